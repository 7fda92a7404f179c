//! Staged runs: `resume CKPT --scene NEXT` carries a run on with another
//! scene. The stage starts from the checkpoint's state, bit for bit, with
//! its own walls, motions, sources, end and time step counted from its
//! first step; a stage's checkpoint resumes bitwise; what the grains are
//! made of may not change, and a scene that changes it is refused at its
//! field, with nothing written.

mod common;
use common::{bits, on_threads};

use std::path::{Path, PathBuf};
use std::process::Command;

use spherodem::checkpoint::resume;
use spherodem::contact::linear::Linear;
use spherodem::resources::Walls;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

/// A small drum: `stage` 1 fills it at rest; the others change what
/// `edit` says in that scene's text.
fn drum() -> String {
    r#"(
    seed: 5,
    time_step: Critical(0.5),
    end: Steps(20000),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "glass", density: 2500.0, law: (kn: 10000.0, restitution: 0.5, friction: 0.5, gamma_t: 5000.0))],
    species: [
        (name: "ball", material: "glass", shape: Sphere(radius: 0.001)),
        (name: "rod", material: "glass", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002)),
    ],
    particles: [(species: "ball", position: (0.0, 0.0, -0.008))],
    sources: [(region: Box(min: (-0.0035, -0.005, -0.005), max: (0.0035, 0.005, 0.004)), rate: 100000.0, count: 40,
               mix: [("ball", 1.0), ("rod", 1.0)], velocity: (0.0, 0.0, -0.3))],
    walls: [
        Tube(point: (0.0, 0.0, 0.0), axis: (1.0, 0.0, 0.0), radius: 0.01),
        Plane(point: (-0.006, 0.0, 0.0), normal: (1.0, 0.0, 0.0)),
        Plane(point: (0.006, 0.0, 0.0), normal: (-1.0, 0.0, 0.0)),
    ],
    output: (every: 100),
)"#
    .to_string()
}

/// The drum turning: no source, the walls spinning at 5 rad/s, 2000 steps
/// of a smaller step.
fn turning() -> String {
    let spin = "motion: Some(Spin(centre: (0.0, 0.0, 0.0), axis: (1.0, 0.0, 0.0), rate: 5.0))";
    edit(
        &drum(),
        &[
            ("seed: 5", "seed: 6"),
            ("time_step: Critical(0.5)", "time_step: Critical(0.3)"),
            ("end: Steps(20000)", "end: Steps(2000)"),
            ("radius: 0.01)", &format!("radius: 0.01, {spin})")),
            (
                "normal: (1.0, 0.0, 0.0))",
                &format!("normal: (1.0, 0.0, 0.0), {spin})"),
            ),
            (
                "normal: (-1.0, 0.0, 0.0))",
                &format!("normal: (-1.0, 0.0, 0.0), {spin})"),
            ),
        ],
    )
    .replace(
        &drum()[drum().find("    sources").unwrap()..drum().find("    walls").unwrap()],
        "",
    )
}

