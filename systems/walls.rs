//! Wall contacts: each skeleton vertex whose sphere reaches into a wall, the
//! tangential histories carried from the last step, the particles beyond a
//! wall; and the moving walls carried to the step's time.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use super::narrow_phase::{Histories, Kind, NO_OVERLAP, Worst, kinds};
use crate::components::{Position, SpeciesId, SpeciesTable, one_table, values};
use crate::geometry::walls::{Wall, clearance, point_to_wall, wall_distance};
use crate::par::{concat, particle_run};
use crate::posed::Posed;
use crate::resources::{
    Clock, Contacts, NEW_CONTACT, Renumbered, StageStart, WallContact, WallMotion, Walls,
};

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
    carried: &'a [(u32, u32)],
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
                let (i, w) = (i as u32, w as u32);
                if kind.vertices == 1 {
                    // A sphere's skeleton is its mass centre.
                    if centre < 0.0 {
                        gone.push((i, w));
                    }
                    touch(
                        (i, w, 0),
                        kind.radius,
                        (x, centre, centre_normal),
                        &mut histories,
                        found,
                        &mut worst,
                    );
                    continue;
                }
                if centre > clear {
                    continue;
                }
                let skeleton = self.posed.skeleton(i as usize, kind.vertices);
                if centre < 0.0 && wall_distance(wall, skeleton) < 0.0 {
                    gone.push((i, w));
                }
                for (v, p) in (0u32..).zip(skeleton) {
                    let (d, normal) = point_to_wall(wall, *p);
                    touch(
                        (i, w, v),
                        kind.radius,
                        (*p, d, normal),
                        &mut histories,
                        found,
                        &mut worst,
                    );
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

/// The contact of vertex `v` of particle `i`'s skeleton with wall `w`,
/// given the vertex, its distance to the wall and the normal there, when
/// the vertex's sphere of `radius` reaches into the wall.
#[inline]
fn touch(
    (i, w, v): (u32, u32, u32),
    radius: f64,
    (p, d, normal): (DVec3, f64, DVec3),
    histories: &mut Histories,
    found: &mut Vec<WallContact>,
    worst: &mut Worst,
) {
    if d >= radius {
        return;
    }
    let overlap = radius - d;
    if overlap > worst.0 {
        *worst = (overlap, i, w);
    }
    let mut c = WallContact {
        i,
        wall: w,
        vertex: v,
        overlap,
        normal,
        point: p + normal * d,
        carried: NEW_CONTACT,
        force: DVec3::ZERO,
    };
    c.carried = histories.of(c.key());
    found.push(c);
}

/// Walls at this step's time (on the stage's clock): each moving wall
/// carried from its scene pose,
/// and every wall's velocity field.
pub fn move_walls(
    clock: Res<Clock>,
    stage: Res<StageStart>,
    mut motion: ResMut<WallMotion>,
    mut walls: ResMut<Walls>,
) {
    let m = &mut *motion;
    let t = stage.time_of(&clock);
    for &(w, base, how) in &m.moving {
        let ((centre, turn, shift), (v, omega)) = how.at(t);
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
