//! Closest points of two posed skeletons, the contact geometry of the paper's
//! §2: x_P ∈ s_P and x_Q ∈ s_Q minimising |x_Q − x_P|, with the barycenter
//! rule when the minimisers form a set. This module must never return a NaN
//! or an undefined normal: intersecting skeletons are an explicit result.
//!
//! # Method
//! 1. Candidates, each a closed form on a pair of features: every vertex of
//!    one skeleton against the other skeleton (point–segment, point–triangle,
//!    point–tetrahedron) and every edge against every edge (segment–segment).
//!    The distance of two convex polytopes is attained on one of these pairs.
//!    A tetrahedron's face planes are computed once for all the vertices
//!    tested against it. The shadows on the vertices' least difference
//!    bound the distance from below: a pair further apart than the caller's
//!    reach stops there, and for a triangle or tetrahedron against a
//!    tetrahedron an edge pair whose shadows lie further apart than that
//!    difference is not computed (it could not be taken). When the planes
//!    normal to the best vertex candidate's difference through its points
//!    split the skeletons to rounding, that candidate is the distance and no
//!    edge pair is computed. A narrow phase warm-starts the list from last
//!    step's winner ([`closest_vertices_hinted`]), which leaves out the
//!    vertices behind its axis and changes no result.
//! 2. Intersection: an edge of one crossing a 2-face of the other, a vertex
//!    inside a tetrahedron, or a candidate distance within rounding of zero.
//!    The edges and faces are searched unless the plane normal to the least
//!    difference separates the skeletons by more than rounding.
//!    The result is then [`Closest::Intersecting`] with the direction and
//!    depth of the smallest translation that separates the skeletons, found by
//!    separating axes (face normals and edge–edge cross products — the facet
//!    normals of the Minkowski difference).
//! 3. Barycenter rule: the minimal difference vector v = x_Q − x_P of two
//!    convex sets is unique, so the minimiser set on s_P is the 2D convex set
//!    F_P ∩ (F_Q − v), F_P and F_Q the faces of the skeletons that support the
//!    plane ⊥ v (a vertex, an edge or a triangle). When both faces have two or
//!    more vertices we intersect them in that plane (interval, clipped segment
//!    or clipped polygon) and return its barycenter (midpoint, or area
//!    centroid), and x_Q = x_P + v. A vertex counts as supporting when it lies
//!    within [`PARALLEL`] radians of the supporting plane, seen from x_P (and
//!    never less than `tolerance`, a few ulps of the coordinates): faces
//!    parallel to 1e-6 rad take the barycenter, features further off keep
//!    their unique minimiser. With a band of rounding size only, a flake
//!    lying on another tilts past it by round-off alone, its contact point
//!    jumps to a vertex, and the stack rocks and walks for good
//!    (`tests/extremes.rs`); a band of 1e-6 rad holds it at rest, and a tilt
//!    that large is a real one.
//!
//! The distance always comes from step 1, so the barycenter rule never changes
//! it. Point–anything pairs skip step 3 (the projection on a convex set is
//! unique).

pub mod details;

use glam::{DVec2, DVec3};

use super::mass::any_perpendicular;
use super::shape::Skeleton;
use details::{
    Tetrahedron, point_segment, point_triangle, segment_crosses_triangle, segment_segment,
};

/// The closest-point relation of two posed skeletons s_P and s_Q.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Closest {
    /// The skeletons are apart: x_P ∈ s_P and x_Q ∈ s_Q minimise the distance
    /// (barycenters of the minimiser sets), `distance` = |x_Q − x_P| > 0.
    Separated {
        /// x_P.
        on_p: DVec3,
        /// x_Q.
        on_q: DVec3,
        /// |x_Q − x_P|.
        distance: f64,
    },
    /// The skeletons touch or intersect: u_n of the paper is undefined.
    /// `direction` (unit, from P towards Q) and `depth` give the smallest
    /// translation of Q that separates them; `point` lies in both skeletons.
    Intersecting {
        /// A point common to both skeletons.
        point: DVec3,
        /// Unit separation direction, from P towards Q.
        direction: DVec3,
        /// Length of the smallest separating translation (≥ 0).
        depth: f64,
    },
}

impl Closest {
    /// The distance of the skeletons (0 when they intersect).
    pub fn distance(&self) -> f64 {
        match *self {
            Closest::Separated { distance, .. } => distance,
            Closest::Intersecting { .. } => 0.0,
        }
    }
}

/// Edges of a simplex with `n` vertices, as vertex index pairs.
fn edges(n: usize) -> &'static [(usize, usize)] {
    const ALL: [(usize, usize); 6] = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3)];
    match n {
        1 => &[],
        2 => &ALL[..1],
        3 => &ALL[..3],
        _ => &ALL,
    }
}

/// 2-faces of a simplex with `n` vertices, as vertex index triples.
fn faces(n: usize) -> &'static [(usize, usize, usize)] {
    const ALL: [(usize, usize, usize); 4] = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)];
    match n {
        0..=2 => &[],
        3 => &ALL[..1],
        _ => &ALL,
    }
}

/// Closest point of simplex `s` to `p`, and whether p lies in it (only a
/// tetrahedron can contain a point in this sense; lower-dimensional contact
/// shows as a zero distance). A tetrahedron comes with its planes, `solid`,
/// computed once for all the points tested against it.
#[inline(always)]
fn point_simplex(p: DVec3, s: &[DVec3], solid: &Option<Tetrahedron>) -> (DVec3, bool) {
    if let Some(t) = solid {
        return t.closest(p);
    }
    match *s {
        [a] => (a, false),
        [a, b] => (point_segment(p, a, b), false),
        [a, b, c] => (point_triangle(p, a, b, c), false),
        _ => unreachable!("a skeleton has 1 to 4 vertices, a tetrahedron its planes"),
    }
}

/// The planes of `s` when it is a tetrahedron.
#[inline(always)]
fn solid(s: &[DVec3]) -> Option<Tetrahedron> {
    match *s {
        [a, b, c, d] => Some(Tetrahedron::new(&[a, b, c, d])),
        _ => None,
    }
}

/// Angle (radians) below which features count as parallel for the
/// barycenter rule (module docs, step 3).
pub const PARALLEL: f64 = 1e-6;

/// The larger of `acc` and `x`, for folds from 0 over values that are not
/// negative: one `maxsd`, where `f64::max` adds five instructions for NaN
/// (exp. 1 resumed at step 100 000: 11.75 G -> 11.51 G instructions over
/// 2000 steps with this in `tolerance`, the extents and the parallel band).
/// The same result for any such values, and a NaN `x` is passed over as
/// `f64::max` passes it.
#[inline(always)]
fn larger(acc: f64, x: f64) -> f64 {
    if x > acc { x } else { acc }
}

/// Absolute length below which two positions are the same up to rounding:
/// 64 ulps of the largest coordinate of either skeleton.
fn tolerance(a: &[DVec3], b: &[DVec3]) -> f64 {
    let big = a
        .iter()
        .chain(b)
        .map(|v| {
            let v = v.abs();
            larger(larger(larger(0.0, v.x), v.y), v.z)
        })
        .fold(0.0, larger);
    64.0 * f64::EPSILON * big
}

/// Closest points of the posed skeletons `p` and `q`.
///
/// Hot: called once per candidate pair per step; see `benches/geometry.rs`.
pub fn closest_points(p: &Skeleton, q: &Skeleton) -> Closest {
    closest_vertices(p.vertices(), q.vertices())
}

