//! Broad phases: from posed covering spheres to candidate particle pairs,
//! sorted and each once. Any pair of particles that intersect must be a
//! candidate; extra candidates only cost narrow-phase time. This module never
//! computes a contact.

use bevy_ecs::prelude::Resource;
use glam::DVec3;
use rayon::prelude::*;

use crate::posed::Posed;

/// The scene's broad phase.
#[derive(Resource)]
pub struct ActiveBroadPhase(pub Box<dyn BroadPhase>);

/// Each particle's bounding radius, by id (for the all-pairs oracle and the
/// pouring checks).
#[derive(Resource, Debug, Clone, Default)]
pub struct Bounding(pub Vec<f64>);

/// Figures a broad phase exposes.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BroadPhaseCounters {
    /// Full rebuilds of the structure since the start.
    pub rebuilds: u64,
    /// Steps whose pairs stood as they were: a grid within its skin, a
    /// triangulation that needed no flip.
    pub reuses: u64,
    /// Edges of the current triangulation (0 for broad phases without one).
    pub edges: u64,
    /// Local regularity tests of facets since the start (triangulation).
    pub facets_tested: u64,
    /// Flips since the start (triangulation).
    pub flips: u64,
    /// Predicate calls the floating-point filter could not decide since the
    /// start (triangulation repairs).
    pub filter_failures: u64,
    /// Particles moved in the triangulation again since the start, once
    /// they had gone half its skin (0 without a skin).
    pub placed: u64,
}

/// A broad phase over covering spheres.
pub trait BroadPhase: Send + Sync {
    /// Name reported in summaries.
    fn name(&self) -> &'static str;
    /// Bring `pairs` up to date: every candidate pair (i < j), sorted, each
    /// once. `pairs` holds this broad phase's previous answer (a broad phase
    /// with a valid pair list may leave it as it is). `bounding` holds each
    /// particle's bounding radius about `centres`.
    fn update(
        &mut self,
        posed: &Posed,
        centres: &[DVec3],
        bounding: &[f64],
        pairs: &mut Vec<(u32, u32)>,
    );
    /// Counters.
    fn counters(&self) -> BroadPhaseCounters;
    /// The particles were renumbered (some left): the next update starts
    /// afresh, from the particles as they are then.
    fn forget(&mut self);
    /// The state a resumed run needs to give the same candidate pairs as
    /// this one would (checkpoints carry it; the bytes are this broad
    /// phase's own).
    fn save_state(&self) -> Vec<u8>;
    /// Take back what [`BroadPhase::save_state`] gave; an error says what
    /// does not fit.
    fn restore_state(&mut self, state: &[u8]) -> Result<(), String>;
}

/// Encode a broad phase's state.
pub fn encode_state<T: serde::Serialize>(state: &T) -> Vec<u8> {
    postcard::to_stdvec(state).expect("plain data encodes")
}

/// Decode a broad phase's state.
pub fn decode_state<T: serde::de::DeserializeOwned>(name: &str, bytes: &[u8]) -> Result<T, String> {
    crate::codec::decode_all(bytes).map_err(|e| format!("{name} broad-phase state: {e}"))
}

/// Every pair of particles whose bounding spheres intersect: O(N²), the test
/// oracle. Independent of the covering spheres.
#[derive(Debug, Default)]
pub struct AllPairs;

impl BroadPhase for AllPairs {
    fn name(&self) -> &'static str {
        "all_pairs"
    }

    fn update(
        &mut self,
        _: &Posed,
        centres: &[DVec3],
        bounding: &[f64],
        pairs: &mut Vec<(u32, u32)>,
    ) {
        pairs.clear();
        let n = centres.len();
        let chunks: Vec<Vec<(u32, u32)>> = (0..n)
            .into_par_iter()
            .with_min_len(64)
            .map(|i| {
                ((i + 1)..n)
                    .filter(|&j| {
                        let reach = bounding[i] + bounding[j];
                        (centres[i] - centres[j]).length_squared() < reach * reach
                    })
                    .map(|j| (i as u32, j as u32))
                    .collect()
            })
            .collect();
        for c in chunks {
            pairs.extend(c);
        }
    }

    fn counters(&self) -> BroadPhaseCounters {
        BroadPhaseCounters::default()
    }

    fn forget(&mut self) {}

    fn save_state(&self) -> Vec<u8> {
        Vec::new()
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), String> {
        if state.is_empty() {
            Ok(())
        } else {
            Err("all_pairs broad phase has no state".into())
        }
    }
}

/// Uniform grid over covering spheres with a Verlet skin: cell lists are
/// built with spheres inflated by the skin, and the pair list is reused until
/// some sphere centre has moved more than half the skin since the build.
#[derive(Debug)]
pub struct Grid {
    skin: f64,
    reference: Vec<DVec3>,
    rebuilds: u64,
    reuses: u64,
    // Reused buffers.
    cell_of: Vec<u32>,
    start: Vec<u32>,
    order: Vec<u32>,
}

impl Grid {
    /// A grid with the given skin (m, ≥ 0).
    pub fn new(skin: f64) -> Grid {
        Grid {
            skin,
            reference: Vec::new(),
            rebuilds: 0,
            reuses: 0,
            cell_of: Vec::new(),
            start: Vec::new(),
            order: Vec::new(),
        }
    }

