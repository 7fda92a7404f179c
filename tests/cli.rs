//! The command line on bad scenes: a located message (file:line:col: field),
//! exit code 2, and nothing written. And every shipped scene checks.

use std::path::{Path, PathBuf};
use std::process::Command;

const GOOD: &str = r#"(
    time_step: Seconds(1e-6),
    end: Steps(10),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [
        (name: "glass", density: 2500.0, law: (kn: 5000.0, restitution: 0.5, friction: 0.5)),
    ],
    species: [
        (name: "ball", material: "glass", shape: Sphere(radius: 0.001)),
    ],
    particles: [
        (species: "ball", position: (0.0, 0.0, 0.002)),
        (species: "ball", position: (0.0, 0.0, 0.005)),
    ],
    sources: [
        (region: Cylinder(centre: (0.0, 0.0), radius: 0.004, bottom: 0.01, top: 0.02), rate: 1000.0, count: 5, mix: [("ball", 1.0)]),
    ],
    walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0))],
)"#;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_spherodem")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spherodem-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Run `spherodem run` on a scene text; (exit code, stderr, summary exists).
fn run(name: &str, text: &str) -> (i32, String, bool) {
    let scene = scratch(&format!("{name}.ron"));
    std::fs::write(&scene, text).unwrap();
    let summary = scratch(&format!("{name}.json"));
    let trace = scratch(&format!("{name}.csv"));
    let out = Command::new(bin())
        .arg("run")
        .arg(&scene)
        .arg("--summary")
        .arg(&summary)
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap();
    let written = summary.exists() || trace.exists();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        written,
    )
}

/// The scene with `from` replaced by `to`, which must occur once.
fn mutate(from: &str, to: &str) -> String {
    assert_eq!(GOOD.matches(from).count(), 1, "{from}");
    GOOD.replacen(from, to, 1)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .expect("needle in text")
        + 1
}

#[track_caller]
fn refused(name: &str, text: &str, line: usize, field: &str, words: &str) {
    let (code, err, written) = run(name, text);
    assert_eq!(code, 2, "{name}: {err}");
    assert!(!written, "{name}: output written for a bad scene");
    let at = format!("{name}.ron:{line}:");
    assert!(err.contains(&at), "{name}: no `{at}` in: {err}");
    assert!(err.contains(field), "{name}: no field `{field}` in: {err}");
    assert!(
        err.to_lowercase().contains(words),
        "{name}: no `{words}` in: {err}"
    );
}

#[test]
fn good_scene_runs_and_writes() {
    let (code, err, written) = run("good", GOOD);
    assert_eq!(code, 0, "{err}");
    assert!(written);
    let summary = std::fs::read_to_string(scratch("good.json")).unwrap();
    for key in [
        "particles",
        "steps",
        "simulated_time",
        "wall_seconds",
        "us_per_particle_step",
        "cpu_us_per_particle_step",
        "steal",
        "contacts",
        "kinetic_energy",
        "candidate_pairs_per_step",
    ] {
        assert!(summary.contains(key), "summary lacks {key}");
    }
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    let energy = |key: &str| summary[key].as_f64().unwrap();
    assert!(
        energy("kinetic_energy_peak") >= energy("kinetic_energy"),
        "the peak kinetic energy is below the final one"
    );
    if cfg!(target_os = "linux") {
        let cpu = summary["cpu_us_per_particle_step"].as_f64();
        assert!(cpu.is_some_and(|c| c >= 0.0), "CPU time {cpu:?}");
        // None when no clock tick fell within the short run.
        let steal = &summary["steal"];
        assert!(
            steal.is_null() || steal.as_f64().is_some_and(|s| (0.0..=1.0).contains(&s)),
            "steal {steal}"
        );
    }
}

#[test]
fn missing_and_unknown_fields() {
    let t = mutate("    end: Steps(10),\n", "");
    refused("missing", &t, t.lines().count(), ": end:", "missing field");
    let t = mutate("density: 2500.0,", "density: 2500.0, colour: 3,");
    refused(
        "unknown",
        &t,
        line_of(&t, "colour"),
        "materials[0]",
        "colour",
    );
    let t = mutate("friction: 0.5)", "friction: 0.5, stiffness: 1.0)");
    refused(
        "unknown_law_field",
        &t,
        line_of(&t, "stiffness"),
        "materials[0].law",
        "stiffness",
    );
}

#[test]
fn wrong_sizes() {
    let t = mutate("Sphere(radius: 0.001)", "Sphere(radius: -0.001)");
    refused(
        "radius",
        &t,
        line_of(&t, "radius: -0.001"),
        "species[0].shape.radius",
        "radius",
    );
    let t = mutate("density: 2500.0", "density: 0.0");
    refused(
        "density",
        &t,
        line_of(&t, "density: 0.0"),
        "materials[0].density",
        "> 0",
    );
    let t = mutate(
        "density: 2500.0,",
        "density: 2500.0, rolling_friction: -0.1,",
    );
    refused(
        "rolling",
        &t,
        line_of(&t, "rolling_friction"),
        "materials[0].rolling_friction",
        ">= 0",
    );
    let t = mutate("kn: 5000.0", "kn: -5.0");
    refused(
        "stiffness",
        &t,
        line_of(&t, "kn: -5.0"),
        "materials[0].law",
        "kn",
    );
}

#[test]
fn unstable_time_step() {
    let t = mutate("Seconds(1e-6)", "Seconds(1e-3)");
    refused(
        "dt",
        &t,
        line_of(&t, "time_step"),
        "time_step",
        "critical step",
    );
}

#[test]
fn initial_overlap() {
    let t = mutate(
        "position: (0.0, 0.0, 0.005)",
        "position: (0.0, 0.0, 0.0025)",
    );
    refused(
        "overlap",
        &t,
        line_of(&t, "0.0025"),
        "particles[1]",
        "overlaps particle 0",
    );
}

