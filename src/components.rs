//! ECS components of a particle and the resources of a simulation. A
//! particle is one entity; its state lives in its components ([`Position`],
//! [`Orientation`], [`Velocity`], [`AngularMomentum`], the [`Force`] and
//! [`Torque`] accumulators, its [`SpeciesId`] and [`ParticleId`]), and what
//! its species shares lives once in [`SpeciesTable`]. Every particle sits
//! in one table of bevy's columnar storage, so that a system reads a
//! component of all particles as one dense slice, indexed by the
//! particle's row (`Query::contiguous_iter`): the hot loops run over
//! contiguous slices and never query entities one by one. The per-step
//! arrays they also need ([`Posed`], [`Contacts`]) are caches that named
//! systems derive from the components each step.

use std::sync::Arc;

use bevy_ecs::prelude::{Component, Resource};
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::geometry::{self, CoveringSphere, Spherosimplex};
use crate::scene::OverlapPolicy;

/// One-field components whose column the hot loops read as a plain slice
/// of their values ([`values`], [`values_mut`]).
///
/// # Safety
/// The type must be `#[repr(transparent)]` over [`Column::Value`].
pub unsafe trait Column: Component + Sized {
    /// The one field's type.
    type Value;
}

/// A column of components as a slice of their values.
#[inline]
pub fn values<C: Column>(column: &[C]) -> &[C::Value] {
    // SAFETY: `C` is `repr(transparent)` over `C::Value` (the trait's
    // contract): same size, alignment and bit validity.
    unsafe { std::slice::from_raw_parts(column.as_ptr().cast(), column.len()) }
}

/// A mutable column of components as a slice of their values.
#[inline]
pub fn values_mut<C: Column>(column: &mut [C]) -> &mut [C::Value] {
    // SAFETY: as in [`values`], and the borrow is the column's.
    unsafe { std::slice::from_raw_parts_mut(column.as_mut_ptr().cast(), column.len()) }
}

macro_rules! column {
    ($(#[$doc:meta])* $name:ident($value:ty)) => {
        $(#[$doc])*
        #[derive(Component, Debug, Clone, Copy, PartialEq, Default)]
        #[repr(transparent)]
        pub struct $name(pub $value);

        // SAFETY: `repr(transparent)` over its one field.
        unsafe impl Column for $name {
            type Value = $value;
        }
    };
}

/// A particle's id: stable for its life (traces, checkpoints and failures
/// name it), where its row in the particles' table changes when another
/// particle is removed.
#[derive(Component, Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
#[repr(transparent)]
pub struct ParticleId(pub u32);

// SAFETY: `repr(transparent)` over its one field.
unsafe impl Column for ParticleId {
    type Value = u32;
}

/// The particle's species: its row of [`SpeciesTable`], which holds what a
/// species' particles share (skeleton, radius, covering spheres, mass and
/// inertia, material) once.
#[derive(Component, Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(transparent)]
pub struct SpeciesId(pub u16);

// SAFETY: `repr(transparent)` over its one field.
unsafe impl Column for SpeciesId {
    type Value = u16;
}

column!(
    /// Mass centre, m.
    Position(DVec3)
);
column!(
    /// Body-to-world rotation.
    Orientation(DQuat)
);
column!(
    /// Velocity of the mass centre, m/s.
    Velocity(DVec3)
);
column!(
    /// Angular momentum about the mass centre, world frame, kg m²/s.
    AngularMomentum(DVec3)
);
column!(
    /// Force on the particle this step, N: the contact forces' sum, which
    /// the force law's system writes first in [`Stage::Forces`](crate::systems::Stage),
    /// then the body forces (gravity, a user's drag) add theirs.
    Force(DVec3)
);
column!(
    /// Torque about the mass centre this step, N m (only in scenes whose
    /// contacts can turn a particle).
    Torque(DVec3)
);

/// Everything fixed about a species, shared by its particles.
#[derive(Debug, Clone)]
pub struct SpeciesData {
    /// Name in the scene.
    pub name: String,
    /// Shape in the body frame.
    pub shape: Spherosimplex,
    /// Mass, kg.
    pub mass: f64,
    /// Principal moments of inertia, kg m².
    pub inertia: DVec3,
    /// Covering spheres, body frame.
    pub covering: Arc<[CoveringSphere]>,
    /// Each covering sphere's centre as weights of the skeleton's vertices
    /// ([`geometry::covering::vertex_weights`]): posing them costs a sum
    /// of the posed vertices, not a rotation each.
    pub covering_weights: Arc<[[f64; 4]]>,
    /// Material index.
    pub material: u16,
    /// Radius of the smallest ball about the mass centre holding the shape.
    pub bounding_radius: f64,
    /// Whether its particles are held in place: infinitely massive, never
    /// moved by the integrator (a species' fixed explicit particles are a
    /// twin species of their own).
    pub fixed: bool,
}

impl SpeciesData {
    /// Whether the species is a sphere: its skeleton is one point, the mass
    /// centre, its inertia isotropic and its one covering sphere itself.
    #[inline]
    pub fn is_sphere(&self) -> bool {
        self.shape.skeleton().kind() == geometry::SkeletonKind::Point
    }

    /// Number of skeleton vertices.
    pub fn vertex_count(&self) -> usize {
        self.shape.skeleton().vertices().len()
    }
}

/// All species of the scene.
#[derive(Resource, Debug, Clone, Default)]
pub struct SpeciesTable(pub Vec<SpeciesData>);

/// Step counter, simulated time and time step.
#[derive(Resource, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// Steps done.
    pub step: u64,
    /// Simulated time, s.
    pub time: f64,
    /// Time step, s.
    pub dt: f64,
    /// The engine's critical step estimate, s.
    pub critical_dt: f64,
}

/// Scene-wide settings the systems read.
#[derive(Resource, Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// ξ_m, m.
    pub max_overlap: f64,
    /// Beyond ξ_m: stop or warn.
    pub on_overlap: OverlapPolicy,
    /// Whether contacts can exert torques (friction, or any non-sphere).
    pub spin: bool,
    /// Whether orientations evolve (any non-sphere, or a traced particle).
    pub orient: bool,
    /// Whether contacts keep a tangential history.
    pub history: bool,
}

