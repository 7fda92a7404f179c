//! Regular triangulations: construction (points per second, random
//! weighted points 10³..10⁶ and the covering spheres of a dense packing),
//! and the broad phase per step on recorded runs of a settled bed (the
//! peers' 8000 spheres) and a flowing one (the rotating drum): the grid
//! (reusing its Verlet list, and rebuilt every step), the kept and repaired
//! triangulation (without a skin, and with the grid's), and a triangulation
//! built afresh each step, on the same posed spheres; then the whole DEM
//! step with the grid and with the triangulation, without and with a skin. Prints µs per particle-step and the
//! ratios to the grid measured in the same run.
//!
//! `cargo bench --bench triangulation` (about 6 minutes).

mod support {
    // Shared with the beds bench, which uses the rod bed too.
    #[allow(dead_code)]
    pub mod beds;
}

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use spherodem::broad::{ActiveBroadPhase, Bounding};
use spherodem::broad::{BroadPhase, Grid};
use spherodem::posed::Posed;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};
use spherodem::triangulation::TriangulationBroadPhase;
use spherodem::triangulation::predicates::{WeightedPoint, filter_failures};
use spherodem::triangulation::regular::Regular;
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

fn random(n: usize, seed: u64) -> Vec<WeightedPoint> {
    let mut s = seed | 1;
    let mut rnd = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| WeightedPoint {
            point: DVec3::new(rnd(), rnd(), rnd()),
            weight: 1e-4 * rnd(),
        })
        .collect()
}

/// A jittered simple-cubic packing of unit spheres: touching neighbours.
fn packing(side: usize) -> Vec<WeightedPoint> {
    let mut out = Vec::new();
    let mut s = 99u64;
    let mut rnd = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for i in 0..side {
        for j in 0..side {
            for k in 0..side {
                let p = DVec3::new(i as f64, j as f64, k as f64) * 2.0
                    + DVec3::new(rnd(), rnd(), rnd()) * 0.1;
                out.push(WeightedPoint {
                    point: p,
                    weight: 1.0,
                });
            }
        }
    }
    out
}

fn construction(c: &mut Criterion) {
    let mut group = c.benchmark_group("regular_triangulation");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5));
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        let pts = random(n, 3);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(format!("random_{n}"), |b| {
            b.iter(|| black_box(Regular::build(black_box(&pts)).unwrap()))
        });
    }
    let pts = packing(22);
    group.throughput(Throughput::Elements(pts.len() as u64));
    group.bench_function(format!("packing_{}", pts.len()), |b| {
        b.iter(|| black_box(Regular::build(black_box(&pts)).unwrap()))
    });
    group.finish();
    let t = Regular::build(&random(100_000, 5)).unwrap();
    println!(
        "random 100000: {:.2} edges per vertex, {:?}, filter failures so far {}",
        t.edges().len() as f64 / 100_000.0,
        t.counters(),
        filter_failures()
    );
}

