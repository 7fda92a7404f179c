//! The regular triangulation against brute force: orientation and local
//! regularity of every facet (exact predicates), the hull is the convex
//! hull, every non-hidden point is a vertex and every hidden point is
//! redundant; on random, lattice (cospherical), duplicated, far-offset and
//! widely weighted input.

use glam::DVec3;
use proptest::prelude::*;
use spherodem::triangulation::predicates::{WeightedPoint, orient3d, power_test};
use spherodem::triangulation::regular::{INFINITE, Regular, Tet};

fn ranked(points: &[WeightedPoint], i: u32) -> (WeightedPoint, u64) {
    (points[i as usize], i as u64)
}

/// Check every invariant; returns (vertices, finite tetrahedra, edges).
fn check(points: &[WeightedPoint]) -> (usize, usize, usize) {
    let t = Regular::build(points).expect("a 3D triangulation");
    let tets: Vec<Tet> = t.tets().copied().collect();
    let pt = |i: u32| points[i as usize].point;
    let mut vertices = std::collections::BTreeSet::new();
    for tet in &tets {
        if !tet.is_infinite() {
            assert_eq!(
                orient3d(pt(tet.v[0]), pt(tet.v[1]), pt(tet.v[2]), pt(tet.v[3])),
                1,
                "tetrahedron not positive"
            );
            let corners = tet.v.map(|x| ranked(points, x));
            // Local regularity: the vertex opposite each facet, in the
            // neighbour, is not in conflict.
            for u in neighbours_of(&tets, tet) {
                let opposite = u.v.iter().copied().find(|x| !tet.v.contains(x)).unwrap();
                if opposite != INFINITE {
                    assert_eq!(
                        power_test(corners, ranked(points, opposite)),
                        -1,
                        "facet not locally regular"
                    );
                }
            }
        }
        for &x in &tet.v {
            if x != INFINITE {
                let _ = vertices.insert(x);
            }
        }
    }
    // The hull: every point on the inner side of every hull facet.
    for tet in tets.iter().filter(|t| t.is_infinite()) {
        let j = tet.v.iter().position(|&x| x == INFINITE).unwrap();
        for (i, p) in points.iter().enumerate() {
            let mut w = tet
                .v
                .map(|x| if x == INFINITE { DVec3::ZERO } else { pt(x) });
            w[j] = p.point;
            assert!(
                orient3d(w[0], w[1], w[2], w[3]) <= 0,
                "point {i} beyond a hull facet"
            );
        }
    }
    for (i, p) in points.iter().enumerate() {
        if t.is_hidden(i) {
            assert!(
                !vertices.contains(&(i as u32)),
                "hidden point {i} is a vertex"
            );
            // Redundant: some finite tetrahedron containing it does not
            // conflict with it.
            let holder = tets.iter().filter(|x| !x.is_infinite()).find(|x| {
                let v = x.v.map(pt);
                (0..4).all(|f| {
                    let mut w = v;
                    w[f] = p.point;
                    orient3d(w[0], w[1], w[2], w[3]) >= 0
                })
            });
            let holder = holder.expect("a hidden point lies inside the hull");
            assert_eq!(
                power_test(
                    holder.v.map(|x| ranked(points, x)),
                    ranked(points, i as u32)
                ),
                -1,
                "hidden point {i} is not redundant"
            );
        } else {
            assert!(
                vertices.contains(&(i as u32)),
                "point {i} neither hidden nor a vertex"
            );
        }
    }
    (
        vertices.len(),
        tets.iter().filter(|x| !x.is_infinite()).count(),
        t.edges().len(),
    )
}

/// Tetrahedra sharing a facet (three vertices) with `tet`.
fn neighbours_of<'a>(tets: &'a [Tet], tet: &'a Tet) -> impl Iterator<Item = &'a Tet> + 'a {
    tets.iter()
        .filter(move |u| u.v.iter().filter(|x| tet.v.contains(x)).count() == 3)
}

