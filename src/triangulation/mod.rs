//! Regular (weighted Delaunay) triangulations of covering spheres, the
//! paper's §3 broad phase: if two particles intersect, some covering spheres
//! of theirs are joined by an edge. Self-contained: exact predicates
//! ([`predicates`]), the triangulation with its kinetic repair
//! ([`regular`]), and the broad-phase adapter below, which knows the engine
//! only through [`Posed`].
//!
//! The adapter keeps one triangulation for the whole run: it moves the
//! covering spheres and repairs by flips, inserts the spheres of particles
//! poured since, and builds from scratch only at the start, when a sphere
//! leaves the enclosing tetrahedron, or when a repair falls back (all
//! counted). A step whose repair changed nothing keeps its pairs.
//!
//! With a skin s > 0 it triangulates each covering sphere grown by s/2
//! where it was when its particle was last placed, and places a particle
//! again (moves its spheres and repairs) only once one of its spheres has
//! gone s/2 from there. Until then each sphere lies inside its grown one,
//! so two intersecting particles have grown spheres that intersect, and
//! the paper's claim for the grown spheres gives the edge. The pairs handed
//! on are the joined particles with two spheres less than s apart where
//! they are held; they stand until a particle is placed or an edge
//! changes, and then only the pairs of the particles placed and the pairs
//! newly joined are tested again. A settled bed then costs a displacement
//! check per step, as a grid's Verlet list does. With s = 0 the
//! triangulation is of the spheres themselves, repaired every step, and
//! every joined pair is handed on.

pub mod predicates;
pub mod regular;

use glam::DVec3;
use rayon::prelude::*;

use crate::broad::{BroadPhase, BroadPhaseCounters, decode_state, encode_state};
use crate::posed::Posed;
use predicates::WeightedPoint;
use regular::{Regular, RepairCounters};

/// Particles per parallel task of the displacement check.
const MIN_LEN: usize = 1024;

/// Joined pairs per parallel task of the skin's filter. Exp. 3 at step
/// 300 000 joins 4520 pairs of its 568 rods; on two threads its broad
/// phase took 0.214-0.232 us per particle-step with the filter on one
/// thread and 0.199-0.212 with these tasks (512 and 256: no better).
const FILTER_RUN: usize = 1024;

/// The triangulation broad phase: candidate pairs are the particle pairs
/// joined by an edge between two of their covering spheres (grown by half
/// the skin), less those whose spheres are all a skin apart.
#[derive(Debug, Default)]
pub struct TriangulationBroadPhase {
    skin: f64,
    triangulation: Option<Regular>,
    /// The enclosing tetrahedron's points (ids 0..4 of the triangulation;
    /// covering sphere k is point k + 4), and the ball about its centre
    /// that is safely inside it.
    enclosing: Option<Enclosing>,
    points: Vec<WeightedPoint>,
    /// The joined particle pairs, when a skin filters them before they are
    /// handed on (with no skin the caller's list is this one).
    joined: Vec<(u32, u32)>,
    /// A ball about each particle's first held sphere that holds all of
    /// them (kept by the skin's filter for the particles not placed since).
    reach: Vec<(DVec3, f64)>,
    /// The particles placed (or added) since the last filter, unless all of
    /// them may have been.
    moved: Vec<bool>,
    all_moved: bool,
    /// The joined pairs and the filter's result when it last ran: a pair
    /// that was joined then, and neither of whose particles has been
    /// placed since, keeps its result.
    joined_before: Vec<(u32, u32)>,
    passed_before: Vec<(u32, u32)>,
    rebuilds: u64,
    reuses: u64,
    placed: u64,
    edges: u64,
    spheres: u64,
    /// Whether the joined pairs are the ones this triangulation gives (so
    /// that a repair's edge changes can be applied to them).
    synced: bool,
    /// Whether the caller's list is the filter of the joined pairs.
    filtered: bool,
    failed: Option<String>,
    /// The counters of the triangulations dropped when particles left.
    earlier: BroadPhaseCounters,
}

