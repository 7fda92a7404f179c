//! Regular (weighted Delaunay) triangulations of covering spheres, the
//! paper's §3 broad phase: if two particles intersect, some covering spheres
//! of theirs are joined by an edge. Self-contained: exact predicates
//! ([`predicates`]), the triangulation with its kinetic repair
//! ([`regular`]), and the broad-phase adapter below, which knows the engine
//! only through [`Posed`].
//!
//! The adapter keeps one triangulation for the whole run: each step it
//! moves the covering spheres and repairs by flips, inserts the spheres of
//! particles poured since, and builds from scratch only at the start, when
//! a sphere leaves the enclosing tetrahedron, or when a repair falls back
//! (all counted). A step whose repair changed nothing keeps its pairs.

pub mod predicates;
pub mod regular;

use glam::DVec3;

use crate::broad::{BroadPhase, BroadPhaseCounters, decode_state, encode_state};
use crate::components::Posed;
use predicates::WeightedPoint;
use regular::{Regular, RepairCounters};

/// The triangulation broad phase: candidate pairs are the particle pairs
/// joined by an edge between two of their covering spheres.
#[derive(Debug, Default)]
pub struct TriangulationBroadPhase {
    triangulation: Option<Regular>,
    /// The enclosing tetrahedron's points (ids 0..4 of the triangulation;
    /// covering sphere k is point k + 4), and the ball about its centre
    /// that is safely inside it.
    enclosing: Option<Enclosing>,
    points: Vec<WeightedPoint>,
    rebuilds: u64,
    reuses: u64,
    edges: u64,
    spheres: u64,
    /// Whether the caller's pair list is the one this triangulation gives
    /// (so that a repair's edge changes can be applied to it).
    synced: bool,
    failed: Option<String>,
}

/// See [`enclosing_tetrahedron`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
struct Enclosing {
    points: [(DVec3, f64); 4],
    centre: DVec3,
    safe: f64,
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

    /// Repair counters over the run.
    pub fn repair_counters(&self) -> RepairCounters {
        self.triangulation
            .as_ref()
            .map(Regular::repair_counters)
            .unwrap_or_default()
    }

    /// Bring the triangulation to `posed`'s spheres; whether its edges may
    /// have changed.
    fn follow(&mut self, posed: &Posed) -> Result<bool, regular::TriangulationError> {
        let centres = &posed.sphere_centres;
        let n = centres.len();
        self.points.clear();
        let inside = self.enclosing.is_some_and(|e| {
            centres
                .iter()
                .all(|c| (*c - e.centre).length_squared() < e.safe * e.safe)
        });
        if !inside {
            self.enclosing = Some(enclosing_tetrahedron(centres));
        }
        let e = self.enclosing.expect("set above");
        self.points.extend(
            e.points
                .map(|(point, weight)| WeightedPoint { point, weight }),
        );
        self.points.extend(
            centres
                .iter()
                .zip(&posed.sphere_radii)
                .map(|(c, r)| WeightedPoint {
                    point: *c,
                    weight: r * r,
                }),
        );
        let kept = self.triangulation.as_ref().map_or(0, |t| t.points().len());
        if !inside || kept == 0 || kept > n + 4 {
            self.rebuilds += 1;
            match &mut self.triangulation {
                Some(t) => t.rebuild(&self.points)?,
                None => self.triangulation = Some(Regular::build(&self.points)?),
            }
            return Ok(true);
        }
        let t = self.triangulation.as_mut().expect("kept > 0");
        let mut changed = t.move_to(&self.points[..kept])?;
        for p in &self.points[kept..] {
            let _ = t.add(*p)?;
            changed = true;
        }
        Ok(changed)
    }
}

