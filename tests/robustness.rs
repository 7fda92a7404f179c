//! Hostile and careless input: a panic in a step ends the run on any
//! thread count; outputs never destroy an input, another output or a
//! non-file; bad output paths are refused before the first step; SIGTERM
//! stops a run as Ctrl-C does; an output that fails mid-run exits 3 with
//! the summary still written; numbers whose use overflows are refused with
//! a located error.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use spherodem::contact::{ContactContext, ForceLaw, Interaction, PairContext};
use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;
use spherodem::systems::ForceLawPlugin;

/// Two balls falling onto a floor, then resting there for `steps` steps.
fn scene(steps: u64, law: &str) -> String {
    format!(
        r#"(
    time_step: Critical(0.2),
    end: Steps({steps}),
    max_overlap: 5e-5,
    force_law: "{law}",
    materials: [(name: "glass", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
    species: [(name: "ball", material: "glass", shape: Sphere(radius: 0.001))],
    particles: [
        (species: "ball", position: (0.0, 0.0, 0.00101)),
        (species: "ball", position: (0.003, 0.0, 0.00101)),
    ],
    walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
)"#
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spherodem-robust-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn spherodem(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The faulty law's material: the linear law's stiffness (its other
/// parameters are passed over).
#[derive(Debug, Clone, serde::Deserialize)]
struct FaultyMaterial {
    kn: f64,
}

/// A law that panics on its first contact, as a bug would.
struct Faulty;

impl ForceLaw for Faulty {
    const NAME: &'static str = "faulty";
    type Material = FaultyMaterial;
    type Pair = f64;
    type State = ();

    fn validate(_: &Self::Material) -> Result<(), String> {
        Ok(())
    }

    fn pair(a: &Self::Material, _: &Self::Material, _: &PairContext) -> f64 {
        a.kn
    }

    fn critical_time_step(kn: &f64, c: &PairContext) -> f64 {
        2.0 / (kn / c.effective_mass_rotating).sqrt()
    }

    fn keeps_state(_: &f64) -> bool {
        false
    }

    fn force(_: &f64, _: &ContactContext, _: &mut ()) -> Interaction {
        panic!("an injected fault")
    }
}

/// A panic inside a step reaches the caller, on one thread and on two
/// (where the idle worker spins between the step's loops and must stop).
#[test]
fn a_panic_in_a_step_ends_the_run_on_any_thread_count() {
    for threads in [1, 2] {
        let (send, receive) = mpsc::channel();
        std::thread::spawn(move || {
            let text = scene(1000, "faulty");
            let file = SceneFile::parse(Path::new("faulty.ron"), &text).unwrap();
            let mut sim = SimulationBuilder::default()
                .add_plugin(ForceLawPlugin::<Faulty>::default())
                .build(&file)
                .unwrap();
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let outcome = pool.install(|| {
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| sim.run(None)))
            });
            let _ = send.send(outcome.is_err());
        });
        let panicked = receive
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("{threads} thread(s): the run hung after a panic"));
        assert!(panicked, "{threads} thread(s): the injected panic was lost");
    }
}

/// Every output that would destroy an input, another output or a
/// non-file, or that cannot be created, is refused with exit code 2 before
/// anything is written.
#[test]
fn outputs_never_overwrite_inputs_or_each_other() {
    let ron = scratch("collide.ron");
    let text = scene(50, "linear");
    std::fs::write(&ron, &text).unwrap();
    let other = scratch("notes.txt");
    std::fs::write(&other, "the user's notes").unwrap();
    let summary = scratch("collide.json");
    let trace = scratch("collide.csv");
    let missing = scratch("no-such-folder").join("s.json");
    let dir = scratch("");
    let cases: Vec<(Vec<&std::ffi::OsStr>, &str)> = vec![
        (vec!["--summary".as_ref(), ron.as_os_str()], "is the input"),
        (vec!["--trace".as_ref(), ron.as_os_str()], "is the input"),
        (
            vec!["--checkpoint".as_ref(), ron.as_os_str()],
            "not a spherodem checkpoint",
        ),
        (
            vec![
                "--trace".as_ref(),
                trace.as_os_str(),
                "--summary".as_ref(),
                trace.as_os_str(),
            ],
            "the same file",
        ),
        (
            vec![
                "--summary".as_ref(),
                summary.as_os_str(),
                "--checkpoint".as_ref(),
                summary.as_os_str(),
            ],
            "the same file",
        ),
        (
            vec!["--checkpoint".as_ref(), other.as_os_str()],
            "not a spherodem checkpoint",
        ),
        (
            vec!["--summary".as_ref(), missing.as_os_str()],
            "folder does not exist",
        ),
        (
            vec!["--summary".as_ref(), dir.as_os_str()],
            "is a directory",
        ),
        (
            vec!["--trace".as_ref(), "/dev/null".as_ref()],
            "not a regular file",
        ),
    ];
    for (extra, says) in cases {
        let _ = std::fs::remove_file(&summary);
        let _ = std::fs::remove_file(&trace);
        let mut args: Vec<&std::ffi::OsStr> = vec!["run".as_ref(), ron.as_os_str()];
        args.extend(extra.iter().copied());
        let o = spherodem(&args);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{extra:?}: {}", stderr(&o));
        assert_eq!(std::fs::read_to_string(&ron).unwrap(), text, "{extra:?}");
        assert_eq!(std::fs::read_to_string(&other).unwrap(), "the user's notes");
        assert!(
            !summary.exists() && !trace.exists(),
            "{extra:?} wrote an output"
        );
    }
    // A checkpoint may carry on in the file it was resumed from.
    let ckpt = scratch("carry.ckpt");
    let o = spherodem(&[
        "run".as_ref(),
        ron.as_os_str(),
        "--checkpoint".as_ref(),
        ckpt.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = spherodem(&[
        "resume".as_ref(),
        ckpt.as_os_str(),
        "--steps".as_ref(),
        "10".as_ref(),
        "--checkpoint".as_ref(),
        ckpt.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // But the summary may not replace it.
    let o = spherodem(&[
        "resume".as_ref(),
        ckpt.as_os_str(),
        "--summary".as_ref(),
        ckpt.as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// A run of the two balls that would go on for ever, checkpointing every
/// 1000 steps to `ckpt` and summarising to `summary`, returned once its
/// first checkpoint is written (within two minutes).
fn endless_run(name: &str, ckpt: &Path, summary: &Path) -> std::process::Child {
    let ron = scratch(&format!("{name}.ron"));
    std::fs::write(&ron, scene(100_000_000, "linear")).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .arg("run")
        .arg(&ron)
        .args(["--checkpoint-every", "1000", "--checkpoint"])
        .arg(ckpt)
        .arg("--summary")
        .arg(summary)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !ckpt.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "{} never appeared",
            ckpt.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

/// SIGTERM, as a batch scheduler sends, stops a run as Ctrl-C does: exit
/// code 1, the summary written, a final checkpoint that resumes.
#[test]
fn sigterm_stops_a_run_with_its_outputs() {
    let (ckpt, summary) = (scratch("term.ckpt"), scratch("term.json"));
    let child = endless_run("term", &ckpt, &summary);
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let failure = report["failure"].as_str().unwrap_or_default();
    assert!(failure.contains("interrupted"), "{report}");
    let o = spherodem(&[
        "resume".as_ref(),
        ckpt.as_os_str(),
        "--steps".as_ref(),
        "10".as_ref(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A checkpoint folder that vanishes mid-run: the run stops at the next
/// checkpoint with exit code 3, names the step, leaves no temporary file
/// and still writes its summary.
#[test]
fn an_output_failing_mid_run_exits_3_with_the_summary() {
    let folder = scratch("vanishing");
    std::fs::create_dir_all(&folder).unwrap();
    let (ckpt, summary) = (folder.join("v.ckpt"), scratch("vanish.json"));
    let child = endless_run("vanish", &ckpt, &summary);
    // The run may be writing its next checkpoint into the folder meanwhile:
    // take it away until it stays away.
    let start = Instant::now();
    while folder.exists() {
        let _ = std::fs::remove_dir_all(&folder);
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "cannot remove {}",
            folder.display()
        );
    }
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("step "), "{}", stderr(&out));
    assert!(!folder.exists(), "a temporary file was left behind");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(
        report["output_errors"].as_array().map(Vec::len),
        Some(1),
        "{report}"
    );
}

/// Numbers whose use overflows (a density whose mass rounds to 0, a time
/// that needs 1e30 steps, a domain beyond the coordinates the predicates
/// can square) and repeated trace ids are refused by `check`, located.
#[test]
fn overflowing_numbers_are_refused_with_a_located_error() {
    let good = scene(50, "linear");
    let cases = [
        ("density: 2500.0", "density: 1e-320", "species[0]"),
        ("end: Steps(50)", "end: Time(1e30)", "end"),
        (
            "walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))]",
            "walls: [Box(min: (-1.0, -1.0, 0.0), max: (1e62, 1.0, 1.0))]",
            "walls[0].max",
        ),
        (
            "(species: \"ball\", position: (0.0, 0.0, 0.00101))",
            "(species: \"ball\", position: (0.0, 0.0, 0.00101), orientation: (1e200, 0.0, 0.0, 0.0))",
            "",
        ),
        (
            "end: Steps(50),",
            "end: Steps(50), output: (trace: [1, 0, 1]),",
            "output.trace[2]",
        ),
        (
            "end: Steps(50),",
            "end: Steps(50), output: (trace: Every),",
            "output.trace",
        ),
    ];
    for (from, to, field) in cases {
        let text = good.replacen(from, to, 1);
        assert_ne!(text, good, "{from}");
        let ron = scratch("overflow.ron");
        std::fs::write(&ron, &text).unwrap();
        let o = spherodem(&["check".as_ref(), ron.as_os_str()]);
        if field.is_empty() {
            // A huge but finite quaternion is only a scale: accepted.
            assert!(o.status.success(), "{to}: {}", stderr(&o));
        } else {
            assert_eq!(o.status.code(), Some(2), "{to}: {}", stderr(&o));
            assert!(stderr(&o).contains(field), "{to}: {}", stderr(&o));
        }
    }
}

/// A direction of any finite length means its direction: a floor whose
/// normal is 1e200 long holds the balls exactly as a unit normal does.
#[test]
fn huge_direction_vectors_keep_their_direction() {
    let run = |normal: &str| {
        let text = scene(300, "linear").replace("normal: (0.0, 0.0, 1.0)", normal);
        let file = SceneFile::parse(Path::new("dir.ron"), &text).unwrap();
        let mut sim = SimulationBuilder::default().build(&file).unwrap();
        sim.run(None).unwrap();
        sim.particles().position.clone()
    };
    assert_eq!(
        run("normal: (0.0, 0.0, 1e200)"),
        run("normal: (0.0, 0.0, 1.0)")
    );
}

/// A pour rate past the integers' range pours its whole count, not one.
#[test]
fn a_huge_pour_rate_pours_the_count() {
    let text = scene(3, "linear").replace(
        "walls:",
        "sources: [(region: Box(min: (-0.01, -0.01, 0.004), max: (0.01, 0.01, 0.02)), rate: 1e30, count: 6, mix: [(\"ball\", 1.0)])],\n    walls:",
    );
    let file = SceneFile::parse(Path::new("rate.ron"), &text).unwrap();
    let mut sim = SimulationBuilder::default().build(&file).unwrap();
    sim.run(None).unwrap();
    assert_eq!(sim.particle_count(), 2 + 6);
}

/// What the parser reads the locator reads alike: a raw-string material
/// name holding quotes and brackets, and a nested block comment, leave a
/// later error located at its field; a byte-order mark is passed over; a
/// byte that is not UTF-8 is named at its line and column.
#[test]
fn the_locator_reads_what_the_parser_reads() {
    let text = scene(10, "linear")
        .replace("name: \"glass\"", "name: r#\"glass \"(A)\" /* x\"#")
        .replace("material: \"glass\"", "material: r#\"glass \"(A)\" /* x\"#")
        .replace(
            "    species:",
            "    /* a comment /* nested */ radius: 1.0, */\n    species:",
        )
        .replace("Sphere(radius: 0.001)", "Sphere(radius: -0.001)");
    let ron = scratch("raw.ron");
    std::fs::write(&ron, &text).unwrap();
    let o = spherodem(&["check".as_ref(), ron.as_os_str()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let line = 1 + text[..text.find("radius: -0.001").unwrap()]
        .matches('\n')
        .count();
    let want = format!("raw.ron:{line}:");
    assert!(
        stderr(&o).contains(&want) && stderr(&o).contains("species[0].shape"),
        "{}",
        stderr(&o)
    );

    let bom = scratch("bom.ron");
    let mut bytes = b"\xEF\xBB\xBF".to_vec();
    bytes.extend_from_slice(scene(10, "linear").as_bytes());
    std::fs::write(&bom, &bytes).unwrap();
    let o = spherodem(&["check".as_ref(), bom.as_os_str()]);
    assert!(o.status.success(), "{}", stderr(&o));

    let latin = scratch("latin.ron");
    let mut bytes = scene(10, "linear").into_bytes();
    let at = bytes.iter().position(|&b| b == b'g').unwrap();
    bytes[at] = 0xE9;
    std::fs::write(&latin, &bytes).unwrap();
    let o = spherodem(&["check".as_ref(), latin.as_os_str()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let before = &bytes[..at];
    let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
    let col = 1 + before.iter().rev().take_while(|&&b| b != b'\n').count();
    assert!(
        stderr(&o).contains(&format!("latin.ron:{line}:{col}:")) && stderr(&o).contains("0xE9"),
        "{}",
        stderr(&o)
    );
}

/// `--connect` with no viewer listening gives up within seconds, with exit
/// code 3 and the reason, instead of waiting on a flush for ever.
#[cfg(feature = "recording")]
#[test]
fn connect_without_a_viewer_gives_up() {
    let ron = scratch("connect.ron");
    std::fs::write(&ron, scene(200, "linear")).unwrap();
    let start = Instant::now();
    let o = spherodem(&["run".as_ref(), ron.as_os_str(), "--connect".as_ref()]);
    assert!(
        start.elapsed() < Duration::from_secs(60),
        "took {:?}",
        start.elapsed()
    );
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("recording"), "{}", stderr(&o));
}

/// A source whose region cannot hold its count by the scene's end says so
/// on stderr and in the summary.
#[test]
fn a_source_short_of_its_count_says_so() {
    let text = scene(200, "linear").replace(
        "walls:",
        "sources: [(region: Box(min: (-0.0025, -0.0025, 0.004), max: (0.0025, 0.0025, 0.0065)), rate: 1e6, count: 50, mix: [(\"ball\", 1.0)])],\n    walls:",
    );
    let (ron, summary) = (scratch("short.ron"), scratch("short.json"));
    std::fs::write(&ron, text).unwrap();
    let o = spherodem(&[
        "run".as_ref(),
        ron.as_os_str(),
        "--summary".as_ref(),
        summary.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("sources[0] poured"), "{}", stderr(&o));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let poured = report["sources"][0]["poured"].as_u64().unwrap();
    assert!(
        poured < 50 && report["sources"][0]["count"] == 50,
        "{report}"
    );
    assert_eq!(report["particles"].as_u64(), Some(2 + poured));
}

/// A law that does not say how it meets a rigid wall refuses a scene that
/// asks for rigid walls, naming the field.
#[test]
fn rigid_walls_need_a_law_that_has_them() {
    let text = scene(10, "faulty").replace(
        "    walls:",
        "    rigid_walls: Some((friction: 0.3, restitution: 0.8)),\n    walls:",
    );
    let file = SceneFile::parse(Path::new("rigid.ron"), &text).unwrap();
    let err = SimulationBuilder::default()
        .add_plugin(ForceLawPlugin::<Faulty>::default())
        .build(&file)
        .err()
        .expect("refused");
    assert!(err.to_string().contains("rigid_walls"), "{err}");
    assert!(err.to_string().contains("no rigid walls"), "{err}");
}
