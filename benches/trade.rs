//! The speed/accuracy trade, measured: what each accuracy knob costs and
//! what it changes, against a reference run with a 10× smaller step.
//!
//! Two cases.
//! - A single impact: two spheres head on, no gravity, each law, the time
//!   step swept as fractions of the critical step. Error: the rebound ratio
//!   against the reference run's; energy drift: |ΔE|/E per simulated second
//!   over 50 elastic impacts (e = 1) in a box; the error's order in the
//!   step, from a least-squares line through log error against log step.
//! - A settled bed: 200 spheres and spherosegments (l/r = 3) poured into a
//!   12 mm cylinder for 0.3 s, then continued for 0.05 s from that same
//!   state under each setting (a pour is chaotic: run from scratch, a
//!   changed step acts like a new seed and the differences measure the
//!   seed, not the knob). Knobs: the time step, the force law, the broad
//!   phase, ξ_m (which sets the covering spheres per rod: 4 at 5e-5 m, more
//!   below), friction (tangential history) off, and two threads. Metrics at
//!   the end: packing fraction of the bed's core, contact count, mean and
//!   largest overlap; cost in seconds per run and µs per particle-step. The
//!   reference is the base setting at 0.01 of the critical step, 10× below
//!   the finest setting; a run at half its step checks that it has
//!   converged.
//!
//!   cargo bench --bench trade
//!
//! prints the two tables (markdown) and writes `target/trade/trade.csv` and
//! `trade.png` (the error of the bed's mean overlap against cost).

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

/// Two 1 mm spheres of the law's material, no gravity, with these RON
/// particles and walls.
fn two_spheres(
    law: &str,
    fraction: f64,
    restitution: f64,
    particles: &str,
    walls: &str,
) -> Simulation {
    build(&format!(
        r#"(time_step: Critical({fraction}), end: Steps(100000000), max_overlap: 1e-4,
            gravity: (0.0, 0.0, 0.0), force_law: "{law}",
            materials: [{}],
            species: [(name: "s", material: "glass", shape: Sphere(radius: 0.001))],
            particles: [{particles}],
            walls: [{walls}])"#,
        material(law, restitution, 0.0)
    ))
}

/// Two spheres head on at ±0.5 m/s: the rebound speed ratio.
fn impact(law: &str, fraction: f64) -> f64 {
    let mut sim = two_spheres(
        law,
        fraction,
        0.5,
        r#"(species: "s", position: (-0.00101, 0.0, 0.0), velocity: (0.5, 0.0, 0.0)),
           (species: "s", position: (0.00101, 0.0, 0.0), velocity: (-0.5, 0.0, 0.0))"#,
        "",
    );
    let mut seen = false;
    loop {
        sim.step().unwrap();
        let touching = !sim.contacts().pairs.is_empty();
        if seen && !touching {
            break;
        }
        seen |= touching;
    }
    let v = &sim.particles().velocity;
    // Separation speed over the approach speed of 1 m/s.
    v[1].x - v[0].x
}

/// |ΔE|/E per simulated second: two elastic spheres bouncing in a 6 mm box,
/// no gravity, for 50 impacts' worth of time.
fn drift(law: &str, fraction: f64) -> f64 {
    let mut sim = two_spheres(
        law,
        fraction,
        1.0,
        r#"(species: "s", position: (-0.0015, 0.0002, 0.0), velocity: (0.5, 0.1, 0.05)),
           (species: "s", position: (0.0015, -0.0003, 0.0001), velocity: (-0.4, 0.2, -0.1))"#,
        "Box(min: (-0.003, -0.003, -0.003), max: (0.003, 0.003, 0.003))",
    );
    let e0 = sim.kinetic_energy();
    // About 50 wall and pair impacts: 4 mm of free flight at ~0.5 m/s each.
    let t = 50.0 * 0.004 / 0.5;
    while sim.clock().time < t {
        sim.run(Some(100)).unwrap();
    }
    (sim.kinetic_energy() - e0).abs() / e0 / sim.clock().time
}

