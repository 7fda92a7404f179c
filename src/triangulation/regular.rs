//! The regular (weighted Delaunay) triangulation of weighted points in 3D,
//! built by incremental Bowyer–Watson insertion after a spatial sort: each
//! new point deletes the tetrahedra it conflicts with (power test) and
//! re-triangulates the cavity from itself. An infinite vertex closes the
//! convex hull, so that every facet has two tetrahedra. Points that conflict
//! with nothing are hidden (redundant); points a heavier one hides leave the
//! triangulation. Tetrahedra are compact arrays (4 vertices, 4 neighbours)
//! with a free list: no allocation per tetrahedron.
//!
//! Degenerate input: cospherical points and equal weights are decided by the
//! predicates' symbolic perturbation; a new point on the plane of a hull
//! facet is in conflict with that facet's infinite tetrahedron exactly when
//! it conflicts with the finite tetrahedron behind it (the orthosphere meets
//! the facet's plane in the facet's orthocircle), which keeps the hull
//! consistent on lattices. Input whose points are all coplanar or collinear
//! has no tetrahedra and is refused.

use std::collections::HashMap;

use glam::DVec3;

use super::predicates::{
    WeightedPoint, orient3d, power_bound, power_conflict_within, power_test_within,
};

mod kinetic;

pub use kinetic::RepairCounters;

/// The infinite vertex.
pub const INFINITE: u32 = u32::MAX;
/// No tetrahedron.
const NONE: u32 = u32::MAX;

/// A tetrahedron: vertices (positively oriented when finite; the infinite
/// vertex stands for a point beyond the hull facet it closes) and the
/// neighbour opposite each vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Tet {
    /// Vertex ids (point indices, or [`INFINITE`]).
    pub v: [u32; 4],
    /// Neighbour opposite v[k].
    pub n: [u32; 4],
}

impl Tet {
    /// Whether one vertex is the infinite one.
    pub fn is_infinite(&self) -> bool {
        self.v.contains(&INFINITE)
    }
}

/// Why a triangulation could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TriangulationError {
    /// All points are coplanar (or fewer than four distinct): no tetrahedron.
    #[error("all {0} points are coplanar or collinear: no 3D triangulation")]
    Flat(usize),
    /// A coordinate or weight is not finite.
    #[error("point {0} has a non-finite coordinate or weight")]
    NonFinite(usize),
}

/// Counters of a build.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BuildCounters {
    /// Tetrahedra created.
    pub created: u64,
    /// Conflict tests (power tests and hull tests).
    pub conflict_tests: u64,
    /// Steps of point location walks.
    pub walk_steps: u64,
}

