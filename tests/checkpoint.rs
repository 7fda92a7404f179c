//! Checkpoints: a run stopped and resumed ends in the very bits of a run that
//! never stopped (1 and 2 threads, grid and triangulation broad phases);
//! damaged checkpoints are refused with exit code 2 and nothing written; a
//! run killed while checkpointing leaves the previous checkpoint whole; a
//! numerical failure leaves the last checkpoint resumable.

mod common;
use common::on_threads;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use spherodem::checkpoint::resume;
use spherodem::contact::hertz_mindlin::HertzMindlin;
use spherodem::contact::linear::Linear;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

/// A frictional pour of four shapes into a cylinder.
fn pour(steps: u64, broad_phase: &str, extra_output: &str) -> String {
    format!(
        r#"(
    seed: 11,
    time_step: Critical(0.5),
    end: Steps({steps}),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "glass", density: 2500.0, law: (kn: 5000.0, restitution: 0.5, friction: 0.5))],
    species: [
        (name: "ball", material: "glass", shape: Sphere(radius: 0.001)),
        (name: "rod", material: "glass", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002)),
        (name: "flake", material: "glass", shape: EqualVolume(kind: Triangle, l_over_r: 1.0, diameter: 0.002)),
        (name: "chip", material: "glass", shape: EqualVolume(kind: Tetrahedron, l_over_r: 0.6, diameter: 0.002)),
    ],
    particles: [(species: "rod", position: (0.0, 0.0, 0.0025), velocity: (0.0, 0.0, -0.3), angular_velocity: (0.0, 30.0, 0.0))],
    sources: [(region: Cylinder(centre: (0.0, 0.0), radius: 0.005, bottom: 0.003, top: 0.015), rate: 20000.0, count: 80,
               velocity: (0.0, 0.0, -1.0), mix: [("ball", 1.0), ("rod", 1.0), ("flake", 1.0), ("chip", 1.0)])],
    walls: [Cylinder(centre: (0.0, 0.0), radius: 0.008, floor: Some(0.0))],
    broad_phase: {broad_phase},
    output: (every: 100{extra_output}),
)"#
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spherodem-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn build(text: &str) -> Simulation {
    let file = SceneFile::parse(Path::new("pour.ron"), text).unwrap();
    SimulationBuilder::default().build(&file).unwrap()
}

/// Checkpoint bytes after `first` steps on `threads_a` threads, then a
/// resume for `second` steps on `threads_b`. The checkpoint must hold
/// frictional histories (particle and wall contacts) if `histories`.
fn split_run(
    text: &str,
    (first, second): (u64, u64),
    (threads_a, threads_b): (usize, usize),
    histories: bool,
) -> Vec<u8> {
    let path = scratch(&format!("split-{first}-{threads_a}-{threads_b}.ckpt"));
    let sim = on_threads(threads_a, || {
        let mut sim = build(text);
        sim.run(Some(first)).unwrap();
        sim
    });
    let kept = |s: &[glam::DVec3]| s.iter().any(|h| *h != glam::DVec3::ZERO);
    let states = sim
        .contact_states::<Linear>()
        .or(sim.contact_states::<HertzMindlin>())
        .unwrap();
    assert!(
        !histories || (kept(&states.pairs) && kept(&states.walls)),
        "no frictional history at the checkpoint: the test would prove little"
    );
    sim.write_checkpoint(&path).unwrap();
    // The file is streamed from the state, not copied from these bytes:
    // both encodings must be the same.
    assert!(
        std::fs::read(&path).unwrap() == sim.checkpoint().unwrap(),
        "the written checkpoint differs from the state's bytes"
    );
    drop(sim);
    on_threads(threads_b, || {
        let (_, mut sim) = resume(&SimulationBuilder::default(), &path, None).unwrap();
        sim.run(Some(second)).unwrap();
        sim.checkpoint().expect("the scene's text is kept")
    })
}

fn straight_run(text: &str, steps: u64, threads: usize) -> Vec<u8> {
    on_threads(threads, || {
        let mut sim = build(text);
        sim.run(Some(steps)).unwrap();
        sim.checkpoint().expect("the scene's text is kept")
    })
}

