//! The bed's measures against closed forms: a simple cubic lattice's
//! packing fraction and coordination number, the stress of a column at
//! rest (the whole column's and its bottom grain's, from its weight), and
//! the mass of grains falling through a plane.

use std::f64::consts::PI;
use std::path::Path;

use spherodem::measure::Value;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

fn build(text: &str) -> Simulation {
    let file = SceneFile::parse(Path::new("measures.ron"), text).unwrap_or_else(|e| panic!("{e}"));
    SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"))
}

fn values(sim: &Simulation) -> Vec<Value> {
    sim.world
        .resource::<spherodem::measure::Measures>()
        .last
        .iter()
        .map(|m| m.value)
        .collect()
}

/// An n³ simple cubic lattice of spheres of radius r at spacing a = 2r −
/// δ, no gravity. The packing fraction of a box of 4³ cells whose faces
/// pass through sphere centres is that of the lattice, 4/3 π r³ / a³ (its
/// grains are cut in halves, quarters and eighths, which the sampling
/// estimates); every sphere touches its lattice neighbours, so the
/// coordination number is 6 (n − 1)/n.
#[test]
fn a_lattice_has_its_packing_fraction_and_coordination() {
    let (n, r, delta) = (6, 0.001, 2e-6);
    let a = 2.0 * r - delta;
    let mut particles = String::new();
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                particles += &format!(
                    "(species: \"ball\", position: ({:e}, {:e}, {:e})),",
                    i as f64 * a,
                    j as f64 * a,
                    k as f64 * a
                );
            }
        }
    }
    let (lo, hi) = (a, 5.0 * a);
    let text = format!(
        r#"(
    gravity: (0.0, 0.0, 0.0),
    time_step: Critical(0.2),
    end: Steps(10),
    max_overlap: 1e-5,
    force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 1e4, restitution: 0.5, friction: 0.5))],
    species: [(name: "ball", material: "m", shape: Sphere(radius: {r}))],
    particles: [{particles}],
    output: (every: 1),
    measures: [
        Packing(region: Box(min: ({lo:e}, {lo:e}, {lo:e}), max: ({hi:e}, {hi:e}, {hi:e})), samples: 40000),
        Coordination(),
        Coordination(region: Some(Box(min: ({lo:e}, {lo:e}, {lo:e}), max: ({hi:e}, {hi:e}, {hi:e})))),
    ],
)"#
    );
    let mut sim = build(&text);
    sim.run(Some(1)).unwrap();
    let v = values(&sim);
    let lattice = 4.0 / 3.0 * PI * r.powi(3) / a.powi(3);
    let Value::Packing { fraction, error } = v[0] else {
        panic!("{:?}", v[0])
    };
    assert!(error > 0.0 && error < 3e-4, "error {error}");
    assert!(
        (fraction - lattice).abs() < 4.0 * error,
        "packing {fraction} ± {error}, the lattice's {lattice}"
    );
    assert!((fraction - lattice).abs() < 1e-3);
    let Value::Coordination {
        mean,
        particles,
        walls,
    } = v[1]
    else {
        panic!("{:?}", v[1])
    };
    assert_eq!(particles, n * n * n);
    assert!(
        (mean - 6.0 * (n - 1) as f64 / n as f64).abs() < 1e-12,
        "{mean}"
    );
    assert_eq!(walls, 0.0);
    // Inside, every sphere has its six.
    let Value::Coordination {
        mean, particles, ..
    } = v[2]
    else {
        panic!()
    };
    assert_eq!(particles, 5 * 5 * 5 - 3 * 5 * 5 + 3 * 5 - 1);
    assert!((mean - 6.0).abs() < 1e-12, "{mean}");
}

