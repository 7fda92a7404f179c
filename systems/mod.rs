//! The systems of one step and their order. Each [`Stage`] reads what the
//! stages before it wrote and nothing later; [`schedule`] adds only the
//! systems a scene needs (no pouring without sources, no wall contacts
//! without walls, no rotation where nothing can turn). The force system is
//! added by the scene's force-law plugin.

pub mod broad_phase;
pub mod forces;
pub mod insert;
pub mod integrate;
pub mod narrow_phase;
pub mod record;

use bevy_ecs::prelude::*;
use bevy_ecs::schedule::SingleThreadedExecutor;
use rayon::prelude::*;

/// Items per rayon task in the per-particle and per-contact loops: below this
/// a loop runs on one thread, where splitting would cost more than it saves.
pub const MIN_LEN: usize = 1024;

/// Particles per rayon task in the per-particle loops of a scene with other
/// shapes than spheres (posing, rotation, walls, and the force sums' ranges
/// of bodies). Each such particle costs several times a sphere, and with
/// [`MIN_LEN`] the paper's pours (a thousand grains) ran these loops on one
/// thread. On two threads, exp. 1 resumed at step 100 000, µs per
/// particle-step: posing 0.014 -> 0.008, walls 0.022 -> 0.015, rotation
/// 0.037 -> 0.021, forces 0.083 -> 0.059 (128 was a little slower).
pub const SHAPE_PARTICLES: usize = 256;

/// Particles per task: [`MIN_LEN`] in a scene of spheres only,
/// [`SHAPE_PARTICLES`] with any other shape (`Settings::orient`).
#[inline]
pub(crate) fn particle_run(shapes: bool) -> usize {
    if shapes { SHAPE_PARTICLES } else { MIN_LEN }
}

/// The one table of a contiguous query over the particles' components, or
/// `None` when there is no particle. Every particle has the same
/// components, so they share one table of bevy's columnar storage and each
/// column is one slice indexed by row.
///
/// # Panics
/// If the particles' components lie in more than one table: a plugin that
/// gives some particles a component of its own must use sparse-set storage
/// for it, which keeps the particles' table whole.
pub(crate) fn one_table<I: IntoIterator>(
    tables: Result<I, bevy_ecs::query::QueryNotDenseError>,
) -> Option<I::Item> {
    let mut tables = tables
        .expect("the particles' queries read table components only")
        .into_iter();
    let first = tables.next()?;
    assert!(
        tables.next().is_none(),
        "the particles' components lie in more than one table: a component that only \
         some particles have must use sparse-set storage (#[component(storage = \"SparseSet\")])"
    );
    Some(first)
}

/// `places` cut into consecutive slots of the given lengths.
pub(crate) fn tile<T>(mut places: &mut [T], lens: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    let mut slots = Vec::new();
    for len in lens {
        let (here, after) = places.split_at_mut(len);
        slots.push(here);
        places = after;
    }
    slots
}

/// Runs of items, in order, into `out` (emptied first), copied in parallel:
/// a serial copy of a big bed's contacts costs as much as half the narrow
/// phase on two threads.
pub(crate) fn concat<'a, T: Copy + Send + Sync + 'a>(
    runs: impl Iterator<Item = &'a [T]>,
    out: &mut Vec<T>,
) {
    let runs: Vec<&[T]> = runs.collect();
    out.clear();
    let total: usize = runs.iter().map(|r| r.len()).sum();
    out.reserve_exact(total);
    let slots = tile(
        &mut out.spare_capacity_mut()[..total],
        runs.iter().map(|r| r.len()),
    );
    slots.into_par_iter().zip(runs).for_each(|(slot, run)| {
        for (s, x) in slot.iter_mut().zip(run) {
            let _ = s.write(*x);
        }
    });
    // SAFETY: the slots tile the first `total` spare places and each was
    // written above, one item per place.
    unsafe { out.set_len(total) };
}

