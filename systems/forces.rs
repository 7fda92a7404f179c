//! Forces stage: the scene's force law, compiled for that law (no dynamic
//! call per contact), turns every contact into a force, and forces and
//! torques are summed per body in one fixed order in the same pass (its
//! wall contacts, then its pair contacts from the last to the first), so
//! that the result does not depend on the number of threads.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use std::mem::MaybeUninit;

use crate::components::one_table;
use crate::par::{particle_run, tile};

use crate::components::{
    Force, ParticleId, Position, SpeciesId, Torque, Velocity, values, values_mut,
};
use crate::contact::{
    ContactContext, ContactState, ForceLaw, Interaction, LawStates, PairTable, WALL, WALL_KIND,
};
use crate::posed::Posed;
use crate::resources::{
    Clock, Contact, ContactStates, Contacts, NEW_CONTACT, Settings, WallContact, WallMotion,
};
use crate::systems::record::ContactOutput;

/// What the laws read of the bodies: everything but the sums they write.
struct Moving<'a> {
    ids: &'a [u32],
    species: &'a [u16],
    /// Each species' material.
    materials: &'a [u16],
    position: &'a [DVec3],
    velocity: &'a [DVec3],
    angular_velocity: &'a [DVec3],
}

impl Moving<'_> {
    /// Velocity of body `i`'s material at `x`.
    #[inline]
    fn velocity_at(&self, i: usize, x: DVec3) -> DVec3 {
        self.velocity[i] + self.angular_velocity[i].cross(x - self.position[i])
    }

    /// The law's view of a contact of body `i` (P) with Q, whose material
    /// moves at `vq` at the contact point and turns at `wq`.
    #[inline(always)]
    fn context(&self, i: usize, q: Other, c: Geometry, dt: f64) -> ContactContext<'_> {
        let rel = q.velocity - self.velocity_at(i, c.point);
        let vn = rel.dot(c.normal);
        ContactContext {
            overlap: c.overlap,
            overlap_rate: -vn,
            normal: c.normal,
            tangential_velocity: rel - c.normal * vn,
            point: c.point,
            centres: [self.position[i], q.centre],
            spins: [self.angular_velocity[i], q.spin],
            species: [self.species[i], q.species],
            dt,
            rows: [i as u32, q.row],
            id_of_row: self.ids,
            material_of: self.materials,
        }
    }

    /// Body `j` as the Q of a contact at `point`.
    #[inline(always)]
    fn other(&self, j: usize, point: DVec3) -> Other {
        Other {
            velocity: self.velocity_at(j, point),
            spin: self.angular_velocity[j],
            centre: self.position[j],
            row: j as u32,
            species: self.species[j],
        }
    }
}

/// A contact's Q as its context needs it (a particle or a wall).
#[derive(Clone, Copy)]
struct Other {
    /// Its material's velocity at the contact point.
    velocity: DVec3,
    spin: DVec3,
    centre: DVec3,
    /// Its row, or a wall's [`WALL`] + index.
    row: u32,
    species: u16,
}

/// A contact's geometry.
#[derive(Clone, Copy)]
struct Geometry {
    point: DVec3,
    normal: DVec3,
    overlap: f64,
}

/// Law `L` with its coefficients and what it reads, for one step.
struct Laws<'a, L: ForceLaw> {
    table: &'a PairTable<L>,
    bodies: Moving<'a>,
    motion: Option<&'a WallMotion>,
    /// Last step's states, which this step's contacts start from.
    old: &'a ContactStates<L::State>,
    dt: f64,
    keep: bool,
    /// Whether some pair's contacts exert torques of their own.
    torques: bool,
    /// Whether each pair's force is kept ([`Contacts::forces`]).
    keep_forces: bool,
    /// Whether this law's forces come first in the step: they start the
    /// sums, the contacts' keys and the kept forces.
    first: bool,
}

