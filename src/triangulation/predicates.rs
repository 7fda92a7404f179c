//! Exact geometric predicates: orient3d and the power test of weighted
//! points, each a floating-point evaluation with a forward error bound that
//! decides the sign when it can, and an exact expansion-arithmetic
//! evaluation (Shewchuk's two-sum and two-product, error-free with FMA) when
//! it cannot. A zero power test is broken by symbolic perturbation of the
//! weights (Devillers & Teillaud), so that every input — cospherical lattices,
//! equal weights, coplanar cells — gets one consistent answer. There is no
//! epsilon anywhere: the bounds below are proven bounds on rounding, not
//! tolerances on geometry.
//!
//! Error bounds (Higham, *Accuracy and Stability of Numerical Algorithms*,
//! §3.1): a sum of products evaluated in floating point along expression
//! trees of depth at most k satisfies |fl(E) − E| ≤ γ_k · P, with
//! γ_k = kε/(1 − kε) and P the same expression on absolute values. orient3d
//! has depth 5 (difference, two products of the 2×2 minor, its difference,
//! the product with the third row and the final sums): we use 8ε·P. The
//! power test has depth 10 (difference; squares and their sums with the
//! weight difference, 5; then the 4×4 cofactor expansion, 5 more): we use
//! 16ε·P. P itself is computed in floating point and rounded upwards by the
//! factor (1 + 16ε) in the comparison.

use std::cell::Cell;

use glam::DVec3;

thread_local! {
    static FILTER_FAILURES: Cell<u64> = const { Cell::new(0) };
}

/// How many predicate calls on this thread the floating-point filter could
/// not decide (each then ran the exact evaluation), since the thread began.
/// Per thread, so that the difference over one triangulation's work is that
/// work's count whatever else runs beside it.
pub fn filter_failures() -> u64 {
    FILTER_FAILURES.with(Cell::get)
}

fn count_filter_failure() {
    FILTER_FAILURES.with(|c| c.set(c.get() + 1));
}

const EPS: f64 = f64::EPSILON / 2.0;

// ---- Expansion arithmetic (non-overlapping sums of f64, increasing). ----

#[inline]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bv = s - a;
    let av = s - bv;
    (s, (a - av) + (b - bv))
}

/// a + b = s + e exactly, when |a| ≥ |b| (or a = 0).
#[inline]
fn fast_two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    (s, b - (s - a))
}

