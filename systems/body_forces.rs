//! Body forces, systems of the forces stage that add to each particle's
//! [`Force`] after the contact forces: gravity. A user's plugin adds its
//! own the same way (a fluid drag, a central field).

use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

use crate::components::{Force, SpeciesId, SpeciesTable, one_table, values, values_mut};
use crate::par::MIN_LEN;
use crate::resources::Gravity;

/// Gravity, a body force: m g added to every particle's [`Force`] (the
/// scene's `gravity`, its [`Gravity`] resource).
pub fn gravity(
    g: Res<Gravity>,
    species: Res<SpeciesTable>,
    mut particles: Query<(&mut Force, &SpeciesId)>,
) {
    let Some((mut force, kind)) = one_table(particles.contiguous_iter_mut()) else {
        return;
    };
    let weight: Vec<DVec3> = species.0.iter().map(|s| g.0 * s.mass).collect();
    values_mut(force.bypass_change_detection())
        .par_chunks_mut(MIN_LEN)
        .zip(values(kind).par_chunks(MIN_LEN))
        .for_each(|(fs, ks)| {
            for (f, k) in fs.iter_mut().zip(ks) {
                *f += weight[*k as usize];
            }
        });
}
