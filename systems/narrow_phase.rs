//! Narrow-phase stage: closest points of candidate skeletons become contacts
//! (the paper's §2), with the tangential histories carried over from the
//! last step. The wall contacts are [`super::walls`], the step's checks
//! [`super::monitor`].

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use crate::components::one_table;
use crate::par::{MIN_LEN, concat, tile};

use crate::components::{Position, SpeciesData, SpeciesId, SpeciesTable, values};
use crate::contact::{ContactGeometry, pair_geometry_hinted, sphere_pair, spheres_within};
use crate::geometry::closest::NO_HINT;
use crate::posed::Posed;
use crate::resources::{Candidates, Contact, Contacts, NEW_CONTACT, Renumbered, Settings};

/// What the narrow phase saw of this step's particle pairs, for the
/// monitor.
#[derive(Resource, Debug, Clone, Copy)]
pub struct PairChecks {
    /// The first pair (in contact order) whose skeletons intersect.
    pub intersecting: Option<(u32, u32)>,
    /// The largest overlap and its pair (the first in contact order among
    /// equals); (0, `u32::MAX`, `u32::MAX`) without contacts.
    pub worst: Worst,
}

/// A largest overlap and what it is between, (overlap, a, b).
pub type Worst = (f64, u32, u32);

/// No overlap yet.
pub(super) const NO_OVERLAP: Worst = (0.0, u32::MAX, u32::MAX);

impl PairChecks {
    /// These checks followed by `later`'s (the later contacts in order).
    fn then(self, later: PairChecks) -> PairChecks {
        PairChecks {
            intersecting: self.intersecting.or(later.intersecting),
            worst: if later.worst.0 > self.worst.0 {
                later.worst
            } else {
                self.worst
            },
        }
    }
}

impl Default for PairChecks {
    fn default() -> PairChecks {
        PairChecks {
            intersecting: None,
            worst: NO_OVERLAP,
        }
    }
}

/// What the narrow phase and the wall contacts read of a species, packed
/// (a species' full data spans several cache lines).
#[derive(Debug, Clone, Copy)]
pub(super) struct Kind {
    /// Skeleton vertices: 1 for a sphere.
    pub(super) vertices: usize,
    /// The radius r.
    pub(super) radius: f64,
    /// Bounding radius about the mass centre.
    pub(super) bounding: f64,
}

/// The [`Kind`] of every species, by species index.
pub(super) fn kinds(table: &[SpeciesData]) -> Vec<Kind> {
    table
        .iter()
        .map(|s| Kind {
            vertices: s.vertex_count(),
            radius: s.shape.radius(),
            bounding: s.bounding_radius,
        })
        .collect()
}

/// [`kinds`] as the pairs' detection sees them: grown by their reach (half
/// the law's range), so that pairs within the range are found; their
/// overlaps are then the grown shapes' less the range.
fn reaching(table: &[SpeciesData]) -> Vec<Kind> {
    let mut kinds = kinds(table);
    for (k, s) in kinds.iter_mut().zip(table) {
        k.radius += s.reach;
        k.bounding += s.reach;
    }
    kinds
}

/// Candidates sifted at a time (a stack buffer of kept indices).
const SIFT: usize = 256;

/// Candidates per rayon task when some particles are not spheres. Their
/// closest points cost a hundred times a sphere pair's distance, so runs of
/// [`MIN_LEN`] left the paper's pours (a thousand grains, about 2600
/// candidates) in three uneven tasks: on two threads exp. 1's narrow phase
/// took 0.36 us per particle-step with them and 0.23 with these (0.24 with
/// 256, 0.27 with 64; 0.50 on one thread).
const SHAPE_CANDIDATES: usize = 128;

/// A chunk's contacts, their checks and its pairs' hints.
type ChunkContacts = (Vec<Contact>, PairChecks, HintList);

/// Pairs' closest-point candidates that won a step, the warm starts of
/// their next ([`crate::geometry::closest::closest_vertices_hinted`]): the
/// pairs' keys, sorted, and each one's winner.
#[derive(Debug, Default)]
struct HintList {
    keys: Vec<(u32, u32)>,
    winners: Vec<u8>,
}

impl HintList {
    fn clear(&mut self) {
        self.keys.clear();
        self.winners.clear();
    }

    fn push(&mut self, key: (u32, u32), winner: u8) {
        self.keys.push(key);
        self.winners.push(winner);
    }
}

