//! Changes to the point set of a [`Regular`] triangulation without building
//! it again: moving points (kinetic repair by flips), adding points and
//! removing them.
//!
//! Which points count as moved: each point has a budget, how far it may go
//! from its reference position with every certificate it takes part in
//! (orientation of its tetrahedra, regularity of its facets, a hidden
//! point's redundancy) proven to hold — the predicates' slack
//! (`orient_slack`, `power_slack`) at the positions it was proven at, less
//! how far the point had already gone from its reference then. Only points past their budget (or with a new
//! weight) are re-based and treated as moved; when none is, the step costs
//! no predicate. Facets are re-certified as they are tested.
//!
//! Repair after motion (Edelsbrunner & Shah's flips, run as Lawson's
//! algorithm): every tetrahedron with a moved vertex must still be
//! positively oriented and the hull still convex, or the combinatorics no
//! longer describe a triangulation: the motion is halved, and past sixteen
//! halvings a few moved points whose neighbours stayed put are taken out
//! and inserted again where they go; otherwise it is built again (a
//! counted fallback). Then each facet with a
//! moved point among its five (its tetrahedra's vertices) is tested for
//! local regularity, and a failing one
//! is flipped by the move its five points allow: 2-3 when the segment
//! between the two opposite vertices crosses the facet, 3-2 when it passes
//! beyond an edge of degree three, 4-1 when beyond a vertex of degree four
//! (that vertex is hidden now). Each flip lowers the lifted surface, so the
//! flips end; a facet that no move fits yet waits until the others are done
//! and is tried again, and if some still fail the triangulation is built
//! again. Finally hidden points whose certificate may have lapsed (all of
//! them after any flip) are located and, if the moved triangulation
//! conflicts with them, inserted again (the 1-4 flip and its larger
//! cavities). The result is the unique regular triangulation of the
//! moved points under the predicates' symbolic perturbation — the one a
//! build gives.

use super::{Filter, INFINITE, NONE, Regular, TriangulationError};
use crate::triangulation::predicates::{
    WeightedPoint, filter_failures, orient_slack, orient3d, power_bound, power_conflict_within,
    power_slack, power_test_certified, power_test_within,
};
use glam::DVec3;

/// Counters of the changes since the triangulation was made (builds from
/// scratch after it are counted here too, not restarted).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RepairCounters {
    /// Repairs after motion ([`Regular::move_to`]).
    pub repairs: u64,
    /// Of those, repairs that no point's certificate sent to a test: every
    /// point stayed within its budget, so the triangulation stood as it
    /// was without a predicate call.
    pub certified: u64,
    /// Points whose motion left their budget (each then had its facets
    /// tested and its budget renewed).
    pub violations: u64,
    /// Local regularity tests of facets.
    pub facets_tested: u64,
    /// 2-3 flips.
    pub flips_23: u64,
    /// 3-2 flips.
    pub flips_32: u64,
    /// 4-1 flips (a vertex became hidden).
    pub flips_41: u64,
    /// Motions halved because a tetrahedron turned over on the way.
    pub halvings: u64,
    /// Hidden points that became vertices again.
    pub reinserted: u64,
    /// Builds from scratch a repair or a removal fell back to.
    pub rebuilds: u64,
    /// Of those, repairs that found a tetrahedron turned over even after
    /// the motion was halved sixteen times.
    pub inverted: u64,
    /// Of those, repairs left with facets no flip fits.
    pub stuck: u64,
    /// Repairs that moved points by taking them out and inserting them
    /// again, when a tetrahedron turned over even after the motion was
    /// halved sixteen times and the other points stayed put.
    pub relocated: u64,
    /// Predicate calls the floating-point filter could not decide, during
    /// repairs, additions and removals.
    pub filter_failures: u64,
}

impl RepairCounters {
    /// All flips.
    pub fn flips(&self) -> u64 {
        self.flips_23 + self.flips_32 + self.flips_41
    }
}

/// Why a repair gave way to a build from scratch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Broken {
    /// A tetrahedron turned over (or flat): no longer a triangulation.
    Inverted,
    /// A hull facet sees a point: the hull is no longer convex.
    Hull,
    /// Facets fail that no flip fits.
    Stuck,
}

/// For face f of a positively oriented tetrahedron, its other three
/// positions in an order (a, b, c) with orient3d(a, b, c, v[f]) > 0.
const FACE: [[usize; 3]; 4] = [[1, 3, 2], [0, 2, 3], [0, 3, 1], [0, 1, 2]];

