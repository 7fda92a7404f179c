//! Forces stage: the scene's force law, compiled for that law (no dynamic
//! call per contact), turns every contact into a force, then forces and
//! torques are summed per body in contact order, so that the result does not
//! depend on the number of threads.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use super::{MIN_LEN, concat};

use crate::components::{
    Bodies, Carried, Clock, Contact, Contacts, Rolling, Settings, WallContact, WallMotion,
};
use crate::contact::{ContactContext, ForceLaw, rotate_history};

/// A law's coefficients for every pair of species, and for every species
/// against the walls' material.
#[derive(Resource)]
pub struct PairTable<L: ForceLaw> {
    /// Number of species.
    pub species: usize,
    /// `pairs[a * species + b]`.
    pub pairs: Vec<L::Pair>,
    /// `walls[a]`.
    pub walls: Vec<L::Pair>,
}

/// Velocity of body `i`'s material at `x`.
#[inline]
fn velocity_at(bodies: &Bodies, i: usize, x: DVec3) -> DVec3 {
    bodies.velocity[i] + bodies.angular_velocity[i].cross(x - bodies.position[i])
}

/// The law's view of a contact of body `i` (P) with Q, whose material moves
/// at `vq` at the contact point.
#[inline(always)]
fn context(
    bodies: &Bodies,
    i: usize,
    vq: DVec3,
    point: DVec3,
    normal: DVec3,
    overlap: f64,
    dt: f64,
) -> ContactContext {
    let rel = vq - velocity_at(bodies, i, point);
    let vn = rel.dot(normal);
    ContactContext {
        overlap,
        overlap_rate: -vn,
        normal,
        tangential_velocity: rel - normal * vn,
        dt,
    }
}

/// Contacts whose histories are turned at a time.
const TURN: usize = 64;

/// Contact forces with law `L`, then per-body sums.
pub fn forces<L: ForceLaw>(
    table: Res<PairTable<L>>,
    clock: Res<Clock>,
    settings: Res<Settings>,
    motion: Option<Res<WallMotion>>,
    rolling: Option<Res<Rolling>>,
    mut contacts: ResMut<Contacts>,
    mut bodies: ResMut<Bodies>,
) {
    let motion = motion.as_deref();
    let dt = clock.dt;
    let history = settings.history;
    let b = &*bodies;
    let n = table.species;
    let c = &mut *contacts;
    // Blocks of contacts: first every history turned into its new tangent
    // plane (a division and a square root each, which overlap in a loop of
    // nothing else), then the law on each. The wall contacts, fewer than a
    // task's worth in a bed, go alongside rather than after.
    let (pairs, walls) = (&mut c.pairs, &mut c.walls);
    let pair_forces = || {
        pairs.par_chunks_mut(TURN).for_each(|block| {
            if history {
                for c in block.iter_mut() {
                    c.history = rotate_history(c.history, c.normal);
                }
            }
            for c in block {
                let (i, j) = (c.i as usize, c.j as usize);
                let pair = &table.pairs[b.species[i] as usize * n + b.species[j] as usize];
                let vq = velocity_at(b, j, c.point);
                let ctx = context(b, i, vq, c.point, c.normal, c.overlap, dt);
                c.force = L::force(pair, &ctx, &mut c.history);
            }
        })
    };
    let wall_forces = || {
        walls.par_iter_mut().with_min_len(MIN_LEN).for_each(|c| {
            let i = c.i as usize;
            let pair = &table.walls[b.species[i] as usize];
            let vq = motion.map_or(DVec3::ZERO, |m| m.velocity_at(c.wall as usize, c.point));
            let ctx = context(b, i, vq, c.point, c.normal, c.overlap, dt);
            if history {
                c.history = rotate_history(c.history, c.normal);
            }
            c.force = L::force(pair, &ctx, &mut c.history);
        })
    };
    rayon::join(wall_forces, pair_forces);
    let b = &mut *bodies;
    if settings.spin {
        sums::<true>(c, b);
        if let Some(r) = rolling.as_deref() {
            roll(r, c, b, motion, dt);
        }
    } else {
        sums::<false>(c, b);
    }
}