/// A particle–particle contact. P = particle `i`, Q = particle `j`, i < j.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    /// P.
    pub i: u32,
    /// Q.
    pub j: u32,
    /// ξ_n, m.
    pub overlap: f64,
    /// u_n, P to Q.
    pub normal: DVec3,
    /// x_C.
    pub point: DVec3,
    /// ξ_⊥ carried between steps.
    pub history: DVec3,
}

/// A particle–wall contact. P = particle, Q = wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WallContact {
    /// The particle.
    pub i: u32,
    /// The wall's index.
    pub wall: u32,
    /// ξ_n, m.
    pub overlap: f64,
    /// u_n, particle to wall.
    pub normal: DVec3,
    /// x_C.
    pub point: DVec3,
    /// ξ_⊥.
    pub history: DVec3,
    /// Force on the wall, N (−force on the particle).
    pub force: DVec3,
}

/// A tangential history the narrow phase carries from the last step to the
/// contact of the same key: (i, j) for pairs, (i, wall) for walls.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Carried {
    /// The contact's key.
    pub key: (u32, u32),
    /// Its ξ_⊥.
    pub history: DVec3,
}

impl Carried {
    /// The entry for a contact's history, none for a zero one.
    #[inline]
    pub fn of(key: (u32, u32), history: DVec3) -> Option<Carried> {
        (history != DVec3::ZERO).then_some(Carried { key, history })
    }
}

/// This step's contacts, and their histories as the forces stage left them
/// for the next step's narrow phase (32 bytes each against a contact's 112;
/// written in the force sums' pass, which reads every contact anyway). A
/// zero history and a missing one mean the same: the forces stage keeps
/// every contact's when the law has histories and none otherwise, a restored
/// checkpoint only the nonzero ones.
#[derive(Resource, Debug, Clone, Default, Serialize, Deserialize)]
pub struct Contacts {
    /// Particle pairs, sorted by (i, j).
    pub pairs: Vec<Contact>,
    /// The pairs' histories, sorted by key.
    pub carried: Vec<Carried>,
    /// Wall contacts, sorted by (i, wall).
    pub walls: Vec<WallContact>,
    /// The wall contacts' histories, sorted by key.
    pub carried_walls: Vec<Carried>,
    /// The normal force f·u_n of each pair contact, in contact order, for
    /// rolling friction (empty without): a pair's force is not kept.
    #[serde(skip)]
    pub pressed: Vec<f64>,
}

