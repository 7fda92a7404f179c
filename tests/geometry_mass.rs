//! Mass properties against closed forms (sphere, spherocylinder) and against
//! an independent Monte Carlo integration (spherotriangles, spherotetrahedra).

use std::f64::consts::PI;

use glam::{DMat3, DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
mod common;
use common::distance_to_simplex;
use spherodem::geometry::{MassProperties, ShapeError, Skeleton, SkeletonKind, Spherosimplex};

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-300)
}

#[test]
fn sphere_matches_closed_form() {
    for r in [1e-6, 0.37, 1e3] {
        let m = MassProperties::of(&Skeleton::Point(DVec3::new(1.0, -2.0, 3.0)), r);
        let v = 4.0 / 3.0 * PI * r.powi(3);
        assert!(close(m.volume, v, 1e-12));
        assert!((m.centre - DVec3::new(1.0, -2.0, 3.0)).length() < 1e-12);
        for k in 0..3 {
            assert!(close(m.inertia.col(k)[k], 0.4 * v * r * r, 1e-12));
        }
    }
}

/// Spherocylinder of half-length l and radius r along z: cylinder plus two
/// hemispheres (centroid 3r/8 from the flat face, own transverse moment
/// 83/320 m r²).
fn capsule_closed_form(l: f64, r: f64) -> (f64, f64, f64) {
    let vc = PI * r * r * 2.0 * l;
    let vh = 2.0 / 3.0 * PI * r.powi(3);
    let axial = vc * r * r / 2.0 + 2.0 * 0.4 * vh * r * r;
    let d = l + 3.0 * r / 8.0;
    let transverse =
        vc * ((2.0 * l).powi(2) / 12.0 + r * r / 4.0) + 2.0 * vh * (83.0 / 320.0 * r * r + d * d);
    (vc + 2.0 * vh, axial, transverse)
}

#[test]
fn spherocylinder_matches_closed_form() {
    for (l, r) in [(3.0, 1.0), (0.5, 2.0), (1e-3, 1e-4), (200.0, 1.0)] {
        let shape = Spherosimplex::regular(SkeletonKind::Segment, l, r).unwrap();
        let (v, axial, transverse) = capsule_closed_form(l, r);
        assert!(close(shape.volume(), v, 1e-12), "{l} {r}");
        let i = shape.principal_inertia();
        // The regular segment lies along body z.
        let expect = [transverse, transverse, axial];
        for k in 0..3 {
            assert!(
                close(i[k], expect[k], 1e-12),
                "{l} {r} {k}: {} vs {}",
                i[k],
                expect[k]
            );
        }
    }
}

/// Steiner's formula V = V(K) + S(K) r + (Σ_e L_e (π − θ_e) / 2) r² + 4π r³ / 3
/// written from the skeleton's quermassintegrals, checked on a tetrahedron.
#[test]
fn steiner_volume_of_regular_tetrahedron() {
    let l = 1.3;
    let r = 0.4;
    let edge = l * (8.0f64 / 3.0).sqrt();
    let vk = edge.powi(3) / (6.0 * 2f64.sqrt());
    let area = 3f64.sqrt() * edge * edge;
    let dihedral = (1.0f64 / 3.0).acos();
    let mean = 6.0 * edge * (PI - dihedral) / 2.0;
    let v = vk + area * r + mean * r * r + 4.0 / 3.0 * PI * r.powi(3);
    let shape = Spherosimplex::regular(SkeletonKind::Tetrahedron, l, r).unwrap();
    assert!(close(shape.volume(), v, 1e-12));
}

