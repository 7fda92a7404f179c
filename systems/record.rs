//! Record stage: every k steps, one trace row per traced particle
//! (`step,time,id,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz`).

use std::io::Write;

use bevy_ecs::prelude::*;

use crate::components::{Bodies, Clock, SpeciesTable};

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

/// Write the rows of the current state. The angular velocity is worked
/// out here from the angular momentum and orientation the step ended with
/// (ω = R I⁻¹ Rᵀ L), so that a row is one state: the bodies' own
/// `angular_velocity` is derived at the start of the next step.
pub fn write_rows(trace: &mut Trace, bodies: &Bodies, species: &SpeciesTable, clock: &Clock) {
    for &id in &trace.ids {
        let i = id as usize;
        if i >= bodies.len() {
            continue;
        }
        let (x, q, v) = (
            bodies.position[i],
            bodies.orientation[i],
            bodies.velocity[i],
        );
        let inertia = species.0[usize::from(bodies.species[i])].inertia;
        let w = q * ((q.inverse() * bodies.angular_momentum[i]) / inertia);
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
    bodies: Res<Bodies>,
    species: Res<SpeciesTable>,
    clock: Res<Clock>,
) {
    if clock.step.is_multiple_of(trace.every) {
        write_rows(&mut trace, &bodies, &species, &clock);
    }
}
