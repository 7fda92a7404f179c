//! Narrow-phase stage: closest points of candidate skeletons become contacts
//! (the paper's §2), wall contacts come from each skeleton's closest point to
//! the wall, tangential histories carry over from the last step, and the
//! largest overlap is checked against ξ_m.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use crate::components::one_table;
use crate::par::{MIN_LEN, concat, particle_run, tile};

use crate::components::{ParticleId, Position, SpeciesData, SpeciesId, SpeciesTable, values};
use crate::contact::{ContactGeometry, pair_geometry, sphere_pair, spheres_within};
use crate::failure::{Failure, Halt};
use crate::geometry::walls::Wall;
use crate::geometry::walls::{clearance, point_to_wall, wall_distance};
use crate::resources::{
    Candidates, Carried, Clock, Contact, Contacts, Posed, Renumbered, Settings, Stats, WallContact,
    WallMotion, Walls,
};
use crate::scene::OverlapPolicy;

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
const NO_OVERLAP: Worst = (0.0, u32::MAX, u32::MAX);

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

/// What the wall contacts saw this step, for the monitor.
#[derive(Resource, Debug, Clone)]
pub struct WallChecks {
    /// Particles whose mass centre is beyond a wall, as (particle, wall), by
    /// particle.
    pub escapes: Vec<(u32, u32)>,
    /// The largest overlap with a wall, as (overlap, particle, wall), the
    /// first in contact order among equals.
    pub worst: Worst,
}

impl Default for WallChecks {
    fn default() -> WallChecks {
        WallChecks {
            escapes: Vec::new(),
            worst: NO_OVERLAP,
        }
    }
}

/// What the narrow phase and the wall contacts read of a species, packed
/// (a species' full data spans several cache lines).
#[derive(Debug, Clone, Copy)]
struct Kind {
    /// Skeleton vertices: 1 for a sphere.
    vertices: usize,
    /// The radius r.
    radius: f64,
    /// Bounding radius about the mass centre.
    bounding: f64,
}

/// The [`Kind`] of every species, by species index.
fn kinds(table: &[SpeciesData]) -> Vec<Kind> {
    table
        .iter()
        .map(|s| Kind {
            vertices: s.vertex_count(),
            radius: s.shape.radius(),
            bounding: s.bounding_radius,
        })
        .collect()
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

/// A chunk's contacts and their checks.
type ChunkContacts = (Vec<Contact>, PairChecks);

/// Particle–particle contacts of the candidate pairs, with last step's
/// tangential histories carried over.
pub fn narrow_phase(
    candidates: Res<Candidates>,
    posed: Res<Posed>,
    particles: Query<(&Position, &SpeciesId)>,
    species: Res<SpeciesTable>,
    mut contacts: ResMut<Contacts>,
    mut checks: ResMut<PairChecks>,
) {
    let (position, kind) = one_table(particles.contiguous_iter())
        .map_or((&[][..], &[][..]), |(x, k)| (values(x), values(k)));
    let kinds = kinds(&species.0);
    let c = &mut *contacts;
    let only_spheres = kinds.iter().all(|k| k.vertices == 1);
    let finder = Finder {
        kinds: &kinds,
        position,
        species: kind,
        posed: &posed,
        carried: &c.carried,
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
            finder.shapes(&candidates.0, |x| pairs.push(x))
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
                let mut out = Out::new(finder.carried, chunk.first().copied(), |x| {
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
                let seen = if only_spheres {
                    finder.spheres(chunk, |x| out.push(x))
                } else {
                    finder.shapes(chunk, |x| out.push(x))
                };
                (out, seen)
            })
            .collect();
        *checks = found
            .iter()
            .fold(PairChecks::default(), |all, f| all.then(f.1));
        concat(found.iter().map(|f| &f.0[..]), pairs);
    }
}

/// What finding a run of candidates' contacts reads.
struct Finder<'a> {
    kinds: &'a [Kind],
    position: &'a [DVec3],
    species: &'a [u16],
    posed: &'a Posed,
    carried: &'a [Carried],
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
        let mut out = Out::new(self.carried, run.first().copied(), push);
        for block in run.chunks(SIFT) {
            let (n, _) = self.sift(block, &mut kept);
            self.kept_spheres(block, &kept[..n], &mut out);
        }
        out.seen
    }

    /// The contacts of candidates `run` of any shapes, each given its
    /// carried history, in order to `push`.
    fn shapes(&self, run: &[(u32, u32)], push: impl FnMut(Contact)) -> PairChecks {
        let mut out = Out::new(self.carried, run.first().copied(), push);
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
                pair_geometry(
                    self.posed.skeleton(a, ka.vertices),
                    ka.radius,
                    self.posed.skeleton(b, kb.vertices),
                    kb.radius,
                )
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
}

