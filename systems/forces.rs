//! Forces stage: the scene's force law, compiled for that law (no dynamic
//! call per contact), turns every contact into a force, then forces and
//! torques are summed per body in contact order, so that the result does not
//! depend on the number of threads.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use super::MIN_LEN;

use crate::components::{Bodies, Carried, Clock, Contacts, Rolling, Settings, WallMotion};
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
    // nothing else), then the law on each.
    c.pairs.par_chunks_mut(TURN).for_each(|block| {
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
    });
    c.walls.par_iter_mut().with_min_len(MIN_LEN).for_each(|c| {
        let i = c.i as usize;
        let pair = &table.walls[b.species[i] as usize];
        let vq = motion.map_or(DVec3::ZERO, |m| m.velocity_at(c.wall as usize, c.point));
        let ctx = context(b, i, vq, c.point, c.normal, c.overlap, dt);
        if history {
            c.history = rotate_history(c.history, c.normal);
        }
        c.force = L::force(pair, &ctx, &mut c.history);
    });
    let b = &mut *bodies;
    b.force.clear();
    b.force.resize(b.position.len(), DVec3::ZERO);
    // The nonzero histories for the next step's narrow phase, gathered in
    // the sums' pass, which reads every contact anyway.
    c.carried.clear();
    c.carried.reserve_exact(c.pairs.len());
    c.carried_walls.clear();
    c.carried_walls.reserve_exact(c.walls.len());
    if settings.spin {
        b.torque.clear();
        b.torque.resize(b.position.len(), DVec3::ZERO);
        for x in &c.pairs {
            let (i, j) = (x.i as usize, x.j as usize);
            b.force[j] += x.force;
            b.force[i] -= x.force;
            b.torque[j] += (x.point - b.position[j]).cross(x.force);
            b.torque[i] -= (x.point - b.position[i]).cross(x.force);
            c.carried.extend(Carried::of((x.i, x.j), x.history));
        }
        for x in &c.walls {
            let i = x.i as usize;
            b.force[i] -= x.force;
            b.torque[i] -= (x.point - b.position[i]).cross(x.force);
            c.carried_walls
                .extend(Carried::of((x.i, x.wall), x.history));
        }
        if let Some(r) = rolling.as_deref() {
            roll(r, c, b, motion, dt);
        }
    } else {
        for x in &c.pairs {
            b.force[x.j as usize] += x.force;
            b.force[x.i as usize] -= x.force;
            c.carried.extend(Carried::of((x.i, x.j), x.history));
        }
        for x in &c.walls {
            b.force[x.i as usize] -= x.force;
            c.carried_walls
                .extend(Carried::of((x.i, x.wall), x.history));
        }
    }
}

/// The viscous part of rolling friction stops a contact's relative rotation
/// over this many steps at the least: with fewer than twice as many contacts
/// on a body, the explicit update neither overshoots nor grows.
const ROLLING_STEPS: f64 = 16.0;

/// Rolling friction torques, added after the contacts' own (the same order
/// on any number of threads). At a contact of P and Q pressed by f_n > 0,
/// the torque on P is −min(μ_r f_n R, I ω / (16 dt)) ω̂, with ω = ω_P − ω_Q
/// their relative rotation (rolling and twisting both: a grain turning about
/// its contact normals is what keeps a settled bed moving without it),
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