/// The stages of a step, run in this order.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Reads the pouring sources and [`Bodies`](crate::components::Bodies);
    /// spawns new particles (entities and rows of `Bodies`) where they do not
    /// overlap anything. System: [`insert::pour`].
    Insert,
    /// Reads `Bodies`; writes [`Posed`](crate::components::Posed) (world
    /// skeletons, covering spheres, angular velocities) and
    /// [`Candidates`](crate::components::Candidates). Systems:
    /// [`broad_phase::pose`], [`broad_phase::broad_phase`].
    BroadPhase,
    /// Reads `Candidates` and `Posed`; writes
    /// [`Contacts`](crate::components::Contacts) with tangential histories
    /// carried over, and checks overlaps against ξ_m; moves the walls that
    /// move. Systems: [`narrow_phase::move_walls`],
    /// [`narrow_phase::narrow_phase`], [`narrow_phase::wall_contacts`],
    /// [`narrow_phase::monitor`].
    NarrowPhase,
    /// Reads `Contacts` and `Bodies`; writes contact forces, the force and
    /// torque of every body, and the histories the next step's
    /// narrow phase carries over. System: [`forces::forces`] for the
    /// scene's law.
    Forces,
    /// Reads forces; writes velocities, positions, angular momenta and
    /// orientations, and advances the clock. Systems:
    /// [`integrate::translate`], [`integrate::rotate`].
    Integrate,
    /// Reads everything; writes trace rows every k steps. System:
    /// [`record::trace`].
    Record,
}

/// What the schedule must contain for a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Needs {
    /// The scene pours particles.
    pub sources: bool,
    /// The scene has walls.
    pub walls: bool,
    /// Some wall moves.
    pub moving_walls: bool,
    /// Contacts exert torques (friction or non-spheres).
    pub spin: bool,
    /// The run traces particles.
    pub trace: bool,
    /// Gravity is not zero.
    pub gravity: bool,
}

/// The force law's system, first in [`Stage::Forces`]: it writes each
/// particle's contact forces, which the body forces (gravity, a user's
/// drag) then add to.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ContactForces;

/// The schedule of a scene, without its force system.
pub fn schedule(needs: Needs) -> Schedule {
    let mut s = Schedule::default();
    let _ = s.set_executor(SingleThreadedExecutor::new());
    s.configure_sets(
        (
            Stage::Insert,
            Stage::BroadPhase,
            Stage::NarrowPhase,
            Stage::Forces,
            Stage::Integrate,
            Stage::Record,
        )
            .chain(),
    );
    if needs.sources {
        s.add_systems(insert::pour.in_set(Stage::Insert));
    }
    s.add_systems(
        (broad_phase::pose, broad_phase::broad_phase)
            .chain()
            .in_set(Stage::BroadPhase),
    );
    if needs.moving_walls {
        s.add_systems(
            (
                narrow_phase::move_walls,
                narrow_phase::narrow_phase,
                narrow_phase::wall_contacts,
                narrow_phase::monitor,
            )
                .chain()
                .in_set(Stage::NarrowPhase),
        );
    } else if needs.walls {
        s.add_systems(
            (
                narrow_phase::narrow_phase,
                narrow_phase::wall_contacts,
                narrow_phase::monitor,
            )
                .chain()
                .in_set(Stage::NarrowPhase),
        );
    } else {
        s.add_systems(
            (narrow_phase::narrow_phase, narrow_phase::monitor)
                .chain()
                .in_set(Stage::NarrowPhase),
        );
    }
    s.configure_sets(ContactForces.in_set(Stage::Forces));
    if needs.gravity {
        s.add_systems(
            integrate::gravity
                .in_set(Stage::Forces)
                .after(ContactForces),
        );
    }
    if needs.spin {
        s.add_systems(
            (integrate::translate, integrate::rotate)
                .chain()
                .in_set(Stage::Integrate),
        );
    } else {
        s.add_systems(integrate::translate.in_set(Stage::Integrate));
    }
    if needs.trace {
        s.add_systems(record::trace.in_set(Stage::Record));
    }
    s
}