impl<'a, P: FnMut(Contact)> Out<'a, P> {
    /// Contacts from key `first` on (the start of `carried` when `None`).
    fn new(carried: &'a [Carried], first: Option<(u32, u32)>, push: P) -> Self {
        Out {
            histories: Histories::from(carried, first),
            seen: PairChecks::default(),
            push,
        }
    }

    /// A contact of i and j with geometry `g`.
    #[inline]
    fn found(&mut self, i: u32, j: u32, g: ContactGeometry) {
        if g.skeletons_intersect && self.seen.intersecting.is_none() {
            self.seen.intersecting = Some((i, j));
        }
        if g.overlap > self.seen.worst.0 {
            self.seen.worst = (g.overlap, i, j);
        }
        (self.push)(Contact {
            i,
            j,
            overlap: g.overlap,
            normal: g.normal,
            point: g.point,
            history: self.histories.of((i, j)),
        });
    }
}

/// A walk through last step's histories (sorted by key), asked for this
/// step's keys in increasing order.
struct Histories<'a> {
    old: &'a [Carried],
    k: usize,
}

impl<'a> Histories<'a> {
    /// A walk that starts at key `first` (the start when `None`).
    fn from(old: &'a [Carried], first: Option<(u32, u32)>) -> Histories<'a> {
        let k = first.map_or(0, |first| old.partition_point(|o| o.key < first));
        Histories { old, k }
    }

    /// The history carried for `key`, zero when none is.
    #[inline]
    fn of(&mut self, key: (u32, u32)) -> DVec3 {
        while self.k < self.old.len() && self.old[self.k].key < key {
            self.k += 1;
        }
        match self.old.get(self.k) {
            Some(o) if o.key == key => o.history,
            _ => DVec3::ZERO,
        }
    }
}

/// Where the wall contacts last measured each particle, how far it may go
/// from there and stay clear of every wall but its near ones, and which of
/// the first eight walls are near (measured every step while it stays
/// within its room; 0 room: measure it against every wall every step).
/// Kept by the system between steps, dropped when the walls change;
/// particles poured in since start at 0. On several threads, each run of
/// particles' buffers are kept too, so that a bed's floor layer does not
/// grow a buffer from nothing every step.
#[derive(Default)]
pub struct WallRoom {
    at: Vec<DVec3>,
    room: Vec<f64>,
    near: Vec<u8>,
    runs: Vec<WallRun>,
}

/// A run of particles' wall contacts and escapes, and the largest overlap
/// among its contacts.
struct WallRun {
    found: Vec<WallContact>,
    gone: Vec<(u32, u32)>,
    worst: Worst,
}

impl Default for WallRun {
    fn default() -> WallRun {
        WallRun {
            found: Vec::new(),
            gone: Vec::new(),
            worst: NO_OVERLAP,
        }
    }
}

/// What measuring particles against the walls reads.
struct WallFinder<'a> {
    walls: &'a [Wall],
    kinds: &'a [Kind],
    position: &'a [DVec3],
    species: &'a [u16],
    posed: &'a Posed,
    carried: &'a [Carried],
}

