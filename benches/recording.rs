//! Recording overhead on a 10⁴-particle bed: the cost of one frame against
//! the cost of the steps between frames at the default interval (1000).
//! Criterion times one frame and one step; the printed ratio is
//! frame / (1000 steps).

mod support {
    // Shared with the beds bench, which uses the sphere beds too.
    #[allow(dead_code)]
    pub mod beds;
}

use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use spherodem::recording::{Coloring, Recorder};
use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

fn overhead(c: &mut Criterion) {
    // 10 000 spherosegments: 25 x 20 x 20 rods of the settled rod bed.
    let text = support::beds::rod_bed(25, 20, 20, 1_000_000);
    let file = SceneFile::parse(Path::new("rods.ron"), &text).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut sim = pool.install(|| {
        let mut sim = SimulationBuilder::default().build(&file).unwrap();
        sim.run(Some(200)).unwrap();
        sim
    });
    let path = std::env::temp_dir().join("spherodem-bench.rrd");
    let mut rec = Recorder::to_file(&path, 1000, Coloring::Species).unwrap();
    rec.log_scene(&file.scene, &sim.world).unwrap();
    let mut group = c.benchmark_group("recording");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10));
    group.bench_function("frame_10k_rods", |b| {
        b.iter_custom(|iters| {
            let start = Instant::now();
            for _ in 0..iters {
                // A new step each time, so that no frame is skipped as a repeat.
                pool.install(|| sim.step()).unwrap();
                rec.frame(&sim.world, 0.0).unwrap();
            }
            start.elapsed()
        })
    });
    group.bench_function("step_10k_rods", |b| {
        b.iter_custom(|iters| {
            let start = Instant::now();
            pool.install(|| sim.run(Some(iters))).unwrap();
            start.elapsed()
        })
    });
    group.finish();
    rec.flush().unwrap();
    // The ratio, measured directly over 20 frames and 2000 steps.
    let start = Instant::now();
    pool.install(|| sim.run(Some(2000))).unwrap();
    let step = start.elapsed().as_secs_f64() / 2000.0;
    let start = Instant::now();
    for _ in 0..20 {
        pool.install(|| sim.step()).unwrap();
        rec.frame(&sim.world, 0.0).unwrap();
    }
    rec.flush().unwrap();
    let frame = start.elapsed().as_secs_f64() / 20.0 - step;
    println!(
        "10000 rods: step {:.3} ms, frame {:.3} ms, overhead at every=1000: {:.3} %",
        step * 1e3,
        frame * 1e3,
        100.0 * frame / (1000.0 * step)
    );
}

criterion_group!(benches, overhead);
criterion_main!(benches);