#[test]
fn source_outside_the_container() {
    let t = mutate("radius: 0.004, bottom", "radius: 0.009, bottom");
    refused(
        "source",
        &t,
        line_of(&t, "radius: 0.009"),
        "sources[0].region",
        "outside wall",
    );
}

#[test]
fn unknown_names() {
    let t = mutate("material: \"glass\"", "material: \"steel\"");
    refused(
        "material",
        &t,
        line_of(&t, "steel"),
        "species[0].material",
        "unknown material",
    );
    let t = mutate("[(\"ball\", 1.0)]", "[(\"cube\", 1.0)]");
    refused(
        "species",
        &t,
        line_of(&t, "cube"),
        "sources[0].mix[0]",
        "unknown species",
    );
    let t = mutate("force_law: \"linear\"", "force_law: \"magic\"");
    refused(
        "law",
        &t,
        line_of(&t, "magic"),
        "force_law",
        "unknown force law",
    );
}

#[test]
fn syntax_error_is_located() {
    let t = mutate("rate: 1000.0,", "rate: 1000.0,,");
    refused("syntax", &t, line_of(&t, ",,"), "", "");
}

#[test]
fn shipped_scenes_check() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ron") {
            let out = Command::new(bin())
                .arg("check")
                .arg(&path)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            n += 1;
        }
    }
    assert!(n >= 5);
}

/// `check` reports each species' covering spheres: never more than the
/// paper takes for its shapes (one for the compact ones, 5 for rods of
/// l/r = 3, 9 for l/r = 6), and exactly as many as the library builds.
#[test]
fn paper_scenes_report_at_most_the_papers_covering_spheres() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    for (scene, most) in [
        ("paper_exp1.ron", &[1, 1, 1, 1][..]),
        ("paper_exp2.ron", &[1, 1][..]),
        ("paper_exp3.ron", &[5][..]),
        ("paper_exp4.ron", &[9][..]),
    ] {
        let path = dir.join(scene);
        let out = Command::new(bin())
            .arg("check")
            .arg(&path)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let got: Vec<usize> = text
            .lines()
            .filter_map(|l| l.strip_suffix(" covering sphere(s)"))
            .map(|l| l.rsplit(' ').next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(got.len(), most.len(), "{scene}: {text}");
        for (n, m) in got.iter().zip(most) {
            assert!(
                (1..=*m).contains(n),
                "{scene}: {n} spheres, the paper takes {m}"
            );
        }
        let file = spherodem::scene::SceneFile::load(&path).unwrap();
        let sim = spherodem::sim::SimulationBuilder::default()
            .build(&file)
            .unwrap();
        let built: Vec<usize> = sim.species().iter().map(|s| s.covering.len()).collect();
        assert_eq!(got, built, "{scene}: check reports what the library built");
    }
}

/// A pouring region beyond a wall names the wall as the scene has it: a
/// cylinder with a floor is one entry of two parts.
#[test]
fn a_region_beyond_a_wall_names_the_scene_s_wall() {
    let t = mutate(
        "radius: 0.004, bottom: 0.01, top: 0.02)",
        "radius: 0.004, bottom: -0.01, top: 0.02)",
    );
    refused(
        "region_below_floor",
        &t,
        line_of(&t, "region:"),
        "sources[0].region",
        "reaches outside walls[0] (part 2 of 2)",
    );
}

#[test]
fn bad_walls_and_motions() {
    let wall = "walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0))],";
    let t = mutate(
        wall,
        "walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0)),\n        Tube(point: (0.0, 0.0, 0.0), axis: (0.0, 0.0, 0.0), radius: 0.006)],",
    );
    refused(
        "tube_axis",
        &t,
        line_of(&t, "Tube("),
        "walls[1].axis",
        "non-zero",
    );
    let t = mutate(
        wall,
        "walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0),\n        motion: Some(Shake(direction: (0.0, 0.0, 1.0), amplitude: -0.001, frequency: 10.0)))],",
    );
    refused(
        "shake_amplitude",
        &t,
        line_of(&t, "Shake("),
        "walls[0].motion.amplitude",
        ">= 0",
    );
    let t = mutate(
        wall,
        "walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0),\n        motion: Some(Spin(centre: (0.0, 0.0, 0.0), axis: (0.0, 0.0, 1.0), speed: 1.0)))],",
    );
    refused(
        "spin_field",
        &t,
        line_of(&t, "Spin("),
        "walls[0].motion",
        "speed",
    );
    let t = mutate(
        wall,
        "walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0)),\n        Funnel(outlet: (0.0, 0.0, 0.0), axis: (0.0, 0.0, 1.0), outlet_radius: 0.001, top_radius: 0.004, height: 0.0)],",
    );
    refused(
        "funnel_height",
        &t,
        line_of(&t, "Funnel("),
        "walls[1].height",
        "> 0",
    );
}

/// A run that ends well says so in one line, through a pipe too: its
/// steps, time, particles and kinetic energy, and the files it wrote.
#[test]
fn a_run_ends_with_a_line_of_what_it_did() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/quickstart.ron");
    let summary = std::env::temp_dir().join(format!("spherodem-line-{}.json", std::process::id()));
    let out = Command::new(bin())
        .arg("run")
        .arg(&scene)
        .args(["--steps", "10", "--summary"])
        .arg(&summary)
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("10 steps to t = ")
            && last.contains(" particles, kinetic energy ")
            && last.contains(" J, in ")
            && last.ends_with(&format!("; wrote {}", summary.display())),
        "{err}"
    );
    std::fs::remove_file(&summary).unwrap();
}