impl Contacts {
    /// `carried` and `carried_walls` from the contacts' histories (as after
    /// the forces stage; a restored checkpoint holds only the contacts).
    pub fn keep_histories(&mut self) {
        self.carried.clear();
        self.carried.extend(
            self.pairs
                .iter()
                .filter_map(|c| Carried::of((c.i, c.j), c.history)),
        );
        self.carried_walls.clear();
        self.carried_walls.extend(
            self.walls
                .iter()
                .filter_map(|c| Carried::of((c.i, c.wall), c.history)),
        );
    }
}

/// Candidate particle pairs from the broad phase, sorted, each once.
#[derive(Resource, Debug, Clone, Default)]
pub struct Candidates(pub Vec<(u32, u32)>);

/// Skeletons and covering spheres posed in the world for this step.
#[derive(Resource, Debug, Clone, Default)]
pub struct Posed {
    /// World vertices of every skeleton: particle i's are the first of the
    /// `stride` from `i * stride` (a sphere's one vertex is its mass
    /// centre). Empty when every particle is a sphere.
    pub vertices: Vec<DVec3>,
    /// Vertices kept per particle: 4, or 0 when every species is a sphere
    /// (a sphere's skeleton is its mass centre, which the bodies hold:
    /// posing a copy had cost a sphere bed 24 B per particle and a store
    /// per step). A fixed stride, not offsets: an offset table puts one
    /// more dependent load before every pair's vertices (a 15 % slower
    /// narrow phase on a bed of rods), and a stride of 2 for rods measured
    /// 4 % slower than 4.
    pub stride: usize,
    /// World centres of all covering spheres, particle by particle.
    pub sphere_centres: Vec<DVec3>,
    /// Their radii.
    pub sphere_radii: Vec<f64>,
    /// Their particle.
    pub sphere_owner: Vec<u32>,
    /// Particle i's spheres are `first[i]..first[i + 1]`.
    pub first: Vec<u32>,
    /// Every particle's angular velocity ω = R I⁻¹ Rᵀ L, rad/s, from its
    /// [`AngularMomentum`] and [`Orientation`] at the start of the step.
    pub angular_velocity: Vec<DVec3>,
}

impl Posed {
    /// The world vertices of particle i's skeleton, `count` of them. In a
    /// scene of spheres nothing is posed: see [`Posed::skeleton_at`].
    #[inline]
    pub fn skeleton(&self, i: usize, count: usize) -> &[DVec3] {
        // At most four, said here so that the closest-point code that takes
        // the slice is compiled knowing it.
        let count = count.min(4);
        &self.vertices[i * self.stride..i * self.stride + count]
    }

    /// The world vertices of particle i's skeleton, `count` of them, a
    /// sphere's (one) read from the mass centres `position`.
    pub fn skeleton_at<'a>(&'a self, position: &'a [DVec3], i: usize, count: usize) -> &'a [DVec3] {
        if count == 1 {
            std::slice::from_ref(&position[i])
        } else {
            self.skeleton(i, count)
        }
    }
}

/// A wall, as the narrow phase sees it (at the current time, for a moving
/// wall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wall {
    /// Half-space {x : (x − point)·normal ≥ 0}.
    Plane {
        /// A point of the plane.
        point: DVec3,
        /// Unit inward normal.
        normal: DVec3,
    },
    /// Inside of the infinite cylinder of radius `radius` about the line
    /// through `centre` along `axis`.
    Cylinder {
        /// A point of the axis.
        centre: DVec3,
        /// Unit axis direction.
        axis: DVec3,
        /// Radius.
        radius: f64,
    },
    /// A thin conical shell, solid on both sides (a funnel or hopper): the
    /// surface swept around `axis` through `outlet` by the segment from
    /// radius `outlet_radius` at height 0 to `top_radius` at `height` along
    /// `axis`. Open at both ends.
    Funnel {
        /// Centre of the outlet circle.
        outlet: DVec3,
        /// Unit axis, from the outlet towards the wide end.
        axis: DVec3,
        /// Radius at the outlet.
        outlet_radius: f64,
        /// Radius at the wide end.
        top_radius: f64,
        /// Distance from the outlet to the wide end along `axis`.
        height: f64,
    },
}

