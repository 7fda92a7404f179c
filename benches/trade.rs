//! The speed/accuracy trade, measured: what each accuracy knob costs and
//! what it changes, against a reference run with a 10× smaller step.
//!
//! Two cases.
//! - A single impact: two spheres head on, no gravity, each law, the time
//!   step swept as fractions of the critical step. Error: the rebound ratio
//!   against the reference run's; energy drift: |ΔE|/E per simulated second
//!   over 50 elastic impacts (e = 1) in a box; the error's order in the
//!   step, from a least-squares line through log error against log step.
//! - A poured bed: 200 spheres and spherosegments (l/r = 3) poured into a
//!   12 mm cylinder and left to settle (0.3 s). Knobs: the time step, the
//!   force law, the broad phase, ξ_m (which sets the covering spheres per
//!   rod: 4 at 5e-5 m, more below), friction (tangential history) off, and
//!   two threads. Metrics at the end: packing fraction of the bed's core,
//!   contact count, mean and largest overlap, each the mean over four seeds
//!   with its spread (a pour is chaotic: a changed step acts like a new
//!   seed, so only a shift beyond the spread is the knob's doing); cost in
//!   seconds per run and µs per particle-step. The reference is the base
//!   setting at a 10× smaller step; a run at half the reference's step
//!   checks that the reference has converged.
//!
//!   cargo bench --bench trade
//!
//! prints the two tables (markdown) and writes `target/trade/trade.csv` and
//! `trade.png` (the shift of the bed's mean overlap against cost).

#[path = "support/plot.rs"]
mod plot;

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use plot::{Series, chart, linear_fit};
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

fn build(text: &str) -> Simulation {
    let file = SceneFile::parse(Path::new("trade.ron"), text).unwrap_or_else(|e| panic!("{e}"));
    SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The material of a law, near the same stiffness (k_n ≈ 1e4 N/m at an
/// overlap of 1e-5 m between 1 mm spheres for Hertz–Mindlin).
fn material(law: &str, restitution: f64, friction: f64) -> String {
    match law {
        "linear" => format!(
            "(name: \"glass\", density: 2500.0, law: (kn: 10000.0, restitution: {restitution}, friction: {friction}, gamma_t: 5000.0))"
        ),
        _ => format!(
            "(name: \"glass\", density: 2500.0, law: (young: 1.3e8, poisson: 0.3, restitution: {restitution}, friction: {friction}))"
        ),
    }
}

/// Two spheres head on at ±0.5 m/s: the rebound speed ratio.
fn impact(law: &str, fraction: f64) -> f64 {
    let text = format!(
        r#"(time_step: Critical({fraction}), end: Steps(100000000), max_overlap: 1e-4,
            gravity: (0.0, 0.0, 0.0), force_law: "{law}",
            materials: [{}],
            species: [(name: "s", material: "glass", shape: Sphere(radius: 0.001))],
            particles: [(species: "s", position: (-0.00101, 0.0, 0.0), velocity: (0.5, 0.0, 0.0)),
                        (species: "s", position: (0.00101, 0.0, 0.0), velocity: (-0.5, 0.0, 0.0))])"#,
        material(law, 0.5, 0.0)
    );
    let mut sim = build(&text);
    let mut seen = false;
    loop {
        sim.step().unwrap();
        let touching = !sim.contacts().pairs.is_empty();
        if seen && !touching {
            break;
        }
        seen |= touching;
    }
    let v = &sim.bodies().velocity;
    (v[1].x - v[0].x) / 1.0
}

/// |ΔE|/E per simulated second: two elastic spheres bouncing in a 6 mm box,
/// no gravity, for 50 impacts' worth of time.
fn drift(law: &str, fraction: f64) -> f64 {
    let text = format!(
        r#"(time_step: Critical({fraction}), end: Steps(100000000), max_overlap: 1e-4,
            gravity: (0.0, 0.0, 0.0), force_law: "{law}",
            materials: [{}],
            species: [(name: "s", material: "glass", shape: Sphere(radius: 0.001))],
            particles: [(species: "s", position: (-0.0015, 0.0002, 0.0), velocity: (0.5, 0.1, 0.05)),
                        (species: "s", position: (0.0015, -0.0003, 0.0001), velocity: (-0.4, 0.2, -0.1))],
            walls: [Box(min: (-0.003, -0.003, -0.003), max: (0.003, 0.003, 0.003))])"#,
        material(law, 1.0, 0.0)
    );
    let mut sim = build(&text);
    let e0 = sim.kinetic_energy();
    // About 50 wall and pair impacts: 4 mm of free flight at ~0.5 m/s each.
    let t = 50.0 * 0.004 / 0.5;
    while sim.clock().time < t {
        sim.run(Some(100)).unwrap();
    }
    (sim.kinetic_energy() - e0).abs() / e0 / sim.clock().time
}

