//! Covering spheres: the paper's bound for one sphere, the counts against
//! the paper's, the covering condition by
//! sampling the particle, and the orthogonality condition over random
//! relative poses at overlaps up to ξ_m (distances by the independent
//! oracle, not by the code under test).

mod common;

use common::simplex_distance;
use glam::{DQuat, DVec3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use spherodem::geometry::covering::{CoveringError, cover_species, vertex_weights};
use spherodem::geometry::{CoveringSphere, SkeletonKind, Spherosimplex};

const XI_PAPER: f64 = 5e-5;
const D_PAPER: f64 = 0.002;

fn paper(kind: SkeletonKind, lr: f64) -> Spherosimplex {
    Spherosimplex::regular_with_volume_of_sphere(kind, lr, D_PAPER).unwrap()
}

#[test]
fn regular_spherotetrahedron_takes_one_sphere_up_to_061() {
    let r = 1.0;
    let xi = r / 8.0;
    let one = |l: f64| {
        let s = Spherosimplex::regular(SkeletonKind::Tetrahedron, l, r).unwrap();
        cover_species(&[s], xi).unwrap()[0].len() == 1
    };
    // The paper's bound: 2l/3 + 2r − ξ_m ≥ √2 (l + r) ⟺ l ≤ 0.6164 r.
    let bound = (2.0 - 0.125 - 2f64.sqrt()) / (2f64.sqrt() - 2.0 / 3.0);
    assert!((bound - 0.6164).abs() < 1e-4);
    assert!(one(0.61));
    assert!(one(bound * (1.0 - 1e-9)));
    assert!(!one(bound * (1.0 + 1e-9)));
    assert!(!one(0.62));
}

/// The paper covers its rods of l/r = 3 and 6 with 5 and 9 spheres; ours
/// may take fewer, and must still cover each rod (checked by sampling it)
/// and keep spheres of two rods apart at every overlap up to ξ_m (the
/// orthogonality property test below runs on these shapes too).
#[test]
fn rods_of_the_papers_ratios_take_at_most_the_papers_spheres_and_are_covered() {
    let mut rng = Pcg64::seed_from_u64(5);
    for (lr, most) in [(3.0, 5), (6.0, 9)] {
        let rod = paper(SkeletonKind::Segment, lr);
        let cover = cover_species(std::slice::from_ref(&rod), XI_PAPER).unwrap();
        assert!(
            (1..=most).contains(&cover[0].len()),
            "l/r = {lr}: {} spheres, the paper takes {most}",
            cover[0].len()
        );
        assert_covered(&rod, &cover[0], &mut rng, 20_000);
    }
}

#[test]
fn too_sharp_shapes_are_refused() {
    // ξ_m ≥ (2 − √2) r cannot be covered by spheres on the axis at all.
    let s = Spherosimplex::regular(SkeletonKind::Segment, 1.0, 1.0).unwrap();
    assert!(matches!(
        cover_species(std::slice::from_ref(&s), 0.6),
        Err(CoveringError::TooSharp { .. })
    ));
    assert!(matches!(
        cover_species(&[s], 1.5),
        Err(CoveringError::Overlap { .. })
    ));
}

/// The shapes of the paper's experiments, plus sharper and flatter ones.
fn zoo() -> Vec<Spherosimplex> {
    vec![
        paper(SkeletonKind::Point, 0.0),
        paper(SkeletonKind::Segment, 0.3),
        paper(SkeletonKind::Triangle, 0.3),
        paper(SkeletonKind::Tetrahedron, 0.6),
        paper(SkeletonKind::Segment, 3.0),
        paper(SkeletonKind::Segment, 6.0),
        paper(SkeletonKind::Triangle, 2.0),
        paper(SkeletonKind::Tetrahedron, 2.0),
    ]
}

fn world(shape: &Spherosimplex, at: DVec3, q: DQuat) -> Vec<DVec3> {
    shape
        .skeleton()
        .vertices()
        .iter()
        .map(|v| at + q * *v)
        .collect()
}

fn spheres(c: &[CoveringSphere], at: DVec3, q: DQuat) -> Vec<(DVec3, f64)> {
    c.iter().map(|s| (at + q * s.centre, s.radius)).collect()
}

#[test]
fn covering_spheres_contain_their_particle() {
    let shapes = zoo();
    let covers = cover_species(&shapes, XI_PAPER).unwrap();
    let mut rng = Pcg64::seed_from_u64(11);
    for (shape, cover) in shapes.iter().zip(&covers) {
        assert_covered(shape, cover, &mut rng, 20_000);
    }
}

/// `samples` random points of `shape` (on its boundary half of the time),
/// each inside one of `cover`'s spheres.
fn assert_covered(
    shape: &Spherosimplex,
    cover: &[CoveringSphere],
    rng: &mut Pcg64,
    samples: usize,
) {
    let v = shape.skeleton().vertices();
    for _ in 0..samples {
        // A random point of the skeleton, pushed out by up to r (on the
        // boundary half of the time).
        let mut w: Vec<f64> = (0..v.len()).map(|_| -rng.random::<f64>().ln()).collect();
        let sum: f64 = w.iter().sum();
        w.iter_mut().for_each(|x| *x /= sum);
        let q: DVec3 = v.iter().zip(&w).map(|(p, x)| *p * *x).sum();
        let dir = loop {
            let d = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - DVec3::ONE;
            if d.length_squared() > 1e-6 && d.length_squared() <= 1.0 {
                break d.normalize();
            }
        };
        let depth = if rng.random::<bool>() {
            1.0
        } else {
            rng.random::<f64>()
        };
        let p = q + dir * (shape.radius() * depth);
        assert!(
            cover
                .iter()
                .any(|s| (p - s.centre).length() <= s.radius * (1.0 + 1e-12)),
            "{:?}: point {p} uncovered",
            shape.skeleton().kind()
        );
    }
}

#[test]
fn covering_centres_are_sums_of_weighted_vertices() {
    // The zoo, skeletons a billionth of their radius across, and skeletons
    // far from their mass centre.
    let mut shapes = zoo();
    for kind in [
        SkeletonKind::Segment,
        SkeletonKind::Triangle,
        SkeletonKind::Tetrahedron,
    ] {
        shapes.push(Spherosimplex::regular(kind, 1e-12, 1e-3).unwrap());
    }
    let covers = cover_species(&shapes, 1e-6).unwrap();
    for (shape, cover) in shapes.iter().zip(&covers) {
        for offset in [DVec3::ZERO, DVec3::new(1e4, -3e3, 2e4)] {
            let v: Vec<DVec3> = shape
                .skeleton()
                .vertices()
                .iter()
                .map(|p| *p + offset)
                .collect();
            let size = v
                .iter()
                .map(|p| (*p - offset).length())
                .fold(shape.radius(), f64::max);
            let far = offset.abs().max_element();
            for s in cover.iter() {
                let centre = s.centre + offset;
                let w = vertex_weights(&v, centre);
                let sum: DVec3 = v.iter().zip(&w).map(|(p, x)| *p * *x).sum();
                let slack = 1e-12 * size + 16.0 * f64::EPSILON * far;
                assert!(
                    (sum - centre).length() <= slack,
                    "{:?}: {sum} for {centre}",
                    shape.skeleton().kind()
                );
                assert_eq!(w[v.len()..].iter().filter(|x| **x != 0.0).count(), 0);
                assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{w:?}");
                // A point of the skeleton: its weights are barycentric.
                assert!(w.iter().all(|x| (-1e-9..=1.0 + 1e-9).contains(x)), "{w:?}");
            }
        }
    }
}

fn rotation() -> impl Strategy<Value = DQuat> {
    (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, 0.0..6.3f64).prop_map(|(x, y, z, a)| {
        let axis = DVec3::new(x, y, z);
        let axis = if axis.length() > 1e-3 {
            axis.normalize()
        } else {
            DVec3::Z
        };
        DQuat::from_axis_angle(axis, a)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    /// Q approaches P along a random direction until the overlap is a random
    /// fraction of ξ_m (found by bisection on the convex distance function);
    /// no pair of their covering spheres may then be closer than orthogonal.
    #[test]
    fn orthogonality_holds_at_every_allowed_overlap(
        i in 0usize..8, j in 0usize..8, qp in rotation(), qq in rotation(),
        dir in rotation(), frac in prop_oneof![Just(1.0), 0.0..1.0f64],
    ) {
        let shapes = zoo();
        let covers = cover_species(&shapes, XI_PAPER).unwrap();
        let (p, q) = (&shapes[i], &shapes[j]);
        let u = dir * DVec3::X;
        let target = p.radius() + q.radius() - frac * XI_PAPER;
        let a = world(p, DVec3::ZERO, qp);
        let distance = |t: f64| simplex_distance(&a, &world(q, u * t, qq));
        let (mut lo, mut hi) = (0.0, p.bounding_radius() + q.bounding_radius() + target);
        // Start the bracket where the skeletons still intersect or are closer.
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            if distance(mid) >= target { hi = mid } else { lo = mid }
        }
        prop_assume!(distance(lo) < target);
        let sp = spheres(&covers[i], DVec3::ZERO, qp);
        let sq = spheres(&covers[j], u * hi, qq);
        for (x, r) in &sp {
            for (y, s) in &sq {
                prop_assert!((*x - *y).length_squared() > r * r + s * s,
                    "species {i} vs {j}: spheres closer than orthogonal");
            }
        }
    }
}
