//! Regular (weighted Delaunay) triangulations of covering spheres, the
//! paper's §3 broad phase: if two particles intersect, some covering spheres
//! of theirs are joined by an edge. Self-contained: exact predicates
//! ([`predicates`]), the triangulation ([`regular`]), and the broad-phase
//! adapter below, which knows the engine only through [`Posed`].
//!
//! This broad phase rebuilds the triangulation every step (each build is
//! counted as a rebuild). Kinetic repair by flips is not implemented yet.

pub mod predicates;
pub mod regular;

use glam::DVec3;

use crate::broad::{BroadPhase, BroadPhaseCounters, decode_state, encode_state};
use crate::components::Posed;
use predicates::WeightedPoint;
use regular::Regular;

/// The triangulation broad phase: candidate pairs are the particle pairs
/// joined by an edge between two of their covering spheres.
#[derive(Debug, Default)]
pub struct TriangulationBroadPhase {
    rebuilds: u64,
    edges: u64,
    spheres: u64,
    failed: Option<String>,
}

impl TriangulationBroadPhase {
    /// Edges of the last triangulation per covering sphere.
    pub fn edges_per_sphere(&self) -> f64 {
        self.edges as f64 / self.spheres.max(1) as f64
    }

    /// Why the last build failed, if it did (no sphere, or a non-finite
    /// one: then every pair of particles is a candidate).
    pub fn failure(&self) -> Option<&str> {
        self.failed.as_deref()
    }
}

/// Four weightless points far around `centres` (a tetrahedron ten times the
/// size of their bounding sphere, turned off the axes), added to every
/// build: the hull is then one tetrahedron in general position, so that
/// coplanar and collinear covering spheres (a monolayer on a floor, a
/// single rod, two spheres) still triangulate, and flat beds give no
/// degenerate hull facets. Their power cells hold no point of any covering
/// sphere (zero weight, far outside, so their power there exceeds every
/// covering sphere's), so no contact loses its edge; edges to them are no
/// pairs.
fn enclosing_tetrahedron(centres: &[DVec3]) -> [WeightedPoint; 4] {
    let lo = centres.iter().fold(DVec3::INFINITY, |m, c| m.min(*c));
    let hi = centres.iter().fold(DVec3::NEG_INFINITY, |m, c| m.max(*c));
    let (centre, reach) = if lo.is_finite() && hi.is_finite() {
        let reach = 0.5 * (hi - lo).length();
        let scale = hi.abs().max(lo.abs()).max_element();
        // A single point (or coincident ones) still needs a tetrahedron.
        (
            0.5 * (lo + hi),
            if reach > 0.0 { reach } else { scale.max(1.0) },
        )
    } else {
        (DVec3::ZERO, 1.0)
    };
    let turn = glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.3, 0.7, 1.1);
    [
        DVec3::new(1.0, 1.0, 1.0),
        DVec3::new(1.0, -1.0, -1.0),
        DVec3::new(-1.0, 1.0, -1.0),
        DVec3::new(-1.0, -1.0, 1.0),
    ]
    .map(|u| WeightedPoint {
        point: centre + turn * u.normalize() * (10.0 * reach),
        weight: 0.0,
    })
}

impl BroadPhase for TriangulationBroadPhase {
    fn name(&self) -> &'static str {
        "triangulation"
    }

    fn update(&mut self, posed: &Posed, centres: &[DVec3], _: &[f64], pairs: &mut Vec<(u32, u32)>) {
        self.rebuilds += 1;
        pairs.clear();
        let points: Vec<WeightedPoint> = posed
            .sphere_centres
            .iter()
            .zip(&posed.sphere_radii)
            .map(|(c, r)| WeightedPoint {
                point: *c,
                weight: r * r,
            })
            .collect();
        self.spheres = points.len() as u64;
        let n = points.len();
        let mut points = points;
        points.extend(enclosing_tetrahedron(&posed.sphere_centres));
        match Regular::build(&points) {
            Ok(t) => {
                self.failed = None;
                let edges = t.edges();
                // An edge to an enclosing point (ids n..n + 4) has b ≥ n.
                self.edges = edges.iter().filter(|&&(_, b)| (b as usize) < n).count() as u64;
                let owner = &posed.sphere_owner;
                pairs.extend(edges.iter().filter_map(|&(a, b)| {
                    if b as usize >= n {
                        return None;
                    }
                    let (i, j) = (owner[a as usize], owner[b as usize]);
                    (i != j).then(|| (i.min(j), i.max(j)))
                }));
                pairs.sort_unstable();
                pairs.dedup();
            }
            Err(e) => {
                // No sphere (or a non-finite one): every pair.
                self.failed = Some(e.to_string());
                self.edges = 0;
                let n = centres.len() as u32;
                pairs.extend((0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))));
            }
        }
    }

    /// Counters only: the triangulation is rebuilt every step.
    fn save_state(&self) -> Vec<u8> {
        encode_state(&(self.rebuilds, self.edges, self.spheres))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), String> {
        (self.rebuilds, self.edges, self.spheres) = decode_state("triangulation", state)?;
        Ok(())
    }

    fn counters(&self) -> BroadPhaseCounters {
        BroadPhaseCounters {
            rebuilds: self.rebuilds,
            reuses: 0,
            edges: self.edges,
        }
    }
}