/// What a facet test found.
enum Facet {
    Regular,
    Flipped,
    /// Not regular, and no flip fits its five points now.
    Stuck,
}

/// The three vertices of face f, sorted: the key that matches a face
/// between tetrahedra.
fn face_key(v: &[u32; 4], f: usize) -> [u32; 3] {
    let mut k = [0u32; 3];
    let mut j = 0;
    for (x, &id) in v.iter().enumerate() {
        if x != f {
            k[j] = id;
            j += 1;
        }
    }
    k.sort_unstable();
    k
}

impl Regular {
    /// The edges the last [`Regular::move_to`] added (true) and removed
    /// (false), in order, as (smaller, larger) ids; None when it made a
    /// change it does not log (an insertion or a build from scratch), after
    /// which the edges must be read afresh.
    pub fn edge_changes(&self) -> Option<&[(u32, u32, bool)]> {
        self.logged.then_some(&self.edge_log[..])
    }

    fn log_edge(&mut self, a: u32, b: u32, added: bool) {
        self.edge_log.push((a.min(b), a.max(b), added));
    }

    /// Whether vertices a and b are joined by an edge (a walk over a's
    /// star).
    pub fn has_edge(&self, a: u32, b: u32) -> bool {
        let start = self.incident[a as usize];
        if self.hidden[a as usize] || self.removed[a as usize] || start == NONE {
            return false;
        }
        let mut seen = vec![start];
        let mut head = 0;
        while head < seen.len() {
            let t = &self.tets[seen[head] as usize];
            head += 1;
            if t.v.contains(&b) {
                return true;
            }
            for f in 0..4 {
                if t.v[f] != a && !seen.contains(&t.n[f]) {
                    seen.push(t.n[f]);
                }
            }
        }
        false
    }

    /// Counters of the changes made to this triangulation.
    pub fn repair_counters(&self) -> RepairCounters {
        self.repairs
    }

    /// Whether to keep budgets (the default) or leave them all at 0. A
    /// caller whose points stay put and then jump, each further than any
    /// budget of a dense set, gains nothing from them: a point that moved
    /// is re-tested anyway, one that did not never is. Without budgets the
    /// repair decides its predicates' signs only, at a fraction of the
    /// cost of their slack.
    pub fn keep_budgets(&mut self, keep: bool) {
        self.no_budgets = !keep;
        if !keep {
            self.budget.iter_mut().for_each(|b| *b = 0.0);
        }
    }

    /// Whether budgets are kept (see [`Regular::keep_budgets`]).
    pub fn keeps_budgets(&self) -> bool {
        !self.no_budgets
    }

    /// Of the points the last [`Regular::move_to`] found moved with a
    /// budget (their weight kept), how many, and how many stayed within
    /// it: whether budgets paid for their slack there. A point's facets
    /// cost several times as much to certify as to test, so budgets pay
    /// only while most points stay within them.
    pub fn budget_use(&self) -> (u64, u64) {
        self.budget_use
    }

    /// [`orient_slack`] of a tetrahedron, or 0 without budgets.
    fn orient_budget(&self, p: [DVec3; 4]) -> f64 {
        if self.no_budgets {
            0.0
        } else {
            orient_slack(p[0], p[1], p[2], p[3])
        }
    }

    /// Move every point to `points` (same ids; weights may change too) and
    /// restore regularity by flips, or by a build from scratch when the
    /// motion turned a tetrahedron over, broke the hull's convexity or left
    /// facets no flip fits (each counted). Returns whether the
    /// triangulation changed (any flip, insertion or build): when it did
    /// not, its edges are the ones before.
    pub fn move_to(&mut self, points: &[WeightedPoint]) -> Result<bool, TriangulationError> {
        assert_eq!(
            points.len(),
            self.points.len(),
            "move_to keeps the point ids"
        );
        if let Some(i) = points
            .iter()
            .position(|p| !(p.point.is_finite() && p.weight.is_finite()))
        {
            return Err(TriangulationError::NonFinite(i));
        }
        let failures = filter_failures();
        self.repairs.repairs += 1;
        self.budget_use = (0, 0);
        self.edge_log.clear();
        self.logged = true;
        if !self.alive.contains(&true) {
            self.points.copy_from_slice(points);
            self.triangulate()?;
            return Ok(true);
        }
        let violators = self.violators(points);
        if !violators.contains(&true) {
            self.points.copy_from_slice(points);
            self.repairs.certified += 1;
            return Ok(false);
        }
        let old = self.points.clone();
        let changed = match self.advance(&old, points, &violators, 0) {
            Ok(changed) => changed,
            Err(why) => {
                self.repairs.rebuilds += 1;
                match why {
                    Broken::Inverted => self.repairs.inverted += 1,
                    Broken::Stuck => self.repairs.stuck += 1,
                    Broken::Hull => {}
                }
                self.points.copy_from_slice(points);
                self.triangulate()?;
                true
            }
        };
        self.repairs.filter_failures += filter_failures() - failures;
        Ok(changed)
    }