/// [`closest_points`] on raw vertex lists (1 to 4 vertices each).
pub fn closest_vertices(a: &[DVec3], b: &[DVec3]) -> Closest {
    dispatch(a, b, tolerance(a, b), f64::INFINITY, NO_HINT).0
}

/// [`closest_vertices`] of skeletons nearer than `reach`, `None` for the
/// others (a narrow phase's question, with `reach` the sum of the radii).
/// Pairs whose shadows on a separating axis ([`across_apart`] for two
/// segments, [`centroid_apart`] otherwise) are further apart get no closest
/// points at all, and pairs that turn out apart skip the barycenter rule.
#[inline(always)]
pub fn closest_vertices_within(a: &[DVec3], b: &[DVec3], reach: f64) -> Option<Closest> {
    closest_vertices_hinted(a, b, reach, NO_HINT).0
}

/// [`closest_vertices_within`] warm-started, as GJK codes are, from what an
/// earlier call learnt of the pair: `hint` is the candidate that call
/// returned (the second of the pair; [`NO_HINT`] for none). The candidate
/// is computed first, and the difference of its points is the axis on
/// which every other vertex and edge pair is bounded from below: those
/// that lie further along it than the candidate's distance are not
/// computed. A skipped candidate could not have been taken (it is further
/// by more than rounding), and the others are taken in the list's order
/// with its ties, so the result is bit for bit the cold one whatever the
/// hint: a hint only saves work, a stale or wrong one costs the
/// candidate's closed form. Returns the winning candidate, the hint for
/// the next call (or [`NO_HINT`]).
#[inline(always)]
pub fn closest_vertices_hinted(
    a: &[DVec3],
    b: &[DVec3],
    reach: f64,
    hint: u8,
) -> (Option<Closest>, u8) {
    let tol = tolerance(a, b);
    // A pair with a hint was near enough last step to be computed, and is
    // most often in contact still: its warm candidate's shadows settle it
    // if it is not, so the centroids' test would be wasted.
    let apart = match (a, b) {
        ([_], [_]) => false,
        ([a0, a1], [b0, b1]) => across_apart(*a0, *a1, *b0, *b1, tol, reach),
        _ => hint == NO_HINT && centroid_apart(a, b, tol, reach),
    };
    if apart {
        return (None, hint);
    }
    let (c, which) = dispatch(a, b, tol, reach, hint);
    ((c.distance() < reach).then_some(c), which)
}

/// Whether skeletons `a` and `b` are provably further apart than `reach`:
/// the gap between their shadows on the line through their centroids (a
/// separating axis), less a margin for rounding (`tol`, [`tolerance`] of
/// the pair, and a relative 1e-9), is above `reach`. Cheaper than the
/// closest points, and it settles most neighbours that do not touch.
///
/// The axis is taken as w = n_a Σb − n_b Σa (n the vertex counts), the
/// centroids' difference times n_a n_b, so the gap is G / |w| with G the
/// gap between the shadows on w; compared as G > 0 and G² > R² |w|², as
/// [`across_apart`] does, with no division and no square root. The margin
/// takes 1-norms, which bound the lengths it stands for from above.
#[inline]
fn centroid_apart(a: &[DVec3], b: &[DVec3], tol: f64, reach: f64) -> bool {
    let o = a[0];
    let sum = |v: &[DVec3]| v.iter().map(|p| *p - o).sum::<DVec3>();
    let w = sum(b) * a.len() as f64 - sum(a) * b.len() as f64;
    let top = interval(a, o, w).1;
    let bottom = interval(b, o, w).0;
    let g = bottom - top;
    let l1 = |v: DVec3| v.abs().element_sum();
    let extent = a.iter().chain(b).map(|p| l1(*p - o)).fold(0.0, larger);
    let r = reach + tol + 1e-9 * (l1(w) + extent);
    g > 0.0 && g * g > r * r * w.length_squared()
}

/// Whether segments [a0, a1] and [b0, b1] are provably further apart than
/// `reach`: the gap between their shadows on the direction across `a`
/// towards `b`'s midpoint (a separating axis, so never more than the
/// distance), less a margin for rounding (`tol` and a relative 1e-9, as
/// [`centroid_apart`]'s), is above `reach`. Cheap, and it settles rods lying
/// side by side, a bed's most common pair that does not touch.
///
/// With d_a = a1 − a0, w from a's midpoint to b's and λ = |d_a|², the axis
/// is A = λ w − (w·d_a) d_a, so the gap is G / |A| with
/// G = w·A − (|d_a·A| + |d_b·A|) / 2. Compared as G > 0 and
/// G² > R² |A|², it needs no division and no square root, which were the
/// latency of a rod bed's narrow phase; the margin takes 1-norms, which
/// bound the lengths it stands for from above.
#[inline]
fn across_apart(a0: DVec3, a1: DVec3, b0: DVec3, b1: DVec3, tol: f64, reach: f64) -> bool {
    let (da, db) = (a1 - a0, b1 - b0);
    let w = (b0 - a0) + 0.5 * (db - da);
    let lambda = da.length_squared();
    let axis = if lambda > 0.0 {
        w * lambda - da * w.dot(da)
    } else {
        w
    };
    let g = w.dot(axis) - 0.5 * (da.dot(axis).abs() + db.dot(axis).abs());
    let l1 = |v: DVec3| v.abs().element_sum();
    let r = reach + tol + 1e-9 * (l1(w) + l1(da) + l1(db));
    g > 0.0 && g * g > r * r * axis.length_squared()
}

/// The fast path where it applies, else the general one. With the distance
/// at least `reach` the result only says so: its distance is at least
/// `reach`, and neither it nor its points need be the skeletons'.
#[inline]
fn dispatch(a: &[DVec3], b: &[DVec3], tol: f64, reach: f64, hint: u8) -> (Closest, u8) {
    if let ([a0, a1], [b0, b1]) = (a, b)
        && let Some(c) = apart_segments([*a0, *a1], [*b0, *b1], tol, reach)
    {
        return (c, NO_HINT);
    }
    general(a, b, tol, reach, hint)
}