#[inline]
fn two_product(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

/// An exact value as a sum of f64 terms.
#[derive(Debug, Clone, Default)]
struct Expansion(Vec<f64>);

impl Expansion {
    fn from(a: f64) -> Expansion {
        Expansion(vec![a])
    }

    /// a − b exactly (one term when the difference is exact).
    fn diff(a: f64, b: f64) -> Expansion {
        let (s, e) = two_sum(a, -b);
        if e == 0.0 {
            Expansion(vec![s])
        } else {
            Expansion(vec![e, s])
        }
    }

    /// Exact sum, by Shewchuk's fast expansion sum with zero elimination:
    /// the terms of both merged by magnitude, then one chain of two-sums.
    /// Nonoverlapping inputs give a nonoverlapping output (IEEE round to
    /// even), in increasing magnitude.
    fn add(&self, other: &Expansion) -> Expansion {
        let (e, f) = (&self.0, &other.0);
        if e.is_empty() {
            return other.clone();
        }
        if f.is_empty() {
            return self.clone();
        }
        let mut merged = Vec::with_capacity(e.len() + f.len());
        let (mut i, mut j) = (0, 0);
        while i < e.len() && j < f.len() {
            if f[j].abs() > e[i].abs() {
                merged.push(e[i]);
                i += 1;
            } else {
                merged.push(f[j]);
                j += 1;
            }
        }
        merged.extend_from_slice(&e[i..]);
        merged.extend_from_slice(&f[j..]);
        let mut out = Vec::with_capacity(merged.len());
        let mut q = merged[0];
        for &g in &merged[1..] {
            let (s, err) = two_sum(q, g);
            if err != 0.0 {
                out.push(err);
            }
            q = s;
        }
        if q != 0.0 || out.is_empty() {
            out.push(q);
        }
        Expansion(out)
    }

    fn neg(&self) -> Expansion {
        Expansion(self.0.iter().map(|x| -x).collect())
    }

    fn sub(&self, other: &Expansion) -> Expansion {
        self.add(&other.neg())
    }

    /// Exact product by one f64, by Shewchuk's scale expansion with zero
    /// elimination (nonoverlapping output in increasing magnitude).
    fn scale(&self, b: f64) -> Expansion {
        let e = &self.0;
        let mut out = Vec::with_capacity(2 * e.len());
        let Some((&first, rest)) = e.split_first() else {
            return Expansion(out);
        };
        let (mut q, low) = two_product(first, b);
        if low != 0.0 {
            out.push(low);
        }
        for &x in rest {
            let (p1, p0) = two_product(x, b);
            let (sum, err) = two_sum(q, p0);
            if err != 0.0 {
                out.push(err);
            }
            let (hi, lo) = fast_two_sum(p1, sum);
            if lo != 0.0 {
                out.push(lo);
            }
            q = hi;
        }
        if q != 0.0 || out.is_empty() {
            out.push(q);
        }
        Expansion(out)
    }

    fn mul(&self, other: &Expansion) -> Expansion {
        let (long, short) = if self.0.len() >= other.0.len() {
            (self, other)
        } else {
            (other, self)
        };
        // Sum the scaled copies pairwise: each term takes part in
        // log₂(short) merges instead of up to `short`.
        let mut parts: Vec<Expansion> = short.0.iter().map(|&b| long.scale(b)).collect();
        while parts.len() > 1 {
            let mut next = Vec::with_capacity(parts.len().div_ceil(2));
            let mut it = parts.chunks_exact(2);
            for pair in &mut it {
                next.push(pair[0].add(&pair[1]));
            }
            next.extend(it.remainder().iter().cloned());
            parts = next;
        }
        parts.pop().unwrap_or_default()
    }

    /// The sign of the exact value: that of its largest nonzero term (terms
    /// do not overlap, so the largest dominates the rest).
    fn sign(&self) -> i32 {
        let mut best = 0.0f64;
        for &x in &self.0 {
            if x != 0.0 && x.abs() >= best.abs() {
                best = x;
            }
        }
        if best > 0.0 {
            1
        } else if best < 0.0 {
            -1
        } else {
            0
        }
    }
}

fn det3(m: [[&Expansion; 3]; 3]) -> Expansion {
    let minor =
        |a: &Expansion, b: &Expansion, c: &Expansion, d: &Expansion| a.mul(d).sub(&b.mul(c));
    let c0 = minor(m[1][1], m[1][2], m[2][1], m[2][2]);
    let c1 = minor(m[1][0], m[1][2], m[2][0], m[2][2]);
    let c2 = minor(m[1][0], m[1][1], m[2][0], m[2][1]);
    m[0][0]
        .mul(&c0)
        .sub(&m[0][1].mul(&c1))
        .add(&m[0][2].mul(&c2))
}

// ---- orient3d ----

/// Sign of the volume of (a, b, c, d): +1 when d lies on the side of plane
/// (a, b, c) that (b − a) × (c − a) points to, −1 on the other, 0 if
/// coplanar. Exact.
///
/// Two filters come before the exact sign. Each of the six products of the
/// permanent P is at most m_x m_y m_z, m the largest difference on each
/// axis, so 6 m_x m_y m_z bounds P at the cost of three maxima; only when
/// that coarse bound cannot decide is P itself computed.
#[inline]
pub fn orient3d(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> i32 {
    let (ad, bd, cd) = (a - d, b - d, c - d);
    let m1 = bd.y * cd.z - bd.z * cd.y;
    let m2 = bd.z * cd.x - bd.x * cd.z;
    let m3 = bd.x * cd.y - bd.y * cd.x;
    let det = ad.x * m1 + ad.y * m2 + ad.z * m3;
    let m = ad.abs().max(bd.abs()).max(cd.abs());
    let coarse = 48.0 * EPS * (1.0 + 16.0 * EPS) * (m.x * m.y * m.z);
    if det > coarse {
        return -1;
    }
    if det < -coarse {
        return 1;
    }
    orient3d_close(a, b, c, d, det)
}

/// [`orient3d`] once the coarse bound could not decide: the permanent's
/// bound, then the exact sign.
#[cold]
#[inline(never)]
fn orient3d_close(a: DVec3, b: DVec3, c: DVec3, d: DVec3, det: f64) -> i32 {
    let (ad, bd, cd) = (a - d, b - d, c - d);
    let perm = ad.x.abs() * ((bd.y * cd.z).abs() + (bd.z * cd.y).abs())
        + ad.y.abs() * ((bd.z * cd.x).abs() + (bd.x * cd.z).abs())
        + ad.z.abs() * ((bd.x * cd.y).abs() + (bd.y * cd.x).abs());
    let bound = 8.0 * EPS * perm * (1.0 + 16.0 * EPS);
    if det > bound {
        return -1;
    }
    if det < -bound {
        return 1;
    }
    count_filter_failure();
    -orient3d_exact(a, b, c, d)
}

/// Exact sign of det[a − d; b − d; c − d] (= −orient3d's convention).
fn orient3d_exact(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> i32 {
    let row = |p: DVec3| {
        [
            Expansion::diff(p.x, d.x),
            Expansion::diff(p.y, d.y),
            Expansion::diff(p.z, d.z),
        ]
    };
    let (ra, rb, rc) = (row(a), row(b), row(c));
    det3([
        [&ra[0], &ra[1], &ra[2]],
        [&rb[0], &rb[1], &rb[2]],
        [&rc[0], &rc[1], &rc[2]],
    ])
    .sign()
}

// ---- Power test ----

/// A weighted point: centre and weight (a sphere's squared radius).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WeightedPoint {
    /// Centre.
    pub point: DVec3,
    /// Weight w = R².
    pub weight: f64,
}

/// Exact power test of `t` against the orthogonal sphere of the positively
/// oriented tetrahedron (p, q, r, s) (orient3d(p, q, r, s) > 0): +1 when t
/// is closer than orthogonal to it (the tetrahedron is in conflict with t),
/// −1 when farther, never 0 — ties are broken by perturbing each weight
/// symbolically, by an amount that decreases with its point's `rank` (lower
/// ranks perturbed more), so that every input gives one consistent answer.
#[inline]
pub fn power_test(p: [(WeightedPoint, u64); 4], t: (WeightedPoint, u64)) -> i32 {
    power_test_within(&p, &t, f64::INFINITY)
}

/// [`power_test`], with a first filter that needs no work of its own: a
/// determinant beyond `bound` has the sign it seems to have, when `bound`
/// is [`power_bound`] of a set holding all five points (or larger).
#[inline]
pub fn power_test_within(
    p: &[(WeightedPoint, u64); 4],
    t: &(WeightedPoint, u64),
    bound: f64,
) -> i32 {
    let s = power_sign(p, t, bound);
    if s != 0 {
        return s;
    }
    power_tie(p, t)
}

/// [`power_test_within`]'s first filter alone, on the points without their
/// ranks: `Some(true)` when `t` is certainly in conflict with the
/// tetrahedron `p`, `Some(false)` when certainly not, `None` when the
/// determinant is within `bound` (the full test then decides). The same
/// determinant, rounded the same way, as the full test's.
#[inline(always)]
pub fn power_conflict_within(
    p: [&WeightedPoint; 4],
    t: &WeightedPoint,
    bound: f64,
) -> Option<bool> {
    let det = power_det(p, t);
    if det > bound {
        Some(false)
    } else if det < -bound {
        Some(true)
    } else {
        None
    }
}

/// [`det4`] of [`power_rows_of`]. On x86_64 it runs two lanes at a time
/// (SSE2, which every x86_64 has): the same operations on the same operands
/// in the same order, so the same bits, in fewer instructions (a build's
/// conflict test 210 → 184 in all); a build and a repair spend most of
/// their power tests here.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn power_det(p: [&WeightedPoint; 4], t: &WeightedPoint) -> f64 {
    // SAFETY: SSE2 is part of the x86_64 baseline, so every x86_64 CPU has
    // the one target feature `power_det_sse2` needs.
    unsafe { power_det_sse2(p, t) }
}

/// [`power_det`] on x86_64.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
#[inline]
fn power_det_sse2(p: [&WeightedPoint; 4], t: &WeightedPoint) -> f64 {
    use std::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_cvtsd_f64, _mm_mul_pd, _mm_set_pd, _mm_set1_pd, _mm_shuffle_pd,
        _mm_sub_pd, _mm_unpackhi_pd, _mm_unpacklo_pd, _mm_xor_pd,
    };
    let [a, b, c, d] = p;
    // Lanes are written [low, high]; `pair` loads two points' coordinate.
    let pair = |lo: f64, hi: f64| _mm_set_pd(hi, lo);
    let swap = |v: __m128d| _mm_shuffle_pd::<0b01>(v, v);
    let low = |v: __m128d| _mm_unpacklo_pd(v, v);
    let high = |v: __m128d| _mm_unpackhi_pd(v, v);
    // Negates the high lane only (exact).
    let flip = pair(0.0, -0.0);
    let (tx, ty, tz) = (
        _mm_set1_pd(t.point.x),
        _mm_set1_pd(t.point.y),
        _mm_set1_pd(t.point.z),
    );
    let tw = _mm_set1_pd(t.weight);
    // The rows' first three columns, [a, b] and [c, d], and the lifts.
    let xab = _mm_sub_pd(pair(a.point.x, b.point.x), tx);
    let yab = _mm_sub_pd(pair(a.point.y, b.point.y), ty);
    let zab = _mm_sub_pd(pair(a.point.z, b.point.z), tz);
    let xcd = _mm_sub_pd(pair(c.point.x, d.point.x), tx);
    let ycd = _mm_sub_pd(pair(c.point.y, d.point.y), ty);
    let zcd = _mm_sub_pd(pair(c.point.z, d.point.z), tz);
    let square = |x: __m128d, y: __m128d, z: __m128d| {
        _mm_add_pd(
            _mm_add_pd(_mm_mul_pd(x, x), _mm_mul_pd(y, y)),
            _mm_mul_pd(z, z),
        )
    };
    let lab = _mm_sub_pd(
        square(xab, yab, zab),
        _mm_sub_pd(pair(a.weight, b.weight), tw),
    );
    let lcd = _mm_sub_pd(
        square(xcd, ycd, zcd),
        _mm_sub_pd(pair(c.weight, d.weight), tw),
    );
    // The six minors of the first two columns: [ab, cd], [bc, da], [ac, bd].
    let (xac, xbd) = (_mm_unpacklo_pd(xab, xcd), _mm_unpackhi_pd(xab, xcd));
    let (yac, ybd) = (_mm_unpacklo_pd(yab, ycd), _mm_unpackhi_pd(yab, ycd));
    let m1 = _mm_sub_pd(_mm_mul_pd(xac, ybd), _mm_mul_pd(xbd, yac));
    let m2 = _mm_sub_pd(_mm_mul_pd(xbd, swap(yac)), _mm_mul_pd(swap(xac), ybd));
    let m3 = _mm_sub_pd(_mm_mul_pd(xab, ycd), _mm_mul_pd(xcd, yab));
    // The 3×3 minors [abc, cda] and [bcd, dab]; a sum is a difference with
    // its term negated.
    let (zac, zbd) = (_mm_unpacklo_pd(zab, zcd), _mm_unpackhi_pd(zab, zcd));
    let first = _mm_add_pd(
        _mm_sub_pd(
            _mm_mul_pd(zac, m2),
            _mm_mul_pd(_mm_xor_pd(zbd, flip), low(m3)),
        ),
        _mm_mul_pd(swap(zac), m1),
    );
    let second = _mm_add_pd(
        _mm_sub_pd(
            _mm_mul_pd(zbd, swap(m1)),
            _mm_mul_pd(_mm_xor_pd(swap(zac), flip), high(m3)),
        ),
        _mm_mul_pd(swap(zbd), m2),
    );
    // [d₃ abc − c₃ dab, b₃ cda − a₃ bcd], then their sum.
    let (lac, lbd) = (_mm_unpacklo_pd(lab, lcd), _mm_unpackhi_pd(lab, lcd));
    let halves = _mm_sub_pd(
        _mm_mul_pd(swap(lbd), first),
        _mm_mul_pd(swap(lac), swap(second)),
    );
    _mm_cvtsd_f64(_mm_add_pd(halves, high(halves)))
}