#[test]
fn resume_is_bitwise_on_one_and_two_threads() {
    let text = pour(100_000, "Grid()", "");
    let whole = straight_run(&text, 3000, 1);
    assert_eq!(
        whole,
        straight_run(&text, 3000, 2),
        "thread count changed bits"
    );
    for (a, b) in [(1, 1), (2, 2), (1, 2), (2, 1)] {
        assert!(
            split_run(&text, (1500, 1500), (a, b), true) == whole,
            "1500 steps on {a} thread(s) + resume for 1500 on {b} differ from 3000 straight"
        );
    }
}

/// A simulation that let go of its scene's text (as a run without
/// checkpoints does) refuses to take one, writes nothing, and runs on
/// exactly as it would have.
#[test]
fn no_checkpoint_once_the_scene_text_is_released() {
    let text = pour(40, "Grid()", "");
    let path = scratch("released.ckpt");
    let mut kept = build(&text);
    let mut released = build(&text);
    released.release_scene_text();
    assert!(released.scene_text().is_none() && released.checkpoint().is_none());
    let err = released.write_checkpoint(&path).unwrap_err();
    assert!(err.to_string().contains("scene's text"), "{err}");
    assert!(!path.exists() && !path.with_extension("ckpt.tmp").exists());
    kept.run(Some(40)).unwrap();
    released.run(Some(40)).unwrap();
    assert_eq!(kept.particles().position, released.particles().position);
}

#[test]
fn resume_is_bitwise_with_the_triangulation() {
    // The triangulation (and with a skin, the particles' anchors) is
    // carried in the checkpoint and repaired after it.
    for broad in ["Triangulation()", "Triangulation(skin: 0.0)"] {
        let text = pour(100_000, broad, "");
        let whole = straight_run(&text, 150, 2);
        assert!(
            split_run(&text, (100, 50), (2, 1), false) == whole,
            "{broad}"
        );
    }
}