    /// Repair from `old` to `new`. A tetrahedron that turns over on the way
    /// went flat between them, past an event the flips would have met had
    /// the motion been followed closer: the motion is halved and each half
    /// repaired in turn, down to 2⁻¹⁶ of it.
    fn advance(
        &mut self,
        old: &[WeightedPoint],
        new: &[WeightedPoint],
        moved: &[bool],
        depth: u32,
    ) -> Result<bool, Broken> {
        self.points.copy_from_slice(new);
        match self.repair(moved) {
            Err(Broken::Inverted) if depth < 16 => {
                self.repairs.halvings += 1;
                let mid: Vec<WeightedPoint> = old
                    .iter()
                    .zip(new)
                    .map(|(a, b)| WeightedPoint {
                        point: a.point.lerp(b.point, 0.5),
                        weight: 0.5 * (a.weight + b.weight),
                    })
                    .collect();
                let first = self.advance(old, &mid, moved, depth + 1)?;
                Ok(self.advance(&mid, new, moved, depth + 1)? || first)
            }
            // A few points moved (at most 32, or a sixteenth), the others
            // stayed put (a skin's placements): move them one by one.
            Err(Broken::Inverted)
                if moved.iter().filter(|&&m| m).count() <= 32.max(new.len() / 16)
                    && (0..new.len()).all(|i| moved[i] || old[i] == new[i]) =>
            {
                self.relocate(old, new, moved)
            }
            done => done,
        }
    }

    /// Move the points that moved from `old` to `new`, all others staying
    /// put, by taking each out and inserting it again where it goes: the
    /// last resort of a repair that turned a tetrahedron over however
    /// finely its motion was cut (a sliver thinner than 2⁻¹⁶ of it), which
    /// no tetrahedron can turn over in. The combinatorics hold for `old`.
    /// Inverted (nothing counted) when a removal had to build afresh.
    fn relocate(
        &mut self,
        old: &[WeightedPoint],
        new: &[WeightedPoint],
        moved: &[bool],
    ) -> Result<bool, Broken> {
        self.repairs.relocated += 1;
        self.points.copy_from_slice(old);
        for i in (0..new.len()).filter(|&i| moved[i] && old[i] != new[i]) {
            // A vertex of i's star, whose own star outlives the removal.
            let t = self.incident[i];
            let near = if t == NONE {
                None
            } else {
                self.tets[t as usize]
                    .v
                    .into_iter()
                    .find(|&x| x != i as u32 && x != INFINITE)
            };
            // The caller counts the filter's failures and any build.
            let (builds, failures) = (self.repairs.rebuilds, self.repairs.filter_failures);
            let removed = self.remove(i as u32);
            self.repairs.filter_failures = failures;
            if removed.is_err() || self.repairs.rebuilds > builds {
                self.repairs.rebuilds = builds;
                self.removed[i] = false;
                return Err(Broken::Inverted);
            }
            self.points[i] = new[i];
            self.reference[i] = new[i].point;
            self.budget[i] = 0.0;
            self.removed[i] = false;
            self.hidden[i] = false;
            self.incident[i] = NONE;
            let hint = near.map_or(0, |x| self.incident[x as usize]);
            let _ = self.insert(i as u32, hint);
        }
        Ok(true)
    }

    /// The points whose motion to `new` leaves their budget (or whose
    /// weight changed): each is re-based at its new position with an
    /// unbounded budget, which the tests of its facets then bound. A point
    /// that has not moved since the last call is never one, whatever its
    /// budget: at the last call it was within its budget where it is, or
    /// re-based and its certificates proven there (or built or inserted
    /// there), and a certificate it shares with points that moved since
    /// holds unless one of those left its budget and is re-tested.
    fn violators(&mut self, new: &[WeightedPoint]) -> Vec<bool> {
        let mut out = vec![false; new.len()];
        let (mut had, mut kept) = (0, 0);
        for (i, p) in new.iter().enumerate() {
            if self.removed[i] || *p == self.points[i] {
                continue;
            }
            let b = self.budget[i];
            let reweighted = p.weight != self.points[i].weight;
            let within = b > 0.0 && (p.point - self.reference[i]).length_squared() < b * b;
            if b > 0.0 && !reweighted {
                had += 1;
                kept += u64::from(within);
            }
            if reweighted || !within {
                out[i] = true;
                self.reference[i] = p.point;
                self.budget[i] = if self.no_budgets { 0.0 } else { f64::INFINITY };
                self.repairs.violations += 1;
            }
        }
        self.budget_use = (had, kept);
        out
    }

