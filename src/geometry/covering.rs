//! Covering spheres Σ of the paper's §3: spheres fixed in a particle's body
//! frame whose union contains the particle (covering condition) and such that
//! any two spheres of different particles are never closer than orthogonal,
//! |x_i − x_j|² > R_i² + R_j², while their particles overlap by at most ξ_m
//! (orthogonality condition). This module chooses Σ per species of a scene; it
//! must never return a set it has not checked against every species pair.
//!
//! # Derivation
//! Every sphere here is centred at a point c of the skeleton s. Write
//! t(c) = dist(c, ∂s) for the inradius of s at c (positive only inside a
//! tetrahedral skeleton, 0 on a point, segment or triangle) and
//! ρ = r + t(c). The ball B(c, t) lies in s, so for two particles whose
//! skeletons are at distance d, the centres satisfy
//! |c_i − c_j| ≥ t_i + t_j + d (subsets are no closer than their supersets).
//! Their overlap is ξ_n = r_i + r_j − d ≤ ξ_m, hence
//!
//! |c_i − c_j| ≥ ρ_i + ρ_j − ξ_m,
//!
//! and the orthogonality condition holds for every relative pose as soon as
//!
//! (ρ_i + ρ_j − ξ_m)² > R_i² + R_j²  for every pair of spheres.      (★)
//!
//! For the regular spherotetrahedron with one sphere at its centroid,
//! R = l + r and ρ = r + l/3, which is exactly the paper's bound
//! 2l/3 + 2r − ξ_m ≥ √2 (l + r); at ξ_m / r = 1/8 it gives l ≤ 0.6164 r.
//!
//! Covering: a sphere of radius R about c covers every point q + y (q ∈ s,
//! |y| ≤ r) with |q − c| + r ≤ R. Point and triangle/tetrahedron pieces use
//! that bound directly (sub-simplices of a midpoint subdivision, each covered
//! about its centroid). Segments use the exact capsule bound: n centres on the
//! axis, the two outer ones at a distance a inside the end points, spacing h;
//! the caps are covered iff R ≥ a + r and the cylinder between two centres iff
//! R² ≥ r² + h²/4. The smallest R for n spheres solves
//! (R − r) + (n − 1)√(R² − r²) = l, so the count needed is the least n whose
//! R satisfies (★) with every species. For the paper's spherosegments (volume
//! of a 2 mm sphere, ξ_m = 5e-5 m) this gives 4 spheres at l/r = 3 and 8 at
//! l/r = 6, one fewer than the paper's 5 and 9: the paper places spheres at
//! the end points, which wastes a cap's worth of length.
//!
//! Within one species and across species the choice is joint: starting from
//! one sphere each, while a pair of species violates (★) the one with the
//! worse ratio R / (ρ − ξ_m / 2) is refined.

use glam::DVec3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::shape::{Skeleton, Spherosimplex};

/// One covering sphere, in its particle's body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CoveringSphere {
    /// Centre, a point of the skeleton.
    pub centre: DVec3,
    /// Radius R (the sphere's weight in the triangulation is R²).
    pub radius: f64,
    /// ρ = r + dist(centre, ∂skeleton): a ball of this radius about the
    /// centre lies inside the particle.
    pub inner: f64,
}

/// Why no covering was found.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CoveringError {
    /// ξ_m must be finite, ≥ 0 and below the smallest radius.
    #[error("largest overlap xi_m = {xi_m} must be finite, >= 0 and below the radius {radius}")]
    Overlap {
        /// ξ_m.
        xi_m: f64,
        /// The smallest radius of the scene.
        radius: f64,
    },
    /// Refining past the limit still violates orthogonality.
    #[error(
        "no covering of species {species} with at most {limit} spheres satisfies orthogonality at xi_m = {xi_m}: make the shape less sharp (larger r) or allow a smaller overlap"
    )]
    TooSharp {
        /// Index of the species.
        species: usize,
        /// Most spheres tried.
        limit: usize,
        /// ξ_m.
        xi_m: f64,
    },
}

/// Most spheres along a segment, and most midpoint subdivision levels of a
/// triangle (4^k pieces) or tetrahedron (8^k pieces).
const SEGMENT_LIMIT: usize = 512;
const SUBDIVISION_LIMIT: usize = 3;

