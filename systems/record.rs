//! Record stage: every k steps, one trace row per traced particle
//! (`step,time,id,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz`).

use bevy_ecs::prelude::*;

use crate::components::one_table;
use crate::trace::{Trace, Traced};

use crate::components::{
    AngularMomentum, Orientation, ParticleId, Position, SpeciesId, SpeciesTable, Velocity, values,
};
use crate::resources::Clock;

/// The components a trace row reads, in the particles' table.
pub type TraceQuery<'w, 's> = Query<
    'w,
    's,
    (
        &'static ParticleId,
        &'static Position,
        &'static Orientation,
        &'static Velocity,
        &'static AngularMomentum,
        &'static SpeciesId,
    ),
>;

/// Trace rows every `every` steps.
pub fn trace(
    mut trace: ResMut<Trace>,
    particles: TraceQuery,
    species: Res<SpeciesTable>,
    clock: Res<Clock>,
) {
    if clock.step.is_multiple_of(trace.every) {
        write_rows(&mut trace, &particles, &species, &clock);
    }
}

/// The rows of the current state ([`Trace::write_rows`]).
pub fn write_rows(
    trace: &mut Trace,
    particles: &TraceQuery,
    species: &SpeciesTable,
    clock: &Clock,
) {
    if let Some((id, x, q, v, l, kind)) = one_table(particles.contiguous_iter()) {
        let traced = Traced {
            id: values(id),
            species: values(kind),
            position: values(x),
            orientation: values(q),
            velocity: values(v),
            angular_momentum: values(l),
        };
        trace.write_rows(traced, species, clock);
    }
}