fn wp(p: DVec3, w: f64) -> WeightedPoint {
    WeightedPoint {
        point: p,
        weight: w,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(60))]

    #[test]
    fn random_weighted_points(
        pts in prop::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, 0.0..0.05f64), 5..120),
        offset in prop_oneof![Just(0.0), Just(1e4)],
    ) {
        let points: Vec<WeightedPoint> = pts.iter().map(|&(x, y, z, w)| wp(DVec3::new(x, y, z) + offset, w)).collect();
        let (v, _, _) = check(&points);
        prop_assert!(v >= 4);
    }

    #[test]
    fn weights_spanning_fourteen_decades(
        pts in prop::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -12.0..2.0f64), 5..80),
    ) {
        let points: Vec<WeightedPoint> = pts.iter().map(|&(x, y, z, w)| wp(DVec3::new(x, y, z), 10f64.powf(w))).collect();
        let _ = check(&points);
    }
}

#[test]
fn simple_cubic_lattice_is_massively_cospherical() {
    let mut points = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..5 {
                points.push(wp(DVec3::new(i as f64, j as f64, k as f64), 0.1));
            }
        }
    }
    let (v, tets, _) = check(&points);
    assert_eq!(v, 125);
    // 64 cubes, each cut into at least 5 tetrahedra.
    assert!(tets >= 64 * 5, "{tets}");
}

#[test]
fn fcc_lattice_far_from_the_origin() {
    let mut points = Vec::new();
    let o = DVec3::splat(1e4);
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                let c = DVec3::new(i as f64, j as f64, k as f64);
                for d in [
                    DVec3::ZERO,
                    DVec3::new(0.5, 0.5, 0.0),
                    DVec3::new(0.5, 0.0, 0.5),
                    DVec3::new(0.0, 0.5, 0.5),
                ] {
                    points.push(wp(o + c + d, 0.01));
                }
            }
        }
    }
    let (v, _, _) = check(&points);
    assert_eq!(v, points.len());
}

#[test]
fn duplicates_and_heavy_points_hide_others() {
    let mut points = vec![
        wp(DVec3::new(0.0, 0.0, 0.0), 0.1),
        wp(DVec3::new(1.0, 0.0, 0.0), 0.1),
        wp(DVec3::new(0.0, 1.0, 0.0), 0.1),
        wp(DVec3::new(0.0, 0.0, 1.0), 0.1),
        wp(DVec3::new(1.0, 1.0, 1.0), 0.1),
    ];
    // An exact duplicate and a light point near a heavy one.
    points.push(points[1]);
    points.push(wp(DVec3::new(0.3, 0.3, 0.3), 2.0));
    points.push(wp(DVec3::new(0.35, 0.3, 0.3), 1e-6));
    let t = Regular::build(&points).unwrap();
    let hidden: Vec<usize> = (0..points.len()).filter(|&i| t.is_hidden(i)).collect();
    assert!(
        hidden.contains(&7),
        "the light point next to the heavy one is hidden: {hidden:?}"
    );
    assert!(
        hidden.contains(&1) != hidden.contains(&5),
        "exactly one of two duplicates is hidden"
    );
    let _ = check(&points);
}

#[test]
fn flat_input_is_refused() {
    let points: Vec<WeightedPoint> = (0..20)
        .map(|k| wp(DVec3::new(k as f64, (k * k) as f64, 0.0), 0.1))
        .collect();
    assert!(Regular::build(&points).is_err());
}

#[test]
fn random_unit_cube_has_about_seven_edges_per_vertex() {
    let mut seed = 7u64;
    let mut rnd = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let points: Vec<WeightedPoint> = (0..20_000)
        .map(|_| wp(DVec3::new(rnd(), rnd(), rnd()), 0.0))
        .collect();
    let t = Regular::build(&points).unwrap();
    let per = t.edges().len() as f64 / points.len() as f64;
    // Random Delaunay in 3D: about 7.77 edges per vertex (less near the hull).
    assert!((7.0..7.8).contains(&per), "{per}");
}