/// A regular triangulation. It serialises whole (buffers aside), so that a
/// restored one goes on exactly as the original would.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Regular {
    points: Vec<WeightedPoint>,
    tets: Vec<Tet>,
    alive: Vec<bool>,
    free: Vec<u32>,
    /// A tetrahedron incident to each vertex; for a hidden point, the
    /// tetrahedron it was last found in (where the next walk to it starts;
    /// it may have died since).
    incident: Vec<u32>,
    hidden: Vec<bool>,
    /// Points taken out ([`Regular::remove`]): neither vertices nor hidden.
    removed: Vec<bool>,
    /// Certificates: each point's position when its budget was last reset,
    /// and how far it may go from there with every facet, orientation and
    /// hidden point it takes part in proven unchanged (see `kinetic`).
    reference: Vec<DVec3>,
    budget: Vec<f64>,
    /// Whether budgets are left at 0 (see [`Regular::keep_budgets`]).
    no_budgets: bool,
    /// See [`Regular::budget_use`].
    #[serde(skip)]
    budget_use: (u64, u64),
    /// Distance of each point from its reference, during a repair.
    #[serde(skip)]
    used: Vec<f64>,
    /// Tetrahedra with a moved vertex, during a repair.
    #[serde(skip)]
    touched: Vec<u32>,
    /// Edges the last repair added and removed, and whether that is all it
    /// changed (see [`Regular::edge_changes`]).
    #[serde(skip)]
    edge_log: Vec<(u32, u32, bool)>,
    #[serde(skip)]
    logged: bool,
    counters: BuildCounters,
    repairs: RepairCounters,
    // Reused buffers of an insertion.
    #[serde(skip)]
    conflict: Vec<u32>,
    #[serde(skip)]
    boundary: Vec<Facet>,
    #[serde(skip)]
    slots: Vec<u32>,
    /// Per point: the insertion that last saw it on its cavity.
    #[serde(skip)]
    seen: Vec<u32>,
    /// An insertion's table of the edges of its cavity's boundary.
    #[serde(skip)]
    glue: Vec<Glue>,
    mark: Vec<u32>,
    // Reused buffers of a flip: outer faces (sorted vertices, neighbour,
    // its slot back) and the new tetrahedra.
    #[serde(skip)]
    outer: Vec<([u32; 3], u32, usize)>,
    #[serde(skip)]
    made: Vec<u32>,
    stamp: u32,
    /// The power tests' first filter during a build (see [`Filter`]).
    #[serde(skip)]
    filter: Filter,
    /// During a build, the id of the point placed at each index (its rank);
    /// empty otherwise.
    #[serde(skip)]
    ranks: Vec<u32>,
}

/// A [`power_bound`] of every point, while a build inserts them or a
/// repair flips (the points do not move then); infinite otherwise, which
/// leaves the power tests to their own filters.
#[derive(Debug, Clone, Copy)]
struct Filter(f64);

impl Default for Filter {
    fn default() -> Filter {
        Filter(f64::INFINITY)
    }
}

/// A facet of a cavity's boundary, as an insertion records it: the new
/// tetrahedron's vertices (the new point at `f`), the outside neighbour and
/// the slot of the cavity's tetrahedron among its neighbours.
#[derive(Debug, Clone, Copy)]
struct Facet {
    v: [u32; 4],
    f: u8,
    back: u8,
    outside: u32,
}

/// An entry of an insertion's edge table: an edge of the cavity's boundary
/// (its two vertex ids, smaller first), the insertion that wrote it, and
/// the new tetrahedron and face (4t + g) through it waiting for their
/// neighbour.
#[derive(Debug, Clone, Copy, Default)]
struct Glue {
    key: u64,
    stamp: u32,
    face: u32,
}

/// Entries of the edge table kept between insertions (larger tables are
/// freed after use).
const GLUE_KEPT: usize = 1 << 12;

/// For distinct positions f and g of a tetrahedron, the two other positions.
const EDGE_OPPOSITE: [[(usize, usize); 4]; 4] = [
    [(0, 0), (2, 3), (1, 3), (1, 2)],
    [(2, 3), (0, 0), (0, 3), (0, 2)],
    [(1, 3), (0, 3), (0, 0), (0, 1)],
    [(1, 2), (0, 2), (0, 1), (0, 0)],
];

/// Morton code of a point quantised on a 2^21 grid over the bounding box.
fn morton(p: DVec3, lo: DVec3, scale: DVec3) -> u64 {
    let q = ((p - lo) * scale).clamp(DVec3::ZERO, DVec3::splat(2_097_151.0));
    let spread = |x: u64| {
        let mut x = x & 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        (x | x << 2) & 0x1249249249249249
    };
    spread(q.x as u64) | spread(q.y as u64) << 1 | spread(q.z as u64) << 2
}

