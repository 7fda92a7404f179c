//! The paper's experiments as shipped: all 1000 grains poured into the
//! cylinder, none leaves it, and the bed comes to rest. Each run takes
//! minutes, so each resumes from a checkpoint its own scene wrote 2000
//! steps before its end (the resume checks that the checkpoint is this
//! scene's, text and all), so that what is asserted is the shipped scene's
//! end.
//!
//! The checkpoints are written again, when the scene or the checkpoint
//! format changes, by
//! `spherodem run scenes/paper_expN.ron --steps S --checkpoint
//! tests/data/paper_expN_near_end.ckpt`, S the scene's steps (from
//! `spherodem check`) less 2000.

use std::path::Path;
use std::process::Command;

use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

/// The kinetic energy below which a bed of the paper's 1000 grains (each of
/// the volume of a 2 mm sphere, of mass `mass`) is at rest.
fn rest(mass: f64) -> f64 {
    let (g, d) = (9.81, 0.002);
    1e-5 * 1000.0 * mass * g * d
}

/// The summary of `spherodem` run with `args` and `--summary`.
fn summary(args: &[&std::ffi::OsStr], name: &str) -> serde_json::Value {
    let path = std::env::temp_dir().join(format!("spherodem-{name}-{}.json", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .args(args)
        .arg("--summary")
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// At rest means here: the bed's kinetic energy is below 1e-5 of N m g d,
/// the work of lifting every grain by its own diameter d (the scene's
/// grains all have the volume of a 2 mm sphere). That is an rms speed of
/// 0.3 % of √(2 g d), what a grain gains falling its own diameter. The
/// four scenes end at 1e-5 to 0.06 of it.
/// A scene's end, as the summary tells it, against the paper's: 1000
/// grains, all inside, at rest, no overlap past ξ_m.
fn assert_poured_and_at_rest(scene: &Path, s: &serde_json::Value) {
    let name = scene.display();
    assert_eq!(s["particles"], 1000, "{name}");
    assert_eq!(s["sources"][0]["poured"], 1000, "{name}");
    assert_eq!(s["outside_walls"], 0, "{name}");
    let sim = SimulationBuilder::default()
        .build(&SceneFile::load(scene).unwrap())
        .unwrap();
    let mass = sim.species()[0].mass;
    assert!(
        sim.species()
            .iter()
            .all(|sp| (sp.mass - mass).abs() < 1e-9 * mass),
        "{name}: the scene's grains have equal volumes"
    );
    let bound = rest(mass);
    let ke = s["kinetic_energy"].as_f64().unwrap();
    assert!(
        ke < bound,
        "{name}: kinetic energy {ke:e} J is not below the rest bound {bound:e} J"
    );
    assert!(s["max_overlap"].as_f64().unwrap() < 5e-5, "{name}");
}

/// A scene's end from its checkpoint 2000 steps before it.
fn from_near_end(n: u32) -> (std::path::PathBuf, serde_json::Value) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene = root.join(format!("scenes/paper_exp{n}.ron"));
    let near = root.join(format!("tests/data/paper_exp{n}_near_end.ckpt"));
    let args = [
        "resume".as_ref(),
        near.as_os_str(),
        "--scene".as_ref(),
        scene.as_os_str(),
    ];
    let s = summary(&args, &format!("exp{n}"));
    assert_eq!(
        s["steps"], 2000,
        "exp. {n} resumed 2000 steps before its end"
    );
    (scene, s)
}

#[test]
fn paper_exp1_ends_poured_and_at_rest() {
    let (scene, s) = from_near_end(1);
    assert_poured_and_at_rest(&scene, &s);
}

#[test]
fn paper_exp2_ends_poured_and_at_rest() {
    let (scene, s) = from_near_end(2);
    assert_poured_and_at_rest(&scene, &s);
}

#[test]
fn paper_exp3_ends_poured_and_at_rest() {
    let (scene, s) = from_near_end(3);
    assert_poured_and_at_rest(&scene, &s);
}

#[test]
fn paper_exp4_ends_poured_and_at_rest() {
    let (scene, s) = from_near_end(4);
    assert_poured_and_at_rest(&scene, &s);
}
