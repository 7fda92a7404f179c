//! A user's plugin, written against spherodem's public API only: a linear
//! fluid drag F = −c v on every particle (a body force, in
//! [`Stage::Forces`]), and its own per-step output, the fastest particle's
//! speed (in [`Stage::Record`]).

use std::sync::{Arc, Mutex};

use bevy_ecs::prelude::*;
use spherodem::components::{Force, ParticleId, Velocity};
use spherodem::resources::Clock;
use spherodem::sim::{Plugin, Simulation, Stage};

/// The drag coefficient c, N s/m.
#[derive(Resource, Debug, Clone, Copy)]
pub struct Drag(pub f64);

/// One row of the plugin's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedRow {
    /// Step.
    pub step: u64,
    /// Simulated time, s.
    pub time: f64,
    /// The fastest particle.
    pub id: u32,
    /// Its speed, m/s.
    pub speed: f64,
}

/// Where the rows go: shared with whoever reads them during or after the
/// run.
#[derive(Resource, Debug, Clone, Default)]
pub struct SpeedLog(pub Arc<Mutex<Vec<SpeedRow>>>);

/// The plugin: drag coefficient `c` and the log its rows go to.
pub struct DragPlugin {
    /// c, N s/m.
    pub c: f64,
    /// The output.
    pub log: SpeedLog,
}

impl Plugin for DragPlugin {
    fn setup(&self, sim: &mut Simulation) {
        sim.insert_resource(Drag(self.c))
            .insert_resource(self.log.clone())
            .add_systems(Stage::Forces, drag)
            .add_systems(Stage::Record, fastest);
    }
}

/// F −= c v, after the contact forces and gravity.
pub fn drag(c: Res<Drag>, mut particles: Query<(&mut Force, &Velocity)>) {
    for (mut f, v) in &mut particles {
        f.0 -= c.0 * v.0;
    }
}

/// The fastest particle's speed, every step.
pub fn fastest(clock: Res<Clock>, log: Res<SpeedLog>, particles: Query<(&ParticleId, &Velocity)>) {
    let best = particles.iter().map(|(id, v)| (id.0, v.0.length())).fold(
        None,
        |best: Option<(u32, f64)>, (id, s)| match best {
            Some((_, b)) if b >= s => best,
            _ => Some((id, s)),
        },
    );
    if let Some((id, speed)) = best {
        log.0
            .lock()
            .expect("the log is not poisoned")
            .push(SpeedRow {
                step: clock.step,
                time: clock.time,
                id,
                speed,
            });
    }
}
