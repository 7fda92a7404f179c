//! Closest points of skeletons against independent oracles: the optimality
//! conditions over every pair of faces (exact), dense barycentric sampling
//! (a bracket), and hand-built degenerate cases with known barycenters.

mod common;

use common::{distance_to_simplex, sample_simplex, simplex_distance};
use glam::{DQuat, DVec3};
use proptest::prelude::*;
use spherodem::geometry::closest::{PARALLEL, closest_vertices};
use spherodem::geometry::{Closest, Skeleton, closest_points};

fn vec3(range: f64) -> impl Strategy<Value = DVec3> {
    (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

/// A well-shaped random simplex with `n` vertices about `centre`.
fn simplex(n: usize) -> impl Strategy<Value = Vec<DVec3>> {
    prop::collection::vec(vec3(1.0), n).prop_filter("well shaped", move |v| {
        let s = Skeleton::from_vertices(v);
        let ok = s.validate().is_ok();
        let wide = match *v.as_slice() {
            [a, b] => (b - a).length() > 0.1,
            [a, b, c] => (b - a).cross(c - a).length() > 0.05,
            [a, b, c, d] => (b - a).cross(c - a).dot(d - a).abs() > 0.02,
            _ => true,
        };
        ok && wide
    })
}

/// Scale, offset and rotation applied to both skeletons alike.
fn placement() -> impl Strategy<Value = (f64, DVec3, DQuat)> {
    (
        -6.0f64..3.0,
        prop_oneof![Just(DVec3::ZERO), vec3(1e3)],
        vec3(1.0),
        0.0..6.3f64,
    )
        .prop_map(|(log_scale, offset, axis, angle)| {
            let axis = if axis.length() > 1e-3 {
                axis.normalize()
            } else {
                DVec3::Z
            };
            (
                10f64.powf(log_scale),
                offset,
                DQuat::from_axis_angle(axis, angle),
            )
        })
}

fn place(v: &[DVec3], (s, o, q): (f64, DVec3, DQuat)) -> Vec<DVec3> {
    v.iter().map(|p| o + q * (*p * s)).collect()
}

fn max_coord(a: &[DVec3], b: &[DVec3]) -> f64 {
    a.iter()
        .chain(b)
        .map(|v| v.abs().max_element())
        .fold(0.0, f64::max)
}

/// The largest distance between two vertices of the pair.
fn extent(a: &[DVec3], b: &[DVec3]) -> f64 {
    a.iter()
        .chain(b)
        .flat_map(|x| a.iter().chain(b).map(move |y| (*x - *y).length()))
        .fold(0.0, f64::max)
}

/// Check one pair against the exact oracle; returns the oracle distance.
/// `flat` is how far x_P and x_Q may be from their skeletons beyond
/// rounding: the barycenter rule flattens faces within the parallel band.
fn check_pair(a: &[DVec3], b: &[DVec3], scale: f64, flat: f64) -> f64 {
    let oracle = simplex_distance(a, b);
    // Both are exact on the stored coordinates up to their rounding: a
    // relative 1e-12 of the scale plus a few hundred ulps of the coordinates.
    let tol = 1e-12 * scale + 512.0 * f64::EPSILON * max_coord(a, b);
    match closest_vertices(a, b) {
        Closest::Separated {
            on_p,
            on_q,
            distance,
        } => {
            assert!(
                (distance - oracle).abs() <= tol,
                "distance {distance} vs oracle {oracle}"
            );
            assert!(((on_q - on_p).length() - distance).abs() <= tol);
            let (off_p, off_q) = (distance_to_simplex(on_p, a), distance_to_simplex(on_q, b));
            assert!(off_p <= tol + flat, "x_P {off_p} off s_P");
            assert!(off_q <= tol + flat, "x_Q {off_q} off s_Q");
        }
        Closest::Intersecting {
            point,
            direction,
            depth,
        } => {
            assert!(
                oracle <= tol,
                "reported intersecting, oracle distance {oracle}"
            );
            assert!((direction.length() - 1.0).abs() < 1e-12 && depth.is_finite() && depth >= 0.0);
            assert!(distance_to_simplex(point, a) <= tol * 10.0 + 1e-9 * scale);
            assert!(distance_to_simplex(point, b) <= tol * 10.0 + 1e-9 * scale);
            // Translating Q by a little more than the depth separates them.
            let shift = direction * (depth + 1e-6 * scale);
            let moved: Vec<DVec3> = b.iter().map(|p| *p + shift).collect();
            assert!(
                simplex_distance(a, &moved) > 0.0,
                "direction does not separate"
            );
        }
    }
    oracle
}

const KINDS: [(usize, usize); 10] = [
    (1, 1),
    (1, 2),
    (1, 3),
    (1, 4),
    (2, 2),
    (2, 3),
    (2, 4),
    (3, 3),
    (3, 4),
    (4, 4),
];

fn pair() -> impl Strategy<Value = (Vec<DVec3>, Vec<DVec3>)> {
    prop::sample::select(KINDS.to_vec()).prop_flat_map(|(n, m)| {
        (simplex(n), simplex(m), vec3(1.6)).prop_map(|(a, b, shift)| {
            let b = b.into_iter().map(|p| p + shift).collect();
            (a, b)
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// x_P and x_Q within the parallel band of their skeletons (1e-6 rad
    /// of the pair's extent): a random pair can have an edge that parallel
    /// to the other's face, and takes the barycenter rule then. Two
    /// triangles at 1.62 times unit size, 1.1e3 from the origin, did
    /// (one case in about 10^5): x_P was 1.0e-6 off its triangle.
    #[test]
    fn generic_pairs_match_the_exact_oracle((a, b) in pair(), at in placement()) {
        let (a, b) = (place(&a, at), place(&b, at));
        let _ = check_pair(&a, &b, at.0, PARALLEL * extent(&a, &b));
    }

    /// Relative 1e-12, or a few ulps of the coordinates for skeletons all
    /// but touching: the difference of two points near 1 is rounded to
    /// 1e-16 whatever its length (a distance of 1.2e-5 came out 7.5e-17
    /// off, before and after the closest-point shortcuts). Skeletons within
    /// the routine's rounding of each other count as touching, at
    /// distance 0: 512 ulps of the largest coordinate, the bound
    /// `check_pair` gives an intersection. A segment and a triangle 2.3e-14
    /// apart with coordinates up to 1.87 did, and a point 5.1e-14 outside
    /// a tetrahedron with coordinates up to 1.24 (its face planes' signs
    /// are rounded products of edges, not distances).
    #[test]
    fn generic_distance_is_relative_1e12_at_the_origin((a, b) in pair()) {
        let oracle = simplex_distance(&a, &b);
        let d = closest_vertices(&a, &b).distance();
        let ulps = 4.0 * f64::EPSILON * max_coord(&a, &b);
        let touching = 512.0 * f64::EPSILON * max_coord(&a, &b);
        prop_assert!((d - oracle).abs() <= (1e-12 * oracle).max(ulps) || (oracle <= touching && d == 0.0),
            "{d} vs {oracle}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Dense sampling brackets the distance: never below it, and within the
    /// grid's spacing above.
    #[test]
    fn dense_sampling_brackets_the_distance((a, b) in pair()) {
        let k = 10;
        let pa = sample_simplex(&a, k);
        let pb = sample_simplex(&b, k);
        let sampled = pa.iter().flat_map(|x| pb.iter().map(move |y| (*x - *y).length()))
            .fold(f64::INFINITY, f64::min);
        let d = closest_vertices(&a, &b).distance();
        let diam = |v: &[DVec3]| v.iter().flat_map(|x| v.iter().map(move |y| (*x - *y).length()))
            .fold(0.0, f64::max);
        prop_assert!(d <= sampled + 1e-12);
        prop_assert!(sampled - d <= (diam(&a) + diam(&b)) / k as f64 + 1e-12);
    }

    /// Features rotated 1e-9 rad off parallel keep an exact distance; they
    /// count as parallel, so x_P and x_Q are within the band of their
    /// skeletons (1e-6 rad of their extent).
    #[test]
    fn nearly_parallel_features((a, b) in pair(), at in placement(), sign in prop::bool::ANY) {
        let tilt = DQuat::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(),
            if sign { 1e-9 } else { -1e-9 });
        let lifted: Vec<DVec3> = a.iter().map(|p| tilt * *p + DVec3::new(0.0, 0.0, 2.5)).collect();
        let _ = b;
        let (a, b) = (place(&a, at), place(&lifted, at));
        let _ = check_pair(&a, &b, at.0, PARALLEL * extent(&a, &b));
    }
}

/// Barycenter of the minimiser set on `a`, by dense sampling: the mean of
/// grid points of `a` whose distance to `b` is within `slack` of the minimum.
fn sampled_barycenter(a: &[DVec3], b: &[DVec3], k: usize, slack: f64) -> DVec3 {
    let pts = sample_simplex(a, k);
    let d: Vec<f64> = pts.iter().map(|p| distance_to_simplex(*p, b)).collect();
    let least = d.iter().copied().fold(f64::INFINITY, f64::min);
    let near: Vec<DVec3> = pts
        .iter()
        .zip(&d)
        .filter(|(_, x)| **x <= least + slack)
        .map(|(p, _)| *p)
        .collect();
    near.iter().copied().sum::<DVec3>() / near.len() as f64
}

fn separated(a: &[DVec3], b: &[DVec3]) -> (DVec3, DVec3, f64) {
    match closest_vertices(a, b) {
        Closest::Separated {
            on_p,
            on_q,
            distance,
        } => (on_p, on_q, distance),
        other => panic!("expected separated, got {other:?}"),
    }
}

#[test]
fn parallel_segments_take_the_middle_of_their_overlap() {
    let a = [DVec3::new(0.0, 0.0, 0.0), DVec3::new(2.0, 0.0, 0.0)];
    let b = [DVec3::new(1.0, 1.0, 0.0), DVec3::new(3.0, 1.0, 0.0)];
    let (p, q, d) = separated(&a, &b);
    assert!((p - DVec3::new(1.5, 0.0, 0.0)).length() < 1e-15);
    assert!((q - DVec3::new(1.5, 1.0, 0.0)).length() < 1e-15);
    assert_eq!(d, 1.0);
    // Antiparallel, posed far from the origin at an odd angle.
    let rot = DQuat::from_axis_angle(DVec3::new(1.0, 1.0, 0.3).normalize(), 0.9);
    let o = DVec3::new(1e3, -1e3, 7e2);
    let a2: Vec<DVec3> = a.iter().map(|p| o + rot * *p).collect();
    let b2: Vec<DVec3> = [b[1], b[0]].iter().map(|p| o + rot * *p).collect();
    let (p, q, d) = separated(&a2, &b2);
    assert!((p - (o + rot * DVec3::new(1.5, 0.0, 0.0))).length() < 1e-10);
    assert!((q - (o + rot * DVec3::new(1.5, 1.0, 0.0))).length() < 1e-10);
    assert!((d - 1.0).abs() < 1e-12);
}

#[test]
fn stacked_triangles_take_the_centroid_of_their_overlap() {
    let t = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(2.0, 0.0, 0.0),
        DVec3::new(0.0, 2.0, 0.0),
    ];
    let up: Vec<DVec3> = t.iter().map(|p| *p + DVec3::Z).collect();
    let (p, q, d) = separated(&t, &up);
    let c = (t[0] + t[1] + t[2]) / 3.0;
    assert!((p - c).length() < 1e-15 && (q - c - DVec3::Z).length() < 1e-15 && d == 1.0);
    // A shifted copy: the overlap is a known triangle.
    let shifted: Vec<DVec3> = t.iter().map(|p| *p + DVec3::new(0.5, 0.5, 1.0)).collect();
    let (p, _, _) = separated(&t, &shifted);
    // Overlap: triangle (0.5,0.5), (1.5,0.5), (0.5,1.5): centroid (5/6, 5/6).
    assert!(
        (p - DVec3::new(5.0 / 6.0, 5.0 / 6.0, 0.0)).length() < 1e-14,
        "{p}"
    );
}

#[test]
fn segment_parallel_to_a_face_takes_the_middle_of_its_shadow() {
    let t = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(4.0, 0.0, 0.0),
        DVec3::new(0.0, 4.0, 0.0),
    ];
    // The segment y = 1, z = 0.5, x from −2 to 2: inside the triangle for
    // x ∈ [0, 2]; on the segment side the minimisers are x ∈ [0, 2].
    let s = [DVec3::new(-2.0, 1.0, 0.5), DVec3::new(2.0, 1.0, 0.5)];
    let (p, q, d) = separated(&s, &t);
    assert!((p - DVec3::new(1.0, 1.0, 0.5)).length() < 1e-15, "{p}");
    assert!((q - DVec3::new(1.0, 1.0, 0.0)).length() < 1e-15, "{q}");
    assert_eq!(d, 0.5);
}

#[test]
fn tetrahedra_face_to_face_take_the_face_overlap_centroid() {
    let base = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(3.0, 0.0, 0.0),
        DVec3::new(0.0, 3.0, 0.0),
        DVec3::new(1.0, 1.0, -2.0),
    ];
    let top = [
        DVec3::new(0.0, 0.0, 0.3),
        DVec3::new(3.0, 0.0, 0.3),
        DVec3::new(0.0, 3.0, 0.3),
        DVec3::new(1.0, 1.0, 2.0),
    ];
    let (p, _, d) = separated(&base, &top);
    assert!((p - DVec3::new(1.0, 1.0, 0.0)).length() < 1e-14 && (d - 0.3).abs() < 1e-15);
}

#[test]
fn vertex_over_a_face_interior() {
    let t = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(4.0, 0.0, 0.0),
        DVec3::new(0.0, 4.0, 0.0),
    ];
    let tet = [
        DVec3::new(1.0, 1.0, 0.25),
        DVec3::new(2.0, 1.0, 3.0),
        DVec3::new(1.0, 2.0, 3.0),
        DVec3::new(1.5, 1.5, 4.0),
    ];
    let (p, q, d) = separated(&t, &tet);
    assert_eq!((p, q, d), (DVec3::new(1.0, 1.0, 0.0), tet[0], 0.25));
}

/// Randomly posed parallel features: the returned points are the barycenters
/// of the minimiser sets found by dense sampling.
#[test]
fn random_parallel_features_match_sampled_barycenters() {
    let cases: Vec<(Vec<DVec3>, Vec<DVec3>)> = vec![
        (
            vec![
                DVec3::new(0.0, 0.0, 0.0),
                DVec3::new(2.0, 0.0, 0.0),
                DVec3::new(0.5, 1.7, 0.0),
            ],
            vec![
                DVec3::new(-0.4, 0.3, 0.6),
                DVec3::new(1.4, -0.2, 0.6),
                DVec3::new(1.0, 1.9, 0.6),
            ],
        ),
        (
            vec![
                DVec3::new(0.0, 0.0, 0.0),
                DVec3::new(2.0, 0.0, 0.0),
                DVec3::new(0.5, 1.7, 0.0),
            ],
            vec![DVec3::new(-0.7, 0.9, 0.4), DVec3::new(1.9, 0.2, 0.4)],
        ),
        (
            vec![
                DVec3::new(0.0, 0.0, 0.0),
                DVec3::new(2.0, 0.0, 0.0),
                DVec3::new(0.5, 1.7, 0.0),
                DVec3::new(0.6, 0.6, -1.5),
            ],
            vec![
                DVec3::new(-0.4, 0.3, 0.6),
                DVec3::new(1.4, -0.2, 0.6),
                DVec3::new(1.0, 1.9, 0.6),
                DVec3::new(0.7, 0.5, 2.0),
            ],
        ),
    ];
    for (k, (a, b)) in cases.into_iter().enumerate() {
        let rot = DQuat::from_axis_angle(DVec3::new(0.2, -1.0, 0.4).normalize(), 1.1 + k as f64);
        let o = DVec3::new(3.0, -1.0, 2.0);
        let a: Vec<DVec3> = a.iter().map(|p| o + rot * *p).collect();
        let b: Vec<DVec3> = b.iter().map(|p| o + rot * *p).collect();
        let (p, q, _) = separated(&a, &b);
        // Sample the side whose minimiser set has the dimension of its grid
        // (the other side's distance grows quadratically off the set).
        let (got, want) = if b.len() < a.len() {
            (q, sampled_barycenter(&b, &a, 2000, 1e-9))
        } else {
            (p, sampled_barycenter(&a, &b, 240, 1e-9))
        };
        assert!(
            (got - want).length() < 0.02,
            "case {k}: {got} vs sampled {want}"
        );
    }
}

#[test]
fn intersecting_skeletons_are_reported() {
    let big = Skeleton::Triangle([
        DVec3::new(-3.0, -3.0, 0.0),
        DVec3::new(6.0, -3.0, 0.0),
        DVec3::new(-3.0, 6.0, 0.0),
    ]);
    let s = Skeleton::Segment([DVec3::new(0.1, 0.2, -1.0), DVec3::new(0.1, 0.2, 0.5)]);
    match closest_points(&big, &s) {
        Closest::Intersecting {
            point,
            direction,
            depth,
        } => {
            // Pushing the segment down by 0.5 clears the triangle.
            assert!((point - DVec3::new(0.1, 0.2, 0.0)).length() < 1e-15);
            assert!((direction + DVec3::Z).length() < 1e-12, "{direction}");
            assert!((depth - 0.5).abs() < 1e-12, "{depth}");
        }
        other => panic!("{other:?}"),
    }
    // Coincident points, a point on a segment, coplanar overlapping
    // triangles: all intersecting, all with a finite unit direction.
    let t = Skeleton::Triangle([
        DVec3::new(-1.0, -1.0, 0.0),
        DVec3::new(2.0, -1.0, 0.0),
        DVec3::new(-1.0, 2.0, 0.0),
    ]);
    let tri2 = Skeleton::Triangle([
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(2.0, 0.0, 0.0),
        DVec3::new(0.0, 2.0, 0.0),
    ]);
    let cases = [
        (Skeleton::Point(DVec3::ONE), Skeleton::Point(DVec3::ONE)),
        (
            Skeleton::Point(DVec3::new(0.5, 0.0, 0.0)),
            Skeleton::Segment([DVec3::ZERO, DVec3::X]),
        ),
        (t, tri2),
    ];
    for (p, q) in cases {
        match closest_points(&p, &q) {
            Closest::Intersecting {
                direction, depth, ..
            } => {
                assert!((direction.length() - 1.0).abs() < 1e-12);
                assert!(depth.is_finite());
            }
            other => panic!("{other:?}"),
        }
    }
    // The coplanar overlap's barycenter is the common point reported.
    if let Closest::Intersecting { point, .. } = closest_points(&t, &tri2) {
        // Overlap of the two triangles is tri2 clipped by x + y ≤ 1: the
        // triangle (0,0),(1,0),(0,1), centroid (1/3, 1/3).
        assert!(
            (point - DVec3::new(1.0 / 3.0, 1.0 / 3.0, 0.0)).length() < 1e-14,
            "{point}"
        );
    }
}