/// Two segments apart whose minimiser is unique: the rod beds' common case,
/// unrolled. The same candidates in the same order as [`general`], the same
/// tie-breaking and the same supporting-vertex test of [`barycenter`], so the
/// result is bit for bit the general one (parallel segments take the middle
/// of their overlap as there); `None` leaves skeletons within `tol` of each
/// other to [`general`].
#[inline]
fn apart_segments(a: [DVec3; 2], b: [DVec3; 2], tol: f64, reach: f64) -> Option<Closest> {
    let mut best = (f64::INFINITY, a[0], b[0]);
    let mut consider = |x: DVec3, y: DVec3| {
        let d2 = (y - x).length_squared();
        if d2 < best.0 {
            best = (d2, x, y);
        }
    };
    consider(a[0], point_segment(a[0], b[0], b[1]));
    consider(a[1], point_segment(a[1], b[0], b[1]));
    consider(point_segment(b[0], a[0], a[1]), b[0]);
    consider(point_segment(b[1], a[0], a[1]), b[1]);
    let (x, y) = segment_segment(a[0], a[1], b[0], b[1]);
    consider(x, y);
    let (d2, xa, xb) = best;
    let d = d2.sqrt();
    if d <= tol {
        return None;
    }
    if d >= reach {
        return Some(Closest::Separated {
            on_p: xa,
            on_q: xb,
            distance: d,
        });
    }
    let v = xb - xa;
    let u = v / d;
    let band = parallel_band(&a, &b, xa, tol);
    let xb = xa + v;
    let (ha, hb) = ((a[0] - xa).dot(u), (a[1] - xa).dot(u));
    let (lb, mb) = ((b[0] - xb).dot(u), (b[1] - xb).dot(u));
    let (top, bottom) = (ha.max(hb), lb.min(mb));
    let both_a = top - ha <= band && top - hb <= band;
    let both_b = lb - bottom <= band && mb - bottom <= band;
    let mut on_p = xa;
    if both_a && both_b {
        let (da, db) = (a[1] - a[0], b[1] - b[0]);
        let scale = da.length().max(db.length());
        if da.cross(db).dot(u).abs() <= 2.0 * band * scale {
            // Parallel: the middle of their overlap, seen along u.
            let e1 = any_perpendicular(u);
            let e2 = u.cross(e1);
            let flat = |p: DVec3| DVec2::new(p.dot(e1), p.dot(e2));
            let fa = [flat(a[0] - xa), flat(a[1] - xa)];
            let fb = [flat(b[0] - xb), flat(b[1] - xb)];
            if let Some(c) = overlap_of_segments(fa, fb, band) {
                on_p = xa + e1 * c.x + e2 * c.y;
            }
        }
    }
    Some(Closest::Separated {
        on_p,
        on_q: on_p + v,
        distance: d,
    })
}

/// [`closest_vertices`] for any pair, the method of the module docs, with
/// the candidate that won last step for this pair (`hint`, [`NO_HINT`]
/// when there is none); returns the winner too.
fn general(a: &[DVec3], b: &[DVec3], tol: f64, reach: f64, hint: u8) -> (Closest, u8) {
    if let ([pa], [pb]) = (a, b) {
        let d = (*pb - *pa).length();
        let c = if d > tol {
            Closest::Separated {
                on_p: *pa,
                on_q: *pb,
                distance: d,
            }
        } else {
            Closest::Intersecting {
                point: *pa,
                direction: DVec3::Z,
                depth: 0.0,
            }
        };
        return (c, NO_HINT);
    }

    let edged = a.len() > 1 && b.len() > 1;
    let (mut best, mut crossing, mut split);
    let mut solids = Solids::default();
    if edged && let Some(warm) = candidate(a, b, hint, &mut solids) {
        let (xa, xb, _) = warm;
        // Warm: last step's winner bounds the distance from above, and its
        // difference is the axis of the shadows that leave out the other
        // candidates.
        let shadows = Shadows::new(a, b, xa, xb - xa, tol);
        if shadows.beyond(reach) {
            let c = Closest::Separated {
                on_p: xa,
                on_q: xb,
                distance: (xb - xa).length(),
            };
            return (c, hint);
        }
        (best, crossing) = shadowed_vertex_candidates(a, b, &shadows, (hint, warm), &mut solids);
        split = shadows.split();
        // The winner is most often last step's: its shadows are known.
        let known = (best.xa == xa && best.xb == xb).then_some(&shadows);
        if !(best.which != NO_HINT && vertices_settle(a, b, &best, tol, known)) {
            best = edge_pairs(a, b, &shadows, best);
        }
    } else {
        (best, crossing) = vertex_candidates(a, b);
        // With edges on both sides, the shadows on the least difference so
        // far bound the distance from below, and each edge pair's.
        split = false;
        if edged {
            let shadows = Shadows::new(a, b, best.xa, best.xb - best.xa, tol);
            if shadows.beyond(reach) {
                // Further apart than the reach: the caller needs no more.
                let c = Closest::Separated {
                    on_p: best.xa,
                    on_q: best.xb,
                    distance: best.d2.sqrt(),
                };
                return (c, best.which);
            }
            split = shadows.split();
            if vertices_settle(a, b, &best, tol, Some(&shadows)) {
                // No edge pair comes closer than rounding.
            } else if a.len() + b.len() < 7 {
                best = every_edge_pair(a, b, best);
            } else {
                best = edge_pairs(a, b, &shadows, best);
            }
        }
    }
    let Best {
        d2: best_d2,
        mut xa,
        mut xb,
        which,
    } = best;
    // Without edges on both sides there is nothing for a hint to save.
    let which = if edged { which } else { NO_HINT };
    // The search tests each edge of one against each face of the other
    // (none with a point, or between segments). Skeletons split by the
    // plane normal to the vertices' least difference, or to the final one,
    // are disjoint; a segment and a triangle have one edge and face pair,
    // too few to be worth trying the final plane first.
    let faced = a.len().min(b.len()) > 1 && a.len().max(b.len()) > 2;
    if crossing.is_none()
        && faced
        && !split
        && (a.len() + b.len() < 6 || !Shadows::new(a, b, xa, xb - xa, tol).split())
    {
        crossing = edge_face_crossing(a, b).or_else(|| edge_face_crossing(b, a));
    }
    let d = best_d2.sqrt();
    if crossing.is_some() || d <= tol {
        let (direction, depth) = separating_translation(a, b);
        let mut point = crossing.unwrap_or(0.5 * (xa + xb));
        if depth <= tol && a.len() > 1 && b.len() > 1 {
            // Flat contact (coplanar or touching faces): the barycenter of
            // the common part of the two supporting faces.
            let band = parallel_band(a, b, point, tol);
            point = barycenter(a, b, point, direction, DVec3::ZERO, band);
        }
        let c = Closest::Intersecting {
            point,
            direction,
            depth,
        };
        return (c, which);
    }
    if edged && d < reach {
        let v = xb - xa;
        let band = parallel_band(a, b, xa, tol);
        xa = barycenter(a, b, xa, v / d, v, band);
        xb = xa + v;
    }
    let c = Closest::Separated {
        on_p: xa,
        on_q: xb,
        distance: d,
    };
    (c, which)
}

/// The candidates of every vertex of each skeleton against the other, and
/// a vertex inside a tetrahedron, if any (the last one found).
#[inline(always)]
fn vertex_candidates(a: &[DVec3], b: &[DVec3]) -> (Best, Option<DVec3>) {
    let mut best = Best::NONE;
    let mut crossing: Option<DVec3> = None;
    let (solid_a, solid_b) = (solid(a), solid(b));
    for (i, &v) in a.iter().enumerate() {
        let (y, inside) = point_simplex(v, b, &solid_b);
        if inside {
            crossing = Some(v);
        }
        best.consider(v, y, i as u8);
    }
    for (k, &w) in b.iter().enumerate() {
        let (x, inside) = point_simplex(w, a, &solid_a);
        if inside {
            crossing = Some(w);
        }
        best.consider(x, w, B_VERTEX + k as u8);
    }
    (best, crossing)
}

