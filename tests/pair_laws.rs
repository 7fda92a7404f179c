//! Laws per pair of materials (`pair_laws`) and the elasto-plastic law:
//! - Walton & Braun's hysteresis rebounds at √(k₁/k₂), and with Luding's
//!   adhesive branch at its closed form, or sticks;
//! - a run with the elasto-plastic law resumed from a checkpoint ends in
//!   the uninterrupted run's bits (δ_max is in the checkpoint);
//! - in a scene of a linear default and a capillary pair, the wet pair
//!   feels Willett's bridge across a gap and the dry pair nothing;
//! - a scene of two laws runs to the same bits on one and two threads and
//!   through a checkpoint;
//! - a pair given a second law that computes the first's forces moves the
//!   grains as the one-law scene does (the sums' order aside);
//! - a pair law's mistakes are located.

mod common;
use common::{bits, on_threads};

use std::f64::consts::PI;
use std::path::Path;

use spherodem::checkpoint::resume;
use spherodem::contact::plastic::ElastoPlastic;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

const R: f64 = 0.001;
const RHO: f64 = 2500.0;

fn parse(text: &str) -> SceneFile {
    SceneFile::parse(Path::new("pairs.ron"), text).unwrap()
}

fn build(text: &str) -> Simulation {
    SimulationBuilder::default().build(&parse(text)).unwrap()
}

fn mass() -> f64 {
    RHO * 4.0 / 3.0 * PI * R.powi(3)
}

