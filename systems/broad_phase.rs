//! Broad-phase stage: pose every skeleton and covering sphere in the world,
//! derive angular velocities, and ask the scene's broad phase for candidate
//! pairs.

use bevy_ecs::prelude::*;

use crate::broad::{ActiveBroadPhase, Bounding};
use crate::components::{
    AngularMomentum, Orientation, Position, SpeciesId, SpeciesTable, one_table, values,
};
use crate::posed::{PoseInput, Posed};
use crate::resources::{Candidates, Settings, Stats};

/// World vertices, covering spheres and angular velocities of every
/// particle ([`Posed::update`]).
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
    let state = PoseInput {
        position,
        orientation,
        momentum,
        kinds,
    };
    posed.update(&mut bounding.0, &species.0, state, settings.orient);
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