/// The pour that makes the bed: 200 spheres and rods into a 12 mm cylinder,
/// 0.3 s, the base setting.
const POUR: &str = r#"(
    seed: 4,
    time_step: Critical(0.5),
    end: Time(0.3),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [MATERIAL],
    species: [SPECIES],
    sources: [(region: Cylinder(centre: (0.0, 0.0), radius: 0.0045, bottom: 0.015, top: 0.03),
               rate: 4000.0, count: 200, mix: [("sphere", 1.0), ("rod", 1.0)], velocity: (0.0, 0.0, -0.3))],
    walls: [Cylinder(centre: (0.0, 0.0), radius: 0.006, floor: Some(0.0))],
)"#;

const SPECIES: &str = r#"(name: "sphere", material: "glass", shape: Sphere(radius: 0.001)),
        (name: "rod", material: "glass", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002))"#;

/// Every particle of `sim` as an explicit RON particle (pose, velocities).
fn particles_of(sim: &Simulation) -> String {
    let b = sim.particles();
    let v = |x: glam::DVec3| format!("({:e}, {:e}, {:e})", x.x, x.y, x.z);
    let mut out = String::new();
    for i in 0..b.len() {
        let q = b.orientation[i];
        writeln!(
            out,
            "(species: \"{}\", position: {}, orientation: ({:e}, {:e}, {:e}, {:e}), velocity: {}, angular_velocity: {}),",
            sim.species()[b.species[i] as usize].name,
            v(b.position[i]),
            q.w,
            q.x,
            q.y,
            q.z,
            v(b.velocity[i]),
            v(b.angular_velocity[i])
        )
        .unwrap();
    }
    out
}