/// [`det4`] of [`power_rows_of`].
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn power_det(p: [&WeightedPoint; 4], t: &WeightedPoint) -> f64 {
    det4(&power_rows_of(p, t).0)
}

/// The sign of a power test whose determinant is exactly zero.
#[cold]
#[inline(never)]
fn power_tie(p: &[(WeightedPoint, u64); 4], t: &(WeightedPoint, u64)) -> i32 {
    // D(w + δ) with δ_k ≫ δ_l for rank k < rank l: the sign is that of the
    // first nonzero partial derivative ∂D/∂w_k in rank order.
    let mut order: Vec<usize> = (0..5).collect();
    let rank = |k: usize| if k < 4 { p[k].1 } else { t.1 };
    order.sort_by_key(|&k| rank(k));
    // The derivative with respect to t's weight is orient3d(p, q, r, s) > 0,
    // so the loop always ends.
    order
        .into_iter()
        .map(|k| perturbed_sign(p, t, k))
        .find(|&d| d != 0)
        .expect("power_test needs a positively oriented tetrahedron")
}

/// The sign of the power test's determinant (−1 when it is positive) with
/// `bound` as the first filter (infinite for none), then the coarse one,
/// then the permanent's bound, then the exact sign.
#[inline(always)]
fn power_sign(p: &[(WeightedPoint, u64); 4], t: &(WeightedPoint, u64), bound: f64) -> i32 {
    let (rows, squares) = power_matrix(p, t);
    let det = det4(&rows);
    if det > bound {
        return -1;
    }
    if det < -bound {
        return 1;
    }
    let coarse = power_coarse(&rows, squares, p, t);
    // For a positively oriented tetrahedron D < 0 exactly when t is closer
    // than orthogonal (Shewchuk's insphere with the opposite orientation
    // convention, lifted by the weights); the tests check it against the
    // orthosphere.
    if det > coarse {
        return -1;
    }
    if det < -coarse {
        return 1;
    }
    power_close(p, t, &rows, det)
}

