//! µs per particle-step on settled beds: the sphere beds of `benches/data/`
//! (the positions, model and step counts LAMMPS is timed on), a settled bed
//! of 8000 spherosegments and one of 8000 spherotetrahedra, on 1 and 2
//! threads. Criterion reports
//! the time per step; throughput is in particles. Then 2000 more steps, the
//! LAMMPS run's unit, print wall and CPU µs per particle-step (the peers
//! report CPU time) and the share of the machine the hypervisor took.
//!
//! `cargo bench --bench beds` (set `SPHERODEM_BEDS=1000,8000` to pick beds).

mod support {
    // The tiled beds are the bed_scene example's.
    #[allow(dead_code)]
    pub mod beds;
}
#[path = "../src/cpu.rs"]
mod cpu;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use cpu::CpuMark;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};
use support::beds::{rod_bed, sphere_bed, tetrahedron_bed};

fn beds_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/data")
}

/// Whether criterion was asked only to run each bench once (`-- --test`).
fn quick() -> bool {
    std::env::args().any(|a| a == "--test")
}

fn build(text: &str) -> Simulation {
    let file = SceneFile::parse(Path::new("bed.ron"), text).unwrap_or_else(|e| panic!("{e}"));
    SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Warm up 500 steps (as the LAMMPS run does), then let criterion time steps.
fn bench_bed(c: &mut Criterion, name: &str, text: &str) {
    let mut group = c.benchmark_group("beds");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20))
        .warm_up_time(Duration::from_secs(1));
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut sim = pool.install(|| {
            let mut sim = build(text);
            sim.run(Some(500)).unwrap_or_else(|f| panic!("{f}"));
            sim
        });
        let n = sim.particle_count() as u64;
        group.throughput(Throughput::Elements(n));
        group.bench_function(format!("{name}/{threads}thread"), |b| {
            b.iter_custom(|iters| {
                pool.install(|| {
                    let start = Instant::now();
                    sim.run(Some(iters)).unwrap_or_else(|f| panic!("{f}"));
                    start.elapsed()
                })
            })
        });
        // The LAMMPS comparison's unit: 2000 timed steps, in CPU time as
        // LAMMPS reports it (on one thread), with the wall time and the
        // share of the machine the hypervisor took meanwhile. Not under
        // `--test`, which only checks that each bench runs.
        if quick() {
            continue;
        }
        let (start, mark) = (Instant::now(), CpuMark::now());
        pool.install(|| sim.run(Some(2000)))
            .unwrap_or_else(|f| panic!("{f}"));
        let end = CpuMark::now();
        let per = |seconds: f64| seconds * 1e6 / (2000.0 * n as f64);
        let us = per(start.elapsed().as_secs_f64());
        let cpu = end
            .cpu_seconds_since(&mark)
            .map_or("-".into(), |c| format!("{:.4}", per(c)));
        let steal = end
            .steal_since(&mark)
            .map_or("-".into(), |s| format!("{:.0} %", 100.0 * s));
        println!(
            "{name} threads={threads}: {us:.4} us per particle-step over 2000 steps, CPU {cpu}, steal {steal} ({} contacts)",
            sim.contacts().pairs.len() + sim.contacts().walls.len()
        );
    }
    group.finish();
}

fn beds(c: &mut Criterion) {
    let pick = std::env::var("SPHERODEM_BEDS")
        .unwrap_or_else(|_| "1000,8000,32000,rods,tetrahedra".into());
    for name in pick.split(',') {
        if name == "rods" {
            bench_bed(c, "rods_8000", &rod_bed(20, 20, 20, 100_000));
        } else if name == "tetrahedra" {
            bench_bed(c, "tetrahedra_8000", &tetrahedron_bed(100_000));
        } else {
            let path = beds_dir().join(format!("settled_{name}.txt"));
            bench_bed(c, &format!("spheres_{name}"), &sphere_bed(&path, 100_000));
        }
    }
}

criterion_group!(benches, beds);
criterion_main!(benches);