/// The winning closest-point candidates of last step's pairs of
/// non-spheres, by key, that warm-start this step's; looked up as the
/// contact states are ([`Histories`]). A hint changes no result, only the
/// work, so hints are not checkpointed (a resumed run starts cold) and are
/// dropped when particles leave instead of renumbered.
#[derive(Resource, Debug, Default)]
pub struct Hints {
    /// Last step's.
    last: HintList,
    /// The buffers of the step before, reused for this step's.
    spare: HintList,
    /// [`Renumbered`]'s count when they were found.
    renumbered: u64,
}

/// Particle–particle contacts of the candidate pairs, with last step's
/// tangential histories carried over.
pub fn narrow_phase(
    candidates: Res<Candidates>,
    posed: Res<Posed>,
    particles: Query<(&Position, &SpeciesId)>,
    species: Res<SpeciesTable>,
    mut contacts: ResMut<Contacts>,
    mut checks: ResMut<PairChecks>,
    (settings, renumbered, mut hints): (Res<Settings>, Res<Renumbered>, ResMut<Hints>),
) {
    let (position, kind) = one_table(particles.contiguous_iter())
        .map_or((&[][..], &[][..]), |(x, k)| (values(x), values(k)));
    let kinds = reaching(&species.0);
    let c = &mut *contacts;
    let only_spheres = kinds.iter().all(|k| k.vertices == 1);
    let hints = &mut *hints;
    if hints.renumbered != renumbered.0 {
        hints.last.clear();
        hints.renumbered = renumbered.0;
    }
    let mut found_hints = std::mem::take(&mut hints.spare);
    found_hints.clear();
    let finder = Finder {
        kinds: &kinds,
        position,
        species: kind,
        posed: &posed,
        carried: &c.carried,
        hints: &hints.last,
        range: settings.range,
    };
    // Last step's share of candidates in contact sizes the buffers (all of
    // them at the first step, but for a bed of spheres on one thread):
    // contacts are the largest array of a dense bed, so it holds a
    // twentieth spare, no doubling, and shrinks when the count falls (a
    // pour settling, a first step sized to every candidate).
    let sized = !c.pairs.is_empty();
    let share = if sized {
        c.pairs.len() as f64 / candidates.0.len().max(1) as f64
    } else {
        1.0
    };
    let room = |n: usize| ((1.05 * share * n as f64) as usize + 64).min(n);
    let want = room(candidates.0.len());
    let pairs = &mut c.pairs;
    pairs.clear();
    if pairs.capacity() > want + want / 4 {
        pairs.shrink_to(want);
    }
    if rayon::current_num_threads() == 1 {
        // One thread: straight into place, no chunk buffers to copy. With
        // no last step to size them by, a bed of spheres counts its
        // contacts first: sized to every candidate, a settled bed of
        // 32 000 spheres reserved 3.6 MB of heap above its steady state at
        // its first step (never written, so never resident).
        let want = if !sized && only_spheres {
            finder.count_spheres(&candidates.0)
        } else {
            want
        };
        pairs.reserve_exact(want);
        *checks = if only_spheres {
            finder.spheres(&candidates.0, |x| pairs.push(x))
        } else {
            finder.shapes(&candidates.0, |x| pairs.push(x), &mut found_hints)
        };
    } else if only_spheres && let Some(kept) = finder.sift_chunks(&candidates.0) {
        // Spheres on several threads: each chunk's kept pairs are exactly
        // its contacts, so each chunk writes them in place, where chunk
        // buffers would cost a copy of every contact (a quarter of the
        // narrow phase on two threads).
        let total: usize = kept.iter().map(Vec::len).sum();
        pairs.reserve_exact(total);
        let slots = tile(
            &mut pairs.spare_capacity_mut()[..total],
            kept.iter().map(Vec::len),
        );
        let seen: Vec<PairChecks> = slots
            .into_par_iter()
            .zip(candidates.0.par_chunks(MIN_LEN))
            .zip(kept)
            .map(|((slot, chunk), kept)| {
                let mut places = slot.iter_mut();
                let mut out = Out::new(&finder, chunk.first().copied(), |x| {
                    let _ = places
                        .next()
                        .expect("a kept sphere pair has one contact")
                        .write(x);
                });
                finder.kept_spheres(chunk, &kept, &mut out);
                let seen = out.seen;
                assert!(
                    places.next().is_none(),
                    "a kept sphere pair gave no contact"
                );
                seen
            })
            .collect();
        *checks = seen
            .into_iter()
            .fold(PairChecks::default(), PairChecks::then);
        // SAFETY: the slots tile the first `total` spare places, and each
        // chunk wrote every place of its slot (checked above).
        unsafe { pairs.set_len(total) };
    } else {
        let chunk = if only_spheres {
            MIN_LEN
        } else {
            SHAPE_CANDIDATES
        };
        let found: Vec<ChunkContacts> = candidates
            .0
            .par_chunks(chunk)
            .map(|chunk| {
                let mut out = Vec::with_capacity(room(chunk.len()));
                let mut hints = HintList::default();
                let seen = if only_spheres {
                    finder.spheres(chunk, |x| out.push(x))
                } else {
                    finder.shapes(chunk, |x| out.push(x), &mut hints)
                };
                (out, seen, hints)
            })
            .collect();
        *checks = found
            .iter()
            .fold(PairChecks::default(), |all, f| all.then(f.1));
        concat(found.iter().map(|f| &f.0[..]), pairs);
        concat(found.iter().map(|f| &f.2.keys[..]), &mut found_hints.keys);
        concat(
            found.iter().map(|f| &f.2.winners[..]),
            &mut found_hints.winners,
        );
    }
    hints.spare = std::mem::replace(&mut hints.last, found_hints);
}

