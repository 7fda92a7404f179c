//! Measures of a bed, taken every output interval (`measures` in a
//! scene): what a LIGGGHTS or Yade user would otherwise script.
//!
//! - **Packing fraction** of a region: the grains' volumes inside it over
//!   its volume. A grain whose bounding ball lies inside counts whole; one
//!   that straddles the boundary counts its volume times the share of
//!   `samples` points drawn in the grain (by rejection from its bounding
//!   box, with a stateless hash of id, step and draw: the same on any
//!   thread count or resume) that fall in the region. The error is that
//!   sampling's standard deviation. Overlaps count in both grains.
//! - **Coordination number**: pair contacts per particle (each pair counts
//!   for both), of the particles whose centre is in the region (all
//!   without one); wall contacts apart.
//! - **Stress** of a region (Love–Weber): σ = (1/V) Σ_p Σ_c (f_c ⊗ (x_c −
//!   x_p)) over the particles p whose centre is in it and their contacts c,
//!   f_c the force on p, x_c the contact point; tension positive, and the
//!   pressure −tr σ / 3. At rest in a container whose walls bear no
//!   friction, the region holding the whole bed has σ_zz V = −Σ m g z_p.
//! - **Mass flow** through a plane: the mass of the centres that crossed
//!   it along its normal, less those back, since the run started, and its
//!   rate over the last interval (checked every step).

use std::collections::HashMap;

use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};
use serde::Serialize;

use crate::components::SpeciesTable;
use crate::geometry::closest::closest_vertices;
use crate::resources::{Clock, Contacts};
use crate::scene::{MeasureSpec, Region};
use crate::trace::Traced;

/// The scene's measures, their last values and what the flow keeps.
#[derive(Resource, Debug)]
pub struct Measures {
    /// Interval in steps.
    pub every: u64,
    /// The scene's measures.
    pub specs: Vec<MeasureSpec>,
    /// Each one's last value.
    pub last: Vec<Measured>,
    /// What each flow keeps (and an unused one for the other measures).
    flows: Vec<Flow>,
}

/// A measure's value at a step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Measured {
    /// The step.
    pub step: u64,
    /// Its time, s.
    pub time: f64,
    /// The value.
    pub value: Value,
}

/// The value of a measure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Value {
    /// A packing fraction and its sampling error (one standard deviation).
    Packing {
        /// The grains' volume in the region over its volume.
        fraction: f64,
        /// Its standard deviation.
        error: f64,
    },
    /// Contacts per particle.
    Coordination {
        /// Pair contacts per particle.
        mean: f64,
        /// The particles counted.
        particles: usize,
        /// Their wall contacts per particle.
        walls: f64,
    },
    /// A stress tensor, Pa.
    Stress {
        /// σ by rows, tension positive.
        tensor: [[f64; 3]; 3],
        /// −tr σ / 3.
        pressure: f64,
    },
    /// Mass through a plane.
    Flow {
        /// Net mass through it since the start, kg.
        mass: f64,
        /// Over the last interval, kg/s.
        rate: f64,
    },
}

impl Measures {
    /// The measures of a scene, taken every `every` steps.
    pub fn new(specs: Vec<MeasureSpec>, every: u64) -> Measures {
        let last = specs
            .iter()
            .map(|s| Measured {
                step: 0,
                time: 0.0,
                value: match s {
                    MeasureSpec::Packing { .. } => Value::Packing {
                        fraction: 0.0,
                        error: 0.0,
                    },
                    MeasureSpec::Coordination { .. } => Value::Coordination {
                        mean: 0.0,
                        particles: 0,
                        walls: 0.0,
                    },
                    MeasureSpec::Stress { .. } => Value::Stress {
                        tensor: [[0.0; 3]; 3],
                        pressure: 0.0,
                    },
                    MeasureSpec::Flow { .. } => Value::Flow {
                        mass: 0.0,
                        rate: 0.0,
                    },
                },
            })
            .collect();
        let flows = vec![Flow::default(); specs.len()];
        Measures {
            every: every.max(1),
            specs,
            last,
            flows,
        }
    }
}

