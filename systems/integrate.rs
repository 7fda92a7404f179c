//! Integrate stage: symplectic Euler for translation (kick, then drift), and
//! for rotation a torque kick of the world-frame angular momentum followed by
//! the free rigid-body rotation: exact for spherical and symmetric bodies,
//! and for asymmetric ones split into exact rotations about the body's
//! principal axes (Strang splitting, Dullweber, Leimkuhler & McLachlan 1997):
//! |L| is kept exactly and the energy error stays bounded for fast-spinning
//! asymmetric bodies. Non-finite results, and particles moving their own
//! radius in one step, stop the run with particle ids.

use bevy_ecs::prelude::*;
use glam::{DQuat, DVec3};
use rayon::prelude::*;

use crate::components::one_table;
use crate::par::{MIN_LEN, particle_run};

use crate::components::{
    AngularMomentum, Force, Orientation, ParticleId, Position, SpeciesId, SpeciesTable, Torque,
    Velocity, values, values_mut,
};
use crate::failure::{Failure, Halt};
use crate::resources::{Clock, Settings, StageStart};

/// Ids of the particles whose entries are not finite (at most 16).
fn non_finite(v: &[DVec3], ids: &[u32]) -> Vec<u32> {
    v.par_iter()
        .with_min_len(MIN_LEN)
        .enumerate()
        .filter(|(_, x)| !x.is_finite())
        .map(|(i, _)| ids[i])
        .collect::<Vec<_>>()
        .into_iter()
        .take(16)
        .collect()
}

/// Velocities and positions; advances the clock.
pub fn translate(
    mut particles: Query<(
        &mut Velocity,
        &mut Position,
        &Force,
        &SpeciesId,
        &ParticleId,
    )>,
    species: Res<SpeciesTable>,
    mut clock: ResMut<Clock>,
    stage: Res<StageStart>,
    mut halt: ResMut<Halt>,
) {
    let dt = clock.dt;
    clock.step += 1;
    // From the stage's start, so that a stage's own step may differ.
    clock.time = stage.time + (clock.step - stage.step) as f64 * dt;
    let Some((mut velocity, mut position, force, kind, ids)) =
        one_table(particles.contiguous_iter_mut())
    else {
        return;
    };
    let (velocity, position) = (
        values_mut(velocity.bypass_change_detection()),
        values_mut(position.bypass_change_detection()),
    );
    let (force, kind, ids) = (values(force), values(kind), values(ids));
    let table = &species.0;
    // Each species' kick step: 0 for fixed particles, whose velocity then
    // stays exactly 0 and position exactly where it is, without a branch
    // in the loop (dt · 1 is dt, so moving particles keep their bits).
    let kick: Vec<f64> = table
        .iter()
        .map(|s| if s.fixed { 0.0 } else { dt })
        .collect();
    // The update reports whether all it wrote is finite and no particle
    // moved its own radius in one step (contacts could then be crossed
    // unseen): the scan for the culprits runs only when something is wrong.
    // A velocity that is not finite fails the step's test (NaN compares
    // false), and a position's coordinates sum to a finite number unless
    // one is not (or the sum overflows: the scan then finds nothing).
    // Runs of MIN_LEN particles, each one loop (a closure per particle
    // costs a call each), zipped so that no index is checked.
    let sound = velocity
        .par_chunks_mut(MIN_LEN)
        .zip(position.par_chunks_mut(MIN_LEN))
        .zip(force.par_chunks(MIN_LEN).zip(kind.par_chunks(MIN_LEN)))
        .map(|((vs, xs), (fs, ks))| {
            let mut sound = true;
            for ((v, x), (f, k)) in vs.iter_mut().zip(xs).zip(fs.iter().zip(ks)) {
                let s = &table[*k as usize];
                *v += *f / s.mass * kick[*k as usize];
                let step = *v * dt;
                *x += step;
                let r = s.shape.radius();
                sound &= (step.length_squared() < r * r) & x.element_sum().is_finite();
            }
            sound
        })
        .reduce(|| true, |a, b| a & b);
    if !sound {
        for (what, column) in [("velocity", &*velocity), ("position", &*position)] {
            let ids = non_finite(column, ids);
            if !ids.is_empty() && halt.0.is_none() {
                halt.0 = Some(Failure::NonFinite {
                    step: clock.step,
                    ids,
                    what,
                });
            }
        }
        let fast: Vec<usize> = (0..velocity.len())
            .filter(|&i| {
                let r = table[kind[i] as usize].shape.radius();
                (velocity[i] * dt).length_squared() >= r * r
            })
            .take(16)
            .collect();
        if let Some(&first) = fast.first()
            && halt.0.is_none()
        {
            halt.0 = Some(Failure::TooFast {
                step: clock.step,
                speed: velocity[first].length(),
                ids: fast.iter().map(|&i| ids[i]).collect(),
                dt,
            });
        }
    }
}

