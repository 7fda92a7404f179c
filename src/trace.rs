//! Traces: every k steps, one CSV row per traced particle, or per
//! particle (`step,time,id,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz`).

use std::io::Write;

use bevy_ecs::prelude::Resource;
use glam::{DQuat, DVec3};

use crate::components::SpeciesTable;
use crate::resources::Clock;

/// Where trace rows go, which particles, how often.
#[derive(Resource)]
pub struct Trace {
    /// Particle ids; every particle when `None`.
    pub ids: Option<Vec<u32>>,
    /// Interval in steps.
    pub every: u64,
    /// The CSV sink.
    pub out: Box<dyn Write + Send + Sync>,
    /// The first write error, if any (reported by the runner).
    pub error: Option<String>,
}

/// The CSV header of a trace.
pub const TRACE_HEADER: &str = "step,time,id,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz";

/// What a trace row reads of the particles, row by row.
#[derive(Debug, Clone, Copy)]
pub struct Traced<'a> {
    /// Ids.
    pub id: &'a [u32],
    /// Species.
    pub species: &'a [u16],
    /// Mass centres.
    pub position: &'a [DVec3],
    /// Orientations.
    pub orientation: &'a [DQuat],
    /// Velocities.
    pub velocity: &'a [DVec3],
    /// Angular momenta.
    pub angular_momentum: &'a [DVec3],
}

impl Trace {
    /// Write the rows of the current state. The angular velocity is worked
    /// out here from the angular momentum and orientation the step ended
    /// with (ω = R I⁻¹ Rᵀ L), so that a row is one state. Rows come in the
    /// order of the trace's ids, a particle that is gone having none, or,
    /// tracing every particle, in the particles' order.
    pub fn write_rows(&mut self, p: Traced, species: &SpeciesTable, clock: &Clock) {
        let mut text = String::new();
        match &self.ids {
            None => (0..p.id.len()).for_each(|i| row(&mut text, &p, i, species, clock)),
            Some(ids) => {
                for &id in ids {
                    // A particle's row is its id until particles are removed.
                    let at = match p.id.get(id as usize) {
                        Some(&at) if at == id => Some(id as usize),
                        _ => p.id.iter().position(|&at| at == id),
                    };
                    if let Some(i) = at {
                        row(&mut text, &p, i, species, clock);
                    }
                }
            }
        }
        if let Err(e) = self.out.write_all(text.as_bytes()) {
            self.error.get_or_insert(e.to_string());
        }
    }
}

/// Row `i`'s line, added to `text`.
fn row(text: &mut String, p: &Traced, i: usize, species: &SpeciesTable, clock: &Clock) {
    use std::fmt::Write;
    let (x, q, v) = (p.position[i], p.orientation[i], p.velocity[i]);
    let inertia = species.0[usize::from(p.species[i])].inertia;
    let w = q * ((q.inverse() * p.angular_momentum[i]) / inertia);
    writeln!(
        text,
        "{},{:e},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
        clock.step,
        clock.time,
        p.id[i],
        x.x,
        x.y,
        x.z,
        q.w,
        q.x,
        q.y,
        q.z,
        v.x,
        v.y,
        v.z,
        w.x,
        w.y,
        w.z
    )
    .expect("writing to a String");
}
