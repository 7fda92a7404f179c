//! The paper's first experiment, run as a user would: all 1000 grains poured
//! into the cylinder, none leaves it, and the bed comes to rest.

use std::path::Path;
use std::process::Command;

use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

/// At rest means here: the bed's kinetic energy is below 1e-5 of N m g d,
/// the work of lifting every grain by its own diameter d (the scene's
/// grains all have the volume of a 2 mm sphere). That is an rms speed of
/// 0.3 % of √(2 g d), what a grain gains falling its own diameter. What is
/// left at the end is a few grains spinning on a contact or rocking on the
/// floor; over seeds 0–5 it ended at about 0.02–0.3 of this bound.
#[test]
fn paper_exp1_pours_and_comes_to_rest() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene = root.join("scenes/paper_exp1.ron");
    let summary = std::env::temp_dir().join(format!("spherodem-exp1-{}.json", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .arg("run")
        .arg(&scene)
        .arg("--summary")
        .arg(&summary)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["particles"], 1000);
    assert_eq!(s["outside_walls"], 0);
    let sim = SimulationBuilder::default()
        .build(&SceneFile::load(&scene).unwrap())
        .unwrap();
    let mass = sim.species()[0].mass;
    assert!(
        sim.species()
            .iter()
            .all(|sp| (sp.mass - mass).abs() < 1e-9 * mass),
        "the scene's grains have equal volumes"
    );
    let (g, d) = (9.81, 0.002);
    let bound = 1e-5 * 1000.0 * mass * g * d;
    let ke = s["kinetic_energy"].as_f64().unwrap();
    assert!(
        ke < bound,
        "kinetic energy {ke:e} J is not below the rest bound {bound:e} J"
    );
    assert!(s["max_overlap"].as_f64().unwrap() < 5e-5);
}