    /// How far each point is from its reference, for [`Regular::tighten`]
    /// (nothing without budgets).
    fn measure_use(&mut self) {
        if self.no_budgets {
            return;
        }
        let mut used = std::mem::take(&mut self.used);
        used.clear();
        used.extend(
            self.points
                .iter()
                .zip(&self.reference)
                .map(|(p, r)| (p.point - *r).length()),
        );
        self.used = used;
    }

    /// Bound the budgets of points `ids` by a certificate proven at the
    /// present positions with `slack`: each may go on while it stays within
    /// `slack` of where it is now.
    fn tighten(&mut self, ids: &[u32], slack: f64) {
        if self.no_budgets {
            return;
        }
        for &x in ids {
            if x != INFINITE {
                let i = x as usize;
                let used = self.used[i];
                self.budget[i] = self.budget[i].min(slack - used);
            }
        }
    }

    /// Restore regularity after the points `moved` moved to where they
    /// are, with the static first filter of the power tests (the points do
    /// not move while it runs).
    fn repair(&mut self, moved: &[bool]) -> Result<bool, Broken> {
        self.filter = Filter(power_bound(&self.points));
        let repaired = self.flip_to_regular(moved);
        self.filter = Filter::default();
        repaired
    }

    /// [`Regular::repair`] under its filter.
    fn flip_to_regular(&mut self, moved: &[bool]) -> Result<bool, Broken> {
        self.measure_use();
        let moves = |v: &[u32; 4]| v.iter().any(|&x| x != INFINITE && moved[x as usize]);
        // The tetrahedra with a moved vertex (marked with a fresh stamp):
        // each must still be positive, and its facets are the ones to test
        // (a facet whose five points include a moved one has it in one of
        // its two tetrahedra).
        self.stamp += 1;
        let stamp = self.stamp;
        let mut touched = std::mem::take(&mut self.touched);
        touched.clear();
        let count = moved.iter().filter(|&&m| m).count();
        if count * 32 < self.tets.len() {
            // Few moved: walk their stars (`seen` marks each walk's
            // tetrahedra with its point, plus one).
            let mut seen = vec![0u32; self.tets.len()];
            let mut stack = Vec::new();
            for (i, _) in moved.iter().enumerate().filter(|(_, m)| **m) {
                let start = self.incident[i];
                if self.hidden[i] || self.removed[i] || start == NONE {
                    continue;
                }
                let walk = i as u32 + 1;
                seen[start as usize] = walk;
                stack.push(start);
                while let Some(k) = stack.pop() {
                    if self.mark[k as usize] != stamp {
                        self.mark[k as usize] = stamp;
                        touched.push(k);
                    }
                    let t = &self.tets[k as usize];
                    for f in 0..4 {
                        // Across the face opposite v[f]: holds i unless v[f] is i.
                        let m = t.n[f];
                        if t.v[f] != i as u32 && seen[m as usize] != walk {
                            seen[m as usize] = walk;
                            stack.push(m);
                        }
                    }
                }
            }
        } else {
            for k in 0..self.tets.len() {
                if self.alive[k] && moves(&self.tets[k].v) {
                    self.mark[k] = stamp;
                    touched.push(k as u32);
                }
            }
        }
        for &k in &touched {
            let t = self.tets[k as usize];
            if !t.is_infinite() {
                let p = t.v.map(|x| self.points[x as usize].point);
                if orient3d(p[0], p[1], p[2], p[3]) <= 0 {
                    self.touched = touched;
                    return Err(Broken::Inverted);
                }
                self.tighten(&t.v, self.orient_budget(p));
            }
        }
        let mut stack = Vec::with_capacity(4 * touched.len());
        for &k in &touched {
            let t = &self.tets[k as usize];
            for f in 0..4 {
                let m = t.n[f];
                if k < m || self.mark[m as usize] != stamp {
                    stack.push((k, f));
                }
            }
        }
        self.touched = touched;
        let mut changed = false;
        let mut stuck = Vec::new();
        loop {
            while let Some(facet) = stack.pop() {
                self.visit(facet, &mut stack, &mut changed, &mut stuck)?;
            }
            if stuck.is_empty() {
                break;
            }
            // Try the waiting facets again now that the others are done:
            // any flip among them may unlock the rest.
            let before = self.repairs.flips();
            let mut still = Vec::new();
            for facet in stuck.drain(..) {
                self.visit(facet, &mut stack, &mut changed, &mut still)?;
            }
            if self.repairs.flips() == before && stack.is_empty() {
                if still.is_empty() {
                    break;
                }
                return Err(Broken::Stuck);
            }
            stuck = still;
        }
        changed |= self.reinsert_hidden(Some(moved), changed);
        Ok(changed)
    }