impl WallFinder<'_> {
    /// The wall contacts of the particles from `first` on, one per place of
    /// [`WallRoom`]'s `at`, `room` and `near` (`places`), with their
    /// carried histories, in order to `found`, and the particles beyond a
    /// wall to `gone`; returns the largest overlap (the first among
    /// equals).
    fn run(
        &self,
        first: usize,
        places: (&mut [DVec3], &mut [f64], &mut [u8]),
        found: &mut Vec<WallContact>,
        gone: &mut Vec<(u32, u32)>,
    ) -> Worst {
        let mut histories = Histories::from(self.carried, Some((first as u32, 0)));
        let mut worst = NO_OVERLAP;
        let (at, room, near) = places;
        let places = at.iter_mut().zip(room.iter_mut()).zip(near.iter_mut());
        for (k, ((at, room), near)) in places.enumerate() {
            let i = first + k;
            let x = self.position[i];
            // Within its room of where it was last measured, a particle is
            // clear of every wall but its near ones: most of a bed's
            // particles, passed over with one distance.
            let within = (x - *at).length_squared() < *room * *room;
            if within && *near == 0 {
                continue;
            }
            let kind = self.kinds[self.species[i] as usize];
            // Beyond this from a wall, the mass centre keeps every vertex
            // further than r from it (a distance to a surface changes no
            // faster than the point moves), with room for rounding.
            let clear = (1.0 + 1e-9) * kind.bounding;
            let mut least = f64::INFINITY;
            let mut close = 0u8;
            for (w, wall) in self.walls.iter().enumerate() {
                let bit = if w < 8 { 1u8 << w } else { 0 };
                if within {
                    // Only the near walls: the others are still clear,
                    // and a wall that would be found clear gives no
                    // contact when measured.
                    if *near & bit == 0 {
                        continue;
                    }
                } else if let Some(r) = clearance(wall, x, clear) {
                    least = least.min(r);
                    continue;
                } else if bit == 0 {
                    least = 0.0;
                } else {
                    close |= bit;
                }
                let (centre, centre_normal) = point_to_wall(wall, x);
                let (d, normal, p) = if kind.vertices == 1 {
                    // A sphere's skeleton is its mass centre.
                    (centre, centre_normal, x)
                } else if centre > clear {
                    continue;
                } else {
                    wall_distance(wall, self.posed.skeleton(i, kind.vertices))
                };
                let (i, w) = (i as u32, w as u32);
                if d < 0.0 && centre < 0.0 {
                    gone.push((i, w));
                }
                if d < kind.radius {
                    let overlap = kind.radius - d;
                    if overlap > worst.0 {
                        worst = (overlap, i, w);
                    }
                    found.push(WallContact {
                        i,
                        wall: w,
                        overlap,
                        normal,
                        point: p + normal * d,
                        history: histories.of((i, w)),
                        force: DVec3::ZERO,
                    });
                }
            }
            if !within {
                *at = x;
                *room = least.max(0.0);
                *near = close;
            }
        }
        worst
    }
}

/// Walls at this step's time: each moving wall carried from its scene pose,
/// and every wall's velocity field.
pub fn move_walls(clock: Res<Clock>, mut motion: ResMut<WallMotion>, mut walls: ResMut<Walls>) {
    let m = &mut *motion;
    for &(w, base, how) in &m.moving {
        let ((centre, turn, shift), (v, omega)) = how.at(clock.time);
        walls.0[w] = base.moved(centre, turn, shift);
        m.velocity[w] = (v, omega, centre + shift);
    }
}