/// The settled bed continued for 0.05 s under one setting.
fn bed(particles: &str, law: &str, fraction: f64, broad: &str, xi: f64, friction: f64) -> String {
    format!(
        r#"(
    time_step: Critical({fraction}),
    end: Time(0.05),
    max_overlap: {xi:e},
    force_law: "{law}",
    materials: [{}],
    species: [{SPECIES}],
    particles: [{particles}],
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
    kinetic_energy: f64,
    rod_spheres: usize,
}

/// The core the packing fraction is measured in: radius 4 mm about the
/// axis, from 2 mm above the floor to 2 mm below the settled bed's top.
#[derive(Debug, Clone, Copy)]
struct Core {
    low: f64,
    high: f64,
    radius: f64,
}

fn run_bed(text: &str, threads: usize, core: Core) -> BedResult {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut sim = build(text);
        let start = Instant::now();
        sim.run(None).unwrap_or_else(|e| panic!("{e}"));
        let seconds = start.elapsed().as_secs_f64();
        let b = sim.particles();
        let particle_steps = b.len() as f64 * sim.clock().step as f64;
        let solid: f64 = (0..b.len())
            .filter(|&i| {
                let p = b.position[i];
                p.z > core.low && p.z < core.high && p.x.hypot(p.y) < core.radius
            })
            .map(|i| sim.species()[b.species[i] as usize].mass / 2500.0)
            .sum();
        let volume = std::f64::consts::PI * core.radius.powi(2) * (core.high - core.low);
        let c = sim.contacts();
        let overlaps: Vec<f64> = c
            .pairs
            .iter()
            .map(|x| x.overlap)
            .chain(c.walls.iter().map(|x| x.overlap))
            .collect();
        BedResult {
            seconds,
            us_per_particle_step: seconds * 1e6 / particle_steps,
            packing: solid / volume,
            contacts: overlaps.len() as f64,
            mean_overlap: overlaps.iter().sum::<f64>() / overlaps.len().max(1) as f64,
            max_overlap: overlaps.iter().copied().fold(0.0, f64::max),
            kinetic_energy: sim.kinetic_energy(),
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
        "case,setting,seconds_per_run,us_per_particle_step,error_packing,error_contacts,error_mean_overlap,error_max_overlap,error_rebound,drift_per_s\n",
    );

    println!("Single impact (rebound ratio; reference: 0.005 of the critical step):\n");
    println!(
        "| law | step / critical | rebound ratio | error vs reference | energy drift per s (e = 1) |"
    );
    println!("|---|---|---|---|---|");
    for law in ["linear", "hertz_mindlin"] {
        let reference = impact(law, 0.005);
        let check = impact(law, 0.0025);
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
            "| {law} | 0.005 (reference) | {reference:.5} | halving its step: {:.1e} | |",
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
        "\nSettled bed (200 spheres and rods poured for 0.3 s, then 0.05 s more under each setting; reference: linear, grid, step 0.01 of critical):\n"
    );
    let particles = {
        let text = POUR
            .replace("MATERIAL", &material("linear", 0.5, 0.5))
            .replace("SPECIES", SPECIES);
        let mut pour = build(&text);
        pour.run(None).unwrap_or_else(|e| panic!("{e}"));
        particles_of(&pour)
    };
    let top = particles
        .lines()
        .filter_map(|l| l.split("position: (").nth(1))
        .filter_map(|l| l.split(')').next())
        .filter_map(|xyz| xyz.split(", ").nth(2)?.parse::<f64>().ok())
        .fold(0.0, f64::max);
    let core = Core {
        low: 0.002,
        high: top - 0.002,
        radius: 0.004,
    };
    let base = |f: f64| bed(&particles, "linear", f, "Grid()", 5e-5, 0.5);
    let reference = run_bed(&base(0.01), 1, core);
    let check = run_bed(&base(0.005), 1, core);
    let settings: Vec<(&str, String, usize)> = vec![
        ("step 0.05", base(0.05), 1),
        ("step 0.1", base(0.1), 1),
        ("step 0.25", base(0.25), 1),
        ("step 0.5 (base)", base(0.5), 1),
        ("step 0.9", base(0.9), 1),
        (
            "Hertz–Mindlin, step 0.5",
            bed(&particles, "hertz_mindlin", 0.5, "Grid()", 5e-5, 0.5),
            1,
        ),
        (
            "triangulation, step 0.5",
            bed(&particles, "linear", 0.5, "Triangulation()", 5e-5, 0.5),
            1,
        ),
        (
            "ξ_m 2e-5, step 0.5",
            bed(&particles, "linear", 0.5, "Grid()", 2e-5, 0.5),
            1,
        ),
        (
            "ξ_m 1e-5, step 0.5",
            bed(&particles, "linear", 0.5, "Grid()", 1e-5, 0.5),
            1,
        ),
        (
            "no friction (no history), step 0.5",
            bed(&particles, "linear", 0.5, "Grid()", 5e-5, 0.0),
            1,
        ),
        ("2 threads, step 0.5", base(0.5), 2),
    ];
    println!(
        "| setting | spheres per rod | s per run | µs per particle-step | packing (core) | error | contacts | error | mean overlap (m) | error | max overlap (m) | error | kinetic energy (J) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let row = |name: &str, r: &BedResult, errors: bool| {
        let e = |a: f64, b: f64| {
            if errors {
                format!("{:.1e}", relative(a, b))
            } else {
                "—".into()
            }
        };
        println!(
            "| {name} | {} | {:.2} | {:.3} | {:.4} | {} | {} | {} | {:.3e} | {} | {:.3e} | {} | {:.1e} |",
            r.rod_spheres,
            r.seconds,
            r.us_per_particle_step,
            r.packing,
            e(r.packing, reference.packing),
            r.contacts,
            e(r.contacts, reference.contacts),
            r.mean_overlap,
            e(r.mean_overlap, reference.mean_overlap),
            r.max_overlap,
            e(r.max_overlap, reference.max_overlap),
            r.kinetic_energy
        );
    };
    row("reference, step 0.01", &reference, false);
    row("reference check, step 0.005", &check, true);
    let mut points = Vec::new();
    for (name, text, threads) in &settings {
        let r = run_bed(text, *threads, core);
        row(name, &r, true);
        writeln!(
            csv,
            "bed,{name},{:e},{:e},{:e},{:e},{:e},{:e},,",
            r.seconds,
            r.us_per_particle_step,
            relative(r.packing, reference.packing),
            relative(r.contacts, reference.contacts),
            relative(r.mean_overlap, reference.mean_overlap),
            relative(r.max_overlap, reference.max_overlap)
        )
        .unwrap();
        points.push(Series {
            name: name.to_string(),
            points: vec![(
                r.seconds,
                100.0 * relative(r.mean_overlap, reference.mean_overlap),
            )],
            joined: false,
        });
    }
    std::fs::write(out.join("trade.csv"), csv).unwrap();
    chart(
        &out.join("trade.png"),
        "Settled bed: error of the mean overlap against cost",
        (
            "CPU seconds per run (0.05 s simulated)",
            "mean overlap error vs reference, % (floor 1e-4)",
        ),
        &points,
        false,
        true,
    )
    .unwrap();
    println!("\nwrote {}", out.display());
}