/// What finding a run of candidates' contacts reads.
struct Finder<'a> {
    kinds: &'a [Kind],
    position: &'a [DVec3],
    species: &'a [u16],
    posed: &'a Posed,
    carried: &'a [(u32, u32)],
    /// Last step's [`Hints`].
    hints: &'a HintList,
    /// The law's range (the kinds are grown by half of it).
    range: f64,
}

/// A sifted candidate: its place in its run and the squared distance of
/// its centres.
type Kept = (u32, f64);

impl Finder<'_> {
    /// The radius of particle `a`.
    #[inline(always)]
    fn radius(&self, a: usize) -> f64 {
        self.kind(a).radius
    }

    /// The [`Kind`] of particle `a`: without a lookup in a scene of one
    /// species (two dependent loads per particle, and a pair's second
    /// particle is anywhere in the arrays).
    #[inline(always)]
    fn kind(&self, a: usize) -> Kind {
        match self.kinds {
            [one] => *one,
            kinds => kinds[self.species[a] as usize],
        }
    }

    /// Sift a run of sphere pairs: the pairs apart leave, each pair written
    /// into `kept` and the kept ones counted without a branch; returns how
    /// many were kept and whether a distance was NaN.
    #[inline]
    fn sift(&self, run: &[(u32, u32)], kept: &mut [Kept]) -> (usize, bool) {
        let position = self.position;
        let (mut n, mut nan) = (0, false);
        for (k, &(i, j)) in run.iter().enumerate() {
            let (a, b) = (i as usize, j as usize);
            let reach = self.radius(a) + self.radius(b);
            let d2 = (position[b] - position[a]).length_squared();
            kept[n] = (k as u32, d2);
            // NaN kept, as in the loop for other shapes.
            nan |= d2.is_nan();
            n += usize::from((d2 < reach * reach) | d2.is_nan());
        }
        (n, nan)
    }

    /// Each chunk of MIN_LEN candidates sifted, `None` if a distance was
    /// NaN. Each chunk's list is cut to its kept pairs: left at its
    /// candidates' length, the lists of a dense bed held 16 B for every
    /// candidate while the contacts were written.
    fn sift_chunks(&self, candidates: &[(u32, u32)]) -> Option<Vec<Vec<Kept>>> {
        candidates
            .par_chunks(MIN_LEN)
            .map(|chunk| {
                let mut kept = vec![(0, 0.0); chunk.len()];
                let (n, nan) = self.sift(chunk, &mut kept);
                kept.truncate(n);
                kept.shrink_to_fit();
                (!nan).then_some(kept)
            })
            .collect()
    }

    /// The contacts of sphere pairs `run`, given its sifted pairs `kept`,
    /// to `out`.
    #[inline]
    fn kept_spheres<P: FnMut(Contact)>(&self, run: &[(u32, u32)], kept: &[Kept], out: &mut Out<P>) {
        let position = self.position;
        for &(k, d2) in kept {
            let (i, j) = run[k as usize];
            let (a, b) = (i as usize, j as usize);
            let g = spheres_within(position[a], self.radius(a), position[b], self.radius(b), d2);
            if let Some(g) = g {
                out.found(i, j, g);
            }
        }
    }

    /// How many of sphere pairs `run` the sift keeps: their contacts, or
    /// more when a distance is zero or NaN.
    fn count_spheres(&self, run: &[(u32, u32)]) -> usize {
        let mut kept = [(0u32, 0.0f64); SIFT];
        run.chunks(SIFT)
            .map(|block| self.sift(block, &mut kept).0)
            .sum()
    }

    /// The contacts of a run of sphere pairs, each given its carried
    /// history, in order to `push`; sifted a block at a time, so that the
    /// square roots and divisions of the kept ones overlap in a loop with no
    /// mispredicted branch between them (a third of a sphere bed's
    /// candidates part): 0.053 -> 0.044 us per particle-step.
    #[inline]
    fn spheres(&self, run: &[(u32, u32)], push: impl FnMut(Contact)) -> PairChecks {
        let mut kept = [(0u32, 0.0f64); SIFT];
        let mut out = Out::new(self, run.first().copied(), push);
        for block in run.chunks(SIFT) {
            let (n, _) = self.sift(block, &mut kept);
            self.kept_spheres(block, &kept[..n], &mut out);
        }
        out.seen
    }

    /// The contacts of candidates `run` of any shapes, each given its
    /// carried history, in order to `push`, their closest points
    /// warm-started from last step's hints and this step's added to `hints`.
    fn shapes(
        &self,
        run: &[(u32, u32)],
        push: impl FnMut(Contact),
        hints: &mut HintList,
    ) -> PairChecks {
        let mut out = Out::new(self, run.first().copied(), push);
        let mut last = Histories::from(&self.hints.keys, run.first().copied());
        for &(i, j) in run {
            let (a, b) = (i as usize, j as usize);
            let (ka, kb) = (self.kind(a), self.kind(b));
            let position = self.position;
            let geometry = if ka.vertices + kb.vertices == 2 {
                // Two spheres: the skeletons are the mass centres.
                sphere_pair(position[a], ka.radius, position[b], kb.radius)
            } else {
                // Bounding spheres apart: no contact, whatever the shapes
                // (the pair came from covering spheres within the broad
                // phase's skin).
                let reach = ka.bounding + kb.bounding;
                if (position[b] - position[a]).length_squared() >= reach * reach {
                    continue;
                }
                let hint = match last.of((i, j)) {
                    NEW_CONTACT => NO_HINT,
                    k => self.hints.winners[k as usize],
                };
                let (geometry, winner) = pair_geometry_hinted(
                    self.posed.skeleton(a, ka.vertices),
                    ka.radius,
                    self.posed.skeleton(b, kb.vertices),
                    kb.radius,
                    hint,
                );
                if winner != NO_HINT {
                    hints.push((i, j), winner);
                }
                geometry
            };
            if let Some(g) = geometry {
                out.found(i, j, g);
            }
        }
        out.seen
    }
}

