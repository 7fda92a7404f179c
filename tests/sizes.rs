//! Size distributions: a species' classes against the closed forms of the
//! distribution (weights and mean factors of a cut lognormal, a uniform),
//! each class the shape scaled with its own mass properties, and a pour
//! that draws a discrete distribution's fractions.

mod common;
use common::erf;

use std::path::Path;

use spherodem::resources::Sources;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

fn pour(sizes: &str, count: u64) -> String {
    format!(
        r#"(
    seed: 9,
    time_step: Critical(0.5),
    end: Steps(100000000),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 1e4, restitution: 0.5, friction: 0.5))],
    species: [
        (name: "ball", material: "m", shape: Sphere(radius: 0.001), sizes: Some({sizes})),
        (name: "rod", material: "m", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002)),
    ],
    sources: [(region: Box(min: (-0.1, -0.1, 0.01), max: (0.1, 0.1, 0.05)), rate: 1e9, count: {count},
               mix: [("ball", 3.0), ("rod", 1.0)])],
    walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
)"#
    )
}

fn build(text: &str) -> Result<Simulation, String> {
    let file = SceneFile::parse(Path::new("sizes.ron"), text).map_err(|e| e.to_string())?;
    SimulationBuilder::default()
        .build(&file)
        .map_err(|e| e.to_string())
}

/// The source's draw: (species, number fraction) from its cumulative mix.
fn fractions(sim: &Simulation) -> Vec<(u16, f64)> {
    let mix = &sim.world.resource::<Sources>().0[0].mix;
    let mut last = 0.0;
    mix.iter()
        .map(|&(k, c)| {
            let f = c - last;
            last = c;
            (k, f)
        })
        .collect()
}

#[test]
fn lognormal_classes_are_the_cut_distribution() {
    let (median, sigma, min, max, k) = (1.1f64, 0.25f64, 0.5f64, 2.0f64, 16usize);
    let sim = build(&pour(
        &format!("Lognormal(median: {median}, sigma: {sigma}, min: {min}, max: {max})"),
        10,
    ))
    .unwrap();
    let table = sim.species();
    // The ball, the rod, then the ball's 16 classes.
    assert_eq!(table.len(), 2 + k);
    let phi = |x: f64| 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
    let (mu, a, b) = (median.ln(), min.ln(), max.ln());
    let cut = phi((b - mu) / sigma) - phi((a - mu) / sigma);
    let draw = fractions(&sim);
    assert_eq!(draw.len(), k + 1);
    for j in 0..k {
        let (lo, hi) = (
            a + (b - a) * j as f64 / k as f64,
            a + (b - a) * (j + 1) as f64 / k as f64,
        );
        let share = phi((hi - mu) / sigma) - phi((lo - mu) / sigma);
        // The mean factor of the class: E[e^x | lo < x < hi].
        let shifted =
            phi((hi - mu - sigma * sigma) / sigma) - phi((lo - mu - sigma * sigma) / sigma);
        let mean = (mu + sigma * sigma / 2.0).exp() * shifted / share;
        let class = &table[2 + j];
        let factor = class.shape.radius() / 0.001;
        assert!(
            (factor - mean).abs() < 1e-9 * mean,
            "class {j}: factor {factor}, not {mean}"
        );
        assert!(
            (class.mass / table[0].mass - factor.powi(3)).abs() < 1e-12,
            "class {j}: mass"
        );
        assert!((class.inertia.x / table[0].inertia.x - factor.powi(5)).abs() < 1e-12);
        assert_eq!(class.name, format!("ball@{factor:.4}"));
        // Three in four poured grains are balls.
        let (kind, f) = draw[j];
        assert_eq!(kind as usize, 2 + j);
        assert!(
            (f - 0.75 * share / cut).abs() < 1e-10,
            "class {j}: fraction {f}"
        );
    }
    assert_eq!(draw[k].0, 1);
    assert!((draw[k].1 - 0.25).abs() < 1e-12);
}

#[test]
fn uniform_classes_are_equal_and_centred() {
    let sim = build(&pour("Uniform(min: 0.8, max: 1.2, classes: 4)", 10)).unwrap();
    let draw = fractions(&sim);
    for (j, want) in [0.85, 0.95, 1.05, 1.15].into_iter().enumerate() {
        let factor = sim.species()[2 + j].shape.radius() / 0.001;
        assert!((factor - want).abs() < 1e-12);
        assert!((draw[j].1 - 0.75 / 4.0).abs() < 1e-12);
    }
}

/// 600 grains poured from a discrete distribution: the big balls' share of
/// the balls is 3/4 within four standard deviations, and every ball has
/// one of the two sizes.
#[test]
fn a_pour_draws_the_discrete_fractions() {
    let mut sim = build(&pour("Discrete([(0.8, 1.0), (1.25, 3.0)])", 600)).unwrap();
    sim.run(Some(20)).unwrap();
    assert_eq!(sim.particle_count(), 600);
    let table = sim.species();
    let p = sim.particles();
    let radii: Vec<f64> = p
        .species
        .iter()
        .map(|&k| &table[k as usize])
        .filter(|s| s.name.starts_with("ball"))
        .map(|s| s.shape.radius())
        .collect();
    assert!(
        radii.iter().all(|&r| r == 0.0008 || r == 0.00125),
        "{radii:?}"
    );
    let n = radii.len() as f64;
    let big = radii.iter().filter(|&&r| r == 0.00125).count() as f64 / n;
    assert!(
        (big - 0.75).abs() < 4.0 * (0.75 * 0.25 / n).sqrt(),
        "{big} of {n} balls are big"
    );
    assert!((n / 600.0 - 0.75).abs() < 4.0 * (0.75 * 0.25 / 600.0f64).sqrt());
}

#[test]
fn bad_distributions_are_refused_at_their_field() {
    for sizes in [
        "Uniform(min: 1.2, max: 0.8)",
        "Lognormal(median: 1.0, sigma: 0.0, min: 0.5, max: 2.0)",
        "Lognormal(median: 1.0, sigma: 0.01, min: 3.0, max: 4.0)",
        "Discrete([])",
        "Discrete([(1.0, -1.0)])",
        "Uniform(min: 0.5, max: 2.0, classes: 0)",
    ] {
        let e = build(&pour(sizes, 10))
            .err()
            .unwrap_or_else(|| panic!("{sizes}: accepted"));
        assert!(
            e.contains("sizes.ron:9:") && e.contains("species[0].sizes"),
            "{sizes}: {e}"
        );
    }
}