fn build(path: &Path, text: &str) -> Simulation {
    let file = SceneFile::parse(path, text).unwrap_or_else(|e| panic!("{e}"));
    SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Consecutive steps of a run, as the broad phase sees them.
struct Recorded {
    posed: Vec<Posed>,
    centres: Vec<Vec<DVec3>>,
    bounding: Vec<f64>,
    particles: usize,
    skin: f64,
}

fn record(sim: &mut Simulation, steps: usize) -> Recorded {
    let mut posed = Vec::new();
    let mut centres = Vec::new();
    for _ in 0..steps {
        sim.step().unwrap_or_else(|e| panic!("{e}"));
        posed.push(sim.world.resource::<Posed>().clone());
        centres.push(sim.particles().position.clone());
    }
    let skin = 0.1
        * sim
            .species()
            .iter()
            .flat_map(|s| s.covering.iter().map(|c| c.radius))
            .fold(f64::INFINITY, f64::min);
    Recorded {
        posed,
        bounding: sim.world.resource::<Bounding>().0.clone(),
        particles: sim.particle_count(),
        centres,
        skin,
    }
}

/// Makes a fresh broad phase.
type Make<'a> = &'a dyn Fn() -> Box<dyn BroadPhase>;

/// Seconds for steps 2.. of `run` with a broad phase from `make`, which
/// sees steps 0 and 1 untimed (a triangulation's first build, and the first
/// repair, which tests every facet to set the budgets).
fn pass(run: &Recorded, make: Make, fresh: bool) -> f64 {
    let mut pairs = Vec::new();
    let mut bp = make();
    for k in 0..2 {
        bp.update(&run.posed[k], &run.centres[k], &run.bounding, &mut pairs);
    }
    let start = Instant::now();
    for k in 2..run.posed.len() {
        if fresh {
            bp = make();
        }
        bp.update(&run.posed[k], &run.centres[k], &run.bounding, &mut pairs);
    }
    black_box(&pairs);
    start.elapsed().as_secs_f64()
}

fn per_step(c: &mut Criterion, name: &str, run: &Recorded) {
    let mut group = c.benchmark_group(format!("broad_phase/{name}"));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(1));
    let steps = run.posed.len() - 2;
    group.throughput(Throughput::Elements((steps * run.particles) as u64));
    let skin = run.skin;
    let grid = move || Box::new(Grid::new(skin)) as Box<dyn BroadPhase>;
    let tri = || Box::new(TriangulationBroadPhase::default()) as Box<dyn BroadPhase>;
    let tri_skin = move || Box::new(TriangulationBroadPhase::new(skin)) as Box<dyn BroadPhase>;
    let cases: [(&str, Make, bool); 5] = [
        ("grid", &grid, false),
        ("grid_rebuilt", &grid, true),
        ("triangulation_repaired", &tri, false),
        ("triangulation_rebuilt", &tri, true),
        ("triangulation_skin", &tri_skin, false),
    ];
    let mut seconds = Vec::new();
    for (label, make, fresh) in cases {
        group.bench_function(label, |b| {
            b.iter_custom(|iters| {
                Duration::from_secs_f64((0..iters).map(|_| pass(run, make, fresh)).sum())
            })
        });
        seconds.push((
            label,
            (0..3)
                .map(|_| pass(run, make, fresh))
                .fold(f64::MAX, f64::min),
        ));
    }
    group.finish();
    let mut bp = TriangulationBroadPhase::default();
    let mut pairs = Vec::new();
    for k in 0..run.posed.len() {
        bp.update(&run.posed[k], &run.centres[k], &run.bounding, &mut pairs);
    }
    let r = bp.repair_counters();
    let unit = 1e6 / (steps * run.particles) as f64;
    let grid_s = seconds[0].1;
    for (label, s) in &seconds {
        println!(
            "{name}: {label:24} {:8.4} us per particle-step, {:6.2}x the grid",
            s * unit,
            s / grid_s
        );
    }
    println!(
        "{name}: per step {:.0} facets tested, {:.1} flips, {:.0} points past their budget, {} rebuilds, {} filter failures over {} steps",
        r.facets_tested as f64 / run.posed.len() as f64,
        r.flips() as f64 / run.posed.len() as f64,
        r.violations as f64 / run.posed.len() as f64,
        r.rebuilds,
        r.filter_failures,
        run.posed.len()
    );
}

fn swap(sim: &mut Simulation, to: Box<dyn BroadPhase>) {
    sim.world.resource_mut::<ActiveBroadPhase>().0 = to;
}

/// The whole step with each broad phase, on the same state.
fn whole_step(c: &mut Criterion, name: &str, sim: &mut Simulation, skin: f64) {
    let mut group = c.benchmark_group(format!("dem_step/{name}"));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(1));
    let n = sim.particle_count();
    group.throughput(Throughput::Elements(n as u64));
    let mut us = Vec::new();
    for label in ["grid", "triangulation", "triangulation_skin"] {
        let fresh: Box<dyn BroadPhase> = match label {
            "grid" => Box::new(Grid::new(skin)),
            "triangulation" => Box::new(TriangulationBroadPhase::default()),
            _ => Box::new(TriangulationBroadPhase::new(skin)),
        };
        swap(sim, fresh);
        sim.run(Some(2)).unwrap_or_else(|e| panic!("{e}"));
        group.bench_function(label, |b| {
            b.iter_custom(|iters| {
                let start = Instant::now();
                sim.run(Some(iters)).unwrap_or_else(|e| panic!("{e}"));
                start.elapsed()
            })
        });
        let start = Instant::now();
        sim.run(Some(200)).unwrap_or_else(|e| panic!("{e}"));
        us.push(start.elapsed().as_secs_f64() * 1e6 / (200.0 * n as f64));
    }
    group.finish();
    println!(
        "{name}: whole step {:.4} us per particle-step with the grid, {:.4} with the triangulation ({:.2}x), {:.4} with the triangulation and the grid's skin ({:.2}x)",
        us[0],
        us[1],
        us[1] / us[0],
        us[2],
        us[2] / us[0]
    );
}

fn per_step_beds(c: &mut Criterion) {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let positions = root.join("benches/data/settled_8000.txt");
    let text = support::beds::sphere_bed(&positions, 1_000_000);
    let mut bed = build(Path::new("settled_8000.ron"), &text);
    bed.run(Some(500)).unwrap_or_else(|e| panic!("{e}"));
    let settled = record(&mut bed, 40);
    per_step(c, "settled_8000_spheres", &settled);
    whole_step(c, "settled_8000_spheres", &mut bed, settled.skin);
    let path = root.join("scenes/rotating_drum.ron");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut drum = build(&path, &text);
    // Past the fill (800 grains) and half a turn of the drum.
    while drum.particle_count() < 800 {
        drum.step().unwrap_or_else(|e| panic!("{e}"));
    }
    drum.run(Some(20_000)).unwrap_or_else(|e| panic!("{e}"));
    let flowing = record(&mut drum, 40);
    per_step(c, "rotating_drum_800", &flowing);
    whole_step(c, "rotating_drum_800", &mut drum, flowing.skin);
}

criterion_group!(benches, construction, per_step_beds);
criterion_main!(benches);