/// Without a skin, repairs with budgets dropped try them again every this
/// many repairs.
const BUDGET_TRIAL: u64 = 256;

/// The triangulation's weight of a sphere of radius r: its square once
/// grown by half the skin.
fn grown_weight(r: f64, skin: f64) -> f64 {
    let grown = r + 0.5 * skin;
    grown * grown
}

/// See [`enclosing_tetrahedron`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
struct Enclosing {
    points: [(DVec3, f64); 4],
    centre: DVec3,
    safe: f64,
}

impl TriangulationBroadPhase {
    /// A triangulation broad phase with the given skin (m, ≥ 0; 0: the
    /// triangulation of the spheres themselves, repaired every step).
    pub fn new(skin: f64) -> TriangulationBroadPhase {
        TriangulationBroadPhase {
            skin,
            ..TriangulationBroadPhase::default()
        }
    }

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

    /// Particles placed again since the start (their spheres moved in the
    /// triangulation, with a skin; new particles are not counted).
    pub fn placed(&self) -> u64 {
        self.placed
    }

    /// Bring the triangulation to `posed`'s spheres, a particle's moved only
    /// once one of them has gone half the skin from where it is held (all
    /// of them without a skin): whether its edges may have changed, and
    /// whether any particle was placed (or added).
    fn follow(&mut self, posed: &Posed) -> Result<(bool, bool), regular::TriangulationError> {
        if self.skin > 0.0
            && let Some(moved) = self.follow_held(posed)?
        {
            return Ok(moved);
        }
        let spheres = &posed.sphere_centres;
        let n = spheres.len();
        self.all_moved = true;
        self.points.clear();
        let inside = self.enclosing.is_some_and(|e| {
            spheres
                .iter()
                .all(|c| (*c - e.centre).length_squared() < e.safe * e.safe)
        });
        if !inside {
            self.enclosing = Some(enclosing_tetrahedron(spheres));
        }
        let e = self.enclosing.expect("set above");
        self.points.extend(
            e.points
                .map(|(point, weight)| WeightedPoint { point, weight }),
        );
        for (c, r) in spheres.iter().zip(&posed.sphere_radii) {
            let weight = grown_weight(*r, self.skin);
            self.points.push(WeightedPoint { point: *c, weight });
        }
        let kept = self.triangulation.as_ref().map_or(0, |t| t.points().len());
        if !inside || kept == 0 || kept > n + 4 {
            self.rebuilds += 1;
            match &mut self.triangulation {
                Some(t) => t.rebuild(&self.points)?,
                None => {
                    let mut t = Regular::build(&self.points)?;
                    // With a skin, spheres stay put and then jump by half
                    // of it, further than any budget of a dense bed.
                    t.keep_budgets(self.skin == 0.0);
                    self.triangulation = Some(t);
                }
            }
            return Ok((true, true));
        }
        let t = self.triangulation.as_mut().expect("kept > 0");
        // Without a skin, budgets pay only while most spheres stay within
        // them (a settled bed). When fewer than half of those that moved
        // with one did (a flowing bed moves further each step than any
        // budget of a packing), the repairs test signs only, and try
        // budgets again at every 256th repair. The choice reads only what a
        // checkpoint keeps, so a resumed run makes the same ones.
        let budgets = self.skin == 0.0;
        if budgets && !t.keeps_budgets() && t.repair_counters().repairs.is_multiple_of(BUDGET_TRIAL)
        {
            t.keep_budgets(true);
        }
        let mut changed = t.move_to(&self.points[..kept])?;
        if budgets && t.keeps_budgets() {
            let (had, kept_within) = t.budget_use();
            if 2 * kept_within < had {
                t.keep_budgets(false);
            }
        }
        for p in &self.points[kept..] {
            let _ = t.add(*p)?;
            changed = true;
        }
        Ok((changed, true))
    }