    fn needs_rebuild(&self, centres: &[DVec3]) -> bool {
        if self.reference.len() != centres.len() || self.skin == 0.0 {
            return true;
        }
        let limit = 0.25 * self.skin * self.skin;
        // Runs of spheres, each told in a loop without branches: rayon's
        // `any` item by item cost some 50 instructions a sphere.
        let run = crate::par::MIN_LEN;
        centres
            .par_chunks(run)
            .zip(self.reference.par_chunks(run))
            .any(|(c, r)| {
                c.iter().zip(r).fold(false, |far, (c, r)| {
                    far | ((*c - *r).length_squared() > limit)
                })
            })
    }

    fn rebuild(&mut self, posed: &Posed, pairs: &mut Vec<(u32, u32)>) {
        self.rebuilds += 1;
        let centres = &posed.sphere_centres;
        let radii = &posed.sphere_radii;
        self.reference.clear();
        self.reference.extend_from_slice(centres);
        pairs.clear();
        let n = centres.len();
        if n == 0 {
            return;
        }
        let lo = centres.iter().fold(DVec3::INFINITY, |m, c| m.min(*c));
        let hi = centres.iter().fold(DVec3::NEG_INFINITY, |m, c| m.max(*c));
        let r_max = radii.iter().copied().fold(0.0, f64::max);
        let extent = (hi - lo).max(DVec3::splat(f64::MIN_POSITIVE));
        // Cells at least 2 R_max + skin wide, and no more than ~2 per sphere
        // (counted in f64: far-flung spheres must not overflow the count).
        // A span beyond f64 (spheres ±1e308 apart) gets one cell.
        let mut h = 2.0 * r_max + self.skin;
        let cells = |h: f64| (extent / h).floor() + DVec3::ONE;
        let most = (2 * n + 64) as f64;
        while extent.is_finite() && h.is_finite() && cells(h).element_product() > most {
            h *= 1.26;
        }
        if !(extent.is_finite() && h.is_finite()) {
            h = f64::INFINITY;
        }
        let cells = |h: f64| {
            if h.is_finite() {
                cells(h).as_uvec3()
            } else {
                glam::UVec3::ONE
            }
        };
        let dims = cells(h);
        let cell_coord = |c: DVec3| ((c - lo) / h).floor().as_uvec3().min(dims - 1);
        let index = |u: glam::UVec3| (u.z * dims.y + u.y) * dims.x + u.x;
        let total = (dims.x * dims.y * dims.z) as usize;
        self.cell_of.clear();
        self.cell_of
            .extend(centres.iter().map(|c| index(cell_coord(*c))));
        self.start.clear();
        self.start.resize(total + 1, 0);
        for &c in &self.cell_of {
            self.start[c as usize + 1] += 1;
        }
        for k in 0..total {
            self.start[k + 1] += self.start[k];
        }
        self.order.clear();
        self.order.resize(n, 0);
        let mut fill = self.start.clone();
        for (s, &c) in self.cell_of.iter().enumerate() {
            self.order[fill[c as usize] as usize] = s as u32;
            fill[c as usize] += 1;
        }
        let skin = self.skin;
        let (start, order) = (&self.start, &self.order);
        let particles = posed.first.len().saturating_sub(1);
        let found: Vec<Vec<(u32, u32)>> = (0..particles)
            .into_par_iter()
            .chunks(256)
            .map(|chunk| {
                let mut out = Vec::new();
                let mut near: Vec<u32> = Vec::new();
                for i in chunk {
                    near.clear();
                    let (a0, a1) = (posed.first[i] as usize, posed.first[i + 1] as usize);
                    for a in a0..a1 {
                        let ca = centres[a];
                        let u = cell_coord(ca);
                        for dz in -1i32..=1 {
                            for dy in -1i32..=1 {
                                for dx in -1i32..=1 {
                                    let v = u.as_ivec3() + glam::IVec3::new(dx, dy, dz);
                                    if v.min_element() < 0 || v.cmpge(dims.as_ivec3()).any() {
                                        continue;
                                    }
                                    let cell = index(v.as_uvec3()) as usize;
                                    for &b in &order[start[cell] as usize..start[cell + 1] as usize]
                                    {
                                        let j = posed.sphere_owner[b as usize];
                                        if j as usize <= i {
                                            continue;
                                        }
                                        let reach = radii[a] + radii[b as usize] + skin;
                                        if (ca - centres[b as usize]).length_squared()
                                            < reach * reach
                                        {
                                            near.push(j);
                                        }
                                    }
                                }
                            }
                        }
                    }
                    near.sort_unstable();
                    near.dedup();
                    out.extend(near.iter().map(|&j| (i as u32, j)));
                }
                out
            })
            .collect();
        pairs.reserve_exact(found.iter().map(Vec::len).sum());
        for f in found {
            pairs.extend(f);
        }
    }
}

impl BroadPhase for Grid {
    fn name(&self) -> &'static str {
        "grid"
    }

    fn update(&mut self, posed: &Posed, _: &[DVec3], _: &[f64], pairs: &mut Vec<(u32, u32)>) {
        if self.needs_rebuild(&posed.sphere_centres) {
            self.rebuild(posed, pairs);
        } else {
            self.reuses += 1;
        }
    }

    fn forget(&mut self) {
        self.reference.clear();
    }

    fn counters(&self) -> BroadPhaseCounters {
        BroadPhaseCounters {
            rebuilds: self.rebuilds,
            reuses: self.reuses,
            ..BroadPhaseCounters::default()
        }
    }

    /// The sphere centres of the last build (the pair list itself is in
    /// the checkpoint's candidates) and the rebuild count.
    fn save_state(&self) -> Vec<u8> {
        encode_state(&(self.rebuilds, self.reuses, &self.reference))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), String> {
        (self.rebuilds, self.reuses, self.reference) = decode_state("grid", state)?;
        Ok(())
    }
}