/// Insertion order: biased randomised rounds (BRIO) of geometrically
/// growing size, each sorted along a Morton curve, so that walks are short
/// and the expected cost stays near linear.
pub fn insertion_order(points: &[WeightedPoint]) -> Vec<u32> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    let lo = points.iter().fold(DVec3::INFINITY, |m, p| m.min(p.point));
    let hi = points
        .iter()
        .fold(DVec3::NEG_INFINITY, |m, p| m.max(p.point));
    let extent = (hi - lo).max(DVec3::splat(f64::MIN_POSITIVE));
    let scale = DVec3::splat(2_097_151.0) / extent;
    // A fixed pseudo-random permutation (deterministic across runs).
    let mut ids: Vec<u32> = (0..n as u32).collect();
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    for i in (1..n).rev() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        ids.swap(i, (state % (i as u64 + 1)) as usize);
    }
    let mut order = Vec::with_capacity(n);
    let mut start = 0;
    let mut size = 1024.min(n);
    while start < n {
        let end = (start + size).min(n);
        let mut round: Vec<(u64, u32)> = ids[start..end]
            .iter()
            .map(|&i| (morton(points[i as usize].point, lo, scale), i))
            .collect();
        round.sort_unstable();
        order.extend(round.into_iter().map(|(_, i)| i));
        start = end;
        size *= 4;
    }
    order
}

impl Regular {
    /// The triangulation of `points` (weights are squared radii).
    pub fn build(points: &[WeightedPoint]) -> Result<Regular, TriangulationError> {
        let mut t = Regular {
            points: points.to_vec(),
            removed: vec![false; points.len()],
            ..Regular::default()
        };
        t.triangulate()?;
        Ok(t)
    }

    /// Replace every point by `points` (new ids, none removed) and
    /// triangulate them from scratch; the counters carry on. On an error the
    /// triangulation is left empty, and the next [`Regular::move_to`] or
    /// [`Regular::add`] triangulates again.
    pub fn rebuild(&mut self, points: &[WeightedPoint]) -> Result<(), TriangulationError> {
        self.points = points.to_vec();
        self.removed = vec![false; points.len()];
        self.triangulate()
    }

    /// Triangulate the points not removed from scratch (the counters carry
    /// on; an error leaves no tetrahedron). Ranks are point ids whatever is
    /// left out, so that the result is the one a repair reaches.
    ///
    /// The points are inserted under their places in the insertion order,
    /// then the tetrahedra take their ids back: consecutive insertions then
    /// read and write neighbouring memory, where input in any order would
    /// scatter them (the points, and what each keeps of its tetrahedra and
    /// marks). Every decision depends on positions, weights and ranks only,
    /// so the tetrahedra, their slots and their vertices' order are those an
    /// insertion under the ids themselves gives.
    fn triangulate(&mut self) -> Result<(), TriangulationError> {
        self.logged = false;
        let n = self.points.len();
        self.tets.clear();
        self.alive.clear();
        self.free.clear();
        self.mark.clear();
        if let Some(i) = self
            .points
            .iter()
            .position(|p| !(p.point.is_finite() && p.weight.is_finite()))
        {
            return Err(TriangulationError::NonFinite(i));
        }
        // Nothing certified yet: the first repair tests everything.
        self.reference = self.points.iter().map(|p| p.point).collect();
        self.budget = vec![0.0; n];
        let removed = &self.removed;
        let order: Vec<u32> = insertion_order(&self.points)
            .into_iter()
            .filter(|&i| !removed[i as usize])
            .collect();
        let placed = order.iter().map(|&i| self.points[i as usize]).collect();
        // The budgets, all 0, serve the placed points as they are.
        let points = std::mem::replace(&mut self.points, placed);
        self.incident = vec![NONE; order.len()];
        self.hidden = vec![false; order.len()];
        self.seen.clear();
        self.ranks = order;
        let built = self.insert_in_order();
        let order = std::mem::take(&mut self.ranks);
        self.points = points;
        self.seen.clear();
        let mut incident = vec![NONE; n];
        let mut hidden = vec![false; n];
        for (k, &i) in order.iter().enumerate() {
            incident[i as usize] = self.incident[k];
            hidden[i as usize] = self.hidden[k];
        }
        self.incident = incident;
        self.hidden = hidden;
        for tet in &mut self.tets {
            for x in &mut tet.v {
                if *x != INFINITE {
                    *x = order[*x as usize];
                }
            }
        }
        built
    }