    /// [`Self::follow`] with a skin, when the kept triangulation holds the
    /// spheres of the first particles and no other: only the particles with
    /// a sphere half a skin from where it is held, and the new ones, are
    /// placed. None when that does not apply (no triangulation yet,
    /// particles removed, or a placed sphere outside the enclosing
    /// tetrahedron's safe ball).
    fn follow_held(
        &mut self,
        posed: &Posed,
    ) -> Result<Option<(bool, bool)>, regular::TriangulationError> {
        let Some(t) = self.triangulation.as_mut() else {
            return Ok(None);
        };
        let (first, spheres) = (&posed.first, &posed.sphere_centres);
        let kept = t.points().len();
        // The particles whose spheres the triangulation holds.
        let held_particles = first.partition_point(|&f| (f as usize) + 4 < kept);
        if kept < 4 || held_particles == first.len() || first[held_particles] as usize + 4 != kept {
            return Ok(None);
        }
        let limit = 0.25 * self.skin * self.skin;
        let held = t.points();
        let gone = |k: usize| (spheres[k] - held[k + 4].point).length_squared() >= limit;
        let total = first.len() - 1;
        if held_particles == total
            && !(0..kept - 4)
                .into_par_iter()
                .with_min_len(MIN_LEN)
                .any(gone)
        {
            return Ok(Some((false, false)));
        }
        let e = self.enclosing.expect("a kept triangulation has one");
        self.points.clear();
        self.points.extend_from_slice(held);
        let mut placed = 0;
        self.moved.resize(total, false);
        for i in 0..total {
            let own = first[i] as usize..first[i + 1] as usize;
            if i < held_particles && !own.clone().any(gone) {
                continue;
            }
            placed += u64::from(i < held_particles);
            self.moved[i] = true;
            for k in own {
                if (spheres[k] - e.centre).length_squared() >= e.safe * e.safe {
                    return Ok(None);
                }
                let p = WeightedPoint {
                    point: spheres[k],
                    weight: grown_weight(posed.sphere_radii[k], self.skin),
                };
                match self.points.get_mut(k + 4) {
                    Some(q) => *q = p,
                    None => self.points.push(p),
                }
            }
        }
        self.placed += placed;
        let mut changed = t.move_to(&self.points[..kept])?;
        for p in &self.points[kept..] {
            let _ = t.add(*p)?;
            changed = true;
        }
        Ok(Some((changed, true)))
    }
}