/// Particle–wall contacts, with last step's tangential histories carried
/// over, and particles beyond a wall.
pub fn wall_contacts(
    walls: Res<Walls>,
    posed: Res<Posed>,
    particles: Query<(&Position, &SpeciesId)>,
    species: Res<SpeciesTable>,
    mut contacts: ResMut<Contacts>,
    mut checks: ResMut<WallChecks>,
    mut room: Local<WallRoom>,
    renumbered: Res<Renumbered>,
) {
    let (position, kind) = one_table(particles.contiguous_iter())
        .map_or((&[][..], &[][..]), |(x, k)| (values(x), values(k)));
    let kinds = kinds(&species.0);
    let n = position.len();
    if walls.is_changed() || renumbered.is_changed() {
        room.at.clear();
        room.room.clear();
        room.near.clear();
    }
    room.at.resize(n, DVec3::ZERO);
    room.room.resize(n, 0.0);
    room.near.resize(n, 0);
    let WallRoom {
        at,
        room,
        near,
        runs,
    } = &mut *room;
    let Contacts {
        walls: found,
        carried_walls,
        ..
    } = &mut *contacts;
    let finder = WallFinder {
        walls: &walls.0,
        kinds: &kinds,
        position,
        species: kind,
        posed: &posed,
        carried: carried_walls,
    };
    found.clear();
    checks.escapes.clear();
    if rayon::current_num_threads() == 1 {
        // One thread: straight into place, no run buffers to copy.
        checks.worst = finder.run(0, (at, room, near), found, &mut checks.escapes);
        return;
    }
    let len = particle_run(!kinds.iter().all(|k| k.vertices == 1));
    runs.resize_with(n.div_ceil(len), WallRun::default);
    runs.par_iter_mut()
        .zip(at.par_chunks_mut(len))
        .zip(room.par_chunks_mut(len))
        .zip(near.par_chunks_mut(len))
        .enumerate()
        .for_each(|(k, (((run, at), room), near))| {
            run.found.clear();
            run.gone.clear();
            run.worst = finder.run(k * len, (at, room, near), &mut run.found, &mut run.gone);
        });
    checks.worst = runs.iter().fold(NO_OVERLAP, |worst, r| {
        if r.worst.0 > worst.0 { r.worst } else { worst }
    });
    for r in runs.iter() {
        checks.escapes.extend_from_slice(&r.gone);
    }
    concat(runs.iter().map(|r| &r.found[..]), found);
}

/// Largest overlap of the step against ξ_m, intersecting skeletons, and
/// particles that left the container (a stop whatever the overlap policy).
pub fn monitor(
    contacts: Res<Contacts>,
    settings: Res<Settings>,
    clock: Res<Clock>,
    pairs: Res<PairChecks>,
    walls: Res<WallChecks>,
    mut stats: ResMut<Stats>,
    mut halt: ResMut<Halt>,
    particles: Query<&ParticleId>,
) {
    // Rows name the particles here; a failure names their ids.
    let ids = one_table(particles.contiguous_iter()).map_or(&[][..], values);
    let id = |row: u32| ids[row as usize];
    let mut worst = pairs.worst;
    if walls.worst.0 > worst.0 {
        worst = (walls.worst.0, walls.worst.1, u32::MAX - walls.worst.2);
    }
    let escapes = &walls.escapes;
    stats.max_overlap = worst;
    stats.max_overlap_run = stats.max_overlap_run.max(worst.0);
    stats.contacts_total += (contacts.pairs.len() + contacts.walls.len()) as u64;
    let step = clock.step;
    if let Some(&(_, wall)) = escapes.first()
        && halt.0.is_none()
    {
        halt.0 = Some(Failure::Escaped {
            step,
            ids: escapes.iter().map(|e| id(e.0)).take(16).collect(),
            wall,
        });
    }
    if let Some((i, j)) = pairs.intersecting
        && settings.on_overlap == OverlapPolicy::Stop
        && halt.0.is_none()
    {
        halt.0 = Some(Failure::Intersecting {
            step,
            i: id(i),
            j: id(j),
        });
    }
    if worst.0 > settings.max_overlap {
        let name = |k: u32| {
            if k > u32::MAX / 2 {
                format!("wall {}", u32::MAX - k)
            } else {
                format!("particle {}", id(k))
            }
        };
        let failure = Failure::Overlap {
            step,
            overlap: worst.0,
            limit: settings.max_overlap,
            a: name(worst.1),
            b: name(worst.2),
        };
        match settings.on_overlap {
            OverlapPolicy::Stop => {
                if halt.0.is_none() {
                    halt.0 = Some(failure);
                }
            }
            OverlapPolicy::Warn => {
                if !stats.warned {
                    stats.warned = true;
                    eprintln!("warning: {failure}");
                }
            }
        }
    }
}
