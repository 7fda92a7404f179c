//! Forces stage: the scene's force law, compiled for that law (no dynamic
//! call per contact), turns every contact into a force, then forces and
//! torques are summed per body in contact order, so that the result does not
//! depend on the number of threads.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use super::MIN_LEN;

use crate::components::{Bodies, Clock, Contacts, Settings, WallMotion};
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
#[inline]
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

/// Contact forces with law `L`, then per-body sums.
pub fn forces<L: ForceLaw>(
    table: Res<PairTable<L>>,
    clock: Res<Clock>,
    settings: Res<Settings>,
    motion: Option<Res<WallMotion>>,
    mut contacts: ResMut<Contacts>,
    mut bodies: ResMut<Bodies>,
) {
    let motion = motion.as_deref();
    let dt = clock.dt;
    let history = settings.history;
    let b = &*bodies;
    let n = table.species;
    let c = &mut *contacts;
    c.pairs.par_iter_mut().with_min_len(MIN_LEN).for_each(|c| {
        let (i, j) = (c.i as usize, c.j as usize);
        let pair = &table.pairs[b.species[i] as usize * n + b.species[j] as usize];
        let vq = velocity_at(b, j, c.point);
        let ctx = context(b, i, vq, c.point, c.normal, c.overlap, dt);
        if history {
            c.history = rotate_history(c.history, c.normal);
        }
        c.force = L::force(pair, &ctx, &mut c.history);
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
    if settings.spin {
        b.torque.clear();
        b.torque.resize(b.position.len(), DVec3::ZERO);
        for c in &c.pairs {
            let (i, j) = (c.i as usize, c.j as usize);
            b.force[j] += c.force;
            b.force[i] -= c.force;
            b.torque[j] += (c.point - b.position[j]).cross(c.force);
            b.torque[i] -= (c.point - b.position[i]).cross(c.force);
        }
        for c in &c.walls {
            let i = c.i as usize;
            b.force[i] -= c.force;
            b.torque[i] -= (c.point - b.position[i]).cross(c.force);
        }
    } else {
        for c in &c.pairs {
            b.force[c.j as usize] += c.force;
            b.force[c.i as usize] -= c.force;
        }
        for c in &c.walls {
            b.force[c.i as usize] -= c.force;
        }
    }
}