/// Rows of the power-test matrix relative to t, in floating point, and the
/// squared lengths of their first three columns.
#[inline(always)]
fn power_matrix(
    p: &[(WeightedPoint, u64); 4],
    t: &(WeightedPoint, u64),
) -> ([[f64; 4]; 4], [f64; 4]) {
    power_rows_of([&p[0].0, &p[1].0, &p[2].0, &p[3].0], &t.0)
}

/// [`power_matrix`] of the weighted points themselves.
#[inline(always)]
fn power_rows_of(p: [&WeightedPoint; 4], t: &WeightedPoint) -> ([[f64; 4]; 4], [f64; 4]) {
    let (tp, tw) = (t.point, t.weight);
    let [pa, pb, pc, pd] = p;
    let (ax, ay, az) = (pa.point.x - tp.x, pa.point.y - tp.y, pa.point.z - tp.z);
    let (bx, by, bz) = (pb.point.x - tp.x, pb.point.y - tp.y, pb.point.z - tp.z);
    let (cx, cy, cz) = (pc.point.x - tp.x, pc.point.y - tp.y, pc.point.z - tp.z);
    let (dx, dy, dz) = (pd.point.x - tp.x, pd.point.y - tp.y, pd.point.z - tp.z);
    let a2 = ax * ax + ay * ay + az * az;
    let b2 = bx * bx + by * by + bz * bz;
    let c2 = cx * cx + cy * cy + cz * cz;
    let d2 = dx * dx + dy * dy + dz * dz;
    let (al, bl, cl, dl) = (
        a2 - (pa.weight - tw),
        b2 - (pb.weight - tw),
        c2 - (pc.weight - tw),
        d2 - (pd.weight - tw),
    );
    let rows = [
        [ax, ay, az, al],
        [bx, by, bz, bl],
        [cx, cy, cz, cl],
        [dx, dy, dz, dl],
    ];
    (rows, [a2, b2, c2, d2])
}

/// The coarse bound on the power test's rounding. As for [`orient3d`], it
/// bounds the permanent: each of its 24 products is at most
/// m_x m_y m_z m_l, the largest magnitude in each column.
#[inline(always)]
fn power_coarse(
    rows: &[[f64; 4]; 4],
    squares: [f64; 4],
    p: &[(WeightedPoint, u64); 4],
    t: &(WeightedPoint, u64),
) -> f64 {
    let big = |c: usize| {
        larger(
            larger(rows[0][c].abs(), rows[1][c].abs()),
            larger(rows[2][c].abs(), rows[3][c].abs()),
        )
    };
    let lift = |k: usize| squares[k] + p[k].0.weight.abs();
    let ml = larger(larger(lift(0), lift(1)), larger(lift(2), lift(3))) + t.0.weight.abs();
    384.0 * EPS * (1.0 + 16.0 * EPS) * (big(0) * big(1) * big(2) * ml)
}

/// A bound on [`power_sign`]'s coarse bound for any five of `points`, for
/// [`power_test_within`]: its formula with each column's largest magnitude
/// replaced by the points' extent along that axis, and the lift column's by
/// the squared extents plus twice the largest weight. Rounding is monotone
/// and every factor is at least the one it replaces, so the result is at
/// least the coarse bound of any five of the points, each difference and
/// square rounded as the coarse bound rounds them. Infinite when there is
/// no point or a coordinate or weight is not finite.
pub fn power_bound(points: &[WeightedPoint]) -> f64 {
    let Some(first) = points.first() else {
        return f64::INFINITY;
    };
    let (mut lo, mut hi, mut w) = (first.point, first.point, 0.0f64);
    for p in points {
        lo = lo.min(p.point);
        hi = hi.max(p.point);
        w = larger(w, p.weight.abs());
    }
    let e = hi - lo;
    let lift = (e.x * e.x + e.y * e.y + e.z * e.z) + w + w;
    let bound = 384.0 * EPS * (1.0 + 16.0 * EPS) * (e.x * e.y * e.z * lift);
    let finite = points
        .iter()
        .all(|p| p.point.is_finite() && p.weight.is_finite());
    if finite && bound.is_finite() {
        bound
    } else {
        f64::INFINITY
    }
}

