//! The resources of a simulation: its clock and settings, the contacts of
//! the step and the per-step caches the hot loops read, the walls, and the
//! run's counters.

use bevy_ecs::prelude::Resource;
use glam::{DQuat, DVec3};
use rand_pcg::Pcg64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::components::SpeciesData;
use crate::geometry::walls::{Motion, Wall};
use crate::par::particle_run;
use crate::scene::{OverlapPolicy, Region};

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

/// The particles' state that [`Posed::update`] reads, row by row.
#[derive(Debug, Clone, Copy)]
pub struct PoseInput<'a> {
    /// Mass centres.
    pub position: &'a [DVec3],
    /// Orientations.
    pub orientation: &'a [DQuat],
    /// Angular momenta.
    pub momentum: &'a [DVec3],
    /// Species.
    pub kinds: &'a [u16],
}

impl Posed {
    /// This step's world vertices, covering spheres and angular velocities
    /// of every particle, in one pass over the particles (blocks of them in
    /// parallel, each writing its own runs of the outputs), and each
    /// particle's bounding radius in `bounding` when the particles changed.
    /// Blocks of particles are [`particle_run`]`(orient)` long.
    pub fn update(
        &mut self,
        bounding: &mut Vec<f64>,
        table: &[SpeciesData],
        state: PoseInput,
        orient: bool,
    ) {
        let PoseInput {
            position,
            orientation,
            momentum,
            kinds,
        } = state;
        let n = position.len();
        let only_spheres = table.iter().all(|s| s.is_sphere());
        self.stride = if only_spheres { 0 } else { 4 };
        // Covering spheres, particle by particle (a prefix sum keeps them dense).
        if self.first.len() != n + 1 {
            self.first.clear();
            self.first.push(0);
            self.sphere_owner.clear();
            self.sphere_radii.clear();
            for i in 0..n {
                let s = &table[kinds[i] as usize];
                for c in s.covering.iter() {
                    self.sphere_owner.push(i as u32);
                    self.sphere_radii.push(c.radius);
                }
                let last = *self.first.last().expect("first holds 0");
                self.first.push(last + s.covering.len() as u32);
            }
            *bounding = (0..n)
                .map(|i| table[kinds[i] as usize].bounding_radius)
                .collect();
        }
        let stride = self.stride;
        let total = self.sphere_owner.len();
        self.vertices.resize(n * stride, DVec3::ZERO);
        self.sphere_centres.resize(total, DVec3::ZERO);
        self.angular_velocity.resize(n, DVec3::ZERO);
        let len = particle_run(orient);
        if only_spheres {
            // Each particle's one covering sphere is itself, its skeleton its
            // mass centre (not posed) and its inertia isotropic.
            let inertia: Vec<f64> = table.iter().map(|s| s.inertia.x).collect();
            let Posed {
                sphere_centres,
                angular_velocity,
                ..
            } = &mut *self;
            sphere_centres
                .par_chunks_mut(len)
                .zip(angular_velocity.par_chunks_mut(len))
                .zip(position.par_chunks(len))
                .zip(momentum.par_chunks(len).zip(kinds.par_chunks(len)))
                .for_each(|(((c, w), x), (l, kind))| {
                    c.copy_from_slice(x);
                    for ((w, l), kind) in w.iter_mut().zip(l).zip(kind) {
                        *w = *l / inertia[*kind as usize];
                    }
                });
            return;
        }
        let Posed {
            vertices,
            sphere_centres,
            first,
            angular_velocity,
            ..
        } = &mut *self;
        // Blocks of particles, each with its own run of every output.
        let mut blocks = Vec::with_capacity(n.div_ceil(len));
        let (mut vertices, mut centres, mut omega) = (
            &mut vertices[..],
            &mut sphere_centres[..],
            &mut angular_velocity[..],
        );
        for start in (0..n).step_by(len) {
            let end = (start + len).min(n);
            let (v, v_rest) = std::mem::take(&mut vertices).split_at_mut((end - start) * stride);
            let spheres = (first[end] - first[start]) as usize;
            let (c, c_rest) = std::mem::take(&mut centres).split_at_mut(spheres);
            let (w, w_rest) = std::mem::take(&mut omega).split_at_mut(end - start);
            blocks.push((start, v, c, w));
            (vertices, centres, omega) = (v_rest, c_rest, w_rest);
        }
        blocks.into_par_iter().for_each(|(start, v, c, w)| {
            let mut spheres = c.iter_mut();
            let end = start + w.len();
            let body = position[start..end]
                .iter()
                .zip(&orientation[start..end])
                .zip(momentum[start..end].iter().zip(&kinds[start..end]));
            for ((v, w), ((x, q), (l, kind))) in v.chunks_mut(stride).zip(w).zip(body) {
                let (x, q, l) = (*x, *q, *l);
                let s = &table[*kind as usize];
                if s.is_sphere() {
                    // The skeleton is the mass centre, the one covering sphere
                    // the sphere itself and the inertia isotropic: no rotation
                    // to apply.
                    v[0] = x;
                    *w = l / s.inertia.x;
                    if let Some(c) = spheres.next() {
                        *c = x;
                    }
                    continue;
                }
                let local = s.shape.skeleton().vertices();
                for (p, local) in v.iter_mut().zip(local) {
                    *p = x + q * *local;
                }
                let weights = &s.covering_weights;
                match v[..local.len()] {
                    [a, b] => sums(weights, &mut spheres, |k| a * k[0] + b * k[1]),
                    [a, b, c] => sums(weights, &mut spheres, |k| a * k[0] + b * k[1] + c * k[2]),
                    [a, b, c, d] => sums(weights, &mut spheres, |k| {
                        a * k[0] + b * k[1] + c * k[2] + d * k[3]
                    }),
                    _ => unreachable!("a one-vertex skeleton is a sphere's, posed above"),
                }
                let body_l = q.inverse() * l;
                *w = q * (body_l / s.inertia);
            }
        });
    }
}

