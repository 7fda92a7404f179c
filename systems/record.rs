//! Record stage: every k steps, one trace row per traced particle
//! (`step,time,id,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz`).

use std::io::Write;

use bevy_ecs::prelude::*;

use super::one_table;

use crate::components::{
    AngularMomentum, Clock, Orientation, ParticleId, Position, SpeciesId, SpeciesTable, Velocity,
    values,
};

/// Where trace rows go, which particles, how often.
#[derive(Resource)]
pub struct Trace {
    /// Particle ids.
    pub ids: Vec<u32>,
    /// Interval in steps.
    pub every: u64,
    /// The CSV sink.
    pub out: Box<dyn Write + Send + Sync>,
    /// The first write error, if any (reported by the runner).
    pub error: Option<String>,
}

/// The CSV header of a trace.
pub const TRACE_HEADER: &str = "step,time,id,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz";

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

/// Write the rows of the current state. The angular velocity is worked
/// out here from the angular momentum and orientation the step ended with
/// (ω = R I⁻¹ Rᵀ L), so that a row is one state. Rows come in the order of
/// the trace's ids; a particle that is gone has none.
pub fn write_rows(
    trace: &mut Trace,
    particles: &TraceQuery,
    species: &SpeciesTable,
    clock: &Clock,
) {
    let Some((ids, x, q, v, l, kind)) = one_table(particles.contiguous_iter()) else {
        return;
    };
    let ids = values(ids);
    for &id in &trace.ids {
        // A particle's row is its id until particles are removed.
        let row = match ids.get(id as usize) {
            Some(&at) if at == id => Some(id as usize),
            _ => ids.iter().position(|&at| at == id),
        };
        let Some(i) = row else { continue };
        let (x, q, v) = (x[i].0, q[i].0, v[i].0);
        let inertia = species.0[usize::from(kind[i].0)].inertia;
        let w = q * ((q.inverse() * l[i].0) / inertia);
        let row = format!(
            "{},{:e},{id},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
            clock.step, clock.time, x.x, x.y, x.z, q.w, q.x, q.y, q.z, v.x, v.y, v.z, w.x, w.y, w.z
        );
        if let Err(e) = trace.out.write_all(row.as_bytes()) {
            trace.error.get_or_insert(e.to_string());
        }
    }
}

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
