//! Broad-phase stage: pose every skeleton and covering sphere in the world,
//! derive angular velocities, and ask the scene's broad phase for candidate
//! pairs.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use super::MIN_LEN;

use crate::broad::BroadPhase;
use crate::components::{Bodies, Candidates, Posed, SpeciesTable, Stats};

/// The scene's broad phase.
#[derive(Resource)]
pub struct ActiveBroadPhase(pub Box<dyn BroadPhase>);

/// Each particle's bounding radius, by id (for the all-pairs oracle and the
/// pouring checks).
#[derive(Resource, Debug, Clone, Default)]
pub struct Bounding(pub Vec<f64>);

/// World vertices, covering spheres and angular velocities of every particle.
pub fn pose(
    mut bodies: ResMut<Bodies>,
    species: Res<SpeciesTable>,
    mut posed: ResMut<Posed>,
    mut bounding: ResMut<Bounding>,
) {
    let n = bodies.len();
    let b = &mut *bodies;
    let table = &species.0;
    if posed.stride == 0 {
        posed.stride = if table.iter().all(|s| s.is_sphere()) {
            1
        } else {
            4
        };
    }
    let stride = posed.stride;
    posed.vertices.resize(n * stride, DVec3::ZERO);
    b.angular_velocity.resize(n, DVec3::ZERO);
    posed
        .vertices
        .par_chunks_mut(stride)
        .zip(b.angular_velocity.par_iter_mut())
        .with_min_len(MIN_LEN)
        .enumerate()
        .for_each(|(i, (v, w))| {
            let s = &table[b.species[i] as usize];
            let (x, q) = (b.position[i], b.orientation[i]);
            if s.is_sphere() {
                // The skeleton is the mass centre and the inertia isotropic:
                // no rotation to apply.
                v[0] = x;
                *w = b.angular_momentum[i] / s.inertia.x;
                return;
            }
            for (p, local) in v.iter_mut().zip(s.shape.skeleton().vertices()) {
                *p = x + q * *local;
            }
            let body_l = q.inverse() * b.angular_momentum[i];
            *w = q * (body_l / s.inertia);
        });
    // Covering spheres, particle by particle (a prefix sum keeps them dense).
    if posed.first.len() != n + 1 {
        posed.first.clear();
        posed.first.push(0);
        posed.sphere_owner.clear();
        posed.sphere_radii.clear();
        for i in 0..n {
            let s = &table[b.species[i] as usize];
            for c in s.covering.iter() {
                posed.sphere_owner.push(i as u32);
                posed.sphere_radii.push(c.radius);
            }
            let last = *posed.first.last().expect("first holds 0");
            posed.first.push(last + s.covering.len() as u32);
        }
        bounding.0 = (0..n)
            .map(|i| table[b.species[i] as usize].bounding_radius)
            .collect();
    }
    let total = posed.sphere_owner.len();
    posed.sphere_centres.resize(total, DVec3::ZERO);
    let Posed {
        sphere_centres,
        sphere_owner,
        first,
        ..
    } = &mut *posed;
    sphere_centres
        .par_iter_mut()
        .with_min_len(MIN_LEN)
        .enumerate()
        .for_each(|(k, c)| {
            let i = sphere_owner[k] as usize;
            let s = &table[b.species[i] as usize];
            *c = if s.is_sphere() {
                b.position[i]
            } else {
                b.position[i] + b.orientation[i] * s.covering[k - first[i] as usize].centre
            };
        });
}

/// Candidate pairs from the scene's broad phase.
pub fn broad_phase(
    mut active: ResMut<ActiveBroadPhase>,
    posed: Res<Posed>,
    bodies: Res<Bodies>,
    bounding: Res<Bounding>,
    mut candidates: ResMut<Candidates>,
    mut stats: ResMut<Stats>,
) {
    active
        .0
        .update(&posed, &bodies.position, &bounding.0, &mut candidates.0);
    stats.candidates = candidates.0.len();
    stats.candidates_total += candidates.0.len() as u64;
    stats.broad = active.0.counters();
}