/// The larger of two numbers that are not NaN (one comparison, where
/// `f64::max` also tests for NaN).
#[inline]
fn larger(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// [`power_sign`] once the coarse bound could not decide: the permanent's
/// bound, then the exact sign.
#[cold]
#[inline(never)]
fn power_close(
    p: &[(WeightedPoint, u64); 4],
    t: &(WeightedPoint, u64),
    rows: &[[f64; 4]; 4],
    det: f64,
) -> i32 {
    let abs_rows = [0, 1, 2, 3].map(|k| {
        let r = rows[k];
        let d2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        [
            r[0].abs(),
            r[1].abs(),
            r[2].abs(),
            d2 + p[k].0.weight.abs() + t.0.weight.abs(),
        ]
    });
    let perm = det4_abs(&abs_rows);
    let bound = 16.0 * EPS * perm * (1.0 + 16.0 * EPS);
    if det > bound {
        return -1;
    }
    if det < -bound {
        return 1;
    }
    count_filter_failure();
    -power_exact(p, t)
}

// ---- Certificates: how far points may move before a sign can change ----
//
// det(M + Δ) − det(M) is the sum, over the nonempty sets S of rows, of the
// determinant with the rows in S taken from Δ. The one-row terms are exact
// by Laplace expansion: Σ_k Δr_k · C_k with C_k the cofactors of row k, so
// they are at most ρ Σ_k ‖C_k‖ when every row moves by less than ρ. Each
// term of j ≥ 2 rows is at most ρ^j times the product of the other rows'
// norms (Hadamard), and those sum to σ_{n−j}(a) ρ^j, σ the elementary
// symmetric polynomials of the row norms a. The slack is a ρ that keeps
// the whole bound below the determinant's proven magnitude.

/// A ρ with `linear` ρ + Σ_{j≥2} σ_{N−j}(a) ρ^j ≤ m (`linear` bounds the
/// sum of the cofactor norms).
fn row_growth<const N: usize>(a: [f64; N], linear: f64, m: f64) -> f64 {
    // sigma[j] = σ_j(a).
    let mut sigma = [0.0f64; 5];
    sigma[0] = 1.0;
    for &x in &a {
        for j in (1..=N).rev() {
            sigma[j] += sigma[j - 1] * x;
        }
    }
    let excess = |rho: f64| {
        let higher = (2..=N).rev().fold(0.0, |acc, j| (acc + sigma[N - j]) * rho);
        (higher + linear) * rho
    };
    // Usually ρ is small beside the norms and the linear term decides: try
    // 0.9 m / linear, halving while the whole sum is above m.
    let mut rho = 0.9 * m / linear.max(f64::MIN_POSITIVE);
    for _ in 0..60 {
        if excess(rho) <= m {
            return rho;
        }
        rho *= 0.5;
    }
    0.0
}

/// A distance δ such that moving each of a, b, c, d by less than δ leaves
/// the sign of orient3d(a, b, c, d) as it is now (0 when the filter cannot
/// prove the present sign). Rows r_k = (b, c, d) − a each move by less than
/// 2δ; the cofactors of a row are the cross product of the other two.
pub fn orient_slack(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> f64 {
    let r = [b - a, c - a, d - a];
    let m = r.map(|x| [x.x, x.y, x.z]);
    let det = det3f(m);
    let perm = det3f_abs(m.map(|row| row.map(f64::abs)));
    let margin = det.abs() - 16.0 * EPS * perm;
    if margin <= 0.0 {
        return 0.0;
    }
    let norms = r.map(|x| x.length());
    let cross = r[1].cross(r[2]).length() + r[2].cross(r[0]).length() + r[0].cross(r[1]).length();
    // The cross products carry rounding of a few ε of their norms' products.
    let linear = cross * (1.0 + 64.0 * EPS)
        + 16.0 * EPS * (norms[1] * norms[2] + norms[2] * norms[0] + norms[0] * norms[1]);
    let delta = 0.49 * row_growth(norms, linear, margin);
    if delta.is_finite() { delta } else { 0.0 }
}

/// A distance δ such that moving each point of `p` and `t` by less than δ
/// (weights fixed) leaves the sign of the power test as it is now (0 when
/// the filter cannot prove the present sign). Rows are (d, |d|² − Δw) with
/// d = p_k − t; the lift column is divided by s = max ‖d‖ so that every
/// column is a length and the bound is not lost to units. Then d moves by
/// less than 2δ and the scaled lift by less than (4δs + 4δ²)/s, so each row
/// by less than ρ = 6δ + 4δ²/s; as for [`orient_slack`],
/// |D' − D| ≤ Π(‖r_k‖ + ρ) − Π‖r_k‖ must stay below |D|/s less its
/// rounding bound.
pub fn power_slack(p: [WeightedPoint; 4], t: WeightedPoint) -> f64 {
    let (rows, abs_rows) = power_rows(&p, t);
    let (det, perm) = (det4(&rows), det4_abs(&abs_rows));
    slack_of(&rows, det, perm)
}

/// The power test of `t` against the tetrahedron `p` (as [`power_test`])
/// and the [`power_slack`] of its answer, from one evaluation: the slack
/// is 0 when the filter could not decide.
pub fn power_test_certified(p: [(WeightedPoint, u64); 4], t: (WeightedPoint, u64)) -> (i32, f64) {
    let (rows, abs_rows) = power_rows(&p.map(|x| x.0), t.0);
    let (det, perm) = (det4(&rows), det4_abs(&abs_rows));
    let bound = 16.0 * EPS * perm * (1.0 + 16.0 * EPS);
    if det.abs() > bound {
        (if det > 0.0 { -1 } else { 1 }, slack_of(&rows, det, perm))
    } else {
        (power_test(p, t), 0.0)
    }
}

/// Rows of the power-test matrix relative to t and their absolute values
/// (the lift's bound adds the weights' magnitudes).
fn power_rows(p: &[WeightedPoint; 4], t: WeightedPoint) -> ([[f64; 4]; 4], [[f64; 4]; 4]) {
    let mut rows = [[0.0f64; 4]; 4];
    let mut abs_rows = [[0.0f64; 4]; 4];
    for k in 0..4 {
        let d = p[k].point - t.point;
        let lift = d.length_squared() - (p[k].weight - t.weight);
        rows[k] = [d.x, d.y, d.z, lift];
        abs_rows[k] = [
            d.x.abs(),
            d.y.abs(),
            d.z.abs(),
            d.length_squared() + p[k].weight.abs() + t.weight.abs(),
        ];
    }
    (rows, abs_rows)
}

/// See [`power_slack`].
fn slack_of(rows: &[[f64; 4]; 4], det: f64, perm: f64) -> f64 {
    let spread = rows.map(|r| r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    let reach2 = spread.iter().copied().fold(0.0, f64::max);
    if reach2 == 0.0 {
        return 0.0;
    }
    let inv = 1.0 / reach2.sqrt();
    let margin = (det.abs() - 32.0 * EPS * perm) * inv;
    if margin <= 0.0 {
        return 0.0;
    }
    let m = rows.map(|r| [r[0], r[1], r[2], r[3] * inv]);
    let norms = [0, 1, 2, 3].map(|k| (spread[k] + m[k][3] * m[k][3]).sqrt());
    let hadamard: f64 = (0..4)
        .map(|k| {
            (0..4)
                .filter(|&j| j != k)
                .map(|j| norms[j])
                .product::<f64>()
        })
        .sum();
    let linear = cofactor_norms(&m) * (1.0 + 64.0 * EPS) + 32.0 * EPS * hadamard;
    let rho = row_growth(norms, linear, margin);
    // The δ of 4δ²/s + 6δ = ρ is 2ρ / (6 + √(36 + 16ρ/s)); with
    // √(36 + x) ≤ 6 + x/12 this is at least 2ρ / (12 + 4ρ/(3s)).
    let delta = 0.99 * 2.0 * rho / (12.0 + (4.0 / 3.0) * rho * inv);
    if delta.is_finite() { delta } else { 0.0 }
}

/// Σ_k ‖C_k‖ for the rows of a 4×4 matrix, C_k the cofactors of row k (the
/// columns of the adjugate), from the twelve 2×2 minors of rows (0, 1) and
/// (2, 3).
fn cofactor_norms(m: &[[f64; 4]; 4]) -> f64 {
    let s0 = m[0][0] * m[1][1] - m[1][0] * m[0][1];
    let s1 = m[0][0] * m[1][2] - m[1][0] * m[0][2];
    let s2 = m[0][0] * m[1][3] - m[1][0] * m[0][3];
    let s3 = m[0][1] * m[1][2] - m[1][1] * m[0][2];
    let s4 = m[0][1] * m[1][3] - m[1][1] * m[0][3];
    let s5 = m[0][2] * m[1][3] - m[1][2] * m[0][3];
    let c5 = m[2][2] * m[3][3] - m[3][2] * m[2][3];
    let c4 = m[2][1] * m[3][3] - m[3][1] * m[2][3];
    let c3 = m[2][1] * m[3][2] - m[3][1] * m[2][2];
    let c2 = m[2][0] * m[3][3] - m[3][0] * m[2][3];
    let c1 = m[2][0] * m[3][2] - m[3][0] * m[2][2];
    let c0 = m[2][0] * m[3][1] - m[3][0] * m[2][1];
    // adj[r][k]: column k of the adjugate is row k's cofactors.
    let adj = [
        [
            m[1][1] * c5 - m[1][2] * c4 + m[1][3] * c3,
            -m[0][1] * c5 + m[0][2] * c4 - m[0][3] * c3,
            m[3][1] * s5 - m[3][2] * s4 + m[3][3] * s3,
            -m[2][1] * s5 + m[2][2] * s4 - m[2][3] * s3,
        ],
        [
            -m[1][0] * c5 + m[1][2] * c2 - m[1][3] * c1,
            m[0][0] * c5 - m[0][2] * c2 + m[0][3] * c1,
            -m[3][0] * s5 + m[3][2] * s2 - m[3][3] * s1,
            m[2][0] * s5 - m[2][2] * s2 + m[2][3] * s1,
        ],
        [
            m[1][0] * c4 - m[1][1] * c2 + m[1][3] * c0,
            -m[0][0] * c4 + m[0][1] * c2 - m[0][3] * c0,
            m[3][0] * s4 - m[3][1] * s2 + m[3][3] * s0,
            -m[2][0] * s4 + m[2][1] * s2 - m[2][3] * s0,
        ],
        [
            -m[1][0] * c3 + m[1][1] * c1 - m[1][2] * c0,
            m[0][0] * c3 - m[0][1] * c1 + m[0][2] * c0,
            -m[3][0] * s3 + m[3][1] * s1 - m[3][2] * s0,
            m[2][0] * s3 - m[2][1] * s1 + m[2][2] * s0,
        ],
    ];
    (0..4)
        .map(|k| (0..4).map(|r| adj[r][k] * adj[r][k]).sum::<f64>().sqrt())
        .sum()
}

fn det3f(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

fn det3f_abs(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] + m[1][2] * m[2][1])
        + m[0][1] * (m[1][0] * m[2][2] + m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] + m[1][1] * m[2][0])
}

/// The rows other than `skip`, for the cofactors of the last column.
const OTHERS: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];