fn bin(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn cli_resume_carries_on_exactly() {
    let scene = scratch("cli.ron");
    let ckpt = scratch("cli.ckpt");
    let extra = format!(", checkpoint: (path: {:?}, every: 500)", ckpt);
    std::fs::write(&scene, pour(2400, "Grid()", &extra)).unwrap();
    let straight = scratch("straight.ckpt");
    let o = bin(&[
        "run".as_ref(),
        scene.as_os_str(),
        "--checkpoint".as_ref(),
        straight.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The scene's checkpoints, stopped at step 1200 (1000 is the last
    // periodic one, 1200 the final).
    let o = bin(&[
        "run".as_ref(),
        scene.as_os_str(),
        "--steps".as_ref(),
        "1200".as_ref(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = scratch("resumed.json");
    let o = bin(&[
        "resume".as_ref(),
        ckpt.as_os_str(),
        "--scene".as_ref(),
        scene.as_os_str(),
        "--summary".as_ref(),
        summary.as_os_str(),
        "--threads".as_ref(),
        "1".as_ref(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read(&ckpt).unwrap() == std::fs::read(&straight).unwrap(),
        "resumed run's final checkpoint differs from the straight run's"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["steps"], 1200, "{s}");
    assert_eq!(s["particles"], 81, "{s}");
}

/// A valid checkpoint of the pour at step 600, and its scene.
fn good_checkpoint(name: &str) -> (PathBuf, PathBuf) {
    let scene = scratch(&format!("{name}.ron"));
    std::fs::write(&scene, pour(600, "Grid()", "")).unwrap();
    let ckpt = scratch(&format!("{name}.ckpt"));
    let o = bin(&[
        "run".as_ref(),
        scene.as_os_str(),
        "--checkpoint".as_ref(),
        ckpt.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    (scene, ckpt)
}

/// `resume` of `bytes` is refused with exit code 2, a message holding
/// `words`, and no output written or overwritten.
#[track_caller]
fn refused(name: &str, bytes: &[u8], scene: Option<&Path>, words: &str) {
    let damaged = scratch(&format!("{name}.damaged"));
    std::fs::write(&damaged, bytes).unwrap();
    let keep = scratch(&format!("{name}.keep"));
    std::fs::write(&keep, b"previous checkpoint").unwrap();
    let (summary, trace) = (
        scratch(&format!("{name}.json")),
        scratch(&format!("{name}.csv")),
    );
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "resume".as_ref(),
        damaged.as_os_str(),
        "--checkpoint".as_ref(),
        keep.as_os_str(),
        "--summary".as_ref(),
        summary.as_os_str(),
        "--trace".as_ref(),
        trace.as_os_str(),
    ];
    if let Some(s) = scene {
        args.extend(["--scene".as_ref(), s.as_os_str()]);
    }
    let o = bin(&args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: {err}");
    assert!(
        err.contains(damaged.to_str().unwrap()),
        "{name}: file not named: {err}"
    );
    assert!(err.contains(words), "{name}: no `{words}` in: {err}");
    assert_eq!(
        std::fs::read(&keep).unwrap(),
        b"previous checkpoint",
        "{name}"
    );
    assert_eq!(
        std::fs::read(&damaged).unwrap(),
        bytes,
        "{name}: input changed"
    );
    assert!(
        !summary.exists() && !trace.exists(),
        "{name}: output written"
    );
}

#[test]
fn damaged_checkpoints_are_refused() {
    let (_, ckpt) = good_checkpoint("damage");
    let good = std::fs::read(&ckpt).unwrap();
    refused("truncated", &good[..good.len() / 2], None, "truncated");
    refused("header-only", &good[..20], None, "truncated");
    refused("empty", b"", None, "not a spherodem checkpoint");
    refused(
        "scene-file",
        pour(10, "Grid()", "").as_bytes(),
        None,
        "not a spherodem checkpoint",
    );
    let mut version = good.clone();
    version[8] = 99;
    refused("version", &version, None, "format version 99");
    for at in [40, good.len() / 3, good.len() - 1] {
        let mut flipped = good.clone();
        flipped[at] ^= 0x10;
        refused(
            &format!("flipped-{at}"),
            &flipped,
            None,
            "checksum mismatch",
        );
    }
    // Another scene is a next stage, which may not change the grains.
    let other = scratch("other.ron");
    let grains = pour(700, "Grid()", "").replace("Sphere(radius: 0.001)", "Sphere(radius: 0.002)");
    std::fs::write(&other, grains).unwrap();
    refused("other-scene", &good, Some(&other), "species[0]: differs");
    // The good file itself resumes.
    let o = bin(&[
        "resume".as_ref(),
        ckpt.as_os_str(),
        "--steps".as_ref(),
        "5".as_ref(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn sigkill_while_checkpointing_leaves_the_previous_one() {
    let scene = scratch("kill.ron");
    std::fs::write(&scene, pour(100_000_000, "Grid()", "")).unwrap();
    let ckpt = scratch("kill.ckpt");
    let tmp = scratch("kill.ckpt.tmp");
    let _ = std::fs::remove_file(&ckpt);
    // A checkpoint every step: a temporary file is being written most of
    // the time.
    let mut child = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .arg("run")
        .arg(&scene)
        .args(["--checkpoint-every", "1", "--checkpoint"])
        .arg(&ckpt)
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let caught = loop {
        if ckpt.exists() && tmp.exists() {
            child.kill().unwrap(); // SIGKILL
            break true;
        }
        if Instant::now() > deadline {
            child.kill().unwrap();
            break false;
        }
        std::thread::sleep(Duration::from_micros(200));
    };
    let _ = child.wait().unwrap();
    assert!(caught, "never saw a checkpoint being written");
    let o = bin(&[
        "resume".as_ref(),
        ckpt.as_os_str(),
        "--steps".as_ref(),
        "20".as_ref(),
    ]);
    assert!(
        o.status.success(),
        "previous checkpoint unusable: {}",
        stderr(&o)
    );
}

#[test]
fn numerical_failure_keeps_the_last_checkpoint() {
    // A ball thrown at the floor so fast that it goes through it, long
    // after the first checkpoints (overlaps only warn here, so that it is
    // the escape that stops the run).
    let text = pour(100_000, "Grid()", "")
        .replace(
            "particles: [",
            "particles: [(species: \"ball\", position: (0.006, 0.0, 0.2), velocity: (0.0, 0.0, -100.0)), ",
        )
        .replace("max_overlap: 5e-5,", "max_overlap: 5e-5, on_overlap: Warn,");
    let scene = scratch("tunnel.ron");
    std::fs::write(&scene, text).unwrap();
    let ckpt = scratch("tunnel.ckpt");
    let run = |args: &[&std::ffi::OsStr]| {
        let o = bin(args);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        let err = stderr(&o);
        let step: u64 = err
            .split("step ")
            .nth(1)
            .and_then(|s| s.split(':').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("no step in: {err}"));
        assert!(err.contains("particle(s) [0] left the container"), "{err}");
        step
    };
    let failed_at = run(&[
        "run".as_ref(),
        scene.as_os_str(),
        "--checkpoint-every".as_ref(),
        "200".as_ref(),
        "--checkpoint".as_ref(),
        ckpt.as_os_str(),
    ]);
    assert!(failed_at > 200, "failed at step {failed_at}");
    // The last checkpoint is from before the failure, and resuming it meets
    // the same failure at the same step.
    let (_, sim) = resume(&SimulationBuilder::default(), &ckpt, None).unwrap();
    assert_eq!(sim.clock().step, (failed_at - 1) / 200 * 200);
    assert_eq!(run(&["resume".as_ref(), ckpt.as_os_str()]), failed_at);
}

#[test]
fn checkpoint_options_are_checked() {
    let scene = scratch("options.ron");
    std::fs::write(&scene, pour(10, "Grid()", "")).unwrap();
    let o = bin(&[
        "run".as_ref(),
        scene.as_os_str(),
        "--checkpoint-every".as_ref(),
        "5".as_ref(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("needs a checkpoint file"),
        "{}",
        stderr(&o)
    );
    let zero = scratch("zero.ron");
    std::fs::write(
        &zero,
        pour(10, "Grid()", ", checkpoint: (path: \"z.ckpt\", every: 0)"),
    )
    .unwrap();
    let o = bin(&["run".as_ref(), zero.as_os_str()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("output.checkpoint.every: must be at least 1"),
        "{}",
        stderr(&o)
    );
}

/// A broken plugin law: finite until the overlap passes 1e-6 m, then NaN
/// (as a square root of a negative number would give).
struct Broken;

impl spherodem::contact::ForceLaw for Broken {
    const NAME: &'static str = "broken";
    type Material = f64;
    type Pair = f64;
    type State = ();

    fn validate(_: &f64) -> Result<(), String> {
        Ok(())
    }

    fn pair(a: &f64, _: &f64, _: &spherodem::contact::PairContext) -> f64 {
        *a
    }

    fn critical_time_step(kn: &f64, c: &spherodem::contact::PairContext) -> f64 {
        2.0 / (kn / c.effective_mass_rotating).sqrt()
    }

    fn keeps_state(_: &f64) -> bool {
        false
    }

    fn force(
        kn: &f64,
        c: &spherodem::contact::ContactContext,
        _: &mut (),
    ) -> spherodem::contact::Interaction {
        spherodem::contact::Interaction::force(
            c.normal * kn * c.overlap * (1e-6 - c.overlap).signum().sqrt(),
        )
    }
}

#[test]
fn nan_stops_the_run_with_ids_and_the_last_checkpoint_replays_it() {
    let scene = r#"(
    time_step: Critical(0.1),
    end: Steps(100000),
    max_overlap: 5e-5,
    gravity: (0.0, 0.0, 0.0),
    force_law: "broken",
    materials: [(name: "m", density: 2500.0, law: 5000.0)],
    species: [(name: "ball", material: "m", shape: Sphere(radius: 0.001))],
    particles: [
        (species: "ball", position: (0.0, 0.0, 0.0)),
        (species: "ball", position: (0.0, 0.0, 0.0021), velocity: (0.0, 0.0, -0.1)),
        (species: "ball", position: (0.01, 0.0, 0.0)),
    ],
)"#;
    let builder = SimulationBuilder::default()
        .add_plugin(spherodem::systems::ForceLawPlugin::<Broken>::default());
    let file = SceneFile::parse(Path::new("broken.ron"), scene).unwrap();
    let mut sim = builder.build(&file).unwrap();
    let ckpt = scratch("broken.ckpt");
    let failure = loop {
        if let Err(f) = sim.step() {
            break f;
        }
        if sim.clock().step.is_multiple_of(50) {
            sim.write_checkpoint(&ckpt).unwrap();
        }
    };
    let step = sim.clock().step;
    match &failure {
        spherodem::failure::Failure::NonFinite { step: s, ids, what } => {
            assert_eq!((*s, ids.as_slice(), *what), (step, &[0, 1][..], "velocity"));
        }
        other => panic!("wrong failure: {other}"),
    }
    assert!(failure.to_string().contains("[0, 1]"), "{failure}");
    // The checkpoint before the failure is whole and meets it again.
    let (_, mut again) = resume(&builder, &ckpt, Some(&file)).unwrap();
    assert_eq!(again.clock().step, (step - 1) / 50 * 50);
    let replayed = again.run(None).unwrap_err();
    assert_eq!(replayed, failure);
}

/// FNV-1a 64, the checkpoint's checksum, written again here.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Checkpoints of a triangulation pour whose state bytes are changed with
/// the checksum recomputed, as a hand-edited or buggy file would be: the
/// resume refuses or accepts them and never panics; an accepted one runs on
/// or stops, within a time bound. Most changes hit the triangulation, the
/// largest part of the state.
#[test]
fn edited_checkpoints_are_refused_or_run_never_panic_on_resume() {
    let text = pour(100_000, "Triangulation()", "");
    let sim = on_threads(1, || {
        let mut sim = build(&text);
        sim.run(Some(150)).unwrap();
        sim
    });
    let good = sim.checkpoint().expect("the scene's text is kept");
    drop(sim);
    let header = 8 + 4 + 8 + 8;
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let (mut refused, mut resumed, mut broke) = (0, 0, 0);
    for case in 0..60 {
        let mut bytes = good.clone();
        for _ in 0..1 + next() % 3 {
            let at = header + (next() as usize) % (bytes.len() - header);
            bytes[at] ^= 1 << (next() % 8);
        }
        let sum = fnv1a(&bytes[header..]);
        bytes[20..28].copy_from_slice(&sum.to_le_bytes());
        let path = scratch(&format!("edited-{case}.ckpt"));
        std::fs::write(&path, &bytes).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let loaded = std::panic::catch_unwind(|| {
                resume(&SimulationBuilder::default(), &path, None).map(|(_, sim)| sim)
            });
            let outcome = match loaded {
                Err(_) => Err("resume panicked"),
                Ok(Err(_)) => Ok(None),
                Ok(Ok(mut sim)) => {
                    // A step may still find the edited state broken: only a
                    // hang is a defect here.
                    let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        let _ = sim.run(Some(3));
                    }));
                    Ok(Some(stepped.is_ok()))
                }
            };
            let _ = tx.send(outcome);
        });
        match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(Ok(Some(true))) => resumed += 1,
            Ok(Ok(Some(false))) => broke += 1,
            Ok(Ok(None)) => refused += 1,
            Ok(Err(what)) => panic!("case {case}: {what}"),
            Err(_) => panic!("case {case}: no answer within 60 s"),
        }
    }
    println!("{refused} refused, {resumed} resumed, {broke} broke a step");
    assert!(
        refused > 0 && resumed > 0,
        "{refused} refused, {resumed} resumed"
    );
}

/// A fixed particle stays fixed across a checkpoint: a pour onto a held
/// ball, stopped and resumed, ends in the bits of the straight run, the
/// ball where it was.
#[test]
fn resume_keeps_fixed_particles() {
    let text = pour(100_000, "Grid()", "").replace(
        "particles: [(species: \"rod\",",
        "particles: [(species: \"ball\", position: (0.004, 0.0, 0.0011), fixed: true), (species: \"rod\",",
    );
    assert!(text.contains("fixed: true"));
    let whole = straight_run(&text, 4000, 1);
    assert!(split_run(&text, (2500, 1500), (1, 2), false) == whole);
    let mut sim = build(&text);
    let mut hits = 0;
    for _ in 0..4000 {
        sim.step().unwrap();
        hits += sim
            .contacts()
            .pairs
            .iter()
            .filter(|c| c.i == 0 || c.j == 0)
            .count();
    }
    assert_eq!(
        sim.particles().position[0],
        glam::DVec3::new(0.004, 0.0, 0.0011)
    );
    assert!(hits > 0, "nothing reached the fixed ball");
}