    /// Test a facet (tetrahedron, face) if its tetrahedron still lives:
    /// `changed` when it flipped, onto `waiting` when no flip fits yet.
    #[inline(always)]
    fn visit(
        &mut self,
        (k, f): (u32, usize),
        stack: &mut Vec<(u32, usize)>,
        changed: &mut bool,
        waiting: &mut Vec<(u32, usize)>,
    ) -> Result<(), Broken> {
        if self.alive[k as usize] {
            match self.facet(k, f, stack)? {
                Facet::Regular => {}
                Facet::Flipped => *changed = true,
                Facet::Stuck => waiting.push((k, f)),
            }
        }
        Ok(())
    }

    /// Test face f of tetrahedron k and flip it if it is not regular and a
    /// flip fits; the faces of new tetrahedra go on `stack`. Inlined: most
    /// facets are regular, and their test alone stays in the repair's loop
    /// (hull facets and flips are calls).
    #[inline(always)]
    fn facet(&mut self, k: u32, f: usize, stack: &mut Vec<(u32, usize)>) -> Result<Facet, Broken> {
        let t1 = self.tets[k as usize];
        let m = t1.n[f];
        let t2 = self.tets[m as usize];
        let g =
            t2.n.iter()
                .position(|&x| x == k)
                .expect("neighbours are mutual");
        let (d, e) = (t1.v[f], t2.v[g]);
        match (t1.is_infinite(), t2.is_infinite()) {
            (false, false) => {}
            (true, true) => return self.hull_edge(t1, t2, d, e),
            // A hull facet: regular by definition.
            _ => return Ok(Facet::Regular),
        }
        self.repairs.facets_tested += 1;
        let v = t1.v;
        // Without budgets, the static filter on the points themselves first,
        // as a build's conflict tests: the ranks' copies only near a tie.
        let pts = &self.points;
        let settled = if self.no_budgets {
            power_conflict_within(
                [
                    &pts[v[0] as usize],
                    &pts[v[1] as usize],
                    &pts[v[2] as usize],
                    &pts[v[3] as usize],
                ],
                &pts[e as usize],
                self.filter.0,
            )
        } else {
            None
        };
        let (sign, slack) = if let Some(conflict) = settled {
            (if conflict { 1 } else { -1 }, 0.0)
        } else {
            // Written out, not mapped: an array's map moves its result with
            // a call to memcpy, a tenth of a flowing bed's repair.
            let p = [
                self.weighted(v[0]),
                self.weighted(v[1]),
                self.weighted(v[2]),
                self.weighted(v[3]),
            ];
            let q = self.weighted(e);
            if self.no_budgets {
                (power_test_within(&p, &q, self.filter.0), 0.0)
            } else {
                power_test_certified(p, q)
            }
        };
        if sign < 0 {
            self.tighten(&t1.v, slack);
            self.tighten(&[e], slack);
            return Ok(Facet::Regular);
        }
        self.flip(k, f, m, stack)
    }

    /// Two hull facets meeting at an edge, of infinite tetrahedra `t1` and
    /// `t2` whose far vertices are `d` and `e`: convex if neither sees the
    /// other's far vertex. Flat or reflex: rebuild (hull flips are not done
    /// here).
    #[inline(never)]
    fn hull_edge(
        &mut self,
        t1: super::Tet,
        t2: super::Tet,
        d: u32,
        e: u32,
    ) -> Result<Facet, Broken> {
        for (t, x) in [(t1, e), (t2, d)] {
            let ids = t.v.map(|y| if y == INFINITE { x } else { y });
            let w = ids.map(|y| self.points[y as usize].point);
            if orient3d(w[0], w[1], w[2], w[3]) >= 0 {
                return Err(Broken::Hull);
            }
            self.tighten(&ids, self.orient_budget(w));
        }
        Ok(Facet::Regular)
    }