impl TriangulationBroadPhase {
    /// The joined pairs with some two spheres, where they are held, less
    /// than a skin apart: each sphere is within half a skin of there. Only
    /// the pairs new since the last filter, or with a particle placed since,
    /// are tested: the others' spheres are held where they were.
    fn filter(&mut self, posed: &Posed, joined: &[(u32, u32)], pairs: &mut Vec<(u32, u32)>) {
        // A ball about each particle's first sphere holding all of them
        // turns most pairs away with one distance.
        let t = self.triangulation.as_ref().expect("followed");
        let (held, skin) = (t.points(), self.skin);
        let (first, radii) = (&posed.first, &posed.sphere_radii);
        let total = first.len() - 1;
        let own = |i: usize| first[i] as usize..first[i + 1] as usize;
        let all = !self.filtered || self.all_moved;
        self.moved.resize(total, true);
        let moved = &self.moved;
        let mut reach = std::mem::take(&mut self.reach);
        reach.resize(total, (DVec3::ZERO, 0.0));
        for (i, r) in reach.iter_mut().enumerate() {
            if all || moved[i] {
                let c = held[first[i] as usize + 4].point;
                let radius = own(i)
                    .map(|k| (held[k + 4].point - c).length() + radii[k])
                    .fold(0.0, f64::max);
                *r = (c, radius);
            }
        }
        let test = |i: usize, j: usize| {
            let ((ci, ri), (cj, rj)) = (reach[i], reach[j]);
            // Widened past the balls' rounding.
            let apart = (ri + rj + skin) * (1.0 + 1e-12);
            if (ci - cj).length_squared() >= apart * apart {
                return false;
            }
            if own(i).len() == 1 && own(j).len() == 1 {
                // Each ball is the sphere.
                return true;
            }
            // A sphere of i a skin past j's ball is a skin past each of its
            // spheres (widened as above): its own tests are skipped.
            own(i).any(|a| {
                let near = (radii[a] + rj + skin) * (1.0 + 1e-12);
                (held[a + 4].point - cj).length_squared() < near * near
                    && own(j).any(|b| {
                        let apart = radii[a] + radii[b] + skin;
                        (held[a + 4].point - held[b + 4].point).length_squared() < apart * apart
                    })
            })
        };
        // Sorted lists, walked in step with a run of the joined pairs from
        // where the run starts in them.
        let (was_joined, passed) = (&self.joined_before, &mut self.passed_before);
        std::mem::swap(passed, pairs);
        let passed = &*passed;
        let sift = |run: &[(u32, u32)], out: &mut Vec<(u32, u32)>| {
            let Some(&start) = run.first() else {
                return;
            };
            let mut at_joined = was_joined.partition_point(|&p| p < start);
            let mut at_passed = passed.partition_point(|&p| p < start);
            for &(i, j) in run {
                let (a, b) = (i as usize, j as usize);
                let kept = if all || moved[a] || moved[b] {
                    None
                } else {
                    while was_joined.get(at_joined).is_some_and(|&p| p < (i, j)) {
                        at_joined += 1;
                    }
                    (was_joined.get(at_joined) == Some(&(i, j))).then(|| {
                        while passed.get(at_passed).is_some_and(|&p| p < (i, j)) {
                            at_passed += 1;
                        }
                        passed.get(at_passed) == Some(&(i, j))
                    })
                };
                if kept.unwrap_or_else(|| test(a, b)) {
                    out.push((i, j));
                }
            }
        };
        pairs.clear();
        if rayon::current_num_threads() == 1 {
            sift(joined, pairs);
        } else {
            let runs: Vec<Vec<(u32, u32)>> = joined
                .par_chunks(FILTER_RUN)
                .map(|run| {
                    let mut out = Vec::with_capacity(run.len());
                    sift(run, &mut out);
                    out
                })
                .collect();
            pairs.reserve_exact(runs.iter().map(Vec::len).sum());
            for run in runs {
                pairs.extend_from_slice(&run);
            }
        }
        self.reach = reach;
        self.moved.fill(false);
        self.all_moved = false;
        self.joined_before.clear();
        self.joined_before.extend_from_slice(joined);
    }