fn minor(m: &[[f64; 4]; 4], skip: usize, abs: bool) -> f64 {
    let [a, b, c] = OTHERS[skip];
    let r = |k: usize| [m[k][0], m[k][1], m[k][2]];
    if abs {
        det3f_abs([r(a), r(b), r(c)])
    } else {
        det3f([r(a), r(b), r(c)])
    }
}

/// The determinant, expanded along the last column with the six 2×2
/// minors of the first two columns shared by the four 3×3 ones (as in
/// Shewchuk's insphere). Its evaluation trees are at most 9 deep, within
/// the power test's bound of 10.
#[inline(always)]
fn det4(m: &[[f64; 4]; 4]) -> f64 {
    let [a, b, c, d] = m;
    let ab = a[0] * b[1] - b[0] * a[1];
    let bc = b[0] * c[1] - c[0] * b[1];
    let cd = c[0] * d[1] - d[0] * c[1];
    let da = d[0] * a[1] - a[0] * d[1];
    let ac = a[0] * c[1] - c[0] * a[1];
    let bd = b[0] * d[1] - d[0] * b[1];
    let abc = a[2] * bc - b[2] * ac + c[2] * ab;
    let bcd = b[2] * cd - c[2] * bd + d[2] * bc;
    let cda = c[2] * da + d[2] * ac + a[2] * cd;
    let dab = d[2] * ab + a[2] * bd + b[2] * da;
    (d[3] * abc - c[3] * dab) + (b[3] * cda - a[3] * bcd)
}

#[inline]
fn det4_abs(m: &[[f64; 4]; 4]) -> f64 {
    (0..4).map(|k| m[k][3] * minor(m, k, true)).sum()
}

/// Exact sign of det4 of the power-test rows.
fn power_exact(p: &[(WeightedPoint, u64); 4], t: &(WeightedPoint, u64)) -> i32 {
    let tp = t.0.point;
    let rows: Vec<[Expansion; 4]> = p
        .iter()
        .map(|(w, _)| {
            let dx = Expansion::diff(w.point.x, tp.x);
            let dy = Expansion::diff(w.point.y, tp.y);
            let dz = Expansion::diff(w.point.z, tp.z);
            let lift = dx
                .mul(&dx)
                .add(&dy.mul(&dy))
                .add(&dz.mul(&dz))
                .sub(&Expansion::from(w.weight))
                .add(&Expansion::from(t.0.weight));
            [dx, dy, dz, lift]
        })
        .collect();
    let minor = |skip: usize| {
        let r: Vec<&[Expansion; 4]> = (0..4).filter(|&k| k != skip).map(|k| &rows[k]).collect();
        det3([
            [&r[0][0], &r[0][1], &r[0][2]],
            [&r[1][0], &r[1][1], &r[1][2]],
            [&r[2][0], &r[2][1], &r[2][2]],
        ])
    };
    let mut det = Expansion(Vec::new());
    for (k, row) in rows.iter().enumerate() {
        let term = row[3].mul(&minor(k));
        det = if k.is_multiple_of(2) {
            det.sub(&term)
        } else {
            det.add(&term)
        };
    }
    det.sign()
}