/// Monte Carlo volume, centre and central inertia, with standard errors.
fn monte_carlo(v: &[DVec3], r: f64, samples: usize, seed: u64) -> (f64, DVec3, DMat3, f64) {
    let lo = v.iter().fold(DVec3::INFINITY, |m, p| m.min(*p)) - DVec3::splat(r);
    let hi = v.iter().fold(DVec3::NEG_INFINITY, |m, p| m.max(*p)) + DVec3::splat(r);
    let boxv = (hi - lo).x * (hi - lo).y * (hi - lo).z;
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut inside = 0usize;
    let mut first = DVec3::ZERO;
    let mut second = DMat3::ZERO;
    for _ in 0..samples {
        let p = lo + (hi - lo) * DVec3::new(rng.random(), rng.random(), rng.random());
        if distance_to_simplex(p, v) <= r {
            inside += 1;
            first += p;
            second += DMat3::from_cols(p * p.x, p * p.y, p * p.z);
        }
    }
    let frac = inside as f64 / samples as f64;
    let vol = boxv * frac;
    let c = first / inside as f64;
    let j = second * (boxv / samples as f64) - DMat3::from_cols(c * c.x, c * c.y, c * c.z) * vol;
    let tr = j.x_axis.x + j.y_axis.y + j.z_axis.z;
    let sigma = (frac * (1.0 - frac) / samples as f64).sqrt() / frac;
    (vol, c, DMat3::from_diagonal(DVec3::splat(tr)) - j, sigma)
}

fn check_against_monte_carlo(v: &[DVec3], r: f64, seed: u64) {
    let exact = MassProperties::of(&Skeleton::from_vertices(v), r);
    let (vol, c, inertia, sigma) = monte_carlo(v, r, 1_000_000, seed);
    // Five standard errors of the hit fraction bound every moment's relative
    // error comfortably (the moments are smoother than the indicator).
    let bar = 5.0 * sigma;
    assert!(
        close(exact.volume, vol, bar),
        "volume {} vs {vol}",
        exact.volume
    );
    let size = v.iter().map(|p| (*p - c).length()).fold(r, f64::max);
    assert!(
        (exact.centre - c).length() < bar * size * 2.0,
        "centre {} vs {c}",
        exact.centre
    );
    let scale = exact.inertia.col(0)[0]
        .abs()
        .max(exact.inertia.col(1)[1].abs());
    for i in 0..3 {
        for j in 0..3 {
            let (e, m) = (exact.inertia.col(i)[j], inertia.col(i)[j]);
            assert!((e - m).abs() < 3.0 * bar * scale, "I[{i}][{j}] {e} vs {m}");
        }
    }
}

#[test]
fn spherotriangle_matches_monte_carlo() {
    let v = [
        DVec3::new(0.1, 0.0, 0.2),
        DVec3::new(1.7, 0.3, -0.1),
        DVec3::new(0.4, 1.1, 0.5),
    ];
    check_against_monte_carlo(&v, 0.35, 1);
    check_against_monte_carlo(Skeleton::regular_triangle(1.0).vertices(), 0.5, 2);
}

#[test]
fn spherotetrahedron_matches_monte_carlo() {
    let v = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.5, 0.2, 0.1),
        DVec3::new(0.3, 1.2, -0.2),
        DVec3::new(0.2, 0.4, 0.9),
    ];
    check_against_monte_carlo(&v, 0.3, 3);
    check_against_monte_carlo(Skeleton::regular_tetrahedron(1.0).vertices(), 0.6, 4);
}

#[test]
fn invariant_under_rotation_and_translation() {
    let v = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.5, 0.2, 0.1),
        DVec3::new(0.3, 1.2, -0.2),
        DVec3::new(0.2, 0.4, 0.9),
    ];
    let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 0.77);
    let t = DVec3::new(1e3, -2e3, 5e2);
    for k in 1..=4 {
        let s = Skeleton::from_vertices(&v[..k]);
        let a = Spherosimplex::new(s, 0.25).unwrap();
        let b = Spherosimplex::new(s.posed(t, q), 0.25).unwrap();
        assert!(close(a.volume(), b.volume(), 1e-12));
        for i in 0..3 {
            assert!(close(
                a.principal_inertia()[i],
                b.principal_inertia()[i],
                1e-9
            ));
        }
    }
}

