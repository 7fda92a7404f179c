//! Insert stage: pouring sources spawn particles at their rate, at random
//! positions of their region where the new particle's bounding sphere meets
//! no other particle's, with random orientations if asked.

use bevy_ecs::prelude::*;
use glam::{DQuat, DVec3};
use rand::Rng;
use rand_pcg::Pcg64;

use crate::components::{Bodies, Clock, SpeciesTable};
use crate::scene::Region;
use crate::sim::spawn_particle;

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

/// Attempts at a free spot per particle per step before waiting a step.
const ATTEMPTS: usize = 32;

fn random_point(region: &Region, margin: f64, rng: &mut Pcg64) -> DVec3 {
    match *region {
        Region::Box { min, max } => {
            let lo = min + DVec3::splat(margin);
            let hi = max - DVec3::splat(margin);
            lo + (hi - lo) * DVec3::new(rng.random(), rng.random(), rng.random())
        }
        Region::Cylinder {
            centre,
            radius,
            bottom,
            top,
        } => {
            let r = (radius - margin).max(0.0) * rng.random::<f64>().sqrt();
            let a = std::f64::consts::TAU * rng.random::<f64>();
            let z =
                (bottom + margin) + (top - bottom - 2.0 * margin).max(0.0) * rng.random::<f64>();
            DVec3::new(centre.0 + r * a.cos(), centre.1 + r * a.sin(), z)
        }
    }
}

/// A uniformly random rotation (Shoemake's method).
pub fn random_rotation(rng: &mut Pcg64) -> DQuat {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (t2, t3) = (std::f64::consts::TAU * u2, std::f64::consts::TAU * u3);
    DQuat::from_xyzw(a * t2.sin(), a * t2.cos(), b * t3.sin(), b * t3.cos()).normalize()
}

/// Pour this step's particles.
pub fn pour(
    mut commands: Commands,
    mut sources: ResMut<Sources>,
    mut bodies: ResMut<Bodies>,
    species: Res<SpeciesTable>,
    clock: Res<Clock>,
) {
    let table = &species.0;
    for src in sources.0.iter_mut() {
        if clock.time < src.start || src.inserted >= src.count {
            continue;
        }
        let due = (((clock.time - src.start) * src.rate).floor() as u64 + 1).min(src.count);
        while src.inserted < due {
            let pick: f64 = src.rng.random();
            let kind = src
                .mix
                .iter()
                .find(|(_, w)| pick < *w)
                .unwrap_or(src.mix.last().expect("mix is not empty"))
                .0;
            let s = &table[kind as usize];
            let reach = s.bounding_radius;
            let mut placed = None;
            for _ in 0..ATTEMPTS {
                let x = random_point(&src.region, reach, &mut src.rng);
                let free = bodies.position.iter().zip(&bodies.species).all(|(p, k)| {
                    let r = reach + table[*k as usize].bounding_radius;
                    (*p - x).length_squared() > r * r
                });
                if free {
                    placed = Some(x);
                    break;
                }
            }
            let Some(x) = placed else { break };
            let q = if src.random_orientation {
                random_rotation(&mut src.rng)
            } else {
                DQuat::IDENTITY
            };
            spawn_particle(
                &mut commands,
                &mut bodies,
                table,
                kind,
                x,
                q,
                src.velocity,
                DVec3::ZERO,
            );
            src.inserted += 1;
        }
    }
}