/// Per-body sums of the contact forces (and torques with `SPIN`), and the
/// nonzero histories for the next step's narrow phase, gathered in the same
/// pass, which reads every contact anyway.
///
/// Each body's sum takes its contacts in contact order on any number of
/// threads. On several, the bodies are cut into one range per thread, and
/// the contacts, sorted by (i, j) with j > i, into the runs whose i lies in
/// each range. A range's body gets its contributions first from contacts of
/// earlier runs (those whose j lies beyond their own range, listed by a
/// first pass), in order, then from its own run, in order: the order of the
/// serial loop.
fn sums<const SPIN: bool>(c: &mut Contacts, b: &mut Bodies) {
    let n = b.position.len();
    b.force.clear();
    b.force.resize(n, DVec3::ZERO);
    if SPIN {
        b.torque.clear();
        b.torque.resize(n, DVec3::ZERO);
    }
    let parts = rayon::current_num_threads().min(n / MIN_LEN).max(1);
    let (pairs, walls) = (&c.pairs[..], &c.walls[..]);
    if parts == 1 {
        c.carried.clear();
        c.carried.reserve_exact(pairs.len());
        c.carried_walls.clear();
        c.carried_walls.reserve_exact(walls.len());
        let whole = Part {
            bodies: 0..n,
            pairs,
            walls,
        };
        let (force, torque) = (&mut b.force[..], &mut b.torque[..]);
        let out = (&mut c.carried, &mut c.carried_walls);
        whole.sum::<SPIN>(&[], force, torque, &b.position, out);
        return;
    }
    let lo: Vec<usize> = (0..=parts).map(|t| t * n / parts).collect();
    let pair_at: Vec<usize> = lo
        .iter()
        .map(|&l| pairs.partition_point(|x| (x.i as usize) < l))
        .collect();
    let wall_at: Vec<usize> = lo
        .iter()
        .map(|&l| walls.partition_point(|x| (x.i as usize) < l))
        .collect();
    let part = |t: usize| Part {
        bodies: lo[t]..lo[t + 1],
        pairs: &pairs[pair_at[t]..pair_at[t + 1]],
        walls: &walls[wall_at[t]..wall_at[t + 1]],
    };
    let crossing: Vec<Vec<&Contact>> = (0..parts)
        .into_par_iter()
        .map(|t| {
            let end = lo[t + 1] as u32;
            part(t).pairs.iter().filter(|x| x.j >= end).collect()
        })
        .collect();
    let mut force_parts = Vec::with_capacity(parts);
    let mut torque_parts = Vec::with_capacity(parts);
    let (mut force, mut torque) = (&mut b.force[..], &mut b.torque[..]);
    for t in 0..parts {
        let len = lo[t + 1] - lo[t];
        let (f, rest) = force.split_at_mut(len);
        force_parts.push(f);
        force = rest;
        let (q, rest) = torque.split_at_mut(if SPIN { len } else { 0 });
        torque_parts.push(q);
        torque = rest;
    }
    let position = &b.position;
    let found: Vec<(Vec<Carried>, Vec<Carried>)> = force_parts
        .into_par_iter()
        .zip(torque_parts)
        .enumerate()
        .map(|(t, (force, torque))| {
            let p = part(t);
            let mut out = (
                Vec::with_capacity(p.pairs.len()),
                Vec::with_capacity(p.walls.len()),
            );
            p.sum::<SPIN>(
                &crossing[..t],
                force,
                torque,
                position,
                (&mut out.0, &mut out.1),
            );
            out
        })
        .collect();
    concat(found.iter().map(|f| &f.0[..]), &mut c.carried);
    concat(found.iter().map(|f| &f.1[..]), &mut c.carried_walls);
}

/// A range of bodies and the contacts whose i lies in it.
struct Part<'a> {
    bodies: std::ops::Range<usize>,
    pairs: &'a [Contact],
    walls: &'a [WallContact],
}