/// A ball at `v` onto a fixed one of the elasto-plastic law: its speed
/// after the contact over `v`, or `None` if it is still in contact after
/// many contact times.
fn plastic_rebound(k1: f64, k2: f64, kc: f64, v: f64) -> Option<f64> {
    let mut sim = build(&format!(
        "(time_step: Critical(0.01), end: Steps(100000000), force_law: \"elasto_plastic\", gravity: (0.0, 0.0, 0.0),
          materials: [(name: \"clay\", density: {RHO}, law: (k1: {k1}, k2: {k2}, kc: {kc}))],
          species: [(name: \"ball\", material: \"clay\", shape: Sphere(radius: {R}))],
          particles: [(species: \"ball\", position: (0.0, 0.0, 0.0), fixed: true),
                      (species: \"ball\", position: ({}, 0.0, 0.0), velocity: ({}, 0.0, 0.0))])",
        2.0 * R * 1.0001,
        -v
    ));
    let mut touched = false;
    for _ in 0..200_000 {
        sim.step().unwrap();
        let touching = !sim.contacts().pairs.is_empty();
        if touching {
            touched = true;
        } else if touched {
            return Some(sim.particles().velocity[1].x / v);
        }
    }
    assert!(touched);
    None
}

/// Luding's rebound for m* = m: loading to δ_max = v √(m/k₁), unloading
/// along k₂ to δ_min = k₂ δ₀/(k₂ + k_c), then along −k_c δ to 0.
fn luding(k1: f64, k2: f64, kc: f64, v: f64) -> f64 {
    let m = mass();
    let peak = v * (m / k1).sqrt();
    let d0 = (1.0 - k1 / k2) * peak;
    let d_min = k2 * d0 / (k2 + kc);
    let out = k1 * k1 * peak * peak / (2.0 * k2)
        - k2 * (d0 - d_min).powi(2) / 2.0
        - kc * d_min * d_min / 2.0;
    (2.0 * out / (m * v * v)).sqrt()
}

#[test]
fn elasto_plastic_impacts_rebound_at_their_closed_forms_or_stick() {
    for (k1, k2, kc) in [
        (5000.0, 5000.0, 0.0),
        (5000.0, 20000.0, 0.0),
        (5000.0, 20000.0, 2000.0),
    ] {
        for v in [0.05, 0.5] {
            let got = plastic_rebound(k1, k2, kc, v).expect("rebounds");
            let want = luding(k1, k2, kc, v);
            if kc == 0.0 {
                assert!(((k1 / k2).sqrt() / want - 1.0).abs() < 1e-12);
            }
            println!("k1 {k1}, k2 {k2}, kc {kc}, v {v}: e = {got:.6}, closed form {want:.6}");
            assert!(
                (got / want - 1.0).abs() < 2e-3,
                "k1 {k1} k2 {k2} kc {kc} v {v}: {got} against {want}"
            );
        }
    }
    // Adhesion past the rebound's energy: the ball stays.
    let (k1, k2, kc) = (5000.0, 20000.0, 50000.0);
    assert!(luding(k1, k2, kc, 0.1).is_nan(), "the closed form sticks");
    assert_eq!(plastic_rebound(k1, k2, kc, 0.1), None);
}

/// A pour into a box: of adhesive clay balls with friction, or (`mixed`)
/// of dry and wet glass balls, whose wet–dry pairs take the capillary law.
fn pour(mixed: bool) -> String {
    let (law, materials, pairs) = if mixed {
        (
            "linear",
            "(name: \"dry\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5, friction: 0.4)),
             (name: \"wet\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5, friction: 0.4))",
            "pair_laws: [(materials: (\"wet\", \"dry\"), law: \"capillary\",
                          parameters: (kn: 5000.0, restitution: 0.5, friction: 0.4, surface_tension: 0.072,
                                       contact_angle: 0.2, bridge_volume: 1e-11))],",
        )
    } else {
        (
            "elasto_plastic",
            "(name: \"dry\", density: 2500.0, law: (k1: 5000.0, k2: 20000.0, kc: 1000.0, friction: 0.4)),
             (name: \"wet\", density: 2500.0, law: (k1: 4000.0, k2: 10000.0, kc: 500.0, friction: 0.3))",
            "",
        )
    };
    format!(
        "(time_step: Critical(0.2), end: Steps(100000000), force_law: \"{law}\", {pairs}
          materials: [{materials}],
          species: [(name: \"dry\", material: \"dry\", shape: Sphere(radius: {R})),
                    (name: \"wet\", material: \"wet\", shape: Sphere(radius: {R}))],
          sources: [(region: Box(min: (-0.004, -0.004, 0.001), max: (0.004, 0.004, 0.009)),
                     rate: 1e6, count: 60, mix: [(\"dry\", 1.0), (\"wet\", 1.0)], velocity: (0.0, 0.0, -0.5))],
          walls: [Box(min: (-0.005, -0.005, 0.0), max: (0.005, 0.005, 0.02))],
          wall_material: \"dry\")"
    )
}

/// The pour run for `steps + more` steps, and for `steps`, looked at
/// (`at_checkpoint`), checkpointed and resumed for `more`: the
/// uninterrupted and the resumed runs.
fn resumed(
    text: &str,
    steps: u64,
    more: u64,
    at_checkpoint: impl FnOnce(&Simulation),
) -> (Simulation, Simulation) {
    let dir = std::env::temp_dir().join(format!(
        "spherodem-pairs-{}-{}",
        std::process::id(),
        text.len()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("pour.ron");
    std::fs::write(&scene, text).unwrap();
    let file = SceneFile::load(&scene).unwrap();
    let mut whole = SimulationBuilder::default().build(&file).unwrap();
    whole.run(Some(steps + more)).unwrap();
    let mut first = SimulationBuilder::default().build(&file).unwrap();
    first.run(Some(steps)).unwrap();
    at_checkpoint(&first);
    let ckpt = dir.join("pour.ckpt");
    first.write_checkpoint(&ckpt).unwrap();
    let (_, mut second) = resume(&SimulationBuilder::default(), &ckpt, None).unwrap();
    second.run(Some(more)).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    (whole, second)
}

fn assert_same_bits(a: &Simulation, b: &Simulation) {
    let (a, b) = (a.particles(), b.particles());
    assert_eq!(a.id, b.id);
    assert_eq!(bits(&a.position), bits(&b.position));
    assert_eq!(bits(&a.velocity), bits(&b.velocity));
    assert_eq!(bits(&a.angular_momentum), bits(&b.angular_momentum));
}

#[test]
fn a_resumed_elasto_plastic_run_ends_in_the_uninterrupted_runs_bits() {
    let text = pour(false);
    let (whole, second) = resumed(&text, 20_000, 20_000, |first| {
        let plastic = first
            .contact_states::<ElastoPlastic>()
            .unwrap()
            .pairs
            .iter()
            .filter(|s| s.peak > 0.0)
            .count();
        assert!(plastic > 10, "{plastic} plastic contacts at the checkpoint");
    });
    assert_same_bits(&whole, &second);
}

#[test]
fn a_wet_pair_feels_the_bridge_across_a_gap_and_a_dry_pair_nothing() {
    let (gamma, theta, volume) = (0.072f64, 0.2f64, 1e-11f64);
    let v = 0.2;
    let mut sim = build(&format!(
        "(time_step: Seconds(1e-7), end: Steps(100000000), force_law: \"linear\", gravity: (0.0, 0.0, 0.0),
          materials: [(name: \"dry\", density: {RHO}, law: (kn: 5000.0, restitution: 0.5)),
                      (name: \"wet\", density: {RHO}, law: (kn: 5000.0, restitution: 0.5))],
          pair_laws: [(materials: (\"dry\", \"wet\"), law: \"capillary\",
                       parameters: (kn: 5000.0, restitution: 1.0, surface_tension: {gamma},
                                    contact_angle: {theta}, bridge_volume: {volume}))],
          species: [(name: \"dry\", material: \"dry\", shape: Sphere(radius: {R})),
                    (name: \"wet\", material: \"wet\", shape: Sphere(radius: {R}))],
          particles: [(species: \"dry\", position: (0.0, 0.0, 0.0), fixed: true),
                      (species: \"dry\", position: ({d}, 0.0, 0.0), velocity: ({v}, 0.0, 0.0)),
                      (species: \"wet\", position: (-{d}, 0.0, 0.0), velocity: (-{v}, 0.0, 0.0))])",
        d = 2.0 * R - 1e-12
    ));
    let dt = 1e-7;
    let s_c = (1.0 + 0.5 * theta) * volume.cbrt();
    let mut steps = 0;
    while steps < 100_000 {
        let before = sim.particles();
        sim.step().unwrap();
        let p = sim.particles();
        steps += 1;
        if steps == 1 {
            continue;
        }
        // The wet ball's pull over the step, from the gap at its start.
        let gap = -before.position[2].x - 2.0 * R;
        if gap > s_c {
            break;
        }
        if gap <= 0.0 {
            continue;
        }
        assert_eq!(
            p.velocity[1], before.velocity[1],
            "the dry pair at a gap of {gap:e} m"
        );
        let hat = gap * (R / volume).sqrt();
        let willett = 2.0 * PI * R * gamma * theta.cos() / (1.0 + 1.05 * hat + 2.5 * hat * hat);
        let want = willett / mass() * dt;
        let got = p.velocity[2].x - before.velocity[2].x;
        assert!(
            (got / want - 1.0).abs() < 1e-9,
            "at a gap of {gap:e} m: {got:e} against {want:e}"
        );
        assert_eq!((p.velocity[2].y, p.velocity[2].z), (0.0, 0.0));
    }
    assert!(steps > 100, "{steps} steps across the gap");
    assert!(
        sim.particles().velocity[2].x < -0.0,
        "the wet ball got away"
    );
}

#[test]
fn a_scene_of_two_laws_keeps_its_bits_across_threads_and_checkpoints() {
    let text = pour(true);
    let one = on_threads(1, || {
        let mut sim = build(&text);
        sim.run(Some(30_000)).unwrap();
        sim
    });
    // On two threads, uninterrupted and through a checkpoint.
    let (two, second) = on_threads(2, || resumed(&text, 15_000, 15_000, |_| {}));
    assert_same_bits(&one, &two);
    assert_same_bits(&two, &second);
    let wet = one
        .contacts()
        .pairs
        .iter()
        .filter(|c| c.overlap < 0.0)
        .count();
    assert!(
        wet > 0,
        "no bridge across a gap: the test would prove little"
    );
}

#[test]
fn a_pair_given_a_law_of_the_same_forces_moves_as_in_one_law() {
    let scene = |pairs: &str| {
        format!(
            "(time_step: Critical(0.2), end: Steps(100000000), force_law: \"linear\", {pairs}
              materials: [(name: \"a\", density: 2500.0, law: (kn: 5000.0, restitution: 1.0, friction: 0.4)),
                          (name: \"b\", density: 2500.0, law: (kn: 5000.0, restitution: 1.0, friction: 0.4))],
              species: [(name: \"a\", material: \"a\", shape: Sphere(radius: {R})),
                        (name: \"b\", material: \"b\", shape: Sphere(radius: {R}))],
              sources: [(region: Box(min: (-0.004, -0.004, 0.001), max: (0.004, 0.004, 0.009)),
                         rate: 1e6, count: 60, mix: [(\"a\", 1.0), (\"b\", 1.0)], velocity: (0.0, 0.0, -0.5))],
              walls: [Box(min: (-0.005, -0.005, 0.0), max: (0.005, 0.005, 0.02))])"
        )
    };
    let mut one = build(&scene(""));
    // k₂ = k₁ and no adhesion: the linear law's elastic spring, its
    // tangential spring and cap, to the bit.
    let mut two = build(&scene(
        "pair_laws: [(materials: (\"a\", \"b\"), law: \"elasto_plastic\",
                      parameters: (k1: 5000.0, k2: 5000.0, friction: 0.4))],",
    ));
    assert_eq!(one.clock().dt, two.clock().dt);
    // Only the sums' order differs, in the last bit, and a pour is chaotic
    // (the first such difference, 1e-19 m near step 2000, grows e-fold in
    // about 150 steps): the pour's first impacts, 3500 steps, keep it far
    // below a picometre.
    let mut met = 0;
    for _ in 0..3500 {
        one.step().unwrap();
        two.step().unwrap();
        met += two.contacts().pairs.len();
    }
    let (a, b) = (one.particles(), two.particles());
    assert_eq!(a.id, b.id);
    assert_eq!(a.id.len(), 60);
    assert!(met > 1000, "{met} contacts over the steps");
    let worst = a
        .position
        .iter()
        .zip(&b.position)
        .map(|(x, y)| (*x - *y).length())
        .fold(0.0, f64::max);
    println!("positions at most {worst:e} m apart");
    assert!(worst < 1e-12, "positions {worst:e} m apart");
}

#[test]
fn a_pair_laws_mistakes_are_located() {
    let scene = |pairs: &str| {
        format!(
            "(time_step: Critical(0.2), end: Steps(10), force_law: \"linear\",
              materials: [(name: \"a\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5)),
                          (name: \"b\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
              pair_laws: [{pairs}],
              species: [(name: \"a\", material: \"a\", shape: Sphere(radius: {R}))])"
        )
    };
    let error = |pairs: &str| {
        SimulationBuilder::default()
            .build(&parse(&scene(pairs)))
            .err()
            .expect("refused")
    };
    let e = error("(materials: (\"a\", \"b\"), law: \"glue\", parameters: ())");
    assert_eq!(e.field, "pair_laws[0].law");
    assert!(
        e.message.contains("unknown force law `glue`"),
        "{}",
        e.message
    );
    let e = error("(materials: (\"a\", \"c\"), law: \"linear\", parameters: ())");
    assert_eq!(e.field, "pair_laws[0].materials");
    let e = error(
        "(materials: (\"a\", \"b\"), law: \"linear\", parameters: (kn: 1.0, restitution: 0.5)),
         (materials: (\"b\", \"a\"), law: \"linear\", parameters: (kn: 1.0, restitution: 0.5))",
    );
    assert_eq!(e.field, "pair_laws[1].materials");
    assert!(e.message.contains("pair_laws[0]"), "{}", e.message);
    let e = error(
        "(materials: (\"a\", \"a\"), law: \"elasto_plastic\", parameters: (k1: 2.0, k2: 1.0))",
    );
    assert_eq!(e.field, "pair_laws[0].parameters");
    assert!(e.message.contains("k2 must be"), "{}", e.message);
    assert!(e.line > 1);
}

#[test]
fn check_names_each_pairs_law() {
    let dir = std::env::temp_dir().join(format!("spherodem-pairs-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("pour.ron");
    std::fs::write(&scene, pour(true)).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .arg("check")
        .arg(&scene)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("  laws: linear; capillary for wet–dry\n"),
        "{text}"
    );
}