/// The covering of `shape` at refinement `level` (0 = one sphere).
pub fn cover(shape: &Spherosimplex, level: usize) -> Vec<CoveringSphere> {
    let r = shape.radius();
    match *shape.skeleton() {
        Skeleton::Point(p) => vec![CoveringSphere {
            centre: p,
            radius: r,
            inner: r,
        }],
        Skeleton::Segment([p0, p1]) => cover_segment(p0, p1, r, level + 1),
        Skeleton::Triangle(v) => subdivide_triangle(v, level)
            .into_iter()
            .map(|t| piece_sphere(&t, r, |_| 0.0))
            .collect(),
        Skeleton::Tetrahedron(v) => subdivide_tetrahedron(v, level)
            .into_iter()
            .map(|t| piece_sphere(&t, r, |c| inradius_at(&v, c)))
            .collect(),
    }
}

/// Most refinement levels `cover` accepts for a skeleton.
fn level_limit(skeleton: &Skeleton) -> usize {
    match skeleton {
        Skeleton::Point(_) => 0,
        Skeleton::Segment(_) => SEGMENT_LIMIT - 1,
        _ => SUBDIVISION_LIMIT,
    }
}

fn cover_segment(p0: DVec3, p1: DVec3, r: f64, n: usize) -> Vec<CoveringSphere> {
    let l = 0.5 * (p1 - p0).length();
    let k = (n - 1) as f64;
    let reach = |big: f64| (big - r) + k * (big * big - r * r).max(0.0).sqrt();
    let (mut lo, mut hi) = (r, r + l);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if reach(mid) >= l {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let a = (hi - r).min(l);
    let h = if n > 1 { 2.0 * (l - a) / k } else { 0.0 };
    let radius = (a + r).max((r * r + 0.25 * h * h).sqrt());
    let dir = (p1 - p0) / (2.0 * l);
    (0..n)
        .map(|i| CoveringSphere {
            centre: p0 + dir * (a + h * i as f64),
            radius,
            inner: r,
        })
        .collect()
}

fn piece_sphere(v: &[DVec3], r: f64, inradius: impl Fn(DVec3) -> f64) -> CoveringSphere {
    let c = v.iter().copied().sum::<DVec3>() / v.len() as f64;
    let reach = v.iter().map(|p| (*p - c).length()).fold(0.0, f64::max);
    CoveringSphere {
        centre: c,
        radius: r + reach,
        inner: r + inradius(c),
    }
}

/// Distance from c (inside) to the boundary of tetrahedron v: the least
/// distance to a face plane, 0 if c is outside.
fn inradius_at(v: &[DVec3; 4], c: DVec3) -> f64 {
    let mut least = f64::INFINITY;
    for k in 0..4 {
        let f = [v[(k + 1) % 4], v[(k + 2) % 4], v[(k + 3) % 4]];
        let n = (f[1] - f[0]).cross(f[2] - f[0]).normalize();
        let inside = n.dot(v[k] - f[0]).signum();
        least = least.min(inside * n.dot(c - f[0]));
    }
    least.max(0.0)
}

fn subdivide_triangle(v: [DVec3; 3], level: usize) -> Vec<[DVec3; 3]> {
    let mut pieces = vec![v];
    for _ in 0..level {
        pieces = pieces
            .into_iter()
            .flat_map(|[a, b, c]| {
                let (ab, bc, ca) = (0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a));
                [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
            })
            .collect();
    }
    pieces
}

fn subdivide_tetrahedron(v: [DVec3; 4], level: usize) -> Vec<[DVec3; 4]> {
    let mut pieces = vec![v];
    for _ in 0..level {
        pieces = pieces
            .into_iter()
            .flat_map(|[a, b, c, d]| {
                let m = |p: DVec3, q: DVec3| 0.5 * (p + q);
                let (ab, ac, ad, bc, bd, cd) =
                    (m(a, b), m(a, c), m(a, d), m(b, c), m(b, d), m(c, d));
                // Bey's red refinement: four corners and the inner octahedron
                // cut along ac–bd, in the vertex orders that keep every
                // descendant in at most three congruence classes (J. Bey,
                // Computing 55, 1995), so pieces shrink without degenerating.
                [
                    [a, ab, ac, ad],
                    [ab, b, bc, bd],
                    [ac, bc, c, cd],
                    [ad, bd, cd, d],
                    [ab, ac, ad, bd],
                    [ab, ac, bc, bd],
                    [ac, ad, bd, cd],
                    [ac, bc, bd, cd],
                ]
            })
            .collect();
    }
    pieces
}

/// Weights of a skeleton's `vertices` (1 to 4) whose sum of weighted
/// vertices is `centre`, a point of the skeleton: its barycentric
/// coordinates, unused places 0. A particle's posed covering spheres are
/// then these sums of its posed vertices, with no rotation of their own. A
/// direction along which the skeleton has no extent (a segment of length
/// 0, say) gets no weight, so that any centre on such a skeleton is its
/// first vertex.
pub fn vertex_weights(vertices: &[DVec3], centre: DVec3) -> [f64; 4] {
    let o = vertices[0];
    let edges: Vec<DVec3> = vertices[1..].iter().map(|v| *v - o).collect();
    let m = edges.len();
    // The normal equations of the edges, G μ = b, by elimination with
    // partial pivoting (at most 3 × 3).
    let mut g = [[0.0f64; 4]; 3];
    for (a, ea) in edges.iter().enumerate() {
        for (b, eb) in edges.iter().enumerate() {
            g[a][b] = ea.dot(*eb);
        }
        g[a][3] = ea.dot(centre - o);
    }
    let scale = (0..m).map(|a| g[a][a]).fold(0.0, f64::max);
    let mut pivots = [None; 3];
    let mut row = 0;
    for col in 0..m {
        let Some(best) = (row..m).max_by(|&x, &y| g[x][col].abs().total_cmp(&g[y][col].abs()))
        else {
            break;
        };
        if g[best][col].abs() <= 1e-12 * scale || scale == 0.0 {
            continue;
        }
        g.swap(row, best);
        let pivot = g[row];
        for (r, other) in g.iter_mut().enumerate().take(m) {
            if r != row {
                let f = other[col] / pivot[col];
                for (x, p) in other[col..].iter_mut().zip(&pivot[col..]) {
                    *x -= f * p;
                }
            }
        }
        pivots[col] = Some(row);
        row += 1;
    }
    let mut w = [0.0f64; 4];
    for col in 0..m {
        if let Some(r) = pivots[col] {
            w[col + 1] = g[r][3] / g[r][col];
        }
    }
    w[0] = 1.0 - w[1..].iter().sum::<f64>();
    w
}

/// Whether two coverings satisfy (★) at `xi_m`.
pub fn orthogonal(a: &[CoveringSphere], b: &[CoveringSphere], xi_m: f64) -> bool {
    a.iter().all(|s| {
        b.iter().all(|t| {
            let gap = s.inner + t.inner - xi_m;
            gap > 0.0 && gap * gap > s.radius * s.radius + t.radius * t.radius
        })
    })
}

/// Worst ratio R / (ρ − ξ_m / 2) of a covering: (★) holds for a pair of
/// identical spheres iff it is below 1.
fn badness(c: &[CoveringSphere], xi_m: f64) -> f64 {
    c.iter()
        .map(|s| s.radius / (s.inner - 0.5 * xi_m).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}

/// Coverings for every species of a scene, jointly valid at `xi_m` (see the
/// module docs), with as few spheres as this construction allows.
pub fn cover_species(
    shapes: &[Spherosimplex],
    xi_m: f64,
) -> Result<Vec<Vec<CoveringSphere>>, CoveringError> {
    let smallest = shapes
        .iter()
        .map(|s| s.radius())
        .fold(f64::INFINITY, f64::min);
    if !(xi_m.is_finite() && xi_m >= 0.0 && xi_m < smallest) {
        return Err(CoveringError::Overlap {
            xi_m,
            radius: smallest,
        });
    }
    let mut levels = vec![0usize; shapes.len()];
    let mut covers: Vec<Vec<CoveringSphere>> = shapes.iter().map(|s| cover(s, 0)).collect();
    loop {
        let violated = (0..shapes.len())
            .flat_map(|i| (i..shapes.len()).map(move |j| (i, j)))
            .find(|&(i, j)| !orthogonal(&covers[i], &covers[j], xi_m));
        let Some((i, j)) = violated else {
            return Ok(covers);
        };
        let refinable = |k: usize| levels[k] < level_limit(shapes[k].skeleton());
        let (first, second) = if badness(&covers[i], xi_m) >= badness(&covers[j], xi_m) {
            (i, j)
        } else {
            (j, i)
        };
        let worse = if refinable(first) {
            first
        } else if refinable(second) {
            second
        } else {
            return Err(CoveringError::TooSharp {
                species: first,
                limit: covers[first].len(),
                xi_m,
            });
        };
        levels[worse] += 1;
        covers[worse] = cover(&shapes[worse], levels[worse]);
    }
}
