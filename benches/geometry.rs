//! ns per closest-point call for each of the 10 unordered pairs of skeleton
//! kinds, on posed random pairs at contact-like distances.

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use spherodem::geometry::{Skeleton, SkeletonKind, closest_points};
use std::hint::black_box;

const KINDS: [SkeletonKind; 4] = [
    SkeletonKind::Point,
    SkeletonKind::Segment,
    SkeletonKind::Triangle,
    SkeletonKind::Tetrahedron,
];

fn random_rotation(rng: &mut Pcg64) -> DQuat {
    let axis = DVec3::new(rng.random(), rng.random(), rng.random()) - DVec3::splat(0.5);
    DQuat::from_axis_angle(
        axis.normalize(),
        rng.random::<f64>() * std::f64::consts::TAU,
    )
}

/// 256 posed pairs of the two kinds, centres 1.5 apart, unit size.
fn pairs(a: SkeletonKind, b: SkeletonKind) -> Vec<(Skeleton, Skeleton)> {
    let mut rng = Pcg64::seed_from_u64(7);
    (0..256)
        .map(|_| {
            let p = Skeleton::regular(a, 1.0).posed(DVec3::ZERO, random_rotation(&mut rng));
            let dir = random_rotation(&mut rng) * DVec3::X;
            let q = Skeleton::regular(b, 1.0).posed(dir * 1.5, random_rotation(&mut rng));
            (p, q)
        })
        .collect()
}

fn closest(c: &mut Criterion) {
    let mut group = c.benchmark_group("closest_points");
    for (i, &a) in KINDS.iter().enumerate() {
        for &b in &KINDS[i..] {
            let set = pairs(a, b);
            group.bench_function(format!("{a}-{b}"), |bench| {
                let mut k = 0;
                bench.iter(|| {
                    let (p, q) = &set[k & 255];
                    k += 1;
                    black_box(closest_points(black_box(p), black_box(q)))
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, closest);
criterion_main!(benches);