/// The poured bed's scene.
fn bed(law: &str, fraction: f64, broad: &str, xi: f64, friction: f64, seed: u64) -> String {
    format!(
        r#"(
    seed: {seed},
    time_step: Critical({fraction}),
    end: Time(0.3),
    max_overlap: {xi:e},
    force_law: "{law}",
    materials: [{}],
    species: [
        (name: "sphere", material: "glass", shape: Sphere(radius: 0.001)),
        (name: "rod", material: "glass", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002)),
    ],
    sources: [(region: Cylinder(centre: (0.0, 0.0), radius: 0.0045, bottom: 0.015, top: 0.03),
               rate: 4000.0, count: 200, mix: [("sphere", 1.0), ("rod", 1.0)], velocity: (0.0, 0.0, -0.3))],
    walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0))],
    broad_phase: {broad},
)"#,
        material(law, 0.5, friction)
    )
}

/// What a bed run ends with, and its cost.
#[derive(Debug, Clone, Copy)]
struct BedResult {
    seconds: f64,
    us_per_particle_step: f64,
    packing: f64,
    contacts: f64,
    mean_overlap: f64,
    max_overlap: f64,
    rod_spheres: usize,
}

/// Seeds of the ensemble each bed setting runs: a pour is chaotic, so a
/// changed step acts like a new seed; only a shift beyond the seeds' spread
/// is the knob's doing.
const SEEDS: [u64; 4] = [1, 2, 3, 4];

/// The ensemble's mean and standard deviation of each figure.
#[derive(Debug, Clone, Copy)]
struct Ensemble {
    mean: BedResult,
    spread: BedResult,
}

