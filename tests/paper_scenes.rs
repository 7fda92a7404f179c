//! The paper's first experiment, run as a user would: all 1000 grains poured
//! into the cylinder, none leaves it, and the bed comes to rest.

use std::path::Path;
use std::process::Command;

/// The end's kinetic energy is partly chance: one to three grains rocking
/// on the floor, fed by the barycenter rule, hold most of it, and with the
/// code of 2026-12-20 one seed in five ends above 1e-6 of the peak (the
/// README's account of exp. 1). A change to the last bits of non-spherical
/// motion can fail this test with nothing else wrong.
#[test]
fn paper_exp1_pours_and_comes_to_rest() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let summary = std::env::temp_dir().join(format!("spherodem-exp1-{}.json", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .arg("run")
        .arg(root.join("scenes/paper_exp1.ron"))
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
    let (ke, peak) = (
        s["kinetic_energy"].as_f64().unwrap(),
        s["kinetic_energy_peak"].as_f64().unwrap(),
    );
    assert!(
        ke < 1e-6 * peak,
        "kinetic energy {ke:e} J is not below 1e-6 of its peak {peak:e} J"
    );
    assert!(s["max_overlap"].as_f64().unwrap() < 5e-5);
}
