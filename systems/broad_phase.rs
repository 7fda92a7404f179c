//! Broad-phase stage: pose every skeleton and covering sphere in the world,
//! derive angular velocities, and ask the scene's broad phase for candidate
//! pairs.

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use super::{one_table, particle_run};

use crate::broad::BroadPhase;
use crate::components::{
    AngularMomentum, Candidates, Orientation, Posed, Position, Settings, SpeciesId, SpeciesTable,
    Stats, values,
};

/// The scene's broad phase.
#[derive(Resource)]
pub struct ActiveBroadPhase(pub Box<dyn BroadPhase>);

/// Each particle's bounding radius, by id (for the all-pairs oracle and the
/// pouring checks).
#[derive(Resource, Debug, Clone, Default)]
pub struct Bounding(pub Vec<f64>);

/// World vertices, covering spheres and angular velocities of every
/// particle, in one pass over the particles (blocks of them in parallel,
/// each writing its own runs of the outputs).
pub fn pose(
    particles: Query<(&Position, &Orientation, &AngularMomentum, &SpeciesId)>,
    species: Res<SpeciesTable>,
    mut posed: ResMut<Posed>,
    mut bounding: ResMut<Bounding>,
    settings: Res<Settings>,
) {
    let (position, orientation, momentum, kinds) = match one_table(particles.contiguous_iter()) {
        Some((x, q, l, k)) => (values(x), values(q), values(l), values(k)),
        None => (&[][..], &[][..], &[][..], &[][..]),
    };
    let n = position.len();
    let table = &species.0;
    let only_spheres = table.iter().all(|s| s.is_sphere());
    posed.stride = if only_spheres { 0 } else { 4 };
    // Covering spheres, particle by particle (a prefix sum keeps them dense).
    if posed.first.len() != n + 1 {
        posed.first.clear();
        posed.first.push(0);
        posed.sphere_owner.clear();
        posed.sphere_radii.clear();
        for i in 0..n {
            let s = &table[kinds[i] as usize];
            for c in s.covering.iter() {
                posed.sphere_owner.push(i as u32);
                posed.sphere_radii.push(c.radius);
            }
            let last = *posed.first.last().expect("first holds 0");
            posed.first.push(last + s.covering.len() as u32);
        }
        bounding.0 = (0..n)
            .map(|i| table[kinds[i] as usize].bounding_radius)
            .collect();
    }
    let stride = posed.stride;
    let total = posed.sphere_owner.len();
    posed.vertices.resize(n * stride, DVec3::ZERO);
    posed.sphere_centres.resize(total, DVec3::ZERO);
    posed.angular_velocity.resize(n, DVec3::ZERO);
    let len = particle_run(settings.orient);
    if only_spheres {
        // Each particle's one covering sphere is itself, its skeleton its
        // mass centre (not posed) and its inertia isotropic.
        let inertia: Vec<f64> = table.iter().map(|s| s.inertia.x).collect();
        let Posed {
            sphere_centres,
            angular_velocity,
            ..
        } = &mut *posed;
        sphere_centres
            .par_chunks_mut(len)
            .zip(angular_velocity.par_chunks_mut(len))
            .zip(position.par_chunks(len))
            .zip(momentum.par_chunks(len).zip(kinds.par_chunks(len)))
            .for_each(|(((c, w), x), (l, kind))| {
                c.copy_from_slice(x);
                for ((w, l), kind) in w.iter_mut().zip(l).zip(kind) {
                    *w = *l / inertia[*kind as usize];
                }
            });
        return;
    }
    let Posed {
        vertices,
        sphere_centres,
        first,
        angular_velocity,
        ..
    } = &mut *posed;
    // Blocks of particles, each with its own run of every output.
    let mut blocks = Vec::with_capacity(n.div_ceil(len));
    let (mut vertices, mut centres, mut omega) = (
        &mut vertices[..],
        &mut sphere_centres[..],
        &mut angular_velocity[..],
    );
    for start in (0..n).step_by(len) {
        let end = (start + len).min(n);
        let (v, v_rest) = std::mem::take(&mut vertices).split_at_mut((end - start) * stride);
        let spheres = (first[end] - first[start]) as usize;
        let (c, c_rest) = std::mem::take(&mut centres).split_at_mut(spheres);
        let (w, w_rest) = std::mem::take(&mut omega).split_at_mut(end - start);
        blocks.push((start, v, c, w));
        (vertices, centres, omega) = (v_rest, c_rest, w_rest);
    }
    blocks.into_par_iter().for_each(|(start, v, c, w)| {
        let mut spheres = c.iter_mut();
        let end = start + w.len();
        let body = position[start..end]
            .iter()
            .zip(&orientation[start..end])
            .zip(momentum[start..end].iter().zip(&kinds[start..end]));
        for ((v, w), ((x, q), (l, kind))) in v.chunks_mut(stride).zip(w).zip(body) {
            let (x, q, l) = (*x, *q, *l);
            let s = &table[*kind as usize];
            if s.is_sphere() {
                // The skeleton is the mass centre, the one covering sphere
                // the sphere itself and the inertia isotropic: no rotation
                // to apply.
                v[0] = x;
                *w = l / s.inertia.x;
                if let Some(c) = spheres.next() {
                    *c = x;
                }
                continue;
            }
            let local = s.shape.skeleton().vertices();
            for (p, local) in v.iter_mut().zip(local) {
                *p = x + q * *local;
            }
            let weights = &s.covering_weights;
            match v[..local.len()] {
                [a, b] => sums(weights, &mut spheres, |k| a * k[0] + b * k[1]),
                [a, b, c] => sums(weights, &mut spheres, |k| a * k[0] + b * k[1] + c * k[2]),
                [a, b, c, d] => sums(weights, &mut spheres, |k| {
                    a * k[0] + b * k[1] + c * k[2] + d * k[3]
                }),
                _ => unreachable!("a one-vertex skeleton is a sphere's, posed above"),
            }
            let body_l = q.inverse() * l;
            *w = q * (body_l / s.inertia);
        }
    });
}

/// A particle's posed covering spheres, each the sum `sum` of the posed
/// vertices with its weights. The species' weights first: a zip takes from
/// its first iterator before it finds the second one done.
#[inline(always)]
fn sums<'a>(
    weights: &[[f64; 4]],
    spheres: &mut impl Iterator<Item = &'a mut DVec3>,
    sum: impl Fn(&[f64; 4]) -> DVec3,
) {
    for (k, c) in weights.iter().zip(spheres) {
        *c = sum(k);
    }
}

/// Candidate pairs from the scene's broad phase.
pub fn broad_phase(
    mut active: ResMut<ActiveBroadPhase>,
    posed: Res<Posed>,
    particles: Query<&Position>,
    bounding: Res<Bounding>,
    mut candidates: ResMut<Candidates>,
    mut stats: ResMut<Stats>,
) {
    let position = one_table(particles.contiguous_iter()).map_or(&[][..], values);
    active
        .0
        .update(&posed, position, &bounding.0, &mut candidates.0);
    stats.candidates = candidates.0.len();
    stats.candidates_total += candidates.0.len() as u64;
    stats.broad = active.0.counters();
}
