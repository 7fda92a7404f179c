//! Helpers of the parallel loops: how long a rayon task's run is, and how
//! runs write into one output in place.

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
pub fn particle_run(shapes: bool) -> usize {
    if shapes { SHAPE_PARTICLES } else { MIN_LEN }
}

/// `places` cut into consecutive slots of the given lengths.
pub fn tile<T>(mut places: &mut [T], lens: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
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
pub fn concat<'a, T: Copy + Send + Sync + 'a>(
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