    /// Flip face f of finite tetrahedron k, which is not regular with its
    /// neighbour m across it, if a flip fits (see [`Regular::facet`]).
    #[inline(never)]
    fn flip(
        &mut self,
        k: u32,
        f: usize,
        m: u32,
        stack: &mut Vec<(u32, usize)>,
    ) -> Result<Facet, Broken> {
        let (t1, t2) = (self.tets[k as usize], self.tets[m as usize]);
        let g =
            t2.n.iter()
                .position(|&x| x == k)
                .expect("neighbours are mutual");
        let (d, e) = (t1.v[f], t2.v[g]);
        let [a, b, c] = FACE[f].map(|x| t1.v[x]);
        let p = |x: u32| self.points[x as usize].point;
        let (pd, pe) = (p(d), p(e));
        // The tetrahedra a 2-3 flip would make, and their orientations:
        // negative ones mark the facet edges the segment de passes beyond.
        let around = [[a, b, e, d], [b, c, e, d], [c, a, e, d]];
        let o = around.map(|w| orient3d(p(w[0]), p(w[1]), pe, pd));
        if o.contains(&0) {
            // Four of the five points coplanar: a 4-4 or 2-2 flip, not done.
            return Ok(Facet::Stuck);
        }
        let negative = o.iter().filter(|&&s| s < 0).count();
        let pos = |t: &super::Tet, x: u32| t.v.iter().position(|&y| y == x).expect("a vertex");
        let made = match negative {
            0 => {
                self.repairs.flips_23 += 1;
                self.log_edge(d, e, true);
                self.replace(&[k, m], &around)
            }
            1 => {
                // Reflex edge xy (z the facet's third vertex): a 3-2 flip if
                // the edge has degree three.
                let r = o.iter().position(|&s| s < 0).expect("one negative");
                let z = [c, a, b][r];
                let t3 = t1.n[pos(&t1, z)];
                if t3 != t2.n[pos(&t2, z)] {
                    return Ok(Facet::Stuck);
                }
                self.repairs.flips_32 += 1;
                let [x, y] = [[a, b], [b, c], [c, a]][r];
                self.log_edge(x, y, false);
                let keep = [around[(r + 1) % 3], around[(r + 2) % 3]];
                self.replace(&[k, m, t3], &keep)
            }
            _ => {
                // Beyond the vertex z of both negative edges: z lies inside
                // the tetrahedron of the positive one; a 4-1 flip if z has
                // degree four.
                let r = o.iter().position(|&s| s > 0).expect("one positive");
                let z = [c, a, b][r];
                let [x, y] = [[a, b], [b, c], [c, a]][r];
                let (tx, ty) = (t1.n[pos(&t1, x)], t1.n[pos(&t1, y)]);
                if tx != t2.n[pos(&t2, x)] || ty != t2.n[pos(&t2, y)] {
                    return Ok(Facet::Stuck);
                }
                self.repairs.flips_41 += 1;
                for w in [x, y, d, e] {
                    self.log_edge(z, w, false);
                }
                let made = self.replace(&[k, m, tx, ty], &[around[r]]);
                self.hidden[z as usize] = true;
                self.incident[z as usize] = made[0];
                made
            }
        };
        for &t in &made {
            if t != NONE {
                stack.extend((0..4).map(|f| (t, f)));
                let v = self.tets[t as usize].v;
                let q = v.map(|x| self.points[x as usize].point);
                self.tighten(&v, self.orient_budget(q));
            }
        }
        Ok(Facet::Flipped)
    }

    /// Replace tetrahedra `old` by tetrahedra with vertices `new` filling
    /// the same region: faces between new ones are glued to each other, the
    /// rest to the old region's outer neighbours. Returns the first three
    /// new tetrahedra (NONE past the end).
    fn replace(&mut self, old: &[u32], new: &[[u32; 4]]) -> [u32; 3] {
        let mut outer = std::mem::take(&mut self.outer);
        outer.clear();
        for &o in old {
            let t = self.tets[o as usize];
            for f in 0..4 {
                let nb = t.n[f];
                if old.contains(&nb) {
                    continue;
                }
                let back = self.tets[nb as usize]
                    .n
                    .iter()
                    .position(|&x| x == o)
                    .expect("neighbours are mutual");
                outer.push((face_key(&t.v, f), nb, back));
            }
        }
        for &o in old {
            self.alive[o as usize] = false;
            self.free.push(o);
        }
        let mut made = std::mem::take(&mut self.made);
        made.clear();
        for v in new {
            let t = self.new_tet(*v);
            made.push(t);
        }
        for (j, v) in new.iter().enumerate() {
            let t = made[j];
            for f in 0..4 {
                if self.tets[t as usize].n[f] != NONE {
                    continue;
                }
                let key = face_key(v, f);
                if let Some(&(_, nb, back)) = outer.iter().find(|o| o.0 == key) {
                    self.tets[t as usize].n[f] = nb;
                    self.tets[nb as usize].n[back] = t;
                    continue;
                }
                let (j2, f2) = new
                    .iter()
                    .enumerate()
                    .skip(j + 1)
                    .find_map(|(j2, w)| {
                        (0..4).find(|&f2| face_key(w, f2) == key).map(|f2| (j2, f2))
                    })
                    .expect("the new tetrahedra fill the region");
                self.tets[t as usize].n[f] = made[j2];
                self.tets[made[j2] as usize].n[f2] = t;
            }
            for &x in v {
                if x != INFINITE {
                    self.incident[x as usize] = t;
                }
            }
        }
        let first = [0, 1, 2].map(|j| made.get(j).copied().unwrap_or(NONE));
        self.outer = outer;
        self.made = made;
        first
    }