#[test]
fn body_frame_is_central_and_principal() {
    let v = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.5, 0.2, 0.1),
        DVec3::new(0.3, 1.2, -0.2),
        DVec3::new(0.2, 0.4, 0.9),
    ];
    let (shape, centre, rotation) =
        Spherosimplex::with_frame(Skeleton::Tetrahedron(v), 0.2).unwrap();
    let body = MassProperties::of(shape.skeleton(), 0.2);
    assert!(body.centre.length() < 1e-12);
    for i in 0..3 {
        for j in 0..3 {
            if i != j {
                assert!(body.inertia.col(i)[j].abs() < 1e-12 * body.inertia.col(0)[0]);
            }
        }
    }
    // The frame maps body vertices back onto the input vertices.
    let back = shape.skeleton().posed(centre, rotation);
    let mut matched = 0;
    for p in back.vertices() {
        if v.iter().any(|q| (*p - *q).length() < 1e-12) {
            matched += 1;
        }
    }
    assert_eq!(matched, 4);
}

#[test]
fn limits_r_to_zero_and_l_to_zero() {
    // l → 0: every kind tends to the sphere of radius r.
    let r = 0.5;
    let sphere = MassProperties::of(&Skeleton::Point(DVec3::ZERO), r);
    for kind in [
        SkeletonKind::Segment,
        SkeletonKind::Triangle,
        SkeletonKind::Tetrahedron,
    ] {
        let m = MassProperties::of(&Skeleton::regular(kind, 1e-7), r);
        assert!(close(m.volume, sphere.volume, 1e-6), "{kind}");
        assert!(
            close(m.inertia.col(0)[0], sphere.inertia.col(0)[0], 1e-6),
            "{kind}"
        );
    }
    // r → 0: the tetrahedron tends to the solid tetrahedron.
    let v = Skeleton::regular_tetrahedron(1.0);
    let edge = (8.0f64 / 3.0).sqrt();
    let solid = edge.powi(3) / (6.0 * 2f64.sqrt());
    let m = MassProperties::of(&v, 1e-9);
    assert!(close(m.volume, solid, 1e-7));
    // Solid regular tetrahedron: I = V a² / 20 about any centroidal axis.
    assert!(close(m.inertia.col(0)[0], solid * edge * edge / 20.0, 1e-7));
}

#[test]
fn paper_shapes_have_the_volume_of_a_2mm_sphere() {
    let target = PI * 0.002f64.powi(3) / 6.0;
    for (kind, lr) in [
        (SkeletonKind::Point, 0.0),
        (SkeletonKind::Segment, 3.0),
        (SkeletonKind::Segment, 6.0),
        (SkeletonKind::Triangle, 0.3),
        (SkeletonKind::Tetrahedron, 0.6),
    ] {
        let s = Spherosimplex::regular_with_volume_of_sphere(kind, lr, 0.002).unwrap();
        assert!(close(s.volume(), target, 1e-12), "{kind}");
        if kind != SkeletonKind::Point {
            assert!(close(s.skeleton().extent() / s.radius(), lr, 1e-12));
        }
    }
}

#[test]
fn degenerate_skeletons_are_rejected() {
    let z = DVec3::ZERO;
    let x = DVec3::X;
    let bad = [
        Skeleton::Segment([x, x]),
        Skeleton::Triangle([z, x, 2.0 * x]),
        Skeleton::Tetrahedron([z, x, DVec3::Y, x + DVec3::Y]),
    ];
    for s in bad {
        assert!(matches!(
            Spherosimplex::new(s, 1.0),
            Err(ShapeError::Degenerate { .. })
        ));
    }
    assert!(matches!(
        Spherosimplex::new(Skeleton::Point(z), -1.0),
        Err(ShapeError::Radius(_))
    ));
    assert!(matches!(
        Spherosimplex::new(Skeleton::Segment([z, DVec3::NAN]), 1.0),
        Err(ShapeError::NonFinite(1))
    ));
    assert!(Spherosimplex::regular(SkeletonKind::Segment, 0.0, 1.0).is_err());
}