/// [`vertex_candidates`] but for the vertices whose shadow on the axis of
/// `shadows` lies further from the other skeleton's than the axis' length
/// (by four margins, [`Shadows::vertex_beyond`]): their candidates cannot come closer than the
/// candidate the axis came from, so they would not be taken, and a vertex
/// inside the other skeleton is never left out (its shadow lies within
/// the other's). A tetrahedron's planes are computed only when a vertex is
/// tested against it.
#[inline(always)]
/// The warm candidate `(which, warm)` is not computed again.
fn shadowed_vertex_candidates(
    a: &[DVec3],
    b: &[DVec3],
    shadows: &Shadows,
    (which, warm): (u8, Warm),
    solids: &mut Solids,
) -> (Best, Option<DVec3>) {
    let mut best = Best::NONE;
    let mut crossing: Option<DVec3> = None;
    for (i, &v) in a.iter().enumerate() {
        if shadows.vertex_beyond(shadows.bottom - shadows.a[i]) {
            continue;
        }
        let (y, inside) = if usize::from(which) == i {
            (warm.1, warm.2)
        } else {
            point_simplex(v, b, solids.b(b))
        };
        if inside {
            crossing = Some(v);
        }
        best.consider(v, y, i as u8);
    }
    for (k, &w) in b.iter().enumerate() {
        if shadows.vertex_beyond(shadows.b[k] - shadows.top) {
            continue;
        }
        let (x, inside) = if usize::from(which) == usize::from(B_VERTEX) + k {
            (warm.0, warm.2)
        } else {
            point_simplex(w, a, solids.a(a))
        };
        if inside {
            crossing = Some(w);
        }
        best.consider(x, w, B_VERTEX + k as u8);
    }
    (best, crossing)
}

/// Whether the best vertex candidate `best` is the skeletons' distance up
/// to rounding, so that no edge pair need be computed: the planes normal
/// to its difference v through its points leave every vertex of `a` behind
/// the first and every vertex of `b` beyond the second (within `tol`, a few
/// ulps of the coordinates: not the relative 1e-9 of the shadows' margin,
/// which would let an edge pair nearer by that much go), so the skeletons
/// are at least |v| − 2 tol apart. Then an edge pair could only tie with
/// it, by rounding. Pairs of segments are left to their edge pair (the
/// fast path's candidates).
/// `known` are the shadows on `best`'s difference when they were computed.
#[inline]
fn vertices_settle(
    a: &[DVec3],
    b: &[DVec3],
    best: &Best,
    tol: f64,
    known: Option<&Shadows>,
) -> bool {
    if a.len() + b.len() < 5 {
        return false;
    }
    let fresh;
    let s = match known {
        Some(s) => s,
        None => {
            fresh = Shadows::new(a, b, best.xa, best.xb - best.xa, tol);
            &fresh
        }
    };
    let slack = tol * s.length;
    s.length > 0.0 && s.top <= slack && s.bottom >= s.length * s.length - slack
}

/// The points of candidate `which` of [`general`]'s list (a vertex of `a`
/// against `b`, a vertex of `b` against `a`, or an edge pair), computed as
/// the list computes them, and whether a vertex lies inside the other
/// skeleton; `None` for [`NO_HINT`] or a candidate the pair does not have.
/// A tetrahedron's planes are kept in `solids` for the later candidates.
#[inline]
fn candidate(a: &[DVec3], b: &[DVec3], which: u8, solids: &mut Solids) -> Option<Warm> {
    let w = usize::from(which);
    if w < a.len() {
        let (y, inside) = point_simplex(a[w], b, solids.b(b));
        return Some((a[w], y, inside));
    }
    if (usize::from(B_VERTEX)..usize::from(B_VERTEX) + b.len()).contains(&w) {
        let v = b[w - usize::from(B_VERTEX)];
        let (x, inside) = point_simplex(v, a, solids.a(a));
        return Some((x, v, inside));
    }
    let e = w.checked_sub(usize::from(EDGE_PAIR))?;
    let (ea, eb) = (edges(a.len()), edges(b.len()));
    let (&(i, j), &(k, l)) = (ea.get(e / 6)?, eb.get(e % 6)?);
    let (x, y) = segment_segment(a[i], a[j], b[k], b[l]);
    Some((x, y, false))
}

/// A warm start's candidate: its points, and whether its vertex lies inside
/// the other skeleton.
type Warm = (DVec3, DVec3, bool);

/// The planes of either skeleton when it is a tetrahedron, each computed
/// when first asked for.
#[derive(Default)]
struct Solids {
    a: Option<Option<Tetrahedron>>,
    b: Option<Option<Tetrahedron>>,
}

impl Solids {
    #[inline(always)]
    fn a(&mut self, a: &[DVec3]) -> &Option<Tetrahedron> {
        self.a.get_or_insert_with(|| solid(a))
    }

    #[inline(always)]
    fn b(&mut self, b: &[DVec3]) -> &Option<Tetrahedron> {
        self.b.get_or_insert_with(|| solid(b))
    }
}

/// `best` after every edge pair of `a` and `b`, none left out.
#[inline(always)]
fn every_edge_pair(a: &[DVec3], b: &[DVec3], mut best: Best) -> Best {
    for (e, &(i, j)) in edges(a.len()).iter().enumerate() {
        for (f, &(k, l)) in edges(b.len()).iter().enumerate() {
            let (x, y) = segment_segment(a[i], a[j], b[k], b[l]);
            best.consider(x, y, edge_pair(e, f));
        }
    }
    best
}

/// The edge–edge candidates of [`general`] after the vertices', for a
/// triangle or a tetrahedron against a tetrahedron (18 or 36 edge pairs).
/// The pairs whose shadows lie further apart than the least difference so
/// far (by more than rounding) cannot come closer and would not be taken,
/// so they are not computed: most of them, for skeletons in contact. Fewer
/// pairs cost less than the test. Out of line, so that [`general`] keeps
/// its candidates in registers for the small pairs.
#[inline(never)]
fn edge_pairs(a: &[DVec3], b: &[DVec3], shadows: &Shadows, mut best: Best) -> Best {
    for (e, &(i, j)) in edges(a.len()).iter().enumerate() {
        for (f, &(k, l)) in edges(b.len()).iter().enumerate() {
            if shadows.edges_apart((i, j), (k, l)) {
                continue;
            }
            let (x, y) = segment_segment(a[i], a[j], b[k], b[l]);
            best.consider(x, y, edge_pair(e, f));
        }
    }
    best
}

/// The least squared distance among the candidates so far, its points
/// (the first of equals) and which candidate it was.
#[derive(Clone, Copy)]
struct Best {
    d2: f64,
    xa: DVec3,
    xb: DVec3,
    which: u8,
}

impl Best {
    /// No candidate yet.
    const NONE: Best = Best {
        d2: f64::INFINITY,
        xa: DVec3::ZERO,
        xb: DVec3::ZERO,
        which: NO_HINT,
    };

    #[inline]
    fn consider(&mut self, x: DVec3, y: DVec3, which: u8) {
        let d2 = (y - x).length_squared();
        if d2 < self.d2 {
            *self = Best {
                d2,
                xa: x,
                xb: y,
                which,
            };
        }
    }
}

/// No candidate: a pair not seen last step, or one whose candidates give
/// no warm start (two points).
pub const NO_HINT: u8 = u8::MAX;

/// The first of [`general`]'s candidates of a vertex of `b` against `a`
/// (those of `a`'s vertices against `b` are 0 to 3), and of its edge pairs.
const B_VERTEX: u8 = 4;
const EDGE_PAIR: u8 = 8;

/// The candidate of edge `e` of `a` and edge `f` of `b`.
#[inline(always)]
fn edge_pair(e: usize, f: usize) -> u8 {
    EDGE_PAIR + (6 * e + f) as u8
}