/// Rotate by `angle` about body axis `k`: q ← q·R, body-frame L ← R⁻¹ L.
#[inline]
fn axis_rotation(q: &mut DQuat, body_l: &mut DVec3, k: usize, angle: f64) {
    let axis = [DVec3::X, DVec3::Y, DVec3::Z][k];
    let r = DQuat::from_axis_angle(axis, angle);
    *q *= r;
    *body_l = r.inverse() * *body_l;
}

/// The symmetry axis of a body with exactly two equal principal moments
/// (to 1e-12, the rounding of the mass properties), if it has one.
#[inline]
fn symmetry_axis(inertia: DVec3) -> Option<usize> {
    let equal = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.max(b);
    if equal(inertia.y, inertia.z) {
        Some(0)
    } else if equal(inertia.x, inertia.z) {
        Some(1)
    } else if equal(inertia.x, inertia.y) {
        Some(2)
    } else {
        None
    }
}

/// One step of free rotation of a body with principal moments `inertia`:
/// exact for spherical and symmetric bodies (spheres, regular tetrahedra;
/// rods and regular triangles, whose free motion is a precession about L at
/// |L|/I₁ composed with a spin about the body axis at L₃(1/I₃ − 1/I₁)), the
/// Strang splitting otherwise.
#[inline]
pub fn free_rotation(q: DQuat, angular_momentum: DVec3, inertia: DVec3, dt: f64) -> DQuat {
    Rotor::of(inertia).turn(q, angular_momentum, dt)
}

/// What [`free_rotation`] needs of a species' principal moments, worked
/// out once per step rather than once per particle: which of its three
/// cases applies, and their constants.
#[derive(Debug, Clone, Copy)]
enum Rotor {
    /// All three moments equal: I.
    Spherical(f64),
    /// Symmetric about body axis K: I₁ and 1/I_K − 1/I₁.
    Symmetric { axis: usize, i1: f64, spin: f64 },
    /// Asymmetric: the principal moments.
    General(DVec3),
}

impl Rotor {
    fn of(inertia: DVec3) -> Rotor {
        if inertia.x == inertia.y && inertia.y == inertia.z {
            return Rotor::Spherical(inertia.x);
        }
        match symmetry_axis(inertia) {
            Some(k) => {
                let i1 = 0.5 * (inertia[(k + 1) % 3] + inertia[(k + 2) % 3]);
                Rotor::Symmetric {
                    axis: k,
                    i1,
                    spin: 1.0 / inertia[k] - 1.0 / i1,
                }
            }
            None => Rotor::General(inertia),
        }
    }

    #[inline]
    fn turn(self, q: DQuat, angular_momentum: DVec3, dt: f64) -> DQuat {
        match self {
            Rotor::Spherical(i) => {
                let w = angular_momentum / i;
                let angle = w.length() * dt;
                if angle == 0.0 {
                    return q;
                }
                (DQuat::from_axis_angle(w / w.length(), angle) * q).normalize()
            }
            // The axis a constant, so that only its component of the body
            // frame's L is worked out.
            Rotor::Symmetric { axis: 0, i1, spin } => {
                symmetric::<0>(q, angular_momentum, i1, spin, dt)
            }
            Rotor::Symmetric { axis: 1, i1, spin } => {
                symmetric::<1>(q, angular_momentum, i1, spin, dt)
            }
            Rotor::Symmetric { i1, spin, .. } => symmetric::<2>(q, angular_momentum, i1, spin, dt),
            Rotor::General(inertia) => {
                let mut q = q;
                let mut l = q.inverse() * angular_momentum;
                for (k, h) in [(0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)] {
                    let angle = h * dt * l[k] / inertia[k];
                    axis_rotation(&mut q, &mut l, k, angle);
                }
                q.normalize()
            }
        }
    }
}