/// `text` with each `from` replaced by its `to`, each found.
fn edit(text: &str, changes: &[(&str, &str)]) -> String {
    changes.iter().fold(text.to_string(), |t, (from, to)| {
        assert!(t.contains(from), "{from}");
        t.replacen(from, to, 1)
    })
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spherodem-stages-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn scene(name: &str, text: &str) -> SceneFile {
    let path = scratch(name);
    std::fs::write(&path, text).unwrap();
    SceneFile::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// The filled drum's checkpoint, written once per test binary's caller.
fn filled(name: &str) -> (Simulation, PathBuf) {
    let file = scene(&format!("{name}-fill.ron"), &drum());
    let mut sim = SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"));
    sim.run(None).unwrap();
    let ckpt = scratch(&format!("{name}-fill.ckpt"));
    sim.write_checkpoint(&ckpt).unwrap();
    (sim, ckpt)
}

fn stage(ckpt: &Path, next: &SceneFile) -> Simulation {
    resume(&SimulationBuilder::default(), ckpt, Some(next))
        .unwrap_or_else(|e| panic!("{e}"))
        .1
}

/// The state a comparison looks at, by row.
fn state(sim: &Simulation) -> (Vec<u32>, Vec<u64>, Vec<u64>, Vec<u64>) {
    let p = sim.particles();
    (
        p.id.clone(),
        bits(&p.position),
        bits(&p.velocity),
        bits(&p.angular_momentum),
    )
}

#[test]
fn a_stage_starts_from_the_checkpoint_with_its_own_clock_walls_and_end() {
    let (fill, ckpt) = filled("start");
    let next = scene("start-turn.ron", &turning());
    let mut turn = stage(&ckpt, &next);
    // The very state the fill ended in, on the stage's clock.
    assert_eq!(state(&turn), state(&fill));
    assert_eq!(fill.particle_count(), 41, "the pour placed its 40");
    let (a, b) = (fill.clock(), turn.clock());
    assert_eq!((b.step, b.time.to_bits()), (a.step, a.time.to_bits()));
    assert!(
        (b.dt / a.dt - 0.6).abs() < 1e-12,
        "Critical(0.3) after Critical(0.5)"
    );
    assert_eq!(turn.end_step(), 20000 + 2000);
    // The walls did not move: their contacts keep their springs.
    assert_eq!(turn.contacts().carried_walls, fill.contacts().carried_walls);
    assert!(!turn.contacts().carried_walls.is_empty());
    let before = turn.angular_momentum().x;
    turn.run(None).unwrap();
    assert_eq!(turn.clock().step, 22000);
    let t = turn.clock().time;
    assert!((t - (a.time + 2000.0 * b.dt)).abs() < 1e-12 * t);
    // The turning drum drags the bed round with it: a good part of the
    // angular momentum the bed would have turning with it at 5 rad/s.
    let after = turn.angular_momentum().x;
    let p = turn.particles();
    let with_drum: f64 = (0..p.len())
        .map(|k| {
            let (m, x) = (turn.species()[p.species[k] as usize].mass, p.position[k]);
            5.0 * m * (x.y * x.y + x.z * x.z)
        })
        .sum();
    assert!(
        after > 0.2 * with_drum && before.abs() < 0.05 * with_drum,
        "angular momentum about the axis {before:e} → {after:e}, {with_drum:e} turning with the drum"
    );
}

/// A stage's checkpoint resumes it bit for bit (on another thread count),
/// and the scene's motions and end count from the stage's start, not from
/// the first scene's.
#[test]
fn a_stage_checkpoint_resumes_bitwise() {
    let (_, ckpt) = filled("bitwise");
    let next = scene("bitwise-turn.ron", &turning());
    let mut whole = stage(&ckpt, &next);
    whole.run(None).unwrap();
    let mut first = stage(&ckpt, &next);
    first.run(Some(1000)).unwrap();
    let middle = scratch("bitwise-middle.ckpt");
    first.write_checkpoint(&middle).unwrap();
    let rest = on_threads(2, || {
        let mut rest = stage(&middle, &next);
        assert_eq!(rest.end_step(), 22000);
        rest.run(None).unwrap();
        rest
    });
    assert_eq!(rest.clock().step, 22000);
    assert_eq!(state(&rest), state(&whole));
    assert_eq!(
        rest.contact_states::<Linear>().unwrap().pairs.len(),
        whole.contact_states::<Linear>().unwrap().pairs.len()
    );
}

/// A shaken floor starts its motion at the stage's first step: after one
/// step it is at A sin(2π f dt), where the first scene's clock would have
/// put it anywhere.
#[test]
fn a_stage_moves_its_walls_on_its_own_clock() {
    let (_, ckpt) = filled("shake");
    let text = edit(
        &turning(),
        &[(
            "Plane(point: (-0.006, 0.0, 0.0), normal: (1.0, 0.0, 0.0), motion: Some(Spin(centre: (0.0, 0.0, 0.0), axis: (1.0, 0.0, 0.0), rate: 5.0)))",
            "Plane(point: (-0.006, 0.0, 0.0), normal: (1.0, 0.0, 0.0), motion: Some(Shake(direction: (1.0, 0.0, 0.0), amplitude: 0.0002, frequency: 50.0)))",
        )],
    );
    let next = scene("shake.ron", &text);
    let mut sim = stage(&ckpt, &next);
    // A step moves the walls to its start's time: the second one's is dt.
    sim.step().unwrap();
    sim.step().unwrap();
    let dt = sim.clock().dt;
    let x = match sim.world.resource::<Walls>().0[1] {
        spherodem::geometry::walls::Wall::Plane { point, .. } => point.x,
        w => panic!("{w:?}"),
    };
    let want = -0.006 + 0.0002 * (std::f64::consts::TAU * 50.0 * dt).sin();
    assert!((x - want).abs() < 1e-15, "the plate is at {x}, not {want}");
}

/// A stage's source pours ids after every id the run gave; a stage may
/// trace a grain of an earlier stage; a wall that is not where it was
/// drops its contacts' states, the others keep theirs.
#[test]
fn a_stage_pours_new_ids_and_drops_the_states_of_walls_that_moved() {
    let (fill, ckpt) = filled("pour");
    let text = edit(
        &drum(),
        &[
            ("count: 40", "count: 10"),
            ("radius: 0.01)", "radius: 0.0101)"),
            (
                "output: (every: 100)",
                "output: (every: 100, trace: [3, 50])",
            ),
        ],
    );
    let next = scene("pour.ron", &text);
    let mut sim = stage(&ckpt, &next);
    let tube = |keys: &[(u32, u32)]| keys.iter().filter(|k| k.1 >> 2 == 0).count();
    let before = &fill.contacts().carried_walls;
    assert!(tube(before) > 0, "grains lay on the tube");
    let kept = &sim.contacts().carried_walls;
    assert_eq!(tube(kept), 0);
    assert_eq!(kept.len(), before.len() - tube(before));
    assert_eq!(
        sim.contact_states::<Linear>().unwrap().walls.len(),
        kept.len()
    );
    sim.run(None).unwrap();
    let mut ids = sim.particles().id;
    ids.sort_unstable();
    assert_eq!(ids, (0..51).collect::<Vec<u32>>());
    assert_eq!(sim.poured(), vec![(10, 10)]);
}

/// What a stage may not change is refused at its field in the next scene,
/// exit code 2, and nothing is written.
#[test]
fn a_stage_that_changes_the_grains_is_refused_at_its_field() {
    let (_, ckpt) = filled("refused");
    let cases = [
        (
            "Sphere(radius: 0.001)",
            "Sphere(radius: 0.0011)",
            "species[0]",
        ),
        ("density: 2500.0", "density: 2600.0", "materials[0]"),
        ("max_overlap: 5e-5", "max_overlap: 4e-5", "max_overlap"),
        (
            "position: (0.0, 0.0, -0.008)",
            "position: (0.0, 0.0, -0.007)",
            "particles",
        ),
        (
            "    output:",
            "    broad_phase: Triangulation(),\n    output:",
            "broad_phase",
        ),
    ];
    for (k, (from, to, field)) in cases.into_iter().enumerate() {
        let next = scratch(&format!("refused-{k}.ron"));
        std::fs::write(&next, edit(&drum(), &[(from, to)])).unwrap();
        let out = scratch(&format!("refused-{k}.json"));
        let o = Command::new(env!("CARGO_BIN_EXE_spherodem"))
            .args([
                "resume".as_ref(),
                ckpt.as_os_str(),
                "--scene".as_ref(),
                next.as_os_str(),
            ])
            .args(["--summary".as_ref(), out.as_os_str()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{field}: {err}");
        assert!(
            err.contains(&format!("refused-{k}.ron:")) && err.contains(&format!(": {field}: ")),
            "{field}: {err}"
        );
        assert!(err.contains("a stage keeps"), "{err}");
        assert!(!out.exists(), "{field}: a summary was written");
    }
}

/// The CLI runs a stage to its own end and says so on its last line.
#[test]
fn cli_runs_a_stage() {
    let (_, ckpt) = filled("cli");
    let next = scratch("cli-turn.ron");
    std::fs::write(&next, turning()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .args([
            "resume".as_ref(),
            ckpt.as_os_str(),
            "--scene".as_ref(),
            next.as_os_str(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let last = err.lines().last().unwrap();
    assert!(last.starts_with("2000 steps to t = "), "{last}");
}

/// The shipped two-stage drum: the turning stage may follow the filling
/// one and keeps every wall contact's spring (the walls start turning
/// from where they stood).
#[test]
fn the_shipped_drum_stages_follow_each_other() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let fill = SceneFile::load(&root.join("drum_fill.ron")).unwrap();
    let turn = SceneFile::load(&root.join("drum_turn.ron")).unwrap();
    let kept = spherodem::checkpoint::stage_scene(&fill, &turn).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(kept, vec![true; 3]);
    assert!(fill.scene.walls.iter().chain(&turn.scene.walls).count() == 6);
    assert!(turn.scene.sources.is_empty() && !fill.scene.sources.is_empty());
}