impl<L: ForceLaw> Laws<'_, L> {
    /// Whether a pair contact is this law's, in a scene of several laws.
    #[inline(always)]
    fn has(&self, c: &Contact) -> bool {
        let s = self.bodies.species;
        let kind = s[c.i as usize] as usize * self.table.species + s[c.j as usize] as usize;
        c.overlap > self.table.gates[kind]
    }

    /// Whether a wall contact is this law's, in a scene of several laws.
    #[inline(always)]
    fn has_wall(&self, c: &WallContact) -> bool {
        c.overlap > self.table.wall_gates[self.bodies.species[c.i as usize] as usize]
    }

    /// A contact's state as the last step left it, or a new one's.
    #[inline(always)]
    fn carried(old: &[L::State], at: u32) -> L::State {
        if at == NEW_CONTACT {
            L::State::default()
        } else {
            old[at as usize]
        }
    }

    /// The states of a block of pair contacts, turned into their new
    /// tangent planes two at a time.
    #[inline(always)]
    fn states(&self, block: &[Contact], states: &mut [L::State]) {
        for (s, c) in states.iter_mut().zip(block) {
            *s = Self::carried(&self.old.pairs, c.carried);
        }
        let mut twos = states.chunks_exact_mut(2).zip(block.chunks_exact(2));
        for (s, c) in &mut twos {
            let [a, b] = s else { unreachable!() };
            L::State::turn_two(a, b, c[0].normal, c[1].normal);
        }
        let done = block.len() & !1;
        for (s, c) in states[done..].iter_mut().zip(&block[done..]) {
            s.turn(c.normal);
        }
    }

    /// A pair contact's interaction, its state already turned.
    #[inline(always)]
    fn pair(&self, c: &Contact, state: &mut L::State) -> Interaction {
        let b = &self.bodies;
        let (i, j) = (c.i as usize, c.j as usize);
        let n = self.table.species;
        let pair = &self.table.pairs[b.species[i] as usize * n + b.species[j] as usize];
        let geometry = Geometry {
            point: c.point,
            normal: c.normal,
            overlap: c.overlap,
        };
        let ctx = b.context(i, b.other(j, c.point), geometry, self.dt);
        L::force(pair, &ctx, state)
    }

    /// A wall contact's force (kept in it) and torque on the particle
    /// besides that force's moment, and its state, turned and updated.
    fn wall(&self, c: &mut WallContact) -> (DVec3, L::State) {
        let b = &self.bodies;
        let i = c.i as usize;
        let pair = &self.table.walls[b.species[i] as usize];
        let w = c.wall as usize;
        let (velocity, spin) = self.motion.map_or((DVec3::ZERO, DVec3::ZERO), |m| {
            (m.velocity_at(w, c.point), m.velocity[w].1)
        });
        let wall = Other {
            velocity,
            spin,
            centre: DVec3::INFINITY,
            row: WALL + c.wall,
            species: WALL_KIND,
        };
        let geometry = Geometry {
            point: c.point,
            normal: c.normal,
            overlap: c.overlap,
        };
        let ctx = b.context(i, wall, geometry, self.dt);
        let mut state = Self::carried(&self.old.walls, c.carried);
        if self.keep {
            state.turn(c.normal);
        }
        let it = L::force(pair, &ctx, &mut state);
        c.force = it.force;
        (it.torque_p, state)
    }
}

/// Contacts whose states are turned at a time.
const TURN: usize = 64;

/// A pair contact whose j lies beyond the range of bodies its i lies in:
/// what the later range's sum needs of it.
struct Crossing {
    j: u32,
    point: DVec3,
    force: DVec3,
    /// The law's torque on Q besides the force's moment.
    torque: DVec3,
}

/// What the forces stage reads and writes of each particle.
type Summed = (
    &'static ParticleId,
    &'static SpeciesId,
    &'static Position,
    &'static Velocity,
    &'static mut Force,
    Option<&'static mut Torque>,
);

/// Law `L`'s contact states: last step's (a resource, which checkpoints and
/// renumbering see), and the buffers of the step before, reused.
type StateBuffers<'w, 's, L> = (
    ResMut<'w, LawStates<L>>,
    Local<'s, ContactStates<<L as ForceLaw>::State>>,
);