    /// Bring `joined` to the particle pairs the triangulation's edges join,
    /// from the repair's edge changes when it can; whether it may have
    /// changed.
    fn join(&mut self, posed: &Posed, changed: bool, joined: &mut Vec<(u32, u32)>) -> bool {
        if self.synced && !changed {
            return false;
        }
        if self.synced && self.apply_changes(posed, joined) {
            return true;
        }
        // Changed beyond flips, or the list is not ours (after a failure or
        // a restore): read the edges afresh.
        self.synced = true;
        joined.clear();
        let t = self.triangulation.as_ref().expect("followed");
        let owner = &posed.sphere_owner;
        let mut edges = 0u64;
        // Edges come in increasing smaller end a, and covering spheres are
        // numbered particle by particle, so the owner of b is never below
        // a's: each particle's partners are gathered, sorted and appended,
        // and the whole list comes out sorted. Ids 0..4 are the enclosing
        // points: their edges are no pairs.
        let mut current = u32::MAX;
        let mut partners: Vec<u32> = Vec::new();
        let flush = |i: u32, partners: &mut Vec<u32>, joined: &mut Vec<(u32, u32)>| {
            partners.sort_unstable();
            partners.dedup();
            joined.extend(partners.drain(..).map(|j| (i, j)));
        };
        t.for_each_edge(|a, b| {
            if a < 4 {
                return;
            }
            edges += 1;
            let (i, j) = (owner[a as usize - 4], owner[b as usize - 4]);
            if i != current {
                flush(current, &mut partners, joined);
                current = i;
            }
            if j != i {
                partners.push(j);
            }
        });
        flush(current, &mut partners, joined);
        self.edges = edges;
        true
    }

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
        let (changed, placed) = match self.follow(posed) {
            Ok(moved) => moved,
            Err(e) => {
                // A non-finite sphere: every pair this step. The
                // triangulation stays as it was (a failed build leaves it
                // empty) and is followed again next step.
                self.failed = Some(e.to_string());
                self.synced = false;
                self.filtered = false;
                self.edges = 0;
                pairs.clear();
                let n = centres.len() as u32;
                pairs.extend((0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))));
                return;
            }
        };
        self.failed = None;
        if self.skin == 0.0 {
            self.join(posed, changed, pairs);
            if !changed {
                self.reuses += 1;
            }
            return;
        }
        let mut joined = std::mem::take(&mut self.joined);
        let rejoined = self.join(posed, changed, &mut joined);
        if rejoined || placed || !self.filtered {
            self.filter(posed, &joined, pairs);
            self.filtered = true;
        } else {
            self.reuses += 1;
        }
        self.joined = joined;
    }

    /// The skin, counters, the enclosing tetrahedron and the triangulation
    /// itself (which holds where each sphere was placed), so that a resumed
    /// run repairs as this one would (the pairs would be the same from a
    /// build, the counters would not).
    fn save_state(&self) -> Vec<u8> {
        encode_state(&(
            self.skin,
            (self.rebuilds, self.reuses, self.placed),
            self.edges,
            self.spheres,
            self.enclosing,
            &self.triangulation,
            self.earlier,
        ))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), String> {
        let skin: f64;
        (
            skin,
            (self.rebuilds, self.reuses, self.placed),
            self.edges,
            self.spheres,
            self.enclosing,
            self.triangulation,
            self.earlier,
        ) = decode_state("triangulation", state)?;
        if skin != self.skin {
            return Err(format!(
                "triangulation broad-phase state has skin {skin} m, the scene {} m",
                self.skin
            ));
        }
        if let Some(t) = &self.triangulation {
            t.check_structure()
                .map_err(|e| format!("triangulation broad-phase state: {e}"))?;
        }
        // The caller's pair list is not known to be this one's: read it
        // afresh at the next step.
        self.synced = false;
        self.filtered = false;
        Ok(())
    }

    fn counters(&self) -> BroadPhaseCounters {
        let r = self.repair_counters();
        let e = &self.earlier;
        BroadPhaseCounters {
            rebuilds: self.rebuilds + r.rebuilds + e.rebuilds,
            reuses: self.reuses,
            edges: self.edges,
            facets_tested: r.facets_tested + e.facets_tested,
            flips: r.flips() + e.flips,
            filter_failures: r.filter_failures + e.filter_failures,
            placed: self.placed,
        }
    }

    /// The triangulation goes with its points' numbering: the next update
    /// builds one of the particles left (a rebuild, counted).
    fn forget(&mut self) {
        let r = self.repair_counters();
        self.earlier.rebuilds += r.rebuilds;
        self.earlier.facets_tested += r.facets_tested;
        self.earlier.flips += r.flips();
        self.earlier.filter_failures += r.filter_failures;
        let kept = TriangulationBroadPhase {
            skin: self.skin,
            rebuilds: self.rebuilds,
            reuses: self.reuses,
            placed: self.placed,
            earlier: self.earlier,
            ..TriangulationBroadPhase::default()
        };
        *self = kept;
    }
}