fn ensemble(text: impl Fn(u64) -> String, threads: usize) -> Ensemble {
    let runs: Vec<BedResult> = SEEDS.iter().map(|&s| run_bed(&text(s), threads)).collect();
    let n = runs.len() as f64;
    let stat = |f: fn(&BedResult) -> f64| {
        let m = runs.iter().map(f).sum::<f64>() / n;
        let v = runs.iter().map(|r| (f(r) - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, v.sqrt())
    };
    let (seconds, s_seconds) = stat(|r| r.seconds);
    let (us, s_us) = stat(|r| r.us_per_particle_step);
    let (packing, s_packing) = stat(|r| r.packing);
    let (contacts, s_contacts) = stat(|r| r.contacts);
    let (mean_overlap, s_mean) = stat(|r| r.mean_overlap);
    let (max_overlap, s_max) = stat(|r| r.max_overlap);
    let rod_spheres = runs[0].rod_spheres;
    Ensemble {
        mean: BedResult {
            seconds,
            us_per_particle_step: us,
            packing,
            contacts,
            mean_overlap,
            max_overlap,
            rod_spheres,
        },
        spread: BedResult {
            seconds: s_seconds,
            us_per_particle_step: s_us,
            packing: s_packing,
            contacts: s_contacts,
            mean_overlap: s_mean,
            max_overlap: s_max,
            rod_spheres,
        },
    }
}

fn run_bed(text: &str, threads: usize) -> BedResult {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut sim = build(text);
        let start = Instant::now();
        let mut particle_steps = 0.0;
        while sim.clock().step < sim.end_step() {
            sim.step().unwrap_or_else(|e| panic!("{e}"));
            particle_steps += sim.bodies().len() as f64;
        }
        let seconds = start.elapsed().as_secs_f64();
        let us = seconds * 1e6 / particle_steps;
        let b = sim.bodies();
        // The core: radius 4 mm about the axis, between 2 mm above the floor
        // and 2 mm below the bed's top (the highest centre).
        let top = b.position.iter().map(|p| p.z).fold(0.0, f64::max);
        let (lo, hi, rc) = (0.002, top - 0.002, 0.004);
        let solid: f64 = (0..b.len())
            .filter(|&i| {
                let p = b.position[i];
                p.z > lo && p.z < hi && p.x.hypot(p.y) < rc
            })
            .map(|i| sim.species()[b.species[i] as usize].mass / 2500.0)
            .sum();
        let core = std::f64::consts::PI * rc * rc * (hi - lo);
        let c = sim.contacts();
        let overlaps: Vec<f64> = c
            .pairs
            .iter()
            .map(|x| x.overlap)
            .chain(c.walls.iter().map(|x| x.overlap))
            .collect();
        BedResult {
            seconds,
            us_per_particle_step: us,
            packing: solid / core,
            contacts: overlaps.len() as f64,
            mean_overlap: overlaps.iter().sum::<f64>() / overlaps.len().max(1) as f64,
            max_overlap: overlaps.iter().copied().fold(0.0, f64::max),
            rod_spheres: sim.species()[1].covering.len(),
        }
    })
}