    /// Insert points 0, 1, … in turn: the first tetrahedron is the first
    /// point, then the first that makes a segment, a triangle and a
    /// tetrahedron with them; every other point follows.
    fn insert_in_order(&mut self) -> Result<(), TriangulationError> {
        let points = &self.points;
        let left = points.len();
        let pt = |i: u32| points[i as usize].point;
        let ids = 0..left as u32;
        let first = 0;
        if left == 0 {
            return Err(TriangulationError::Flat(left));
        }
        let second = ids
            .clone()
            .find(|&i| pt(i) != pt(first))
            .ok_or(TriangulationError::Flat(left))?;
        let third = ids
            .clone()
            .find(|&i| {
                (pt(second) - pt(first))
                    .cross(pt(i) - pt(first))
                    .length_squared()
                    > 0.0
            })
            .ok_or(TriangulationError::Flat(left))?;
        let fourth = ids
            .clone()
            .find(|&i| orient3d(pt(first), pt(second), pt(third), pt(i)) != 0)
            .ok_or(TriangulationError::Flat(left))?;
        self.initial([first, second, third, fourth]);
        self.filter = Filter(power_bound(&self.points));
        let mut last = 0u32;
        for i in ids {
            if [first, second, third, fourth].contains(&i) {
                continue;
            }
            last = self.insert(i, last);
        }
        self.filter = Filter::default();
        Ok(())
    }

    fn new_tet(&mut self, v: [u32; 4]) -> u32 {
        self.counters.created += 1;
        let k = self.slot();
        self.tets[k as usize] = Tet { v, n: [NONE; 4] };
        k
    }

    /// A live slot for a tetrahedron (from the free list when it has one),
    /// its contents left for the caller to write.
    fn slot(&mut self) -> u32 {
        if let Some(k) = self.free.pop() {
            self.alive[k as usize] = true;
            k
        } else {
            self.tets.push(Tet {
                v: [NONE; 4],
                n: [NONE; 4],
            });
            self.alive.push(true);
            self.mark.push(0);
            (self.tets.len() - 1) as u32
        }
    }

    fn initial(&mut self, mut v: [u32; 4]) {
        let p = |i: u32| self.points[i as usize].point;
        if orient3d(p(v[0]), p(v[1]), p(v[2]), p(v[3])) < 0 {
            v.swap(0, 1);
        }
        let mut made = vec![self.new_tet(v)];
        // The infinite tetrahedron on the face opposite v[k]: the infinite
        // vertex replaces v[k] and two vertices swap, so that replacing the
        // infinite vertex by a point beyond that face is positive.
        for k in 0..4 {
            let mut w = v;
            w[k] = INFINITE;
            w.swap((k + 1) % 4, (k + 2) % 4);
            made.push(self.new_tet(w));
        }
        let mut faces: HashMap<[u32; 3], (u32, usize)> = HashMap::new();
        for &t in &made {
            for f in 0..4 {
                let mut key: Vec<u32> = (0..4)
                    .filter(|&x| x != f)
                    .map(|x| self.tets[t as usize].v[x])
                    .collect();
                key.sort_unstable();
                let key = [key[0], key[1], key[2]];
                match faces.remove(&key) {
                    Some((u, g)) => {
                        self.tets[t as usize].n[f] = u;
                        self.tets[u as usize].n[g] = t;
                    }
                    None => {
                        let _ = faces.insert(key, (t, f));
                    }
                }
            }
        }
        for &i in &v {
            self.incident[i as usize] = made[0];
        }
    }