/// [`Rotor::turn`] of a body symmetric about body axis K.
#[inline(always)]
fn symmetric<const K: usize>(
    q: DQuat,
    angular_momentum: DVec3,
    i1: f64,
    spin: f64,
    dt: f64,
) -> DQuat {
    let l3 = (q.inverse() * angular_momentum)[K];
    let len = angular_momentum.length();
    let precession = if len > 0.0 {
        DQuat::from_axis_angle(angular_momentum / len, len * dt / i1)
    } else {
        DQuat::IDENTITY
    };
    let axis = [DVec3::X, DVec3::Y, DVec3::Z][K];
    let spin = DQuat::from_axis_angle(axis, l3 * spin * dt);
    (precession * q * spin).normalize()
}

/// A fixed particle's prescribed turn: at its angular velocity
/// ω = R I⁻¹ Rᵀ L, held constant in the world frame whatever its shape
/// (where a free body would precess): q ← exp(ω dt) q, and L ← R I Rᵀ ω
/// for the new R, from which the next step derives the same ω.
#[inline]
fn prescribed_turn(q: &mut DQuat, l: &mut DVec3, inertia: DVec3, dt: f64) {
    let w = *q * ((q.inverse() * *l) / inertia);
    let angle = w.length() * dt;
    if angle == 0.0 {
        return;
    }
    *q = (DQuat::from_axis_angle(w / w.length(), angle) * *q).normalize();
    *l = *q * ((q.inverse() * w) * inertia);
}

/// Angular momenta and orientations.
pub fn rotate(
    mut particles: Query<(
        &mut AngularMomentum,
        &mut Orientation,
        &Torque,
        &SpeciesId,
        &ParticleId,
    )>,
    species: Res<SpeciesTable>,
    settings: Res<Settings>,
    clock: Res<Clock>,
    mut halt: ResMut<Halt>,
) {
    let Some((mut momentum, mut orientation, torque, kind, ids)) =
        one_table(particles.contiguous_iter_mut())
    else {
        return;
    };
    let (momentum, orientation) = (
        values_mut(momentum.bypass_change_detection()),
        values_mut(orientation.bypass_change_detection()),
    );
    let (torque, kind, ids) = (values(torque), values(kind), values(ids));
    let dt = clock.dt;
    let rotors: Vec<Rotor> = species.0.iter().map(|s| Rotor::of(s.inertia)).collect();
    // As in `translate`: a fixed particle's torque kick is 0, and it
    // turns at its prescribed angular velocity.
    let kick: Vec<f64> = species
        .0
        .iter()
        .map(|s| if s.fixed { 0.0 } else { dt })
        .collect();
    let orient = settings.orient;
    // The update reports whether all it wrote is finite (the momentum's
    // components sum to a finite number unless one is not, or the sum
    // overflows: the scan then finds nothing): the scan for the culprits
    // runs only when something is wrong.
    let len = particle_run(orient);
    let sound = momentum
        .par_chunks_mut(len)
        .zip(orientation.par_chunks_mut(len))
        .zip(torque.par_chunks(len).zip(kind.par_chunks(len)))
        .map(|((ls, qs), (ts, ks))| {
            let mut sound = true;
            for ((l, q), (t, k)) in ls.iter_mut().zip(qs).zip(ts.iter().zip(ks)) {
                let kick = kick[*k as usize];
                *l += *t * kick;
                if orient {
                    if kick > 0.0 {
                        *q = rotors[*k as usize].turn(*q, *l, dt);
                    } else {
                        prescribed_turn(q, l, species.0[*k as usize].inertia, dt);
                    }
                    // A quaternion's components are at most 1: their sum
                    // is finite unless one is not.
                    sound &= (q.x + q.y + (q.z + q.w)).is_finite();
                }
                sound &= l.element_sum().is_finite();
            }
            sound
        })
        .reduce(|| true, |a, b| a & b);
    if sound {
        return;
    }
    let turned: Vec<u32> = (0..orientation.len())
        .filter(|&i| !orientation[i].is_finite())
        .take(16)
        .map(|i| ids[i])
        .collect();
    for (what, culprits) in [
        ("angular momentum", non_finite(momentum, ids)),
        ("orientation", turned),
    ] {
        if !culprits.is_empty() && halt.0.is_none() {
            halt.0 = Some(Failure::NonFinite {
                step: clock.step,
                ids: culprits,
                what,
            });
        }
    }
}
