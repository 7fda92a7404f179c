//! Exact mass properties of spherosimplices: volume, mass centre and inertia
//! tensor, per unit density. Never sampled.
//!
//! The body K ⊕ B_r (K the skeleton) is cut along the normal cones of K's
//! faces into disjoint pieces, each with a closed-form moment:
//! - K itself (a tetrahedron, or nothing for a flat skeleton);
//! - over each 2-face F with outward normal n, the prism {p + h n : p ∈ F,
//!   0 ≤ h ≤ r} (both sides of a triangle skeleton);
//! - along each edge, a wedge of a cylinder of radius r whose opening angle is
//!   that of the edge's normal cone (π − dihedral angle for a tetrahedron, π
//!   for a triangle, 2π for a segment);
//! - at each vertex v, the sector of the ball B(v, r) over the vertex's normal
//!   cone (a spherical triangle for a tetrahedron, a lune for a triangle, a
//!   hemisphere for a segment, the whole ball for a point).
//!
//! For each piece we accumulate the volume V, the first moment ∫x dV and the
//! second moment ∫x xᵀ dV about the input origin. Vertex sectors need their
//! solid angle Ω (Van Oosterom–Strackee) and the vector ∫u dΩ over the cone
//! (½ Σ θₑ mₑ over the cone's great-circle edges); their own second moments
//! sum, over all vertices, to that of one whole ball, because the vertex
//! normal cones tile the sphere of directions.

use std::f64::consts::PI;

use glam::{DMat3, DVec3};

use super::shape::Skeleton;

/// Volume, mass centre and central inertia of a body, per unit density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Volume.
    pub volume: f64,
    /// Mass centre (centroid).
    pub centre: DVec3,
    /// Inertia tensor about the centre, per unit density:
    /// I = tr(J) 𝟙 − J with J = ∫(x − c)(x − c)ᵀ dV.
    pub inertia: DMat3,
}

/// Running sums of the zeroth, first and second moments of volume.
#[derive(Debug, Clone, Copy)]
struct Moments {
    volume: f64,
    first: DVec3,
    second: DMat3,
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

fn sym(a: DVec3, b: DVec3) -> DMat3 {
    outer(a, b) + outer(b, a)
}

impl Moments {
    const ZERO: Moments = Moments {
        volume: 0.0,
        first: DVec3::ZERO,
        second: DMat3::ZERO,
    };

    fn add(&mut self, volume: f64, first: DVec3, second: DMat3) {
        self.volume += volume;
        self.first += first;
        self.second += second;
    }

    /// The solid tetrahedron: ∫ppᵀ = V/20 (Σ vvᵀ + s sᵀ), s = Σ v.
    fn tetrahedron(&mut self, v: &[DVec3; 4]) {
        let vol = (v[1] - v[0]).cross(v[2] - v[0]).dot(v[3] - v[0]).abs() / 6.0;
        let s = v[0] + v[1] + v[2] + v[3];
        let vv = v.iter().fold(DMat3::ZERO, |m, p| m + outer(*p, *p));
        self.add(vol, vol * s / 4.0, (vv + outer(s, s)) * (vol / 20.0));
    }

    /// The prism {p + h n : p ∈ F, 0 ≤ h ≤ r} over triangle F = (a, b, c).
    fn prism(&mut self, f: [DVec3; 3], n: DVec3, r: f64) {
        let area = 0.5 * (f[1] - f[0]).cross(f[2] - f[0]).length();
        let s = f[0] + f[1] + f[2];
        let m_f = area * s / 3.0;
        let vv = f.iter().fold(DMat3::ZERO, |m, p| m + outer(*p, *p));
        let j_f = (vv + outer(s, s)) * (area / 12.0);
        self.add(
            area * r,
            r * m_f + 0.5 * r * r * area * n,
            j_f * r + sym(m_f, n) * (0.5 * r * r) + outer(n, n) * (area * r * r * r / 3.0),
        );
    }