impl Measures {
    /// Take the measures due at this step of `rows`; the flows every step.
    pub fn take(
        &mut self,
        clock: &Clock,
        rows: &Traced,
        species: &SpeciesTable,
        contacts: &Contacts,
    ) {
        let (id, kind, x) = (rows.id, rows.species, rows.position);
        let due = clock.step.is_multiple_of(self.every);
        let Measures {
            specs, last, flows, ..
        } = self;
        for ((spec, last), flow) in specs.iter().zip(last.iter_mut()).zip(flows.iter_mut()) {
            if let MeasureSpec::Flow { point, normal } = spec {
                let crossed = crossings(flow, id, kind, x, *point, normal.normalize(), species);
                flow.mass += crossed;
                flow.gathered += crossed;
            }
            if !due {
                continue;
            }
            let value = match spec {
                MeasureSpec::Flow { .. } => {
                    let seconds = clock.time - flow.since;
                    let rate = if seconds > 0.0 {
                        flow.gathered / seconds
                    } else {
                        0.0
                    };
                    (flow.gathered, flow.since) = (0.0, clock.time);
                    Value::Flow {
                        mass: flow.mass,
                        rate,
                    }
                }
                MeasureSpec::Packing { region, samples } => {
                    packing(region, *samples, clock.step, rows, species)
                }
                MeasureSpec::Coordination { region } => coordination(region.as_ref(), x, contacts),
                MeasureSpec::Stress { region } => stress(region, x, contacts),
            };
            *last = Measured {
                step: clock.step,
                time: clock.time,
                value,
            };
        }
    }
}

/// What a flow keeps between steps: each row's side of its plane and the
/// row's id, the net mass through it, and the mass and time since its
/// last measure.
#[derive(Debug, Clone, Default)]
struct Flow {
    ids: Vec<u32>,
    sides: Vec<bool>,
    mass: f64,
    gathered: f64,
    since: f64,
}

/// The net mass whose centres crossed the plane along `normal` since the
/// last step, the sides kept by row.
fn crossings(
    flow: &mut Flow,
    id: &[u32],
    kind: &[u16],
    x: &[DVec3],
    point: DVec3,
    normal: DVec3,
    species: &SpeciesTable,
) -> f64 {
    let Flow { ids, sides, .. } = flow;
    let now: Vec<bool> = x.iter().map(|p| (*p - point).dot(normal) >= 0.0).collect();
    // Rows keep their particles until some are removed; then by id.
    let same = ids.len() <= id.len() && ids[..] == id[..ids.len()];
    let before: HashMap<u32, bool> = if same {
        HashMap::new()
    } else {
        ids.iter().copied().zip(sides.iter().copied()).collect()
    };
    let mut mass = 0.0;
    for (row, (&side, &i)) in now.iter().zip(id).enumerate() {
        let was = if same {
            sides.get(row).copied()
        } else {
            before.get(&i).copied()
        };
        if let Some(was) = was
            && was != side
        {
            let m = species.0[usize::from(kind[row])].mass;
            mass += if side { m } else { -m };
        }
    }
    *ids = id.to_vec();
    *sides = now;
    mass
}

