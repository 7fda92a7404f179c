//! Construction of regular triangulations: points per second for random
//! weighted points and for the covering spheres of a dense packing.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use spherodem::triangulation::predicates::{WeightedPoint, filter_failures};
use spherodem::triangulation::regular::Regular;
use std::hint::black_box;
use std::time::Duration;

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
    for n in [1_000usize, 10_000, 100_000] {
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

criterion_group!(benches, construction);
criterion_main!(benches);