fn relative(a: f64, reference: f64) -> f64 {
    (a - reference).abs() / reference.abs()
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = root.join("target/trade");
    std::fs::create_dir_all(&out).unwrap();
    plot::register_font();
    let mut csv = String::from(
        "case,setting,seconds_per_run,us_per_particle_step,shift_packing,shift_contacts,shift_mean_overlap,shift_max_overlap,error_rebound,drift_per_s\n",
    );

    println!("Single impact (rebound ratio; reference: 0.01 of the critical step):\n");
    println!(
        "| law | step / critical | rebound ratio | error vs reference | energy drift per s (e = 1) |"
    );
    println!("|---|---|---|---|---|");
    for law in ["linear", "hertz_mindlin"] {
        let reference = impact(law, 0.01);
        let check = impact(law, 0.005);
        let mut order = Vec::new();
        for f in [0.05, 0.1, 0.2, 0.5, 0.9] {
            let e = impact(law, f);
            let d = drift(law, f);
            order.push((f64::ln(f), relative(e, reference).max(1e-300).ln()));
            println!(
                "| {law} | {f} | {e:.5} | {:.1e} | {d:.1e} |",
                relative(e, reference)
            );
            writeln!(
                csv,
                "impact,{law} {f},,,,,,,{:e},{d:e}",
                relative(e, reference)
            )
            .unwrap();
        }
        println!(
            "| {law} | 0.01 (reference) | {reference:.5} | halving its step: {:.1e} | |",
            relative(check, reference)
        );
        let fit = linear_fit(&order);
        println!(
            "| {law} | error ≈ C f^p, least squares in log-log | | C = {:.1e}, p = {:.2} (R² {:.3}) | |",
            fit.intercept.exp(),
            fit.slope,
            fit.r2
        );
    }

    println!(
        "\nPoured bed (200 spheres and rods, 0.3 s, mean ± spread over {} seeds; reference: linear, grid, step 0.05 of critical):\n",
        SEEDS.len()
    );
    let base = |f: f64| move |seed| bed("linear", f, "Grid()", 5e-5, 0.5, seed);
    let reference = ensemble(base(0.05), 1);
    let check = ensemble(base(0.025), 1);
    type Setting = (&'static str, Box<dyn Fn(u64) -> String>, usize);
    let settings: Vec<Setting> = vec![
        ("step 0.1", Box::new(base(0.1)), 1),
        ("step 0.25", Box::new(base(0.25)), 1),
        ("step 0.5 (base)", Box::new(base(0.5)), 1),
        ("step 0.9", Box::new(base(0.9)), 1),
        (
            "Hertz–Mindlin, step 0.5",
            Box::new(|s| bed("hertz_mindlin", 0.5, "Grid()", 5e-5, 0.5, s)),
            1,
        ),
        (
            "triangulation, step 0.5",
            Box::new(|s| bed("linear", 0.5, "Triangulation", 5e-5, 0.5, s)),
            1,
        ),
        (
            "ξ_m 2e-5, step 0.5",
            Box::new(|s| bed("linear", 0.5, "Grid()", 2e-5, 0.5, s)),
            1,
        ),
        (
            "ξ_m 1e-5, step 0.5",
            Box::new(|s| bed("linear", 0.5, "Grid()", 1e-5, 0.5, s)),
            1,
        ),
        (
            "no friction (no history), step 0.5",
            Box::new(|s| bed("linear", 0.5, "Grid()", 5e-5, 0.0, s)),
            1,
        ),
        ("2 threads, step 0.5", Box::new(base(0.5)), 2),
    ];
    println!(
        "| setting | spheres per rod | s per run | µs per particle-step | packing (core) | shift | contacts | shift | mean overlap (m) | shift | max overlap (m) | shift |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let row = |name: &str, r: &Ensemble, shifts: bool| {
        let (m, s) = (&r.mean, &r.spread);
        let e = |a: f64, b: f64| {
            if shifts {
                format!("{:.1e}", relative(a, b))
            } else {
                "—".into()
            }
        };
        let rm = &reference.mean;
        println!(
            "| {name} | {} | {:.1} | {:.3} | {:.4} ± {:.4} | {} | {:.0} ± {:.0} | {} | {:.2e} ± {:.1e} | {} | {:.2e} ± {:.1e} | {} |",
            m.rod_spheres,
            m.seconds,
            m.us_per_particle_step,
            m.packing,
            s.packing,
            e(m.packing, rm.packing),
            m.contacts,
            s.contacts,
            e(m.contacts, rm.contacts),
            m.mean_overlap,
            s.mean_overlap,
            e(m.mean_overlap, rm.mean_overlap),
            m.max_overlap,
            s.max_overlap,
            e(m.max_overlap, rm.max_overlap)
        );
    };
    row("reference, step 0.05", &reference, false);
    row("reference check, step 0.025", &check, true);
    let mut points = Vec::new();
    for (name, text, threads) in &settings {
        let r = ensemble(text, *threads);
        row(name, &r, true);
        let (m, rm) = (&r.mean, &reference.mean);
        writeln!(
            csv,
            "bed,{name},{:e},{:e},{:e},{:e},{:e},{:e},,",
            m.seconds,
            m.us_per_particle_step,
            relative(m.packing, rm.packing),
            relative(m.contacts, rm.contacts),
            relative(m.mean_overlap, rm.mean_overlap),
            relative(m.max_overlap, rm.max_overlap)
        )
        .unwrap();
        points.push(Series {
            name: name.to_string(),
            points: vec![(m.seconds, 100.0 * relative(m.mean_overlap, rm.mean_overlap))],
            joined: false,
        });
    }
    println!(
        "\nSeed-to-seed spread of the reference (relative): packing {:.1e}, contacts {:.1e}, mean overlap {:.1e}, max overlap {:.1e}.",
        reference.spread.packing / reference.mean.packing,
        reference.spread.contacts / reference.mean.contacts,
        reference.spread.mean_overlap / reference.mean.mean_overlap,
        reference.spread.max_overlap / reference.mean.max_overlap
    );
    std::fs::write(out.join("trade.csv"), csv).unwrap();
    chart(
        &out.join("trade.png"),
        "Poured bed: shift of the mean overlap against cost",
        (
            "CPU seconds per run (0.3 s simulated)",
            "mean overlap shift vs reference, %",
        ),
        &points,
        false,
    )
    .unwrap();
    println!("\nwrote {}", out.display());
}