impl TriangulationBroadPhase {
    /// Bring `pairs` up to date from the last repair's edge changes alone
    /// (flips only: the usual case). Each particle pair an added or removed
    /// edge touches is a candidate exactly when some edge of the repaired
    /// triangulation joins two of its spheres. False (nothing done) when
    /// the repair did more than flips.
    fn apply_changes(&mut self, posed: &Posed, pairs: &mut Vec<(u32, u32)>) -> bool {
        let t = self.triangulation.as_ref().expect("followed");
        let Some(log) = t.edge_changes() else {
            return false;
        };
        let owner = &posed.sphere_owner;
        let mut touched: Vec<(u32, u32)> = Vec::new();
        for &(a, b, added) in log {
            if a < 4 {
                continue;
            }
            if added {
                self.edges += 1;
            } else {
                self.edges -= 1;
            }
            let (i, j) = (owner[a as usize - 4], owner[b as usize - 4]);
            if i != j {
                touched.push((i.min(j), i.max(j)));
            }
        }
        touched.sort_unstable();
        touched.dedup();
        let first = &posed.first;
        for (i, j) in touched {
            let spheres = |p: u32| first[p as usize]..first[p as usize + 1];
            let joined = spheres(i).any(|a| spheres(j).any(|b| t.has_edge(a + 4, b + 4)));
            match (pairs.binary_search(&(i, j)), joined) {
                (Err(at), true) => pairs.insert(at, (i, j)),
                (Ok(at), false) => {
                    let _ = pairs.remove(at);
                }
                _ => {}
            }
        }
        true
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
fn enclosing_tetrahedron(centres: &[DVec3]) -> Enclosing {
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
    let size = 10.0 * reach;
    Enclosing {
        points: [
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, -1.0, -1.0),
            DVec3::new(-1.0, 1.0, -1.0),
            DVec3::new(-1.0, -1.0, 1.0),
        ]
        .map(|u| (centre + turn * u.normalize() * size, 0.0)),
        centre,
        // The inscribed ball of a regular tetrahedron has a third of its
        // circumradius; keep a margin inside it.
        safe: 0.95 * size / 3.0,
    }
}

impl BroadPhase for TriangulationBroadPhase {
    fn name(&self) -> &'static str {
        "triangulation"
    }

    fn update(&mut self, posed: &Posed, centres: &[DVec3], _: &[f64], pairs: &mut Vec<(u32, u32)>) {
        self.spheres = posed.sphere_centres.len() as u64;
        match self.follow(posed) {
            Ok(false) if self.synced => self.reuses += 1,
            Ok(true) if self.synced && self.apply_changes(posed, pairs) => {}
            // Changed beyond flips, or the caller's list is not ours (after
            // a failure or a restore): read the edges afresh.
            Ok(changed) => {
                if !changed {
                    self.reuses += 1;
                }
                self.failed = None;
                self.synced = true;
                pairs.clear();
                let t = self.triangulation.as_ref().expect("followed");
                let owner = &posed.sphere_owner;
                let mut edges = 0u64;
                // Edges come in increasing smaller end a, and covering
                // spheres are numbered particle by particle, so the owner of
                // b is never below a's: each particle's partners are
                // gathered, sorted and appended, and the whole list comes
                // out sorted. Ids 0..4 are the enclosing points: their edges
                // are no pairs.
                let mut current = u32::MAX;
                let mut partners: Vec<u32> = Vec::new();
                let flush = |i: u32, partners: &mut Vec<u32>, pairs: &mut Vec<(u32, u32)>| {
                    partners.sort_unstable();
                    partners.dedup();
                    pairs.extend(partners.drain(..).map(|j| (i, j)));
                };
                t.for_each_edge(|a, b| {
                    if a < 4 {
                        return;
                    }
                    edges += 1;
                    let (i, j) = (owner[a as usize - 4], owner[b as usize - 4]);
                    if i != current {
                        flush(current, &mut partners, pairs);
                        current = i;
                    }
                    if j != i {
                        partners.push(j);
                    }
                });
                flush(current, &mut partners, pairs);
                self.edges = edges;
            }
            Err(e) => {
                // A non-finite sphere: every pair this step. The
                // triangulation stays as it was (a failed build leaves it
                // empty) and is followed again next step.
                self.failed = Some(e.to_string());
                self.synced = false;
                self.edges = 0;
                pairs.clear();
                let n = centres.len() as u32;
                pairs.extend((0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))));
            }
        }
    }

    /// Counters, the enclosing tetrahedron and the triangulation itself,
    /// so that a resumed run repairs as this one would (the pairs would be
    /// the same from a build, the counters would not).
    fn save_state(&self) -> Vec<u8> {
        encode_state(&(
            self.rebuilds,
            self.reuses,
            self.edges,
            self.spheres,
            self.enclosing,
            &self.triangulation,
        ))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), String> {
        (
            self.rebuilds,
            self.reuses,
            self.edges,
            self.spheres,
            self.enclosing,
            self.triangulation,
        ) = decode_state("triangulation", state)?;
        // The caller's pair list is not known to be this one's: read it
        // afresh at the next step.
        self.synced = false;
        Ok(())
    }

    fn counters(&self) -> BroadPhaseCounters {
        let r = self.repair_counters();
        BroadPhaseCounters {
            rebuilds: self.rebuilds + r.rebuilds,
            reuses: self.reuses,
            edges: self.edges,
            facets_tested: r.facets_tested,
            flips: r.flips(),
            filter_failures: r.filter_failures,
        }
    }
}