/// What reads the pair forces on some steps: the contact and ParaView
/// outputs and the measures.
type ForceReaders<'w> = (
    Option<Res<'w, ContactOutput>>,
    Option<Res<'w, crate::vtk::VtkOutput>>,
    Option<Res<'w, crate::measure::Measures>>,
);

/// Contact forces with law `L`, and per-body sums of forces (and torques
/// with spin) in a fixed order, so that the result does not depend on the
/// number of threads: each body's wall contacts in contact order, then its
/// pair contacts in reverse contact order.
///
/// The bodies are cut into one range per thread, and the contacts, sorted
/// by (i, j) with j > i, into the runs whose i lies in each range. Each
/// range sums its wall contacts, then its run from the last contact to the
/// first, each force found as the sum reaches it, and lists the pairs whose
/// j lies beyond it. Then each range takes the listed pairs of earlier
/// ranges, the latest first. A body's contributions from earlier ranges
/// are its earliest contacts, so they come last in reverse order: no range
/// waits for another, where forward order would make every later range
/// wait for the pairs reaching into it before it could start. The states
/// for the next step's narrow phase, and their keys, are written in their
/// places in the same pass.
///
/// In a scene of several laws (`SHARED`), each law's system takes the
/// contacts of its own pairs ([`PairTable::gates`]) and adds to the sums
/// of the laws before it, in the scene's order; a scene of one law tests
/// no contact.
pub fn forces<L: ForceLaw, const SHARED: bool>(
    table: Res<PairTable<L>>,
    clock: Res<Clock>,
    settings: Res<Settings>,
    motion: Option<Res<WallMotion>>,
    posed: Res<Posed>,
    readers: ForceReaders,
    mut contacts: ResMut<Contacts>,
    (mut states, mut spare): StateBuffers<L>,
    mut particles: Query<Summed>,
) {
    let motion = motion.as_deref();
    let Some((ids, species, position, velocity, mut force, mut torque)) =
        one_table(particles.contiguous_iter_mut())
    else {
        return;
    };
    let (ids, species, position, velocity) = (
        values(ids),
        values(species),
        values(position),
        values(velocity),
    );
    let force = values_mut(force.bypass_change_detection());
    let torque = match (&mut torque, settings.spin) {
        (Some(t), true) => values_mut(t.bypass_change_detection()),
        _ => &mut [][..],
    };
    // Last step's states move aside, and their buffers of the step before
    // take this step's.
    let states = &mut states.0;
    std::mem::swap(states, &mut *spare);
    let laws = Laws {
        table: &table,
        bodies: Moving {
            ids,
            species,
            materials: &table.materials,
            position,
            velocity,
            angular_velocity: &posed.angular_velocity,
        },
        motion,
        old: &spare,
        dt: clock.dt,
        keep: settings.keep_states,
        torques: table.torques,
        keep_forces: {
            // They read them at the end of steps they divide.
            let (output, vtk, measures) = &readers;
            let due =
                |every: Option<u64>| every.is_some_and(|k| (clock.step + 1).is_multiple_of(k));
            due(output.as_ref().map(|o| o.every))
                || due(vtk.as_ref().map(|o| o.every))
                || due(measures.as_ref().map(|o| o.every))
        },
        first: table.first,
    };
    let run = particle_run(settings.orient);
    if settings.spin {
        sums::<L, true, SHARED>(&laws, &mut contacts, states, force, torque, run);
    } else {
        sums::<L, false, SHARED>(&laws, &mut contacts, states, force, torque, run);
    }
}

/// `items` cut at the given places (the first at 0).
fn cut<'a, T>(items: &'a mut [T], at: &[usize]) -> Vec<&'a mut [T]> {
    tile(items, at.windows(2).map(|w| w[1] - w[0]))
}