/// A particle's posed covering spheres, each the sum `sum` of the posed
/// vertices with its weights. The species' weights first: a zip takes from
/// its first iterator before it finds the second one done.
#[inline(always)]
fn sums<'a>(
    weights: &[[f64; 4]],
    spheres: &mut impl Iterator<Item = &'a mut DVec3>,
    sum: impl Fn(&[f64; 4]) -> DVec3,
) {
    for (k, c) in weights.iter().zip(spheres) {
        *c = sum(k);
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

/// The id the next particle gets: ids are never reused, so a removed
/// particle's id names no other.
#[derive(Resource, Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NextId(pub u32);

/// A pouring source's state.
#[derive(Debug, Clone)]
pub struct SourceState {
    /// Region of insertion.
    pub region: Region,
    /// Particles per second.
    pub rate: f64,
    /// Total to insert.
    pub count: u64,
    /// Species indices and cumulative weights (last = 1).
    pub mix: Vec<(u16, f64)>,
    /// Initial velocity.
    pub velocity: DVec3,
    /// Random orientations.
    pub random_orientation: bool,
    /// Start time, s.
    pub start: f64,
    /// Inserted so far.
    pub inserted: u64,
    /// The source's random stream.
    pub rng: Pcg64,
}

/// The scene's sources.
#[derive(Resource, Debug, Clone, Default)]
pub struct Sources(pub Vec<SourceState>);

/// The scene's sinks and what left through each.
#[derive(Resource, Debug, Clone, Default)]
pub struct Sinks(pub Vec<Sink>);

/// A sink: its region, and the particles that left through it.
#[derive(Debug, Clone, PartialEq)]
pub struct Sink {
    /// Where particles leave.
    pub region: Region,
    /// What left.
    pub removed: Removed,
}

/// What left through a sink.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Removed {
    /// Particles.
    pub count: u64,
    /// Their mass, kg.
    pub mass: f64,
    /// When the first left, s.
    pub first: f64,
    /// When the last left, s.
    pub last: f64,
}

/// Changed whenever particles leave: the rows of the particles after the
/// removed ones change, and what a system keeps by row between steps must
/// be dropped. Counts the removals.
#[derive(Resource, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Renumbered(pub u64);

/// Gravity's acceleration, m/s² (the scene's `gravity`).
#[derive(Resource, Debug, Clone, Copy, PartialEq)]
pub struct Gravity(pub DVec3);