/// The power test's answer when w_k alone is perturbed upwards: the sign of
/// −∂D/∂w_k (the power test is −sign(D), see `power_sign`).
///
/// D = Σ_k lift_k C_k with C_k = (−1)^{k+3} M_k the cofactors of the lift
/// column and M_k = det[p_a − t; p_b − t; p_c − t] over the other rows, whose
/// sign is −orient3d(p_a, p_b, p_c, t). lift_k holds −w_k, so
/// −∂D/∂w_k = C_k, of sign (−1)^k orient3d(p_a, p_b, p_c, t). Every lift
/// holds +w_t, so −∂D/∂w_t = −det[p_k | 1] = orient3d(p_0, p_1, p_2, p_3).
fn perturbed_sign(p: &[(WeightedPoint, u64); 4], t: &(WeightedPoint, u64), k: usize) -> i32 {
    let pts = [p[0].0.point, p[1].0.point, p[2].0.point, p[3].0.point];
    if k == 4 {
        return orient3d(pts[0], pts[1], pts[2], pts[3]);
    }
    let others: Vec<DVec3> = (0..4).filter(|&j| j != k).map(|j| pts[j]).collect();
    let o = orient3d(others[0], others[1], others[2], t.0.point);
    if k.is_multiple_of(2) { o } else { -o }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(x: f64, y: f64, z: f64, w: f64) -> WeightedPoint {
        WeightedPoint {
            point: DVec3::new(x, y, z),
            weight: w,
        }
    }

    /// The power distance of t to the orthogonal sphere of (p, q, r, s),
    /// computed independently by solving for the orthocentre.
    fn power_distance(p: [WeightedPoint; 4], t: WeightedPoint) -> f64 {
        // |c − p_i|² − w_i = ρ for all i: linear in (c, ρ − |c|²).
        let mut a = [[0.0f64; 3]; 3];
        let mut b = [0.0f64; 3];
        for i in 1..4 {
            let d = p[i].point - p[0].point;
            a[i - 1] = [2.0 * d.x, 2.0 * d.y, 2.0 * d.z];
            b[i - 1] = p[i].point.length_squared() - p[i].weight - p[0].point.length_squared()
                + p[0].weight;
        }
        let det = det3f(a);
        let solve = |col: usize| {
            let mut m = a;
            for r in 0..3 {
                m[r][col] = b[r];
            }
            det3f(m) / det
        };
        let c = DVec3::new(solve(0), solve(1), solve(2));
        let rho = (c - p[0].point).length_squared() - p[0].weight;
        (c - t.point).length_squared() - t.weight - rho
    }

    #[test]
    fn orient3d_signs() {
        let (o, x, y, z) = (DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z);
        assert_eq!(orient3d(o, x, y, z), 1);
        assert_eq!(orient3d(o, y, x, z), -1);
        assert_eq!(orient3d(o, x, y, DVec3::new(0.3, 0.3, 0.0)), 0);
        // Nearly coplanar: decided exactly.
        let tiny = DVec3::new(0.5, 0.5, 1e-300);
        assert_eq!(orient3d(o, x, y, tiny), 1);
        let far = DVec3::splat(1e4);
        assert_eq!(
            orient3d(o + far, x + far, y + far, DVec3::new(0.1, 0.2, 1e-12) + far),
            1
        );
    }

    #[test]
    fn power_test_agrees_with_the_orthosphere() {
        let p = [
            wp(0.0, 0.0, 0.0, 0.1),
            wp(1.0, 0.0, 0.0, 0.2),
            wp(0.0, 1.0, 0.0, 0.0),
            wp(0.0, 0.0, 1.0, 0.3),
        ];
        assert_eq!(orient3d(p[0].point, p[1].point, p[2].point, p[3].point), 1);
        let mut seed = 1u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 3.0 - 1.0
        };
        for _ in 0..2000 {
            let t = wp(rnd(), rnd(), rnd(), rnd().abs());
            let pd = power_distance(p, t);
            let ranked = [(p[0], 0), (p[1], 1), (p[2], 2), (p[3], 3)];
            let s = power_test(ranked, (t, 4));
            assert_eq!(s, if pd < 0.0 { 1 } else { -1 }, "pd {pd}");
        }
    }

    #[test]
    fn cospherical_points_get_consistent_perturbed_answers() {
        // The eight corners of a cube are cospherical with equal weights:
        // for the tetrahedron on four of them, each other corner gets a
        // nonzero answer, the same on repeated calls.
        let c: Vec<WeightedPoint> = (0..8)
            .map(|k| {
                wp(
                    (k & 1) as f64,
                    ((k >> 1) & 1) as f64,
                    ((k >> 2) & 1) as f64,
                    0.5,
                )
            })
            .collect();
        let tet = [c[0], c[1], c[2], c[4]];
        let ranked = [(tet[0], 0), (tet[1], 1), (tet[2], 2), (tet[3], 4)];
        assert_eq!(
            orient3d(tet[0].point, tet[1].point, tet[2].point, tet[3].point),
            1
        );
        for k in [3usize, 5, 6, 7] {
            let a = power_test(ranked, (c[k], k as u64 + 10));
            assert_ne!(a, 0);
            assert_eq!(a, power_test(ranked, (c[k], k as u64 + 10)));
        }
        assert!(filter_failures() > 0);
    }

    use num_bigint::BigInt;

    fn det_big3(m: [[BigInt; 3]; 3]) -> BigInt {
        let t = |a: &BigInt, b: &BigInt, c: &BigInt, d: &BigInt| a * b - c * d;
        &m[0][0] * t(&m[1][1], &m[2][2], &m[1][2], &m[2][1])
            - &m[0][1] * t(&m[1][0], &m[2][2], &m[1][2], &m[2][0])
            + &m[0][2] * t(&m[1][0], &m[2][1], &m[1][1], &m[2][0])
    }

    fn signum(x: &BigInt) -> i32 {
        match x.sign() {
            num_bigint::Sign::Minus => -1,
            num_bigint::Sign::NoSign => 0,
            num_bigint::Sign::Plus => 1,
        }
    }

    /// The power-test determinant of integer points, exactly (big
    /// integers): the oracle of the expansion arithmetic.
    fn power_det_big(p: &[[i64; 4]; 4], t: [i64; 4]) -> BigInt {
        let rows: Vec<[BigInt; 4]> = p
            .iter()
            .map(|q| {
                let d: Vec<BigInt> = (0..3).map(|k| BigInt::from(q[k] - t[k])).collect();
                let lift = d.iter().map(|x| x * x).sum::<BigInt>() - q[3] + t[3];
                [d[0].clone(), d[1].clone(), d[2].clone(), lift]
            })
            .collect();
        (0..4)
            .map(|k| {
                let [a, b, c] = OTHERS[k];
                let r = |j: usize| [rows[j][0].clone(), rows[j][1].clone(), rows[j][2].clone()];
                let m = det_big3([r(a), r(b), r(c)]);
                if k % 2 == 0 {
                    -(&rows[k][3] * m)
                } else {
                    &rows[k][3] * m
                }
            })
            .sum()
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config::with_cases(2000))]
        /// A build's static bound is at least the coarse bound of any five
        /// of its points (so that it decides only what the coarse filter
        /// would), on random and lattice points at tiny and huge scales,
        /// far from the origin, with weights over fourteen decades.
        #[test]
        fn power_bound_covers_the_coarse_bound_of_any_five(
            coords in proptest::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -12.0..2.0f64), 5..40),
            lattice in proptest::bool::ANY,
            scale in proptest::sample::select(vec![1e-9, 1e-3, 1.0, 1e3]),
            offset in proptest::sample::select(vec![0.0, 1.0, 1e4, -3e7]),
            picks in proptest::collection::vec(proptest::collection::vec(0..40usize, 5), 1..8),
        ) {
            let points: Vec<WeightedPoint> = coords
                .iter()
                .map(|&(x, y, z, w)| {
                    let q = DVec3::new(x, y, z) * 4.0;
                    let q = if lattice { q.round() } else { q };
                    let weight = if lattice { scale * scale } else { 10f64.powf(w) * scale * scale };
                    wp(q.x * scale + offset, q.y * scale, q.z * scale - offset, weight)
                })
                .collect();
            let bound = power_bound(&points);
            for pick in &picks {
                let at = |k: usize| (points[pick[k] % points.len()], 0u64);
                let p = [at(0), at(1), at(2), at(3)];
                let t = at(4);
                let (rows, squares) = power_matrix(&p, &t);
                proptest::prop_assert!(bound >= power_coarse(&rows, squares, &p, &t));
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config::with_cases(4000))]
        /// The filters' determinant (two lanes at a time on x86_64) is the
        /// scalar one bit for bit, on random and lattice points at tiny and
        /// huge scales, far from the origin, with weights over fourteen
        /// decades, equal and zero weights, and repeated points.
        #[test]
        fn power_det_is_the_scalar_determinant(
            coords in proptest::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -12.0..2.0f64), 5),
            lattice in proptest::bool::ANY,
            repeat in proptest::option::of((0..5usize, 0..5usize)),
            scale in proptest::sample::select(vec![1e-9, 1e-3, 1.0, 1e3]),
            offset in proptest::sample::select(vec![0.0, 1.0, 1e4, -3e7]),
        ) {
            let mut points: Vec<WeightedPoint> = coords
                .iter()
                .map(|&(x, y, z, w)| {
                    let q = DVec3::new(x, y, z) * 4.0;
                    let q = if lattice { q.round() } else { q };
                    let weight = if lattice { scale * scale * q.x.abs() } else { 10f64.powf(w) * scale * scale };
                    wp(q.x * scale + offset, q.y * scale, q.z * scale - offset, weight)
                })
                .collect();
            if let Some((i, j)) = repeat {
                points[i] = points[j];
            }
            let p = [&points[0], &points[1], &points[2], &points[3]];
            let scalar = det4(&power_rows_of(p, &points[4]).0);
            proptest::prop_assert_eq!(power_det(p, &points[4]).to_bits(), scalar.to_bits());
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config::with_cases(4000))]
        /// The exact evaluations against big-integer arithmetic, on integer
        /// points of a wide range, of a tiny lattice (where zeros abound)
        /// and of that lattice blown up, offset from the origin.
        #[test]
        fn exact_evaluations_match_integer_arithmetic(
            wide in proptest::collection::vec(-(1i64 << 50)..(1i64 << 50), 20),
            small in proptest::collection::vec(-2i64..3, 20),
            jitter in proptest::collection::vec(-1i64..2, 20),
            kind in 0..4usize,
            offset in -(1i64 << 20)..(1i64 << 20),
        ) {
            // Wide points; a tiny lattice (exact zeros); the lattice blown
            // up by 2^48, jittered by ±1 (nearly degenerate: the determinant
            // is 2^-48 of its terms, beyond any floating evaluation) or not
            // (exact zeros of large terms). Weights are kept below 2^52 so
            // that every input is an exact f64.
            let near: Vec<i64> = small.iter().zip(&jitter).map(|(s, j)| (s << 48) + j).collect();
            let scaled: Vec<i64> = small.iter().map(|s| (s << 48) + 3).collect();
            let v = [&wide, &small, &near, &scaled][kind];
            let pt = |k: usize| [v[4 * k] + offset, v[4 * k + 1], v[4 * k + 2] - offset, v[4 * k + 3].abs()];
            let p = [pt(0), pt(1), pt(2), pt(3)];
            let t = pt(4);
            let f = |q: [i64; 4]| (wp(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64), 0u64);
            let pf = [f(p[0]), f(p[1]), f(p[2]), f(p[3])];
            proptest::prop_assert_eq!(power_exact(&pf, &f(t)), signum(&power_det_big(&p, t)));
            let d = |k: usize| [0, 1, 2].map(|c| BigInt::from(p[k][c] - t[c]));
            let point = |q: [i64; 4]| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64);
            proptest::prop_assert_eq!(
                orient3d_exact(point(p[0]), point(p[1]), point(p[2]), point(t)),
                signum(&det_big3([d(0), d(1), d(2)]))
            );
        }
    }
}