/// The forces and sums of [`forces`] (torques with `SPIN`; `torque` is
/// empty without), the bodies cut into one range per thread of at least
/// `run` bodies. With states kept, every contact's is, in contact order,
/// each written in its place by the range that has it, into `states`.
fn sums<L: ForceLaw, const SPIN: bool, const SHARED: bool>(
    laws: &Laws<L>,
    c: &mut Contacts,
    states: &mut ContactStates<L::State>,
    force: &mut [DVec3],
    torque: &mut [DVec3],
    run: usize,
) {
    let n = force.len();
    let parts = rayon::current_num_threads().min(n / run).max(1);
    let Contacts {
        pairs,
        carried,
        walls,
        carried_walls,
        forces,
    } = c;
    let lo: Vec<usize> = (0..=parts).map(|t| t * n / parts).collect();
    let pair_at: Vec<usize> = lo
        .iter()
        .map(|&l| pairs.partition_point(|x| (x.i as usize) < l))
        .collect();
    let wall_at: Vec<usize> = lo
        .iter()
        .map(|&l| walls.partition_point(|x| (x.i as usize) < l))
        .collect();
    let kept = |at: &[usize]| -> Vec<usize> {
        if laws.keep {
            at.to_vec()
        } else {
            vec![0; parts + 1]
        }
    };
    let (carried_at, carried_wall_at) = (kept(&pair_at), kept(&wall_at));
    // The keys, in contact order: the next step's narrow phase finds each
    // state by them.
    if laws.first {
        carried.clear();
        carried_walls.clear();
        if laws.keep {
            carried.extend(pairs.iter().map(|x| (x.i, x.j)));
            carried_walls.extend(walls.iter().map(WallContact::key));
        }
    }
    let ContactStates {
        pairs: pair_states,
        walls: wall_states,
    } = states;
    pair_states.clear();
    pair_states.reserve_exact(carried_at[parts]);
    wall_states.clear();
    wall_states.reserve_exact(carried_wall_at[parts]);
    if laws.first {
        forces.clear();
    }
    let forces_at = if laws.keep_forces {
        forces.resize(pairs.len(), DVec3::ZERO);
        pair_at.clone()
    } else {
        vec![0; parts + 1]
    };
    let runs: Vec<Part> = cut(pairs, &pair_at)
        .into_iter()
        .zip(cut(walls, &wall_at))
        .zip(cut(forces, &forces_at))
        .enumerate()
        .map(|(t, ((pairs, walls), forces))| Part {
            bodies: lo[t]..lo[t + 1],
            pairs,
            walls,
            forces,
        })
        .collect();
    let torque_at: Vec<usize> = if SPIN { lo.clone() } else { vec![0; parts + 1] };
    let sum_range = |(((p, force), torque), out): (((Part, _), _), _)| -> Vec<Crossing> {
        p.sum::<L, SPIN, SHARED>(laws, force, torque, out)
    };
    let work = runs
        .into_iter()
        .zip(cut(force, &lo))
        .zip(cut(torque, &torque_at))
        .zip(
            cut(
                &mut pair_states.spare_capacity_mut()[..carried_at[parts]],
                &carried_at,
            )
            .into_iter()
            .zip(cut(
                &mut wall_states.spare_capacity_mut()[..carried_wall_at[parts]],
                &carried_wall_at,
            )),
        );
    if parts == 1 {
        work.for_each(|w| {
            let _ = sum_range(w);
        });
    } else {
        let reaching: Vec<Vec<Crossing>> = work
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(sum_range)
            .collect();
        // Then each range takes the pairs of earlier ranges that reach into
        // it, the latest first: every body's pairs summed from the last
        // contact to the first, as on one thread.
        let position = laws.bodies.position;
        cut(force, &lo)
            .into_par_iter()
            .zip(cut(torque, &torque_at))
            .enumerate()
            .for_each(|(t, (force, torque))| {
                let (base, end) = (lo[t], lo[t + 1]);
                for x in reaching[..t].iter().rev().flatten() {
                    let j = x.j as usize;
                    if (base..end).contains(&j) {
                        force[j - base] += x.force;
                        if SPIN {
                            // As the range itself adds them: the moment,
                            // then the law's torque.
                            torque[j - base] += (x.point - position[j]).cross(x.force);
                            if laws.torques {
                                torque[j - base] += x.torque;
                            }
                        }
                    }
                }
            });
    }
    // SAFETY: the ranges' slots tile the first places of each list's spare
    // capacity, and each range wrote every one of its slots (a state for
    // each of its contacts when states are kept, no slot otherwise).
    unsafe {
        pair_states.set_len(carried_at[parts]);
        wall_states.set_len(carried_wall_at[parts]);
    }
}