    /// The wedge of the cylinder of radius r along edge [a, b] whose section is
    /// the circular sector from unit direction `e1` through the unit direction
    /// `e2` (both ⊥ edge, e1 ⊥ e2) over the angle `phi`.
    fn wedge(&mut self, a: DVec3, b: DVec3, e1: DVec3, e2: DVec3, phi: f64, r: f64) {
        let len = (b - a).length();
        let area = 0.5 * phi * r * r;
        let (s1, c1) = phi.sin_cos();
        let (s2, c2) = (2.0 * phi).sin_cos();
        let first = (e1 * s1 + e2 * (1.0 - c1)) * (r * r * r / 3.0);
        let r4 = r.powi(4) / 4.0;
        let second = (outer(e1, e1) * (0.5 * phi + 0.25 * s2)
            + outer(e2, e2) * (0.5 * phi - 0.25 * s2)
            + sym(e1, e2) * (0.25 * (1.0 - c2)))
            * r4;
        let mid = 0.5 * (a + b);
        let pp = (outer(a, a) + outer(b, b)) / 3.0 + sym(a, b) / 6.0;
        self.add(
            len * area,
            len * (area * mid + first),
            (pp * area + sym(mid, first) + second) * len,
        );
    }

    /// The sector of B(v, r) over a cone of solid angle `omega` with
    /// ∫u dΩ = `w`, without its own second moment about v (see module docs).
    fn sector(&mut self, v: DVec3, omega: f64, w: DVec3, r: f64) {
        let vol = omega * r * r * r / 3.0;
        let r4 = r.powi(4) / 4.0;
        self.add(vol, vol * v + r4 * w, outer(v, v) * vol + sym(v, w) * r4);
    }

    /// The second moment of a whole ball of radius r about its centre: the sum
    /// of the vertex sectors' own second moments.
    fn ball_own_second(&mut self, r: f64) {
        self.second += DMat3::from_diagonal(DVec3::splat(4.0 * PI * r.powi(5) / 15.0));
    }