/// Where found contacts go: their carried histories looked up in order,
/// the checks the monitor reads, and the contact handed on.
struct Out<'a, P: FnMut(Contact)> {
    histories: Histories<'a>,
    seen: PairChecks,
    push: P,
    /// The law's range, by which the shapes were grown.
    range: f64,
}

impl<'a, P: FnMut(Contact)> Out<'a, P> {
    /// Contacts from key `first` on (the start of `carried` when `None`).
    fn new(finder: &Finder<'a>, first: Option<(u32, u32)>, push: P) -> Self {
        Out {
            histories: Histories::from(finder.carried, first),
            seen: PairChecks::default(),
            push,
            range: finder.range,
        }
    }

    /// A contact of i and j with geometry `g`.
    #[inline]
    fn found(&mut self, i: u32, j: u32, g: ContactGeometry) {
        if g.skeletons_intersect && self.seen.intersecting.is_none() {
            self.seen.intersecting = Some((i, j));
        }
        // The true overlap (the grown shapes' less the range: the same
        // number without one).
        let overlap = g.overlap - self.range;
        if overlap > self.seen.worst.0 {
            self.seen.worst = (overlap, i, j);
        }
        (self.push)(Contact {
            i,
            j,
            overlap,
            normal: g.normal,
            point: g.point,
            carried: self.histories.of((i, j)),
        });
    }
}

/// A walk through sorted keys of last step (its kept states, its hints),
/// asked for this step's keys in increasing order.
pub(super) struct Histories<'a> {
    old: &'a [(u32, u32)],
    k: usize,
}

impl<'a> Histories<'a> {
    /// A walk that starts at key `first` (the start when `None`).
    pub(super) fn from(old: &'a [(u32, u32)], first: Option<(u32, u32)>) -> Histories<'a> {
        let k = first.map_or(0, |first| old.partition_point(|o| *o < first));
        Histories { old, k }
    }

    /// Where the state kept for `key` is, [`NEW_CONTACT`] when none is.
    #[inline]
    pub(super) fn of(&mut self, key: (u32, u32)) -> u32 {
        while self.k < self.old.len() && self.old[self.k] < key {
            self.k += 1;
        }
        match self.old.get(self.k) {
            Some(o) if *o == key => self.k as u32,
            _ => NEW_CONTACT,
        }
    }
}