/// Five balls stacked on a floor in a frictionless tube, come to rest. The
/// stress of a region holding the whole column: σ_zz V = −Σ m g z_p (the
/// floor's contacts sit at z = 0); of a region holding the bottom ball
/// only: σ_zz V = −(2k − 1) r m g for k balls (the floor's k m g and the
/// ball above's (k − 1) m g, each at a lever r).
#[test]
fn a_column_at_rest_has_the_stress_of_its_weight() {
    let (r, k, g) = (0.001, 5, 9.81);
    let balls: String = (0..k)
        .map(|i| {
            format!(
                "(species: \"ball\", position: (0.0, 0.0, {:e})),",
                r + 2.0 * r * i as f64
            )
        })
        .collect();
    let top = 2.0 * r * k as f64;
    let text = format!(
        r#"(
    gravity: (0.0, 0.0, -{g}),
    time_step: Critical(0.2),
    end: Steps(100000000),
    max_overlap: 1e-4,
    force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 1e4, restitution: 0.3, friction: 0.0))],
    species: [(name: "ball", material: "m", shape: Sphere(radius: {r}))],
    particles: [{balls}],
    walls: [Cylinder(centre: (0.0, 0.0), radius: {tube:e}, floor: Some(0.0))],
    output: (every: 1000),
    measures: [
        Stress(region: Box(min: (-0.002, -0.002, -0.0001), max: (0.002, 0.002, {top:e}))),
        Stress(region: Box(min: (-0.002, -0.002, -0.0001), max: (0.002, 0.002, {slab:e}))),
    ],
)"#,
        tube = 1.05 * r,
        slab = 1.5 * r,
    );
    let mut sim = build(&text);
    let steps = (0.3 / sim.clock().dt / 1000.0).ceil() as u64 * 1000;
    sim.run(Some(steps)).unwrap();
    assert!(
        sim.kinetic_energy() < 1e-15,
        "not at rest: {:e} J",
        sim.kinetic_energy()
    );
    let m = sim.species()[0].mass;
    let p = sim.particles();
    let weight_moment: f64 = p.position.iter().map(|x| m * g * x.z).sum();
    let v = values(&sim);
    let volume = |h: f64| 0.004 * 0.004 * (h + 0.0001);
    let Value::Stress { tensor, pressure } = v[0] else {
        panic!()
    };
    let want = -weight_moment / volume(top);
    assert!(
        (tensor[2][2] - want).abs() < 1e-6 * want.abs(),
        "σ_zz {} vs {want}",
        tensor[2][2]
    );
    assert!(
        (pressure + tensor[2][2] / 3.0).abs() < 1e-9 * want.abs(),
        "only σ_zz bears the weight"
    );
    let Value::Stress { tensor, .. } = v[1] else {
        panic!()
    };
    let want = -(2 * k - 1) as f64 * r * m * g / volume(1.5 * r);
    // The contact point of two balls is at their overlaps' middle, off r
    // by δ/2: 1e-3 of it.
    assert!(
        (tensor[2][2] - want).abs() < 2e-3 * want.abs(),
        "bottom σ_zz {} vs {want}",
        tensor[2][2]
    );
}

/// 40 balls poured above a plane, falling through it: the mass through it
/// along −z is theirs, 40 m, and none is counted twice.
#[test]
fn falling_grains_carry_their_mass_through_a_plane() {
    let text = r#"(
    seed: 3,
    time_step: Critical(0.2),
    end: Steps(100000000),
    max_overlap: 1e-4,
    force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 1e4, restitution: 0.5, friction: 0.5))],
    species: [(name: "ball", material: "m", shape: Sphere(radius: 0.001))],
    sources: [(region: Box(min: (-0.02, -0.02, 0.01), max: (0.02, 0.02, 0.02)), rate: 1e9, count: 40,
               mix: [("ball", 1.0)], velocity: (0.0, 0.0, -0.5))],
    output: (every: 500),
    measures: [Flow(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, -1.0))],
)"#;
    let mut sim = build(text);
    let steps = (0.15 / sim.clock().dt / 500.0).ceil() as u64 * 500;
    sim.run(Some(steps)).unwrap();
    assert!(sim.particles().position.iter().all(|x| x.z < -0.001));
    let m = sim.species()[0].mass;
    let Value::Flow { mass, rate } = values(&sim)[0] else {
        panic!()
    };
    assert!(
        (mass - 40.0 * m).abs() < 1e-9 * m,
        "{mass} kg, not {}",
        40.0 * m
    );
    assert_eq!(rate, 0.0, "none crosses at the end");
}

#[test]
fn bad_measures_are_refused_at_their_field() {
    for (measure, field) in [
        (
            "Packing(region: Box(min: (0.0, 0.0, 0.0), max: (0.0, 1.0, 1.0)))",
            "measures[0].region",
        ),
        (
            "Packing(region: Box(min: (0.0, 0.0, 0.0), max: (1.0, 1.0, 1.0)), samples: 0)",
            "measures[0].samples",
        ),
        (
            "Flow(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 0.0))",
            "measures[0].normal",
        ),
    ] {
        let text = format!(
            r#"(time_step: Critical(0.2), end: Steps(10), max_overlap: 1e-4, force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 1e4, restitution: 0.5, friction: 0.5))],
    species: [(name: "ball", material: "m", shape: Sphere(radius: 0.001))],
    measures: [{measure}])"#
        );
        let file = SceneFile::parse(Path::new("m.ron"), &text).unwrap();
        let e = SimulationBuilder::default()
            .build(&file)
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains(&format!(": {field}: ")), "{e}");
    }
}