/// A range of bodies, and the contacts whose i lies in it.
struct Part<'a> {
    bodies: std::ops::Range<usize>,
    pairs: &'a mut [Contact],
    walls: &'a mut [WallContact],
    /// The pairs' forces, where they are kept (empty otherwise).
    forces: &'a mut [DVec3],
}

/// Slots for a range's kept states: one per pair contact and one per wall
/// contact, or none when states are not kept.
type Slots<'a, S> = (&'a mut [MaybeUninit<S>], &'a mut [MaybeUninit<S>]);

impl Part<'_> {
    /// This range's sums into `force` and `torque` (the range's own places,
    /// zeroed first; `torque` empty without `SPIN`): its wall contacts, in order,
    /// then its pair contacts from the last to the first, each force found
    /// as the sum reaches it. Returns the pairs whose j lies beyond the
    /// range, in the order met, for the later range's sum. The contacts'
    /// states go to `out`.
    fn sum<L: ForceLaw, const SPIN: bool, const SHARED: bool>(
        self,
        laws: &Laws<L>,
        force: &mut [DVec3],
        torque: &mut [DVec3],
        out: Slots<L::State>,
    ) -> Vec<Crossing> {
        let position = laws.bodies.position;
        let (base, end) = (self.bodies.start, self.bodies.end);
        let keep = laws.keep;
        if laws.first {
            force.fill(DVec3::ZERO);
            torque.fill(DVec3::ZERO);
        }
        let torques = laws.torques;
        for (k, x) in self.walls.iter_mut().enumerate() {
            if SHARED && !laws.has_wall(x) {
                if keep {
                    let _ = out.1[k].write(L::State::default());
                }
                continue;
            }
            let (turn, state) = laws.wall(x);
            let i = x.i as usize;
            force[i - base] -= x.force;
            if SPIN {
                torque[i - base] -= (x.point - position[i]).cross(x.force);
                if torques {
                    torque[i - base] += turn;
                }
            }
            if keep {
                let _ = out.1[k].write(state);
            }
        }
        let last = end as u32;
        let keep_forces = laws.keep_forces;
        let mut reaching = Vec::new();
        // Blocks of contacts from the end: first every state fetched and
        // turned (for a tangential spring a division and a square root
        // each, two contacts to an instruction, in a loop of nothing else),
        // then the law and the sums on each, last first.
        let mut states = [L::State::default(); TURN];
        let mut next = self.pairs.len();
        for block in self.pairs.rchunks(TURN) {
            next -= block.len();
            let states = &mut states[..block.len()];
            if keep {
                laws.states(block, states);
            } else {
                states.fill(L::State::default());
            }
            for (k, x) in block.iter().enumerate().rev() {
                if SHARED && !laws.has(x) {
                    if keep {
                        let _ = out.0[next + k].write(L::State::default());
                    }
                    continue;
                }
                let (i, j) = (x.i as usize, x.j as usize);
                let it = laws.pair(x, &mut states[k]);
                let f = it.force;
                let inside = x.j < last;
                if inside {
                    force[j - base] += f;
                }
                force[i - base] -= f;
                if SPIN {
                    if inside {
                        torque[j - base] += (x.point - position[j]).cross(f);
                    }
                    torque[i - base] -= (x.point - position[i]).cross(f);
                    if torques {
                        if inside {
                            torque[j - base] += it.torque_q;
                        }
                        torque[i - base] += it.torque_p;
                    }
                }
                if keep {
                    let _ = out.0[next + k].write(states[k]);
                }
                if keep_forces {
                    self.forces[next + k] = f;
                }
                if !inside {
                    reaching.push(Crossing {
                        j: x.j,
                        point: x.point,
                        force: f,
                        torque: if torques { it.torque_q } else { DVec3::ZERO },
                    });
                }
            }
        }
        reaching
    }
}
