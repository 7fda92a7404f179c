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

#[cfg(feature = "recording")]
pub use recording::{ActiveRecording, RecordTo, RecordingPlugin, finish_recording};

/// The rerun recording as a plugin.
#[cfg(feature = "recording")]
mod recording {
    use std::path::PathBuf;
    use std::time::Instant;

    use bevy_ecs::prelude::*;

    use crate::recording::{Coloring, Recorder};
    use crate::resources::Clock;
    use crate::scene::{ColorBy, SceneFile};
    use crate::sim::{Plugin, Simulation, Stage};

    /// Where a recording goes.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub enum RecordTo {
        /// A `.rrd` file, written as the run goes.
        File(PathBuf),
        /// A running rerun viewer (`rerun` listening on its default port).
        Viewer,
    }

    /// A rerun recording of the run: the scene's geometry and the state it
    /// is added at, then a frame every `output.every` steps (the scene's,
    /// colored as its `output.color` says), by a system of
    /// [`Stage::Record`]. A library user adds it to the builder; the CLI
    /// adds it to the simulation it built once the outputs are checked.
    /// What goes wrong is kept in [`ActiveRecording::error`], and the
    /// recording stops there.
    #[derive(Debug, Clone)]
    pub struct RecordingPlugin {
        /// Where it goes.
        pub to: RecordTo,
    }

    /// The recording of a run, in the world.
    #[derive(Resource)]
    pub struct ActiveRecording {
        recorder: Option<Recorder>,
        /// The first error, if any: nothing more is recorded after it.
        pub error: Option<String>,
        /// The step and time of the last frame.
        since: (u64, Instant),
    }

    impl Plugin for RecordingPlugin {
        fn setup(&self, sim: &mut Simulation) {
            let started = start(&self.to, sim);
            let step = sim.clock().step;
            let (recorder, error) = match started {
                Ok(r) => (Some(r), None),
                Err(e) => (None, Some(e)),
            };
            let _ = sim
                .insert_resource(ActiveRecording {
                    recorder,
                    error,
                    since: (step, Instant::now()),
                })
                .add_builtin_systems(Stage::Record, frame);
        }
    }

    fn start(to: &RecordTo, sim: &Simulation) -> Result<Recorder, String> {
        let text = sim
            .scene_text()
            .ok_or("a recording reads the scene's text, which the simulation released")?;
        let file = SceneFile::parse(sim.scene_path(), text).map_err(|e| e.to_string())?;
        let out = &file.scene.output;
        let coloring = match out.color {
            ColorBy::Species => Coloring::Species,
            ColorBy::Speed => Coloring::Speed,
        };
        let mut r = match to {
            RecordTo::File(path) => Recorder::to_file(path, out.every, coloring),
            RecordTo::Viewer => Recorder::connect(out.every, coloring),
        }
        .map_err(|e| e.to_string())?;
        r.log_scene(&file.scene, &sim.world)
            .and_then(|_| r.frame(&sim.world, 0.0))
            .map_err(|e| e.to_string())?;
        Ok(r)
    }

    /// A frame when one is due, with the wall time per step since the
    /// last.
    pub fn frame(world: &mut World) {
        world.resource_scope(|world, mut rec: Mut<ActiveRecording>| {
            let step = world.resource::<Clock>().step;
            let ActiveRecording {
                recorder,
                error,
                since,
            } = &mut *rec;
            let Some(r) = recorder.as_mut().filter(|r| error.is_none() && r.due(step)) else {
                return;
            };
            let wall =
                since.1.elapsed().as_secs_f64() / (step.saturating_sub(since.0)).max(1) as f64;
            if let Err(e) = r.frame(world, wall) {
                *error = Some(format!("step {step}: {e}"));
            }
            *since = (step, Instant::now());
        });
    }

    /// The end of a recording: the last state's frame (a frame at a step
    /// already recorded writes nothing) and the flush. The first error of
    /// the recording, if any.
    pub fn finish_recording(world: &mut World) -> Result<(), String> {
        let Some(mut rec) = world.remove_resource::<ActiveRecording>() else {
            return Ok(());
        };
        if let (Some(r), None) = (rec.recorder.as_mut(), &rec.error) {
            let done = r.frame(world, 0.0).and_then(|_| r.flush());
            if let Err(e) = done {
                rec.error = Some(e.to_string());
            }
        }
        match rec.error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}