/// The shadows of two skeletons on the difference v = xb − xa of two of
/// their points, from xa and unnormalised: in units of |v|, the gap between
/// them bounds the distance of the skeletons from below, and the gap
/// between two edges' shadows the distance of the edges. Every comparison
/// allows a margin for rounding: `tol` ([`tolerance`]) and a relative 1e-9
/// of the extent from xa (1-norms, as [`centroid_apart`]'s margin).
struct Shadows {
    a: [f64; 4],
    b: [f64; 4],
    /// The greatest of `a`, the least of `b`.
    top: f64,
    bottom: f64,
    /// |v|.
    length: f64,
    margin: f64,
}

impl Shadows {
    #[inline]
    fn new(a: &[DVec3], b: &[DVec3], xa: DVec3, v: DVec3, tol: f64) -> Shadows {
        let shadow = |s: &[DVec3]| {
            let mut h = [0.0; 4];
            for (h, p) in h.iter_mut().zip(s) {
                *h = (*p - xa).dot(v);
            }
            h
        };
        let (ha, hb) = (shadow(a), shadow(b));
        let l1 = |p: DVec3| p.abs().element_sum();
        let extent = a.iter().chain(b).map(|p| l1(*p - xa)).fold(0.0, larger);
        Shadows {
            top: ha[..a.len()]
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max),
            bottom: hb[..b.len()].iter().copied().fold(f64::INFINITY, f64::min),
            a: ha,
            b: hb,
            length: v.length(),
            margin: tol + 1e-9 * extent,
        }
    }

    /// Whether the skeletons are further apart than `reach`.
    #[inline]
    fn beyond(&self, reach: f64) -> bool {
        self.bottom - self.top > (reach + self.margin) * self.length
    }

    /// Whether the plane normal to v splits the skeletons: they are
    /// disjoint, so no edge of one crosses a face of the other. Touching
    /// skeletons are most of a narrow phase's pairs.
    #[inline]
    fn split(&self) -> bool {
        self.bottom - self.top > self.margin * self.length
    }

    /// Whether edges (i, j) of a and (k, l) of b are further apart than |v|.
    #[inline]
    fn edges_apart(&self, (i, j): (usize, usize), (k, l): (usize, usize)) -> bool {
        self.beyond_length(self.b[k].min(self.b[l]) - self.a[i].max(self.a[j]))
    }

    /// Whether a gap between shadows is more than |v| (by more than
    /// rounding): the features it lies between are further apart than the
    /// candidate v came from.
    #[inline]
    fn beyond_length(&self, gap: f64) -> bool {
        gap > (self.length + self.margin) * self.length
    }

    /// [`Shadows::beyond_length`] for a vertex's candidate, by four
    /// margins: a vertex left out is further than |v| by more than the
    /// 2 tol within which its candidate could settle the pair
    /// ([`vertices_settle`]), so a warm start leaves out none that a cold
    /// one would take.
    #[inline]
    fn vertex_beyond(&self, gap: f64) -> bool {
        gap > (self.length + 4.0 * self.margin) * self.length
    }
}

/// A point where an edge of `a` crosses a 2-face of `b`.
fn edge_face_crossing(a: &[DVec3], b: &[DVec3]) -> Option<DVec3> {
    for &(i, j) in edges(a.len()) {
        for &(k, l, m) in faces(b.len()) {
            if let Some(x) = segment_crosses_triangle(a[i], a[j], b[k], b[l], b[m]) {
                return Some(x);
            }
        }
    }
    None
}

fn centroid(v: &[DVec3]) -> DVec3 {
    v.iter().copied().sum::<DVec3>() / v.len() as f64
}

/// Smallest translation separating intersecting skeletons: the separating
/// axis of least overlap among face normals and edge–edge cross products. When
/// the Minkowski difference is flat or thinner (two segments, collinear
/// features, coincident points) the depth is 0 along a normal of its span.
fn separating_translation(a: &[DVec3], b: &[DVec3]) -> (DVec3, f64) {
    let towards = centroid(b) - centroid(a);
    let mut best = (DVec3::ZERO, f64::INFINITY);
    let mut try_axis = |n: DVec3| {
        let len = n.length();
        if len == 0.0 || !len.is_finite() {
            return;
        }
        let n = n / len;
        let (lo_a, hi_a) = interval(a, DVec3::ZERO, n);
        let (lo_b, hi_b) = interval(b, DVec3::ZERO, n);
        let forward = hi_a - lo_b;
        let backward = hi_b - lo_a;
        let (depth, dir) = if forward < backward || (forward == backward && towards.dot(n) >= 0.0) {
            (forward, n)
        } else {
            (backward, -n)
        };
        if depth < best.1 {
            best = (dir, depth.max(0.0));
        }
    };
    for s in [a, b] {
        for &(i, j, k) in faces(s.len()) {
            try_axis((s[j] - s[i]).cross(s[k] - s[i]));
        }
    }
    for &(i, j) in edges(a.len()) {
        for &(k, l) in edges(b.len()) {
            let ea = a[j] - a[i];
            let eb = b[l] - b[k];
            let c = ea.cross(eb);
            if c.length_squared() > 1e-24 * ea.length_squared() * eb.length_squared() {
                try_axis(c);
            }
        }
    }
    if best.1.is_finite() {
        return best;
    }
    // No facet normal: the features span a line or a point.
    let line = a
        .iter()
        .chain(b)
        .map(|v| *v - a[0])
        .max_by(|x, y| x.length_squared().total_cmp(&y.length_squared()))
        .filter(|t| t.length_squared() > 0.0);
    let n = match line {
        Some(t) => {
            let t = t.normalize();
            let off = towards - t * towards.dot(t);
            if off.length_squared() > 0.0 {
                off.normalize()
            } else {
                any_perpendicular(t)
            }
        }
        None if towards.length_squared() > 0.0 => towards.normalize(),
        None => DVec3::Z,
    };
    (n, 0.0)
}

/// The shadow of `s` on the line through `o` along `n`: the least and the
/// greatest (v − o)·n.
fn interval(s: &[DVec3], o: DVec3, n: DVec3) -> (f64, f64) {
    s.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            let x = (*v - o).dot(n);
            (lo.min(x), hi.max(x))
        })
}

/// How far off the supporting plane a vertex may be and still support:
/// [`PARALLEL`] radians seen from `x`, at least `tol`.
fn parallel_band(a: &[DVec3], b: &[DVec3], x: DVec3, tol: f64) -> f64 {
    let reach2 = a
        .iter()
        .chain(b)
        .map(|p| (*p - x).length_squared())
        .fold(0.0, larger);
    tol.max(PARALLEL * reach2.sqrt())
}