impl Part<'_> {
    /// This range's sums into `force` and `torque` (the range's own places;
    /// `torque` empty without `SPIN`): first the contacts of earlier ranges
    /// with j here (`earlier`, each range's list in order), then this
    /// range's own contacts and wall contacts, whose nonzero histories go to
    /// `out`.
    fn sum<const SPIN: bool>(
        &self,
        earlier: &[Vec<&Contact>],
        force: &mut [DVec3],
        torque: &mut [DVec3],
        position: &[DVec3],
        out: (&mut Vec<Carried>, &mut Vec<Carried>),
    ) {
        let (base, end) = (self.bodies.start, self.bodies.end);
        for x in earlier.iter().flatten() {
            let j = x.j as usize;
            if (base..end).contains(&j) {
                force[j - base] += x.force;
                if SPIN {
                    torque[j - base] += (x.point - position[j]).cross(x.force);
                }
            }
        }
        for x in self.pairs {
            let (i, j) = (x.i as usize, x.j as usize);
            if j < end {
                force[j - base] += x.force;
            }
            force[i - base] -= x.force;
            if SPIN {
                if j < end {
                    torque[j - base] += (x.point - position[j]).cross(x.force);
                }
                torque[i - base] -= (x.point - position[i]).cross(x.force);
            }
            out.0.extend(Carried::of((x.i, x.j), x.history));
        }
        for x in self.walls {
            let i = x.i as usize;
            force[i - base] -= x.force;
            if SPIN {
                torque[i - base] -= (x.point - position[i]).cross(x.force);
            }
            out.1.extend(Carried::of((x.i, x.wall), x.history));
        }
    }
}

/// The viscous part of rolling friction stops a contact's relative rotation
/// over this many steps at the least: the explicit update does not
/// overshoot on a body with up to this many contacts, and stays stable
/// with fewer than twice as many.
const ROLLING_STEPS: f64 = 16.0;

/// Rolling friction torques, added after the contacts' own (the same order
/// on any number of threads). At a contact of P and Q pressed by f_n > 0,
/// the torque on P is −min(μ_r f_n R, I ω / (16 dt)) ω̂, with ω = ω_P − ω_Q
/// their relative rotation (rolling and twisting both: a turn about the
/// contact normal meets no tangential force),
/// R = a_P a_Q / (a_P + a_Q) from the lever arms a = |x_C − x|, and
/// I = I_P I_Q / (I_P + I_Q) from each species' smallest principal moment;
/// Q gets the opposite torque. Above the creep speed μ_r f_n R 16 dt / I this
/// is the constant directional torque of LIGGGHTS' `cdt` model; below it the
/// torque is viscous, so that bodies come to rest instead of chattering.
/// Against a wall, a_Q is infinite (R = a_P), I = I_P and ω_Q the wall's.
fn roll(r: &Rolling, c: &Contacts, b: &mut Bodies, motion: Option<&WallMotion>, dt: f64) {
    let torque = |mu: f64, fn_: f64, arm: f64, inertia: f64, w: DVec3| {
        let wl = w.length();
        if mu == 0.0 || fn_ <= 0.0 || wl == 0.0 {
            return DVec3::ZERO;
        }
        let m = (mu * fn_ * arm).min(inertia * wl / (ROLLING_STEPS * dt));
        w * (m / wl)
    };
    for x in &c.pairs {
        let (i, j) = (x.i as usize, x.j as usize);
        let (si, sj) = (b.species[i] as usize, b.species[j] as usize);
        let a_p = (x.point - b.position[i]).length();
        let a_q = (x.point - b.position[j]).length();
        let arm = if a_p + a_q > 0.0 {
            a_p * a_q / (a_p + a_q)
        } else {
            0.0
        };
        let (ip, iq) = (r.inertia[si], r.inertia[sj]);
        let t = torque(
            r.pairs[si * r.species + sj],
            x.force.dot(x.normal),
            arm,
            ip * iq / (ip + iq),
            b.angular_velocity[i] - b.angular_velocity[j],
        );
        b.torque[i] -= t;
        b.torque[j] += t;
    }
    for x in &c.walls {
        let i = x.i as usize;
        let s = b.species[i] as usize;
        let spin = motion.map_or(DVec3::ZERO, |m| m.velocity[x.wall as usize].1);
        // The wall's force on the particle is −force, along −normal.
        let t = torque(
            r.walls[s],
            x.force.dot(x.normal),
            (x.point - b.position[i]).length(),
            r.inertia[s],
            b.angular_velocity[i] - spin,
        );
        b.torque[i] -= t;
    }
}