    /// Locate hidden points and insert again those the triangulation now
    /// conflicts with; the others are certified in the tetrahedron holding
    /// them. All of them when `all` (or `moved` is None), else those whose
    /// certificate may have lapsed: moved, or held by a tetrahedron that
    /// died or has a moved vertex. Returns whether any was inserted.
    fn reinsert_hidden(&mut self, moved: Option<&[bool]>, all: bool) -> bool {
        let mut any = false;
        let mut last = 0u32;
        for i in 0..self.points.len() {
            if !self.hidden[i] || self.removed[i] {
                continue;
            }
            let near = self.incident[i];
            if let Some(moved) = moved.filter(|_| !all) {
                let held = (near as usize) < self.tets.len()
                    && self.alive[near as usize]
                    && !self.tets[near as usize]
                        .v
                        .iter()
                        .any(|&x| x == INFINITE || moved[x as usize]);
                if held && !moved[i] {
                    continue;
                }
            }
            let start = if (near as usize) < self.tets.len() && self.alive[near as usize] {
                near
            } else {
                last
            };
            let t = self.locate(self.points[i].point, start);
            if self.conflicts(t, i as u32) {
                self.hidden[i] = false;
                self.incident[i] = NONE;
                self.repairs.reinserted += 1;
                last = self.insert(i as u32, t);
                any = true;
            } else {
                self.incident[i] = t;
                last = t;
                self.certify_hidden(i as u32, t);
            }
        }
        any
    }

    /// Bound the budgets of hidden point `i` and the corners of the
    /// tetrahedron `t` holding it by how far they may move with `i` still
    /// inside `t` and still redundant there.
    fn certify_hidden(&mut self, i: u32, t: u32) {
        let tet = self.tets[t as usize];
        let mut ids = [i; 5];
        ids[..4].copy_from_slice(&tet.v);
        if tet.is_infinite() || self.no_budgets {
            // On the plane of a hull facet (or keeping no budgets): test
            // again next time.
            self.tighten(&ids, 0.0);
            return;
        }
        let corners = tet.v.map(|x| self.points[x as usize]);
        let p = self.points[i as usize];
        let mut slack = power_slack(corners, p);
        for f in 0..4 {
            let mut w = corners.map(|c| c.point);
            w[f] = p.point;
            slack = slack.min(orient_slack(w[0], w[1], w[2], w[3]));
        }
        self.tighten(&ids, slack);
    }

    /// Add a point (a new id, the next one) and insert it. Returns its id.
    pub fn add(&mut self, p: WeightedPoint) -> Result<u32, TriangulationError> {
        let i = self.points.len() as u32;
        if !(p.point.is_finite() && p.weight.is_finite()) {
            return Err(TriangulationError::NonFinite(i as usize));
        }
        let failures = filter_failures();
        self.points.push(p);
        self.reference.push(p.point);
        self.budget.push(0.0);
        self.incident.push(NONE);
        self.hidden.push(false);
        self.removed.push(false);
        if !self.alive.contains(&true) {
            // Nothing triangulated yet (too few points, or all flat).
            return self.triangulate().map(|()| i);
        }
        let near = (0..i as usize)
            .rev()
            .map(|x| self.incident[x])
            .find(|&t| t != NONE && self.alive[t as usize])
            .unwrap_or(0);
        let _ = self.insert(i, near);
        self.repairs.filter_failures += filter_failures() - failures;
        Ok(i)
    }