/// The barycenter of the minimiser set on `a`, given one minimiser `xa` and
/// the unique minimal difference vector `v` along the unit `u` (see the
/// module docs, step 3; v = 0 for a flat contact of touching skeletons).
fn barycenter(a: &[DVec3], b: &[DVec3], xa: DVec3, u: DVec3, v: DVec3, tol: f64) -> DVec3 {
    let xb = xa + v;
    // Each vertex's height along u, from its skeleton's point, once: what
    // `interval` and the supporting tests below each computed.
    let height = |s: &[DVec3], o: DVec3| {
        let mut h = [0.0; 4];
        for (h, p) in h.iter_mut().zip(s) {
            *h = (*p - o).dot(u);
        }
        h
    };
    let (ha, hb) = (height(a, xa), height(b, xb));
    let (ha, hb) = (&ha[..a.len()], &hb[..b.len()]);
    let top = ha.iter().fold(f64::NEG_INFINITY, |t, h| t.max(*h));
    let bottom = hb.iter().fold(f64::INFINITY, |t, h| t.min(*h));
    // The common case first, without projecting: the minimiser is unique
    // when one side supports with a single vertex, or both with edges that
    // are not parallel (their cross product along u is what the planar test
    // below compares with tol, given twice its margin here).
    let on_a = |i: &usize| top - ha[*i] <= tol;
    let on_b = |k: &usize| hb[*k] - bottom <= tol;
    let (na, nb) = (
        (0..a.len()).filter(on_a).count(),
        (0..b.len()).filter(on_b).count(),
    );
    if na == 1 || nb == 1 {
        return xa;
    }
    if na == 2 && nb == 2 {
        let mut ea = (0..a.len()).filter(on_a).map(|i| a[i]);
        let mut eb = (0..b.len()).filter(on_b).map(|k| b[k]);
        let (a0, a1) = (ea.next().expect("two"), ea.next().expect("two"));
        let (b0, b1) = (eb.next().expect("two"), eb.next().expect("two"));
        let (da, db) = (a1 - a0, b1 - b0);
        let scale = da.length().max(db.length());
        if da.cross(db).dot(u).abs() > 2.0 * tol * scale {
            return xa;
        }
    }
    let e1 = any_perpendicular(u);
    let e2 = u.cross(e1);
    let flat = |p: DVec3| DVec2::new(p.dot(e1), p.dot(e2));
    let mut fa = [DVec2::ZERO; 3];
    let mut na = 0;
    for (i, p) in a.iter().enumerate() {
        if on_a(&i) && na < 3 {
            fa[na] = flat(*p - xa);
            na += 1;
        }
    }
    let mut fb = [DVec2::ZERO; 3];
    let mut nb = 0;
    for (k, p) in b.iter().enumerate() {
        if on_b(&k) && nb < 3 {
            fb[nb] = flat(*p - xb);
            nb += 1;
        }
    }
    let centre = match (na, nb) {
        (2, 2) => overlap_of_segments([fa[0], fa[1]], [fb[0], fb[1]], tol),
        (2, 3) => clip_segment([fa[0], fa[1]], [fb[0], fb[1], fb[2]]),
        (3, 2) => clip_segment([fb[0], fb[1]], [fa[0], fa[1], fa[2]]),
        (3, 3) => clip_triangles([fa[0], fa[1], fa[2]], [fb[0], fb[1], fb[2]]),
        _ => None,
    };
    match centre {
        Some(c) => xa + e1 * c.x + e2 * c.y,
        None => xa,
    }
}