    /// Point `i` with its rank: its id, or during a build the id of the
    /// point placed at `i`.
    fn weighted(&self, i: u32) -> (WeightedPoint, u64) {
        let rank = self.ranks.get(i as usize).copied().unwrap_or(i);
        (self.points[i as usize], rank as u64)
    }

    /// Whether tetrahedron `k` conflicts with point `i`. Inlined where an
    /// insertion tests: the finite case is most tests, and the call cost
    /// about 33 of the 184 instructions of each.
    #[inline(always)]
    fn conflicts(&mut self, k: u32, i: u32) -> bool {
        self.counters.conflict_tests += 1;
        let tet = self.tets[k as usize];
        // The infinite vertex is the largest id: one comparison for the
        // common finite case.
        if tet.v.iter().fold(0, |m, &x| m.max(x)) == INFINITE {
            let j = tet.v.iter().position(|&x| x == INFINITE).unwrap_or(0);
            return self.hull_conflicts(k, j, i);
        }
        // The static filter on references, without the ranks' copies; the
        // full test only near a tie.
        let (points, bound) = (&self.points, self.filter.0);
        if bound < f64::INFINITY
            && let Some(c) = power_conflict_within(
                tet.v.map(|x| &points[x as usize]),
                &points[i as usize],
                bound,
            )
        {
            return c;
        }
        let v = tet.v.map(|x| self.weighted(x));
        power_test_within(&v, &self.weighted(i), self.filter.0) > 0
    }

    /// Whether infinite tetrahedron `k` (infinite vertex at `j`) conflicts
    /// with point `i`: whether `i` is beyond its hull facet, or on the
    /// facet's plane and in conflict with the finite tetrahedron behind.
    #[inline(never)]
    fn hull_conflicts(&mut self, k: u32, j: usize, i: u32) -> bool {
        let tet = self.tets[k as usize];
        let p = self.points[i as usize].point;
        let w = tet.v.map(|x| {
            if x == INFINITE {
                p
            } else {
                self.points[x as usize].point
            }
        });
        match orient3d(w[0], w[1], w[2], w[3]) {
            1 => true,
            -1 => false,
            _ => self.conflicts(tet.n[j], i),
        }
    }