    /// Take point `i` out: a hidden point just leaves; a vertex's star is
    /// filled with the regular triangulation of its link (the tetrahedra of
    /// that triangulation inside the star), then hidden points the removal
    /// uncovers are inserted. A hull vertex, or a link whose triangulation
    /// does not match the star's boundary, falls back to a counted build.
    pub fn remove(&mut self, i: u32) -> Result<(), TriangulationError> {
        let iu = i as usize;
        if self.removed[iu] {
            return Ok(());
        }
        let failures = filter_failures();
        self.removed[iu] = true;
        if self.hidden[iu] {
            self.hidden[iu] = false;
            self.incident[iu] = NONE;
            return Ok(());
        }
        let result = match self.fill_star(i) {
            Some(()) => {
                self.measure_use();
                let _ = self.reinsert_hidden(None, true);
                Ok(())
            }
            None => {
                self.repairs.rebuilds += 1;
                self.triangulate()
            }
        };
        self.repairs.filter_failures += filter_failures() - failures;
        result
    }

    /// Replace the star of vertex `i` by the regular triangulation of its
    /// link restricted to the star; None (nothing changed) when it cannot.
    fn fill_star(&mut self, i: u32) -> Option<()> {
        // The star, by a walk over tetrahedra holding i.
        let mut star = vec![self.incident[i as usize]];
        let mut head = 0;
        while head < star.len() {
            let t = self.tets[star[head] as usize];
            head += 1;
            if t.is_infinite() {
                return None;
            }
            for f in 0..4 {
                if t.v[f] != i && !star.contains(&t.n[f]) {
                    star.push(t.n[f]);
                }
            }
        }
        let mut link: Vec<u32> = star
            .iter()
            .flat_map(|&t| self.tets[t as usize].v)
            .filter(|&x| x != i)
            .collect();
        link.sort_unstable();
        link.dedup();
        // Local ids in the order of the global ones: the same ranks, so the
        // same symbolic perturbation.
        let local = Regular::build(
            &link
                .iter()
                .map(|&x| self.points[x as usize])
                .collect::<Vec<_>>(),
        )
        .ok()?;
        let global = |x: u32| {
            if x == INFINITE {
                INFINITE
            } else {
                link[x as usize]
            }
        };
        let tets: Vec<super::Tet> = local.tets.clone();
        let mut keys = std::collections::HashMap::new();
        for (k, t) in tets.iter().enumerate() {
            if local.alive[k] {
                for f in 0..4 {
                    let _ = keys.insert(face_key(&t.v.map(global), f), (k, f));
                }
            }
        }
        // The local tetrahedron on the inner side of each boundary face
        // (where i was), then all those reached from them without crossing
        // the boundary.
        let boundary: std::collections::HashSet<[u32; 3]> = star
            .iter()
            .map(|&t| {
                let v = self.tets[t as usize].v;
                face_key(&v, v.iter().position(|&x| x == i).expect("in the star"))
            })
            .collect();
        let mut inside = Vec::new();
        let mut seen = vec![false; tets.len()];
        for &t in &star {
            let v = self.tets[t as usize].v;
            let f = v.iter().position(|&x| x == i).expect("in the star");
            let key = face_key(&v, f);
            // Of the two local tetrahedra on this face, the one whose fourth
            // vertex is on i's side.
            let (k, g) = *keys.get(&key)?;
            let mut w = v;
            let candidates = [(k, g), {
                let nb = tets[k].n[g];
                let h = tets[nb as usize].n.iter().position(|&x| x as usize == k)?;
                (nb as usize, h)
            }];
            let mut found = None;
            for (c, h) in candidates {
                let x = global(tets[c].v[h]);
                if x == INFINITE {
                    continue;
                }
                w[f] = x;
                let p = w.map(|y| self.points[y as usize].point);
                if orient3d(p[0], p[1], p[2], p[3]) > 0 {
                    found = Some(c);
                }
            }
            let c = found?;
            if !seen[c] {
                seen[c] = true;
                inside.push(c);
            }
        }
        let mut head = 0;
        while head < inside.len() {
            let t = tets[inside[head]];
            head += 1;
            for f in 0..4 {
                if boundary.contains(&face_key(&t.v.map(global), f)) {
                    continue;
                }
                let nb = t.n[f] as usize;
                if tets[nb].is_infinite() {
                    return None;
                }
                if !seen[nb] {
                    seen[nb] = true;
                    inside.push(nb);
                }
            }
        }
        let new: Vec<[u32; 4]> = inside.iter().map(|&k| tets[k].v.map(global)).collect();
        let _ = self.replace(&star, &new);
        // The new tetrahedra are not certified: test them next time.
        for &x in &link {
            self.budget[x as usize] = 0.0;
        }
        self.incident[i as usize] = NONE;
        Some(())
    }
}