impl Wall {
    /// This wall moved rigidly: rotated by `turn` about `centre`, then
    /// translated by `shift`.
    pub fn moved(&self, centre: DVec3, turn: DQuat, shift: DVec3) -> Wall {
        let at = |p: DVec3| centre + turn * (p - centre) + shift;
        match *self {
            Wall::Plane { point, normal } => Wall::Plane {
                point: at(point),
                normal: turn * normal,
            },
            Wall::Cylinder {
                centre: c,
                axis,
                radius,
            } => Wall::Cylinder {
                centre: at(c),
                axis: turn * axis,
                radius,
            },
            Wall::Funnel {
                outlet,
                axis,
                outlet_radius,
                top_radius,
                height,
            } => Wall::Funnel {
                outlet: at(outlet),
                axis: turn * axis,
                outlet_radius,
                top_radius,
                height,
            },
        }
    }
}

/// A wall's prescribed rigid motion (the wall is not pushed back by the
/// particles).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Motion {
    /// Rotation at `rate` rad/s (right-handed) about the line through
    /// `centre` along `axis`: a rotating drum, a stirrer.
    Spin {
        /// A point of the rotation axis.
        centre: DVec3,
        /// Axis direction (normalised when the scene is built).
        axis: DVec3,
        /// Angular speed, rad/s.
        rate: f64,
    },
    /// Translation by `amplitude`·sin(2π·`frequency`·t) along `direction`:
    /// a shaken box.
    Shake {
        /// Direction (normalised when the scene is built).
        direction: DVec3,
        /// Amplitude, m.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
    },
}

impl Motion {
    /// This motion with unit directions, as the engine uses it.
    pub fn normalised(self) -> Motion {
        match self {
            Motion::Spin { centre, axis, rate } => Motion::Spin {
                centre,
                axis: axis.normalize(),
                rate,
            },
            Motion::Shake {
                direction,
                amplitude,
                frequency,
            } => Motion::Shake {
                direction: direction.normalize(),
                amplitude,
                frequency,
            },
        }
    }

    /// At time `t`: (rotation centre, rotation, translation) carrying the
    /// wall from its scene pose, and (linear velocity, angular velocity)
    /// of the wall's material, about the same centre.
    pub fn at(&self, t: f64) -> ((DVec3, DQuat, DVec3), (DVec3, DVec3)) {
        match *self {
            Motion::Spin { centre, axis, rate } => (
                (centre, DQuat::from_axis_angle(axis, rate * t), DVec3::ZERO),
                (DVec3::ZERO, axis * rate),
            ),
            Motion::Shake {
                direction,
                amplitude,
                frequency,
            } => {
                let w = std::f64::consts::TAU * frequency;
                (
                    (
                        DVec3::ZERO,
                        DQuat::IDENTITY,
                        direction * amplitude * (w * t).sin(),
                    ),
                    (direction * amplitude * w * (w * t).cos(), DVec3::ZERO),
                )
            }
        }
    }
}

/// The scene's walls.
#[derive(Resource, Debug, Clone, Default)]
pub struct Walls(pub Vec<Wall>);

/// The walls that move: each one's scene pose and motion, and the current
/// velocity field of every wall (zero for fixed ones), which the contact
/// forces read. Present only in scenes with a moving wall.
#[derive(Resource, Debug, Clone, Default)]
pub struct WallMotion {
    /// (wall index, scene pose, motion).
    pub moving: Vec<(usize, Wall, Motion)>,
    /// Per wall: (linear velocity, angular velocity, rotation centre).
    pub velocity: Vec<(DVec3, DVec3, DVec3)>,
}

