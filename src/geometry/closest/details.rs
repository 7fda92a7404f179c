//! Closed-form closest points between pairs of features (vertex, edge, face),
//! the raw routines the skeleton-level dispatch combines. Each returns one
//! minimiser; the barycenter rule for sets of minimisers lives in `mod.rs`.

use glam::DVec3;

/// Closest point of segment [a, b] to p.
#[inline]
pub fn point_segment(p: DVec3, a: DVec3, b: DVec3) -> DVec3 {
    let ab = b - a;
    let len2 = ab.length_squared();
    if len2 == 0.0 {
        return a;
    }
    let t = ((p - a).dot(ab) / len2).clamp(0.0, 1.0);
    a + ab * t
}

/// Closest point of triangle (a, b, c) to p, by Voronoi regions of the
/// triangle's features (Ericson, Real-Time Collision Detection §5.1.5).
#[inline]
pub fn point_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Signed volume (×6) of (a, b, c, d): positive when d is on the side of
/// (a, b, c) that the right-hand normal (b − a) × (c − a) points to.
#[inline]
pub fn orient(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> f64 {
    (b - a).cross(c - a).dot(d - a)
}

/// A tetrahedron's faces as planes, for testing many points against it:
/// each face's normal and its opposite vertex's [`orient`], computed once.
#[derive(Debug, Clone, Copy)]
pub struct Tetrahedron {
    v: [DVec3; 4],
    normal: [DVec3; 4],
    inside: [f64; 4],
}

impl Tetrahedron {
    /// Faces (i, j, k) of [`orient`] and the vertex l opposite each.
    const FACES: [(usize, usize, usize, usize); 4] =
        [(1, 2, 3, 0), (0, 3, 2, 1), (0, 1, 3, 2), (0, 2, 1, 3)];

    /// The planes of tetrahedron `v`.
    #[inline]
    pub fn new(v: &[DVec3; 4]) -> Tetrahedron {
        let mut normal = [DVec3::ZERO; 4];
        let mut inside = [0.0; 4];
        for (f, &(i, j, k, l)) in Self::FACES.iter().enumerate() {
            // orient(v[i], v[j], v[k], ·), its cross product shared.
            normal[f] = (v[j] - v[i]).cross(v[k] - v[i]);
            inside[f] = normal[f].dot(v[l] - v[i]);
        }
        Tetrahedron {
            v: *v,
            normal,
            inside,
        }
    }

    /// Whether p lies in the closed tetrahedron: on each face's vertex's
    /// side of it, or on the face.
    #[inline]
    pub fn contains(&self, p: DVec3) -> bool {
        !self.sees(p).contains(&true)
    }

    /// The faces p sees, by [`Tetrahedron::FACES`]: those whose plane p is
    /// not on the inner side of (or a NaN makes it unknown).
    #[inline]
    fn sees(&self, p: DVec3) -> [bool; 4] {
        let mut sees = [false; 4];
        for (f, &(i, ..)) in Self::FACES.iter().enumerate() {
            let side = self.normal[f].dot(p - self.v[i]) * self.inside[f];
            sees[f] = side.partial_cmp(&0.0).is_none_or(|o| o.is_lt());
        }
        sees
    }

    /// Closest point to p, and whether p is inside. Outside, the closest
    /// point lies on a face that p sees (p beyond its plane): where it lies
    /// on several faces, p is beyond the plane of one of them at least, since
    /// p − x is a sum of their outward normals. So only the faces p sees
    /// are searched, one or two of the four for a grain's vertex near a
    /// neighbour's face.
    #[inline]
    pub fn closest(&self, p: DVec3) -> (DVec3, bool) {
        let sees = self.sees(p);
        if !sees.contains(&true) {
            return (p, true);
        }
        let v = &self.v;
        // The faces of FACES in increasing vertex order, not orient's: the
        // order point_triangle rounds with, which every result depends on.
        let faces = [(1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)];
        let mut best = v[0];
        let mut best_d2 = f64::INFINITY;
        for (f, (i, j, k)) in faces.into_iter().enumerate() {
            if !sees[f] {
                continue;
            }
            let x = point_triangle(p, v[i], v[j], v[k]);
            let d2 = (x - p).length_squared();
            if d2 < best_d2 {
                best_d2 = d2;
                best = x;
            }
        }
        (best, false)
    }
}

/// Whether p lies in the closed tetrahedron v.
#[inline]
pub fn point_in_tetrahedron(p: DVec3, v: &[DVec3; 4]) -> bool {
    Tetrahedron::new(v).contains(p)
}

/// Closest point of the closed tetrahedron v to p, and whether p is inside.
#[inline]
pub fn point_tetrahedron(p: DVec3, v: &[DVec3; 4]) -> (DVec3, bool) {
    Tetrahedron::new(v).closest(p)
}

/// Closest points of segments [p0, p1] and [q0, q1] (Ericson §5.1.9). For
/// parallel segments one pair of minimisers is returned.
#[inline]
pub fn segment_segment(p0: DVec3, p1: DVec3, q0: DVec3, q1: DVec3) -> (DVec3, DVec3) {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    let c = d1.dot(r);
    let b = d1.dot(d2);
    let denom = a * e - b * b;
    // Parallel when the sine² of the angle is below rounding: the clamped
    // projection below is then exact for one pair of minimisers.
    let mut s = if denom > 1e-14 * a * e {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (p0 + d1 * s, q0 + d2 * t)
}

/// Where segment [p0, p1] crosses triangle (a, b, c) through its plane, if
/// it does (endpoints on opposite closed sides, crossing point in the closed
/// triangle). A segment lying in the triangle's plane returns `None`: such a
/// contact is found as a zero distance by the vertex and edge tests.
#[inline]
pub fn segment_crosses_triangle(
    p0: DVec3,
    p1: DVec3,
    a: DVec3,
    b: DVec3,
    c: DVec3,
) -> Option<DVec3> {
    let s0 = orient(a, b, c, p0);
    let s1 = orient(a, b, c, p1);
    if (s0 > 0.0 && s1 > 0.0) || (s0 < 0.0 && s1 < 0.0) || (s0 == 0.0 && s1 == 0.0) {
        return None;
    }
    // Sides of the segment's line against the triangle's edges.
    let u = orient(p0, p1, a, b);
    let v = orient(p0, p1, b, c);
    let w = orient(p0, p1, c, a);
    let all_pos = u >= 0.0 && v >= 0.0 && w >= 0.0;
    let all_neg = u <= 0.0 && v <= 0.0 && w <= 0.0;
    if !(all_pos || all_neg) {
        return None;
    }
    let t = s0 / (s0 - s1);
    Some(p0 + (p1 - p0) * t)
}