/// A stateless uniform in [0, 1) of (`a`, `b`, `c`): SplitMix64 of their mix.
fn uniform(a: u64, b: u64, c: u64) -> f64 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(c.wrapping_mul(0x1656_67B1_9E37_79F9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// The region's volume.
fn volume(region: &Region) -> f64 {
    match *region {
        Region::Box { min, max } => (max - min).element_product(),
        Region::Cylinder {
            radius,
            bottom,
            top,
            ..
        } => std::f64::consts::PI * radius * radius * (top - bottom),
    }
}

/// Whether the ball of `radius` about `c` lies inside the region.
fn ball_inside(region: &Region, c: DVec3, radius: f64) -> bool {
    match *region {
        Region::Box { min, max } => {
            (c - min).cmpge(DVec3::splat(radius)).all()
                && (max - c).cmpge(DVec3::splat(radius)).all()
        }
        Region::Cylinder {
            centre,
            radius: big,
            bottom,
            top,
        } => {
            let off = (c.x - centre.0).hypot(c.y - centre.1);
            off + radius <= big && c.z - radius >= bottom && c.z + radius <= top
        }
    }
}

fn packing(region: &Region, samples: u32, step: u64, p: &Traced, species: &SpeciesTable) -> Value {
    let (id, kind, x, q) = (p.id, p.species, p.position, p.orientation);
    let (lo, hi) = region.bounds();
    let (mut inside, mut variance) = (0.0, 0.0);
    for i in 0..x.len() {
        let s = &species.0[usize::from(kind[i])];
        let (c, reach) = (x[i], s.bounding_radius);
        if (c - lo).cmplt(DVec3::splat(-reach)).any() || (hi - c).cmplt(DVec3::splat(-reach)).any()
        {
            continue;
        }
        let v = s.shape.volume();
        if ball_inside(region, c, reach) {
            inside += v;
            continue;
        }
        let skeleton: Vec<DVec3> = s
            .shape
            .skeleton()
            .vertices()
            .iter()
            .map(|p| c + q[i] * *p)
            .collect();
        let r2 = s.shape.radius() * s.shape.radius();
        let (mut hits, mut drawn, mut tries) = (0u64, 0u64, 0u64);
        while drawn < u64::from(samples) && tries < 64 * u64::from(samples) {
            let k = tries * 3;
            tries += 1;
            let p = c + DVec3::new(
                uniform(u64::from(id[i]), step, k),
                uniform(u64::from(id[i]), step, k + 1),
                uniform(u64::from(id[i]), step, k + 2),
            ) * (2.0 * reach)
                - DVec3::splat(reach);
            let d = closest_vertices(std::slice::from_ref(&p), &skeleton).distance();
            if d * d > r2 {
                continue;
            }
            drawn += 1;
            hits += u64::from(region.contains(p));
        }
        let share = hits as f64 / drawn.max(1) as f64;
        inside += v * share;
        variance += v * v * share * (1.0 - share) / drawn.max(1) as f64;
    }
    let total = volume(region);
    Value::Packing {
        fraction: inside / total,
        error: variance.sqrt() / total,
    }
}

fn coordination(region: Option<&Region>, x: &[DVec3], contacts: &Contacts) -> Value {
    let counted: Vec<bool> = x
        .iter()
        .map(|p| region.is_none_or(|r| r.contains(*p)))
        .collect();
    let particles = counted.iter().filter(|&&c| c).count();
    let pairs: usize = contacts
        .pairs
        .iter()
        .map(|c| usize::from(counted[c.i as usize]) + usize::from(counted[c.j as usize]))
        .sum();
    let walls = contacts
        .walls
        .iter()
        .filter(|c| counted[c.i as usize])
        .count();
    let per = |n: usize| n as f64 / particles.max(1) as f64;
    Value::Coordination {
        mean: per(pairs),
        particles,
        walls: per(walls),
    }
}

fn stress(region: &Region, x: &[DVec3], contacts: &Contacts) -> Value {
    let inside = |i: u32| region.contains(x[i as usize]);
    let mut sum = DMat3::ZERO;
    // f ⊗ l as columns: column j is f l_j.
    let mut add = |f: DVec3, l: DVec3| sum += DMat3::from_cols(f * l.x, f * l.y, f * l.z);
    for (c, f) in contacts.pairs.iter().zip(&contacts.forces) {
        // f is the force on Q; −f on P.
        if inside(c.i) {
            add(-*f, c.point - x[c.i as usize]);
        }
        if inside(c.j) {
            add(*f, c.point - x[c.j as usize]);
        }
    }
    for c in contacts.walls.iter().filter(|c| inside(c.i)) {
        add(-c.force, c.point - x[c.i as usize]);
    }
    let s = sum / volume(region);
    let tensor = [0, 1, 2].map(|i| [0, 1, 2].map(|j| s.col(j)[i]));
    Value::Stress {
        tensor,
        pressure: -(tensor[0][0] + tensor[1][1] + tensor[2][2]) / 3.0,
    }
}