    /// A tetrahedron containing point `p` (or an infinite one whose hull
    /// facet sees it), by a visibility walk from `start`. The face a step
    /// came through is not tested again: `p` is on this side of it.
    fn locate(&mut self, p: DVec3, start: u32) -> u32 {
        let mut k = if (start as usize) < self.tets.len() && self.alive[start as usize] {
            start
        } else {
            (0..self.tets.len() as u32)
                .find(|&x| self.alive[x as usize])
                .expect("a live tetrahedron")
        };
        // Walk from a finite tetrahedron: an infinite start would end the
        // walk before it began.
        if let Some(j) = self.tets[k as usize].v.iter().position(|&x| x == INFINITE) {
            k = self.tets[k as usize].n[j];
        }
        let mut rot = 0usize;
        let mut from = NONE;
        'walk: loop {
            self.counters.walk_steps += 1;
            let tet = self.tets[k as usize];
            if tet.is_infinite() {
                return k;
            }
            rot = (rot + 1) & 3;
            let w = tet.v.map(|x| self.points[x as usize].point);
            for f in 0..4 {
                let face = (f + rot) & 3;
                if tet.n[face] == from {
                    continue;
                }
                let mut w = w;
                w[face] = p;
                // p beyond face `face` when replacing its opposite vertex by p
                // turns the tetrahedron negative.
                if orient3d(w[0], w[1], w[2], w[3]) < 0 {
                    from = k;
                    k = tet.n[face];
                    continue 'walk;
                }
            }
            return k;
        }
    }

    /// Insert point `i`; returns a tetrahedron near it (the next walk's start).
    ///
    /// The cavity's tetrahedra are found breadth first; each boundary facet
    /// is recorded with its outside neighbour before anything is written,
    /// so that the new tetrahedra can take the cavity's slots. The new
    /// tetrahedra meet across the faces through `i`, one per edge of the
    /// cavity's boundary: those are matched in a small hash table of the
    /// edges, keyed by their two vertex ids.
    fn insert(&mut self, i: u32, hint: u32) -> u32 {
        self.logged = false;
        let p = self.points[i as usize].point;
        let mut start = self.locate(p, hint);
        if !self.conflicts(start, i) {
            if !self.tets[start as usize].is_infinite() {
                // Inside a tetrahedron it does not conflict with: redundant.
                self.hidden[i as usize] = true;
                self.incident[i as usize] = start;
                return start;
            }
            // On the plane of a hull facet it does not conflict with: it may
            // still be beyond another facet. Rare (coplanar hull points), so
            // a scan settles it.
            match (0..self.tets.len() as u32)
                .find(|&k| self.alive[k as usize] && self.conflicts(k, i))
            {
                Some(k) => start = k,
                None => {
                    self.hidden[i as usize] = true;
                    self.incident[i as usize] = start;
                    return start;
                }
            }
        }
        // Two fresh stamps: tetrahedra in conflict get the second, and those
        // tested and found outside the first, so that a tetrahedron on
        // several facets of the cavity is tested once.
        self.stamp += 2;
        let stamp = self.stamp;
        let outside = stamp - 1;
        let mut conflict = std::mem::take(&mut self.conflict);
        let mut boundary = std::mem::take(&mut self.boundary);
        conflict.clear();
        boundary.clear();
        conflict.push(start);
        self.mark[start as usize] = stamp;
        let mut head = 0;
        while head < conflict.len() {
            let k = conflict[head];
            head += 1;
            let tk = self.tets[k as usize];
            for f in 0..4 {
                let m = tk.n[f];
                let mark = self.mark[m as usize];
                if mark == stamp {
                    continue;
                }
                if mark != outside && self.conflicts(m, i) {
                    self.mark[m as usize] = stamp;
                    conflict.push(m);
                } else {
                    self.mark[m as usize] = outside;
                    let back = self.tets[m as usize]
                        .n
                        .iter()
                        .position(|&x| x == k)
                        .expect("neighbours are mutual");
                    let mut v = tk.v;
                    v[f] = i;
                    boundary.push(Facet {
                        v,
                        f: f as u8,
                        back: back as u8,
                        outside: m,
                    });
                }
            }
        }
        // Slots for the new tetrahedra: the cavity's own first.
        let mut slots = std::mem::take(&mut self.slots);
        slots.clear();
        slots.extend_from_slice(&conflict[..conflict.len().min(boundary.len())]);
        while slots.len() < boundary.len() {
            slots.push(self.slot());
        }
        for &k in &conflict[slots.len().min(conflict.len())..] {
            self.alive[k as usize] = false;
            self.free.push(k);
        }
        self.counters.created += boundary.len() as u64;
        // The boundary's vertices keep a new tetrahedron as their incident
        // one, and their facets' certificates are void.
        if self.seen.len() < self.points.len() {
            self.seen.resize(self.points.len(), 0);
        }
        for (b, facet) in boundary.iter().enumerate() {
            for &x in &facet.v {
                if x != INFINITE && self.seen[x as usize] != stamp {
                    self.seen[x as usize] = stamp;
                    self.incident[x as usize] = slots[b];
                    self.budget[x as usize] = 0.0;
                }
            }
        }
        // The cavity's other vertices are on no new tetrahedron: hidden by
        // i now.
        let last = *slots.last().expect("a cavity has a boundary");
        for &k in &conflict {
            for x in self.tets[k as usize].v {
                if x != INFINITE && self.seen[x as usize] != stamp {
                    self.seen[x as usize] = stamp;
                    self.hidden[x as usize] = true;
                    self.incident[x as usize] = last;
                }
            }
        }
        // The edge table: open addressing over at least four slots per
        // facet (each facet brings three edges, each edge comes twice), its
        // entries live only when they carry this insertion's stamp.
        let bits = (4 * boundary.len()).next_power_of_two().trailing_zeros();
        let size = 1usize << bits;
        if self.glue.len() < size {
            self.glue.resize(size, Glue::default());
        }
        let glue = &mut self.glue[..size];
        for (b, facet) in boundary.iter().enumerate() {
            let new = slots[b];
            let f = facet.f as usize;
            let mut n = [NONE; 4];
            n[f] = facet.outside;
            self.tets[facet.outside as usize].n[facet.back as usize] = new;
            // The three faces through i: opposite each other vertex, each
            // holding i and the edge of the two remaining vertices.
            for (g, &(a, c)) in EDGE_OPPOSITE[f].iter().enumerate() {
                if g == f {
                    continue;
                }
                let (x, y) = (facet.v[a], facet.v[c]);
                let key = (x.min(y) as u64) << 32 | x.max(y) as u64;
                let mut at = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - bits)) as usize;
                loop {
                    let cell = &mut glue[at];
                    if cell.stamp != stamp {
                        *cell = Glue {
                            key,
                            stamp,
                            face: new << 2 | g as u32,
                        };
                        break;
                    }
                    if cell.key == key {
                        let (other, h) = (cell.face >> 2, cell.face & 3);
                        n[g] = other;
                        self.tets[other as usize].n[h as usize] = new;
                        break;
                    }
                    at = (at + 1) & (size - 1);
                }
            }
            self.tets[new as usize] = Tet { v: facet.v, n };
        }
        self.incident[i as usize] = last;
        self.budget[i as usize] = 0.0;
        if self.glue.len() > GLUE_KEPT {
            // A huge cavity (a heavy point hiding many): do not keep its
            // table.
            self.glue = Vec::new();
        }
        self.conflict = conflict;
        self.boundary = boundary;
        self.slots = slots;
        last
    }

    /// Whether this triangulation, read back from a checkpoint, is one the
    /// operations can work on without indexing past an array or walking in
    /// circles: its per-point and per-tetrahedron arrays have matching
    /// lengths, every live tetrahedron names existing points (or the
    /// infinite one), has no finite vertex twice, is not turned over, and
    /// has live neighbours that name it back across the same three
    /// vertices; the free list holds dead slots once each; each vertex's
    /// incident tetrahedron is a live one holding it. An error names the
    /// first flaw.
    pub fn check_structure(&self) -> Result<(), String> {
        let n = self.points.len();
        for (what, len) in [
            ("incident", self.incident.len()),
            ("hidden", self.hidden.len()),
            ("removed", self.removed.len()),
            ("reference", self.reference.len()),
            ("budget", self.budget.len()),
        ] {
            if len != n {
                return Err(format!("{len} {what} entries for {n} points"));
            }
        }
        let t = self.tets.len();
        if self.alive.len() != t || self.mark.len() != t {
            return Err(format!(
                "{} liveness and {} mark entries for {t} tetrahedra",
                self.alive.len(),
                self.mark.len()
            ));
        }
        if let Some(p) = self
            .points
            .iter()
            .position(|p| !(p.point.is_finite() && p.weight.is_finite()))
        {
            return Err(format!("point {p} is not finite"));
        }
        let mut freed = vec![false; t];
        for &k in &self.free {
            let k = k as usize;
            if k >= t || self.alive[k] || std::mem::replace(&mut freed[k], true) {
                return Err(format!(
                    "free slot {k} is out of range, live or listed twice"
                ));
            }
        }
        let live = |k: u32| (k as usize) < t && self.alive[k as usize];
        for (k, tet) in self.tets.iter().enumerate().filter(|(k, _)| self.alive[*k]) {
            for (f, &v) in tet.v.iter().enumerate() {
                if v != INFINITE && (v as usize >= n || tet.v[..f].contains(&v)) {
                    return Err(format!(
                        "tetrahedron {k} has vertex {v} out of range or twice"
                    ));
                }
            }
            if tet.v.iter().filter(|&&v| v == INFINITE).count() > 1 {
                return Err(format!("tetrahedron {k} has two infinite vertices"));
            }
            if !tet.is_infinite() {
                let p = |v: u32| self.points[v as usize].point;
                if orient3d(p(tet.v[0]), p(tet.v[1]), p(tet.v[2]), p(tet.v[3])) < 0 {
                    return Err(format!("tetrahedron {k} is turned over"));
                }
            }
            for f in 0..4 {
                let u = tet.n[f];
                if !live(u) {
                    return Err(format!(
                        "tetrahedron {k} has a dead or missing neighbour {u}"
                    ));
                }
                let other = &self.tets[u as usize];
                let shared = (0..4)
                    .filter(|&g| g != f)
                    .all(|g| other.v.contains(&tet.v[g]));
                if !shared || !other.n.contains(&(k as u32)) {
                    return Err(format!(
                        "tetrahedra {k} and {u} are not neighbours across a face"
                    ));
                }
            }
        }
        for (v, &k) in self.incident.iter().enumerate() {
            let vertex = !self.hidden[v] && !self.removed[v];
            if vertex && !(live(k) && self.tets[k as usize].v.contains(&(v as u32))) {
                return Err(format!(
                    "vertex {v}'s incident tetrahedron {k} does not hold it"
                ));
            }
        }
        Ok(())
    }

    /// The input points.
    pub fn points(&self) -> &[WeightedPoint] {
        &self.points
    }

    /// Live tetrahedra (finite and infinite).
    pub fn tets(&self) -> impl Iterator<Item = &Tet> {
        self.tets
            .iter()
            .zip(&self.alive)
            .filter(|(_, a)| **a)
            .map(|(t, _)| t)
    }

    /// Whether point `i` is hidden (redundant: not a vertex).
    pub fn is_hidden(&self, i: usize) -> bool {
        self.hidden[i]
    }

    /// Whether point `i` was taken out by [`Regular::remove`].
    pub fn is_removed(&self, i: usize) -> bool {
        self.removed[i]
    }

    /// Counters of the build.
    pub fn counters(&self) -> BuildCounters {
        self.counters
    }

    /// Every finite edge once, as (smaller, larger) vertex ids, sorted.
    pub fn edges(&self) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        self.for_each_edge(|a, b| out.push((a, b)));
        out.sort_unstable();
        out
    }

    /// Call `f(a, b)` once for every finite edge, a < b, in increasing a
    /// (b in no set order): a walk over each vertex's star, with no sort
    /// and no table of edges.
    pub fn for_each_edge(&self, mut f: impl FnMut(u32, u32)) {
        // Marks hold the vertex whose star is being walked, plus one.
        let mut seen_tet = vec![0u32; self.tets.len()];
        let mut seen_vertex = vec![0u32; self.points.len()];
        let mut stack = Vec::new();
        for a in 0..self.points.len() as u32 {
            let start = self.incident[a as usize];
            if self.hidden[a as usize] || self.removed[a as usize] || start == NONE {
                continue;
            }
            let stamp = a + 1;
            seen_tet[start as usize] = stamp;
            stack.push(start);
            while let Some(t) = stack.pop() {
                let tet = &self.tets[t as usize];
                for k in 0..4 {
                    let b = tet.v[k];
                    if b == a {
                        continue;
                    }
                    // Across the face opposite b: another tetrahedron with a.
                    let m = tet.n[k];
                    if seen_tet[m as usize] != stamp {
                        seen_tet[m as usize] = stamp;
                        stack.push(m);
                    }
                    if b != INFINITE && b > a && seen_vertex[b as usize] != stamp {
                        seen_vertex[b as usize] = stamp;
                        f(a, b);
                    }
                }
            }
        }
    }
}