    fn finish(self) -> MassProperties {
        let c = self.first / self.volume;
        let j = self.second - outer(c, c) * self.volume;
        let trace = j.x_axis.x + j.y_axis.y + j.z_axis.z;
        MassProperties {
            volume: self.volume,
            centre: c,
            inertia: DMat3::from_diagonal(DVec3::splat(trace)) - j,
        }
    }
}

/// A unit vector perpendicular to unit `t`.
pub(crate) fn any_perpendicular(t: DVec3) -> DVec3 {
    let helper = if t.x.abs() < 0.6 { DVec3::X } else { DVec3::Y };
    t.cross(helper).normalize()
}

fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

fn segment(m: &mut Moments, [a, b]: [DVec3; 2], r: f64) {
    let t = (b - a).normalize();
    let e1 = any_perpendicular(t);
    m.wedge(a, b, e1, t.cross(e1), 2.0 * PI, r);
    m.sector(a, 2.0 * PI, -PI * t, r);
    m.sector(b, 2.0 * PI, PI * t, r);
}

fn triangle(m: &mut Moments, v: [DVec3; 3], r: f64) {
    let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize();
    m.prism(v, n, r);
    m.prism(v, -n, r);
    // In-plane outward normal of the edge opposite vertex k.
    let out = |k: usize| {
        let (a, b) = (v[(k + 1) % 3], v[(k + 2) % 3]);
        let o = n.cross(b - a).normalize();
        if o.dot(v[k] - a) > 0.0 { -o } else { o }
    };
    let o = [out(0), out(1), out(2)];
    for k in 0..3 {
        m.wedge(v[(k + 1) % 3], v[(k + 2) % 3], n, o[k], PI, r);
    }
    for k in 0..3 {
        // The lune at v[k] spans the azimuths between the outward normals of
        // its two edges (opposite v[k+1] and v[k+2]).
        let (f1, o2) = (o[(k + 1) % 3], o[(k + 2) % 3]);
        let beta = angle(f1, o2);
        let f2 = (o2 - f1 * f1.dot(o2)).normalize();
        let w = (f1 * beta.sin() + f2 * (1.0 - beta.cos())) * (0.5 * PI);
        m.sector(v[k], 2.0 * beta, w, r);
    }
}

fn tetrahedron(m: &mut Moments, v: [DVec3; 4], r: f64) {
    m.tetrahedron(&v);
    // Face k is opposite vertex k; its outward normal points away from v[k].
    let normal = |k: usize| {
        let f = [v[(k + 1) % 4], v[(k + 2) % 4], v[(k + 3) % 4]];
        let n = (f[1] - f[0]).cross(f[2] - f[0]).normalize();
        if n.dot(v[k] - f[0]) > 0.0 { -n } else { n }
    };
    let n = [normal(0), normal(1), normal(2), normal(3)];
    for k in 0..4 {
        m.prism([v[(k + 1) % 4], v[(k + 2) % 4], v[(k + 3) % 4]], n[k], r);
    }
    // Edge (i, j) lies on the two faces opposite the other two vertices.
    for i in 0..4 {
        for j in i + 1..4 {
            let others: Vec<usize> = (0..4).filter(|&k| k != i && k != j).collect();
            let (n1, n2) = (n[others[0]], n[others[1]]);
            let phi = angle(n1, n2);
            let e2 = (n2 - n1 * n1.dot(n2)).normalize();
            m.wedge(v[i], v[j], n1, e2, phi, r);
        }
    }
    // Vertex k's normal cone is spanned by the normals of the three faces
    // through it: those opposite the other three vertices.
    for k in 0..4 {
        let c = [n[(k + 1) % 4], n[(k + 2) % 4], n[(k + 3) % 4]];
        let triple = c[0].dot(c[1].cross(c[2])).abs();
        let omega = 2.0 * triple.atan2(1.0 + c[0].dot(c[1]) + c[1].dot(c[2]) + c[2].dot(c[0]));
        let mut w = DVec3::ZERO;
        for e in 0..3 {
            let (a, b, opposite) = (c[e], c[(e + 1) % 3], c[(e + 2) % 3]);
            let mut plane = a.cross(b).normalize();
            if plane.dot(opposite) < 0.0 {
                plane = -plane;
            }
            w += plane * (0.5 * angle(a, b));
        }
        m.sector(v[k], omega, w, r);
    }
}

impl MassProperties {
    /// Exact mass properties of skeleton ⊕ B(0, r), per unit density, in the
    /// skeleton's frame. The skeleton must be valid ([`Skeleton::validate`]).
    pub fn of(skeleton: &Skeleton, r: f64) -> MassProperties {
        // Moments about the vertex centroid, so that a body far from the
        // origin keeps its central moments free of cancellation.
        let vertices = skeleton.vertices();
        let origin = vertices.iter().copied().sum::<DVec3>() / vertices.len() as f64;
        let local = skeleton.map(|v| v - origin);
        let mut m = Moments::ZERO;
        match local {
            Skeleton::Point(p) => m.sector(p, 4.0 * PI, DVec3::ZERO, r),
            Skeleton::Segment(v) => segment(&mut m, v, r),
            Skeleton::Triangle(v) => triangle(&mut m, v, r),
            Skeleton::Tetrahedron(v) => tetrahedron(&mut m, v, r),
        }
        m.ball_own_second(r);
        let mut props = m.finish();
        props.centre += origin;
        props
    }

    /// Principal moments (ascending) and a right-handed rotation whose
    /// columns are the principal axes.
    pub fn principal(&self) -> (DVec3, DMat3) {
        symmetric_eigen(self.inertia)
    }
}

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations:
/// eigenvalues ascending, eigenvectors as the columns of a rotation matrix.
pub fn symmetric_eigen(m: DMat3) -> (DVec3, DMat3) {
    let mut a = m.to_cols_array_2d();
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let scale = a.iter().flatten().fold(0.0f64, |s, x| s.max(x.abs()));
    for _sweep in 0..64 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off <= 1e-300 || off <= scale * 1e-17 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with the rotation J in the (p, q) plane.
            for row in &mut a {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (row_p, row_q) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * row_p[k] - s * row_q[k];
                a[q][k] = s * row_p[k] + c * row_q[k];
            }
            for row in &mut v {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    // v holds the eigenvectors as columns in row-major storage.
    let mut pairs: Vec<(f64, DVec3)> = (0..3)
        .map(|k| (a[k][k], DVec3::new(v[0][k], v[1][k], v[2][k])))
        .collect();
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (x, y) = (pairs[0].1.normalize(), pairs[1].1.normalize());
    let z = x.cross(y);
    (
        DVec3::new(pairs[0].0, pairs[1].0, pairs[2].0),
        DMat3::from_cols(x, y, z),
    )
}