impl WallMotion {
    /// Velocity of wall `w`'s material at `x`.
    #[inline]
    pub fn velocity_at(&self, w: usize, x: DVec3) -> DVec3 {
        let (v, omega, centre) = self.velocity[w];
        v + omega.cross(x - centre)
    }
}

/// Rolling friction (a scene's materials' `rolling_friction`), present only
/// when some material has it: per pair of species and per species against
/// the walls, μ_r, and each species' smallest principal moment of inertia.
#[derive(Resource, Debug, Clone, Default)]
pub struct Rolling {
    /// Number of species.
    pub species: usize,
    /// `pairs[a * species + b]`: μ_r of species a against species b.
    pub pairs: Vec<f64>,
    /// `walls[a]`: μ_r of species a against the walls' material.
    pub walls: Vec<f64>,
    /// Smallest principal moment of inertia of each species, kg m².
    pub inertia: Vec<f64>,
}

/// Per-step figures the run reports.
#[derive(Resource, Debug, Clone, Default, Serialize, Deserialize)]
pub struct Stats {
    /// Candidate pairs this step.
    pub candidates: usize,
    /// Sum of candidate pairs over all steps.
    pub candidates_total: u64,
    /// Sum of contacts (pairs and walls) over all steps.
    pub contacts_total: u64,
    /// Largest overlap this step and its pair (i, j); a wall k is coded as
    /// j = u32::MAX − k.
    pub max_overlap: (f64, u32, u32),
    /// Largest overlap over the run.
    pub max_overlap_run: f64,
    /// Whether the overlap warning was given.
    pub warned: bool,
    /// The broad phase's counters after this step.
    pub broad: crate::broad::BroadPhaseCounters,
}

/// Why a run stopped early: what was seen, at which step, on which
/// particles.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Failure {
    /// A position, velocity or angular momentum became NaN or infinite.
    #[error("step {step}: non-finite state of particle(s) {ids:?} ({what})")]
    NonFinite {
        /// Step.
        step: u64,
        /// Particle ids (at most 16).
        ids: Vec<u32>,
        /// Which quantity.
        what: &'static str,
    },
    /// An overlap exceeded ξ_m: contacts may be missed from here on.
    #[error(
        "step {step}: overlap {overlap:e} m between {a} and {b} exceeds max_overlap {limit:e} m (covering spheres are valid only below it): reduce the time step, stiffen the material or raise max_overlap"
    )]
    Overlap {
        /// Step.
        step: u64,
        /// ξ_n.
        overlap: f64,
        /// ξ_m.
        limit: f64,
        /// First body.
        a: String,
        /// Second body.
        b: String,
    },
    /// Particles moved their own radius or more in one step: contacts could
    /// be crossed between two steps without ever being seen.
    #[error(
        "step {step}: particle(s) {ids:?} move their radius or more in one step (the first at {speed:e} m/s with a step of {dt:e} s): contacts could be crossed unseen; reduce the time step"
    )]
    TooFast {
        /// Step.
        step: u64,
        /// Particle ids (at most 16).
        ids: Vec<u32>,
        /// Speed of the first, m/s.
        speed: f64,
        /// The time step, s.
        dt: f64,
    },
    /// Particles left the container: their mass centre is beyond a wall.
    #[error("step {step}: particle(s) {ids:?} left the container (mass centre beyond wall {wall})")]
    Escaped {
        /// Step.
        step: u64,
        /// Particle ids (at most 16).
        ids: Vec<u32>,
        /// The first wall they crossed.
        wall: u32,
    },
    /// Two skeletons intersect: the contact normal is undefined.
    #[error("step {step}: skeletons of particles {i} and {j} intersect")]
    Intersecting {
        /// Step.
        step: u64,
        /// P.
        i: u32,
        /// Q.
        j: u32,
    },
}

/// The first failure of the run, if any; systems set it, the runner stops.
#[derive(Resource, Debug, Clone, Default)]
pub struct Halt(pub Option<Failure>);

/// The id the next particle gets: ids are never reused, so a removed
/// particle's id names no other.
#[derive(Resource, Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NextId(pub u32);