fn cross2(a: DVec2, b: DVec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Midpoint of the overlap of two parallel segments; `None` when they are not
/// parallel (then the minimiser is unique).
fn overlap_of_segments(a: [DVec2; 2], b: [DVec2; 2], tol: f64) -> Option<DVec2> {
    let da = a[1] - a[0];
    let db = b[1] - b[0];
    let scale = da.length().max(db.length());
    if cross2(da, db).abs() > tol * scale {
        return None;
    }
    let len2 = da.length_squared();
    let t0 = (b[0] - a[0]).dot(da) / len2;
    let t1 = (b[1] - a[0]).dot(da) / len2;
    let lo = t0.min(t1).max(0.0);
    let hi = t0.max(t1).min(1.0);
    (lo <= hi).then(|| a[0] + da * (0.5 * (lo + hi)))
}

/// The triangle's vertices in counter-clockwise order.
fn ccw(t: [DVec2; 3]) -> [DVec2; 3] {
    if cross2(t[1] - t[0], t[2] - t[0]) < 0.0 {
        [t[0], t[2], t[1]]
    } else {
        t
    }
}

/// Midpoint of the part of segment `s` inside triangle `t`.
fn clip_segment(s: [DVec2; 2], t: [DVec2; 3]) -> Option<DVec2> {
    let t = ccw(t);
    let d = s[1] - s[0];
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for k in 0..3 {
        let (p, q) = (t[k], t[(k + 1) % 3]);
        let e = q - p;
        // Inside when cross(e, x − p) ≥ 0, x = s0 + λ d.
        let at0 = cross2(e, s[0] - p);
        let slope = cross2(e, d);
        if slope == 0.0 {
            if at0 < 0.0 {
                return None;
            }
        } else if slope > 0.0 {
            lo = lo.max(-at0 / slope);
        } else {
            hi = hi.min(-at0 / slope);
        }
    }
    (lo <= hi).then(|| s[0] + d * (0.5 * (lo + hi)))
}

/// Area centroid of the intersection of two triangles (Sutherland–Hodgman).
fn clip_triangles(a: [DVec2; 3], b: [DVec2; 3]) -> Option<DVec2> {
    let b = ccw(b);
    let mut poly: Vec<DVec2> = a.to_vec();
    for k in 0..3 {
        let (p, q) = (b[k], b[(k + 1) % 3]);
        let e = q - p;
        let side = |x: DVec2| cross2(e, x - p);
        let mut out = Vec::with_capacity(poly.len() + 1);
        for i in 0..poly.len() {
            let (x, y) = (poly[i], poly[(i + 1) % poly.len()]);
            let (sx, sy) = (side(x), side(y));
            if sx >= 0.0 {
                out.push(x);
            }
            if (sx >= 0.0) != (sy >= 0.0) {
                out.push(x + (y - x) * (sx / (sx - sy)));
            }
        }
        poly = out;
        if poly.is_empty() {
            return None;
        }
    }
    let origin = poly[0];
    let mut area = 0.0;
    let mut moment = DVec2::ZERO;
    for i in 1..poly.len().saturating_sub(1) {
        let (p, q) = (poly[i] - origin, poly[i + 1] - origin);
        let w = cross2(p, q);
        area += w;
        moment += (p + q) * w;
    }
    let (lo, hi) = poly
        .iter()
        .fold((poly[0], poly[0]), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    if area.abs() > 1e-12 * (hi - lo).length_squared() {
        Some(origin + moment / (3.0 * area))
    } else {
        // A sliver: the polygon is a segment or a point.
        Some(0.5 * (lo + hi))
    }
}

#[cfg(test)]
mod tests {
    use glam::DQuat;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    use super::*;

    /// The fast path agrees with the general one bit for bit, and says how
    /// often it answered.
    fn agree(a: [DVec3; 2], b: [DVec3; 2]) -> bool {
        let tol = tolerance(&a, &b);
        let fast = apart_segments(a, b, tol, f64::INFINITY);
        let full = general(&a, &b, tol, f64::INFINITY, NO_HINT).0;
        if let Some(c) = fast {
            assert_eq!(c, full, "{a:?} {b:?}");
        }
        assert_eq!(closest_vertices(&a, &b), full);
        // Asked within a reach: the same answer or none, as the distance
        // says, from the fast and the general path alike.
        for reach in [0.5, 0.9, 1.0, 1.1, 2.0].map(|f| f * full.distance()) {
            let want = (full.distance() < reach).then_some(full);
            assert_eq!(closest_vertices_within(&a, &b, reach), want);
            let general = general(&a, &b, tol, reach, NO_HINT).0;
            assert_eq!((general.distance() < reach).then_some(general), want);
        }
        fast.is_some()
    }

    fn unit() -> impl Strategy<Value = DVec3> {
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64)
            .prop_map(|(x, y, z)| DVec3::new(x, y, z))
            .prop_filter("a direction", |v| v.length_squared() > 1e-6)
            .prop_map(DVec3::normalize)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// Random segments at scales 1e-6..1e3, offset up to 1e4.
        #[test]
        fn random_segments(
            p in prop::array::uniform4(unit()),
            lengths in prop::array::uniform4(0.0..2.0f64),
            scale_exp in -6i32..4,
            offset in (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64),
        ) {
            let s = 10f64.powi(scale_exp);
            let o = DVec3::new(offset.0, offset.1, offset.2);
            let a = [o + p[0] * s * lengths[0], o + p[1] * s * lengths[1]];
            let b = [o + p[2] * s * lengths[2], o + p[3] * s * lengths[3]];
            let _ = agree(a, b);
        }

        /// Parallel and nearly parallel segments, side by side, overlapping,
        /// end to end and collinear, tilted by 0 to 1e-4 rad about any axis
        /// (across the barycenter rule's 1e-6 rad band), and crossing ones.
        #[test]
        fn nearly_parallel_segments(
            d in unit(),
            axis in unit(),
            tilt_exp in -14i32..-3,
            exact in prop::bool::ANY,
            gap in prop::sample::select(vec![0.0, 1e-9, 1e-3, 0.3, 1.0]),
            shift in -2.5..2.5f64,
            len in 0.2..2.0f64,
            offset in (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64),
        ) {
            let o = DVec3::new(offset.0, offset.1, offset.2);
            let tilt = if exact { 0.0 } else { 10f64.powi(tilt_exp) };
            let e = DQuat::from_axis_angle(axis, tilt) * d;
            let side = any_perpendicular(d);
            let a = [o, o + d];
            let start = o + d * shift + side * gap;
            let answered = agree(a, [start, start + e * len]);
            prop_assert!(answered || gap < 0.3, "apart segments left to the general path");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// Segments found apart by their shadows are further apart than
        /// the reach, at reaches below, at and just below the distance:
        /// rods side by side, tilted, crossing, end to end, at scales
        /// 1e-6..1e3 and offsets to 1e4.
        #[test]
        fn across_apart_never_parts_segments_within_reach(
            d in unit(),
            e in unit(),
            tilt_exp in -14i32..0,
            parallel in prop::bool::ANY,
            side in unit(),
            gap in 0.0..3.0f64,
            shift in -2.5..2.5f64,
            lengths in (0.0..2.0f64, 0.0..2.0f64),
            scale_exp in -6i32..4,
            offset in (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64),
        ) {
            let s = 10f64.powi(scale_exp);
            let o = DVec3::new(offset.0, offset.1, offset.2);
            let dir = if parallel {
                DQuat::from_axis_angle(e, 10f64.powi(tilt_exp)) * d
            } else {
                e
            };
            let across = (side - d * side.dot(d)).normalize_or_zero();
            let a = [o, o + d * s * lengths.0];
            let start = o + (d * shift + across * gap) * s;
            let b = [start, start + dir * s * lengths.1];
            let distance = closest_vertices(&a, &b).distance();
            for reach in [0.25, 0.5, 1.0, 2.0].map(|f| f * s).into_iter().chain([distance, 0.999_999 * distance]) {
                let apart = across_apart(a[0], a[1], b[0], b[1], tolerance(&a, &b), reach);
                prop_assert!(!apart || distance > reach, "apart by more than {reach}, distance {distance}");
                let within = closest_vertices_within(&a, &b, reach);
                prop_assert_eq!(within.is_some(), distance < reach);
            }
        }
    }

    /// Rods side by side, or one across the other's middle, further apart
    /// than the reach are settled by their shadows; touching ones are not.
    #[test]
    fn across_apart_settles_rods_side_by_side() {
        let a = [DVec3::ZERO, DVec3::new(3.0, 0.0, 0.0)];
        let beside = [DVec3::new(0.5, 0.0, 2.5), DVec3::new(3.5, 0.0, 2.5)];
        let above = [DVec3::new(1.5, -1.5, 2.5), DVec3::new(1.5, 1.5, 2.5)];
        for b in [beside, above] {
            let tol = tolerance(&a, &b);
            // Tight: the shadows' gap is the distance, 2.5.
            assert!(across_apart(a[0], a[1], b[0], b[1], tol, 2.4999));
            assert!(across_apart(a[0], a[1], b[0], b[1], tol, 2.0));
            assert!(!across_apart(a[0], a[1], b[0], b[1], tol, 2.5));
            assert!(!across_apart(a[0], a[1], b[0], b[1], tol, 3.0));
        }
    }

    fn simplex(n: usize) -> impl Strategy<Value = Vec<DVec3>> {
        prop::collection::vec(
            (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, y, z)| DVec3::new(x, y, z)),
            n,
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// Skeletons found apart by their centroid shadows are further
        /// apart than the reach (below, at and just below the distance),
        /// for every pair of skeleton kinds, nearly flat ones included, at
        /// scales 1e-6..1e3 and offsets to 1e4.
        #[test]
        fn centroid_apart_never_parts_skeletons_within_reach(
            (a, b) in (1usize..5, 1usize..5).prop_flat_map(|(n, m)| (simplex(n), simplex(m))),
            flatten in prop::sample::select(vec![1.0, 1e-2, 1e-4]),
            shift in (-3.0..3.0f64, -3.0..3.0f64, -3.0..3.0f64),
            scale_exp in -6i32..4,
            offset in (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64),
        ) {
            let s = 10f64.powi(scale_exp);
            let o = DVec3::new(offset.0, offset.1, offset.2);
            let d = DVec3::new(shift.0, shift.1, shift.2);
            let a: Vec<DVec3> = a.iter().map(|p| o + *p * s).collect();
            let b: Vec<DVec3> = b
                .iter()
                .map(|p| o + (DVec3::new(p.x, p.y, p.z * flatten) + d) * s)
                .collect();
            // Skeletons as scenes can have them (degenerate ones are refused).
            let valid = |v: &[DVec3]| Skeleton::from_vertices(v).validate().is_ok();
            prop_assume!(valid(&a) && valid(&b));
            let distance = closest_vertices(&a, &b).distance();
            for reach in [0.25, 0.5, 1.0, 2.0].map(|f| f * s).into_iter().chain([distance, 0.999_999 * distance]) {
                let apart = centroid_apart(&a, &b, tolerance(&a, &b), reach);
                prop_assert!(!apart || distance > reach, "apart by more than {reach}, distance {distance}");
                let within = closest_vertices_within(&a, &b, reach);
                prop_assert_eq!(within.is_some(), distance < reach);
            }
        }
    }

    /// The vertices `v` scaled by `s` about the origin and moved to `o`.
    fn placed(v: &[DVec3], o: DVec3, s: f64) -> Vec<DVec3> {
        v.iter().map(|p| o + *p * s).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// The edge pairs `edge_pairs` leaves out would not have been
        /// taken: its result is the one of every pair, bit for bit, for a
        /// triangle or tetrahedron against a tetrahedron, apart, touching,
        /// crossing or parallel, at every scale.
        #[test]
        fn pruned_edge_pairs_match_all_of_them(
            n in 3usize..5,
            a in simplex(4),
            b in simplex(4),
            shift in (-2.5..2.5f64, -2.5..2.5f64, -2.5..2.5f64),
            parallel in prop::bool::ANY,
            scale_exp in -6i32..4,
            offset in (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64),
        ) {
            let (s, o) = (10f64.powi(scale_exp), DVec3::new(offset.0, offset.1, offset.2));
            let d = DVec3::new(shift.0, shift.1, shift.2);
            let mut b: Vec<DVec3> = b.iter().map(|p| *p + d).collect();
            if parallel {
                // b's first face in the plane of a's, moved along its normal.
                let normal = (a[1] - a[0]).cross(a[2] - a[0]).normalize_or_zero();
                for k in 0..3 {
                    b[k] = a[k] + d - normal * normal.dot(d) + normal * (shift.0 * 0.1);
                }
            }
            let (a, b) = (placed(&a[..n], o, s), placed(&b, o, s));
            let tol = tolerance(&a, &b);
            let start = vertex_candidates(&a, &b).0;
            let every = every_edge_pair(&a, &b, start);
            let shadows = Shadows::new(&a, &b, start.xa, start.xb - start.xa, tol);
            let pruned = edge_pairs(&a, &b, &shadows, start);
            prop_assert_eq!((pruned.d2, pruned.xa, pruned.xb), (every.d2, every.xa, every.xb));
        }

        /// A warm start changes nothing but the work: from every hint (each
        /// candidate, one the pair does not have, none, and the winner of
        /// the pair a little moved, as a narrow phase's next step gives),
        /// the result within every reach is bit for bit the cold one, for
        /// every pair of skeleton kinds apart, touching, crossing, face to
        /// face or nearly so, at scales 1e-6..1e3 and offsets to 1e4.
        #[test]
        fn warm_starts_give_the_cold_result(
            (n, m) in (1usize..5, 1usize..5),
            a in simplex(4),
            b in simplex(4),
            shift in (-2.5..2.5f64, -2.5..2.5f64, -2.5..2.5f64),
            parallel in prop::sample::select(vec![0.0, 1e-12, 1e-7, 1e-3]),
            nudge in (-1e-2..1e-2f64, -1e-2..1e-2f64, -1e-2..1e-2f64),
            scale_exp in -6i32..4,
            offset in (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64),
        ) {
            let (s, o) = (10f64.powi(scale_exp), DVec3::new(offset.0, offset.1, offset.2));
            let d = DVec3::new(shift.0, shift.1, shift.2);
            let mut b: Vec<DVec3> = b.iter().map(|p| *p + d).collect();
            if parallel > 0.0 && n > 2 && m > 2 {
                // b's first face in the plane of a's, moved along its
                // normal and tilted by `parallel` rad.
                let normal = (a[1] - a[0]).cross(a[2] - a[0]).normalize_or_zero();
                let tilt = DQuat::from_axis_angle(any_perpendicular(normal), parallel);
                for k in 0..3 {
                    b[k] = tilt * (a[k] - a[0]) + a[0] + d - normal * normal.dot(d) + normal * (shift.0 * 0.1);
                }
            }
            let (a, b) = (placed(&a[..n], o, s), placed(&b[..m], o, s));
            let valid = |v: &[DVec3]| Skeleton::from_vertices(v).validate().is_ok();
            prop_assume!(valid(&a) && valid(&b));
            let moved: Vec<DVec3> = b.iter().map(|p| *p + DVec3::new(nudge.0, nudge.1, nudge.2) * s).collect();
            let last = closest_vertices_hinted(&a, &moved, f64::INFINITY, NO_HINT).1;
            let distance = closest_vertices(&a, &b).distance();
            for reach in [0.5, 1.0, 2.0].map(|f| f * s).into_iter().chain([distance, 1.000_001 * distance, f64::INFINITY]) {
                let (cold, winner) = closest_vertices_hinted(&a, &b, reach, NO_HINT);
                prop_assert_eq!(cold, closest_vertices_within(&a, &b, reach));
                for hint in (0..EDGE_PAIR + 36).chain([winner, last, NO_HINT, 200]) {
                    let (warm, _) = closest_vertices_hinted(&a, &b, reach, hint);
                    prop_assert_eq!(warm, cold, "hint {} at reach {}", hint, reach);
                }
            }
        }

        /// Skeletons whose shadows split them have no edge crossing a face, and
        /// are further apart than rounding (shapes as above, segments and
        /// triangles too, closer: about one in thirteen crosses).
        #[test]
        fn split_skeletons_have_no_crossing(
            (n, m) in (2usize..5, 2usize..5).prop_filter("a face", |(n, m)| n.max(m) > &2),
            a in simplex(4),
            b in simplex(4),
            shift in (-1.2..1.2f64, -1.2..1.2f64, -1.2..1.2f64),
            scale_exp in -6i32..4,
            offset in (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64),
        ) {
            let (s, o) = (10f64.powi(scale_exp), DVec3::new(offset.0, offset.1, offset.2));
            let d = DVec3::new(shift.0, shift.1, shift.2);
            let b: Vec<DVec3> = b.iter().map(|p| *p + d).collect();
            let (a, b) = (placed(&a[..n], o, s), placed(&b[..m], o, s));
            let tol = tolerance(&a, &b);
            // The planes general tries: normal to the vertices' least
            // difference, and to the least of every candidate.
            let vertices = vertex_candidates(&a, &b).0;
            let every = every_edge_pair(&a, &b, vertices);
            for best in [vertices, every] {
                if Shadows::new(&a, &b, best.xa, best.xb - best.xa, tol).split() {
                    prop_assert!(every.d2.sqrt() > tol);
                    prop_assert_eq!(edge_face_crossing(&a, &b), None);
                    prop_assert_eq!(edge_face_crossing(&b, &a), None);
                }
            }
        }
    }

    /// Stacked triangles and a tetrahedron above a point: the centroid
    /// shadows settle them up to their distance, not beyond.
    #[test]
    fn centroid_apart_is_tight_along_the_centroids() {
        let t = |z: f64| {
            [
                DVec3::new(0.0, 0.0, z),
                DVec3::new(1.0, 0.0, z),
                DVec3::new(0.0, 1.0, z),
            ]
        };
        let (low, high) = (t(0.0), t(2.0));
        let tol = tolerance(&low, &high);
        assert!(centroid_apart(&low, &high, tol, 1.9999));
        assert!(!centroid_apart(&low, &high, tol, 2.0));
        let point = [DVec3::new(0.25, 0.25, -1.0)];
        let tet = [t(0.0)[0], t(0.0)[1], t(0.0)[2], DVec3::new(0.25, 0.25, 1.0)];
        let tol = tolerance(&point, &tet);
        assert!(!centroid_apart(&point, &tet, tol, 1.0));
        assert!(centroid_apart(&point, &tet, tol, 0.5));
    }

    /// On random segments apart the fast path answers nearly always, so it
    /// is the one the bit-for-bit check exercises.
    #[test]
    fn the_fast_path_answers_random_apart_segments() {
        let mut rng = Pcg64::seed_from_u64(7);
        let mut answered = 0;
        for _ in 0..2000 {
            let mut v = || DVec3::new(rng.random(), rng.random(), rng.random());
            let (a0, a1, b0, b1) = (v(), v(), v(), v());
            let lift = DVec3::new(0.0, 0.0, 2.0);
            if agree([a0, a1], [b0 + lift, b1 + lift]) {
                answered += 1;
            }
        }
        assert!(answered >= 1990, "{answered} of 2000");
    }
}
