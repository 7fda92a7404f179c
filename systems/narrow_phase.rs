//! Narrow-phase stage: closest points of candidate skeletons become contacts
//! (the paper's §2), wall contacts come from each skeleton's closest point to
//! the wall, tangential histories carry over from the last step, and the
//! largest overlap is checked against ξ_m.

use bevy_ecs::prelude::*;
use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::{MIN_LEN, concat};

use crate::components::{
    Bodies, Candidates, Carried, Clock, Contact, Contacts, Failure, Halt, Posed, Settings,
    SpeciesData, SpeciesTable, Stats, Wall, WallContact, WallMotion, Walls,
};
use crate::contact::ContactGeometry;
use crate::geometry::closest::{PARALLEL, closest_vertices_within};
use crate::geometry::mass::any_perpendicular;
use crate::scene::OverlapPolicy;

/// What the narrow phase saw of this step's particle pairs, for the
/// monitor.
#[derive(Resource, Debug, Clone, Copy)]
pub struct PairChecks {
    /// The first pair (in contact order) whose skeletons intersect.
    pub intersecting: Option<(u32, u32)>,
    /// The largest overlap and its pair (the first in contact order among
    /// equals); (0, `u32::MAX`, `u32::MAX`) without contacts.
    pub worst: Worst,
}

/// A largest overlap and what it is between, (overlap, a, b).
pub type Worst = (f64, u32, u32);

/// No overlap yet.
const NO_OVERLAP: Worst = (0.0, u32::MAX, u32::MAX);

impl PairChecks {
    /// These checks followed by `later`'s (the later contacts in order).
    fn then(self, later: PairChecks) -> PairChecks {
        PairChecks {
            intersecting: self.intersecting.or(later.intersecting),
            worst: if later.worst.0 > self.worst.0 {
                later.worst
            } else {
                self.worst
            },
        }
    }
}

impl Default for PairChecks {
    fn default() -> PairChecks {
        PairChecks {
            intersecting: None,
            worst: NO_OVERLAP,
        }
    }
}

/// What the wall contacts saw this step, for the monitor.
#[derive(Resource, Debug, Clone)]
pub struct WallChecks {
    /// Particles whose mass centre is beyond a wall, as (particle, wall), by
    /// particle.
    pub escapes: Vec<(u32, u32)>,
    /// The largest overlap with a wall, as (overlap, particle, wall), the
    /// first in contact order among equals.
    pub worst: Worst,
}

impl Default for WallChecks {
    fn default() -> WallChecks {
        WallChecks {
            escapes: Vec::new(),
            worst: NO_OVERLAP,
        }
    }
}

/// What the narrow phase and the wall contacts read of a species, packed
/// (a species' full data spans several cache lines).
#[derive(Debug, Clone, Copy)]
struct Kind {
    /// Skeleton vertices: 1 for a sphere.
    vertices: usize,
    /// The radius r.
    radius: f64,
    /// Bounding radius about the mass centre.
    bounding: f64,
}

/// The [`Kind`] of every species, by species index.
fn kinds(table: &[SpeciesData]) -> Vec<Kind> {
    table
        .iter()
        .map(|s| Kind {
            vertices: s.vertex_count(),
            radius: s.shape.radius(),
            bounding: s.bounding_radius,
        })
        .collect()
}

/// Contact geometry of two spheres centred at `a` and `b`, `None` when
/// apart.
#[inline]
fn sphere_pair(a: DVec3, ra: f64, b: DVec3, rb: f64) -> Option<ContactGeometry> {
    let d2 = (b - a).length_squared();
    let reach = ra + rb;
    if d2 >= reach * reach {
        return None;
    }
    spheres_within(a, ra, b, rb, d2)
}

/// Contact geometry of two spheres whose centres are `d2` apart squared,
/// that value already known to be below the square of their reach (or NaN).
#[inline]
fn spheres_within(a: DVec3, ra: f64, b: DVec3, rb: f64, d2: f64) -> Option<ContactGeometry> {
    if d2 > 0.0 {
        return Some(ContactGeometry::of_spheres(a, b, d2.sqrt(), ra, rb));
    }
    closest_vertices_within(&[a], &[b], ra + rb).map(|c| ContactGeometry::from_closest(&c, ra, rb))
}

/// Contact geometry of a pair of posed particles, `None` when apart.
#[inline]
pub fn pair_geometry(va: &[DVec3], ra: f64, vb: &[DVec3], rb: f64) -> Option<ContactGeometry> {
    if let ([a], [b]) = (va, vb) {
        return sphere_pair(*a, ra, *b, rb);
    }
    closest_vertices_within(va, vb, ra + rb).map(|c| ContactGeometry::from_closest(&c, ra, rb))
}

/// Candidates sifted at a time (a stack buffer of kept indices).
const SIFT: usize = 256;

/// A chunk's contacts and their checks.
type ChunkContacts = (Vec<Contact>, PairChecks);

/// Particle–particle contacts of the candidate pairs, with last step's
/// tangential histories carried over.
pub fn narrow_phase(
    candidates: Res<Candidates>,
    posed: Res<Posed>,
    bodies: Res<Bodies>,
    species: Res<SpeciesTable>,
    mut contacts: ResMut<Contacts>,
    mut checks: ResMut<PairChecks>,
) {
    let kinds = kinds(&species.0);
    let c = &mut *contacts;
    let carried = &c.carried;
    // The contacts of some candidates (a run of the sorted list), appended
    // to `out`, each given its carried history in the same pass.
    let only_spheres = kinds.iter().all(|k| k.vertices == 1);
    let find = |chunk: &[(u32, u32)], out: &mut Vec<Contact>| {
        let mut seen = PairChecks::default();
        let mut histories = Histories::from(carried, chunk.first().copied());
        let mut found = |i: u32, j: u32, g: ContactGeometry| {
            if g.skeletons_intersect && seen.intersecting.is_none() {
                seen.intersecting = Some((i, j));
            }
            if g.overlap > seen.worst.0 {
                seen.worst = (g.overlap, i, j);
            }
            out.push(Contact {
                i,
                j,
                overlap: g.overlap,
                normal: g.normal,
                point: g.point,
                history: histories.of((i, j)),
                force: DVec3::ZERO,
            });
        };
        if only_spheres {
            let mut kept = [(0u32, 0.0f64); SIFT];
            for block in chunk.chunks(SIFT) {
                // Sift: the pairs apart leave here, each pair written and
                // the kept ones counted without a branch, so that the square
                // roots and divisions of the kept ones overlap in a loop with
                // no mispredicted branch between them (a third of a sphere
                // bed's candidates part): 0.053 -> 0.044 us per particle-step.
                let mut n = 0;
                for (k, &(i, j)) in block.iter().enumerate() {
                    let (a, b) = (i as usize, j as usize);
                    let reach = kinds[bodies.species[a] as usize].radius
                        + kinds[bodies.species[b] as usize].radius;
                    let d2 = (bodies.position[b] - bodies.position[a]).length_squared();
                    kept[n] = (k as u32, d2);
                    // NaN kept, as in the loop for other shapes.
                    n += usize::from((d2 < reach * reach) | d2.is_nan());
                }
                for &(k, d2) in &kept[..n] {
                    let (i, j) = block[k as usize];
                    let (a, b) = (i as usize, j as usize);
                    let g = spheres_within(
                        bodies.position[a],
                        kinds[bodies.species[a] as usize].radius,
                        bodies.position[b],
                        kinds[bodies.species[b] as usize].radius,
                        d2,
                    );
                    if let Some(g) = g {
                        found(i, j, g);
                    }
                }
            }
        } else {
            for &(i, j) in chunk {
                let (a, b) = (i as usize, j as usize);
                let ka = kinds[bodies.species[a] as usize];
                let kb = kinds[bodies.species[b] as usize];
                let geometry = if ka.vertices + kb.vertices == 2 {
                    // Two spheres: the skeletons are the mass centres.
                    sphere_pair(bodies.position[a], ka.radius, bodies.position[b], kb.radius)
                } else {
                    // Bounding spheres apart: no contact, whatever the shapes
                    // (the pair came from covering spheres within the broad
                    // phase's skin).
                    let reach = ka.bounding + kb.bounding;
                    if (bodies.position[b] - bodies.position[a]).length_squared() >= reach * reach {
                        continue;
                    }
                    pair_geometry(
                        posed.skeleton(a, ka.vertices),
                        ka.radius,
                        posed.skeleton(b, kb.vertices),
                        kb.radius,
                    )
                };
                if let Some(g) = geometry {
                    found(i, j, g);
                }
            }
        }
        seen
    };
    // Last step's share of candidates in contact sizes the buffers (all of
    // them at the first step): contacts are the largest array of a dense
    // bed, so it holds a twentieth spare, no doubling, and shrinks when the
    // count falls (a pour settling, a first step sized to every candidate).
    let share = if c.pairs.is_empty() {
        1.0
    } else {
        c.pairs.len() as f64 / candidates.0.len().max(1) as f64
    };
    let room = |n: usize| ((1.05 * share * n as f64) as usize + 64).min(n);
    let want = room(candidates.0.len());
    c.pairs.clear();
    if c.pairs.capacity() > want + want / 4 {
        c.pairs.shrink_to(want);
    }
    if rayon::current_num_threads() == 1 {
        // One thread: straight into place, no chunk buffers to copy.
        c.pairs.reserve_exact(want);
        *checks = find(&candidates.0, &mut c.pairs);
    } else {
        let found: Vec<ChunkContacts> = candidates
            .0
            .par_chunks(MIN_LEN)
            .map(|chunk| {
                let mut out = Vec::with_capacity(room(chunk.len()));
                let seen = find(chunk, &mut out);
                (out, seen)
            })
            .collect();
        *checks = found
            .iter()
            .fold(PairChecks::default(), |all, f| all.then(f.1));
        concat(found.iter().map(|f| &f.0[..]), &mut c.pairs);
    }
}

/// A walk through last step's histories (sorted by key), asked for this
/// step's keys in increasing order.
struct Histories<'a> {
    old: &'a [Carried],
    k: usize,
}

impl<'a> Histories<'a> {
    /// A walk that starts at key `first` (the start when `None`).
    fn from(old: &'a [Carried], first: Option<(u32, u32)>) -> Histories<'a> {
        let k = first.map_or(0, |first| old.partition_point(|o| o.key < first));
        Histories { old, k }
    }

    /// The history carried for `key`, zero when none is.
    #[inline]
    fn of(&mut self, key: (u32, u32)) -> DVec3 {
        while self.k < self.old.len() && self.old[self.k].key < key {
            self.k += 1;
        }
        match self.old.get(self.k) {
            Some(o) if o.key == key => o.history,
            _ => DVec3::ZERO,
        }
    }
}

/// Give each of `new` the carried history of its key; both sorted by key,
/// `new` any run of this step's contacts.
fn carry<T>(
    old: &[Carried],
    new: &mut [T],
    key: impl Fn(&T) -> (u32, u32),
    set: impl Fn(&mut T, DVec3),
) {
    // Nothing carried (no friction, or no contact last step): no pass.
    if old.is_empty() {
        return;
    }
    let mut histories = Histories::from(old, new.first().map(&key));
    for c in new.iter_mut() {
        let h = histories.of(key(c));
        set(c, h);
    }
}

/// Distance of point `p` to a wall's surface, signed (negative beyond a
/// plane or outside a cylinder; a funnel's shell is solid on both sides, so
/// never negative), and the unit normal from `p` towards the surface.
#[inline]
pub fn point_to_wall(wall: &Wall, p: DVec3) -> (f64, DVec3) {
    // The component of x across a unit axis, and its length.
    let across = |x: DVec3, axis: DVec3| x - axis * x.dot(axis);
    match *wall {
        Wall::Plane { point, normal } => ((p - point).dot(normal), -normal),
        Wall::Cylinder {
            centre,
            axis,
            radius,
        } => {
            let radial = across(p - centre, axis);
            let len = radial.length();
            let normal = if len > 0.0 {
                radial / len
            } else {
                any_perpendicular(axis)
            };
            (radius - len, normal)
        }
        Wall::Funnel {
            outlet,
            axis,
            outlet_radius,
            top_radius,
            height,
        } => {
            // In the meridian half-plane of p: (ρ, s) against the segment
            // from (outlet_radius, 0) to (top_radius, height).
            let rel = p - outlet;
            let s = rel.dot(axis);
            let radial = across(rel, axis);
            let rho = radial.length();
            let e = if rho > 0.0 {
                radial / rho
            } else {
                any_perpendicular(axis)
            };
            let (a, b) = (
                DVec2::new(outlet_radius, 0.0),
                DVec2::new(top_radius, height),
            );
            let ab = b - a;
            let here = DVec2::new(rho, s);
            let t = ((here - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
            let gap = a + ab * t - here;
            let d = gap.length();
            let normal = if d > 0.0 {
                (e * gap.x + axis * gap.y) / d
            } else {
                // On the shell: its normal, towards the axis side.
                let n = DVec2::new(ab.y, -ab.x).normalize();
                e * n.x + axis * n.y
            };
            (d, normal)
        }
    }
}

/// Whether point `p` is certainly further than `margin` > 0 from a wall's
/// surface on its inner side, told without a square root where the wall
/// allows (`false` when unsure: the caller then measures).
#[inline]
fn clear_of(wall: &Wall, p: DVec3, margin: f64) -> bool {
    match *wall {
        Wall::Plane { point, normal } => (p - point).dot(normal) > margin,
        Wall::Cylinder {
            centre,
            axis,
            radius,
        } => {
            let rel = p - centre;
            let radial = rel - axis * rel.dot(axis);
            // Inside radius − margin by a relative 1e-9, for rounding.
            let inner = (radius - margin) * (1.0 - 1e-9);
            inner > 0.0 && radial.length_squared() < inner * inner
        }
        Wall::Funnel { .. } => false,
    }
}

/// Closest point of a posed skeleton to a wall: (signed distance to the wall
/// surface, unit normal from the particle towards the wall, the point). The
/// distance is the closest vertex's (exact for planes and the inside of
/// cylinders, whose distance is concave along the skeleton; a funnel's shell
/// is curved on both sides, and a skeleton straddling its rim is measured
/// at its vertices). The vertices tied for closest (a face flat on a plane,
/// a segment along a cylinder, to within `geometry::closest::PARALLEL`
/// radians) give their barycenter as the point, and the normal there.
#[inline]
pub fn wall_distance(wall: &Wall, v: &[DVec3]) -> (f64, DVec3, DVec3) {
    if let [p] = v {
        let (d, normal) = point_to_wall(wall, *p);
        return (d, normal, *p);
    }
    let scale = v.iter().map(|p| p.abs().max_element()).fold(0.0, f64::max);
    let extent = v.iter().map(|p| (*p - v[0]).length()).fold(0.0, f64::max);
    let tol = (64.0 * f64::EPSILON * scale.max(1.0)).max(PARALLEL * extent);
    let mut d = [0.0; 4];
    for (k, p) in v.iter().enumerate() {
        d[k] = point_to_wall(wall, *p).0;
    }
    let least = d[..v.len()].iter().copied().fold(f64::INFINITY, f64::min);
    let (sum, n) = v
        .iter()
        .zip(d)
        .filter(|(_, dk)| *dk <= least + tol)
        .fold((DVec3::ZERO, 0.0), |(s, n), (p, _)| (s + *p, n + 1.0));
    let x = sum / n;
    (least, point_to_wall(wall, x).1, x)
}

/// Walls at this step's time: each moving wall carried from its scene pose,
/// and every wall's velocity field.
pub fn move_walls(clock: Res<Clock>, mut motion: ResMut<WallMotion>, mut walls: ResMut<Walls>) {
    let m = &mut *motion;
    for &(w, base, how) in &m.moving {
        let ((centre, turn, shift), (v, omega)) = how.at(clock.time);
        walls.0[w] = base.moved(centre, turn, shift);
        m.velocity[w] = (v, omega, centre + shift);
    }
}

/// A chunk's wall contacts, and its escaped (particle, wall) pairs.
type ChunkWallContacts = (Vec<WallContact>, Vec<(u32, u32)>);

/// Particle–wall contacts, and particles beyond a wall.
pub fn wall_contacts(
    walls: Res<Walls>,
    posed: Res<Posed>,
    bodies: Res<Bodies>,
    species: Res<SpeciesTable>,
    mut contacts: ResMut<Contacts>,
    mut checks: ResMut<WallChecks>,
) {
    let kinds = kinds(&species.0);
    let n = bodies.len();
    let found: Vec<ChunkWallContacts> = (0..n.div_ceil(MIN_LEN))
        .into_par_iter()
        .map(|chunk| {
            let mut out = Vec::new();
            let mut gone = Vec::new();
            for i in chunk * MIN_LEN..((chunk + 1) * MIN_LEN).min(n) {
                let k = kinds[bodies.species[i] as usize];
                let x = bodies.position[i];
                // Beyond this from a wall, the mass centre keeps every
                // vertex further than r from it (a distance to a surface
                // changes no faster than the point moves), with room for
                // rounding.
                let clear = (1.0 + 1e-9) * k.bounding;
                for (w, wall) in walls.0.iter().enumerate() {
                    if clear_of(wall, x, clear) {
                        continue;
                    }
                    let (centre, centre_normal) = point_to_wall(wall, x);
                    let (d, normal, p) = if k.vertices == 1 {
                        // A sphere's skeleton is its mass centre.
                        (centre, centre_normal, x)
                    } else if centre > clear {
                        continue;
                    } else {
                        wall_distance(wall, posed.skeleton(i, k.vertices))
                    };
                    if d < 0.0 && centre < 0.0 {
                        gone.push((i as u32, w as u32));
                    }
                    if d < k.radius {
                        out.push(WallContact {
                            i: i as u32,
                            wall: w as u32,
                            overlap: k.radius - d,
                            normal,
                            point: p + normal * d,
                            history: DVec3::ZERO,
                            force: DVec3::ZERO,
                        });
                    }
                }
            }
            (out, gone)
        })
        .collect();
    let c = &mut *contacts;
    c.walls.clear();
    checks.escapes.clear();
    checks.worst = NO_OVERLAP;
    for (f, gone) in found {
        for x in &f {
            if x.overlap > checks.worst.0 {
                checks.worst = (x.overlap, x.i, x.wall);
            }
        }
        c.walls.extend(f);
        checks.escapes.extend(gone);
    }
    carry(
        &c.carried_walls,
        &mut c.walls,
        |x| (x.i, x.wall),
        |x, h| x.history = h,
    );
}

/// Largest overlap of the step against ξ_m, intersecting skeletons, and
/// particles that left the container (a stop whatever the overlap policy).
pub fn monitor(
    contacts: Res<Contacts>,
    settings: Res<Settings>,
    clock: Res<Clock>,
    pairs: Res<PairChecks>,
    walls: Res<WallChecks>,
    mut stats: ResMut<Stats>,
    mut halt: ResMut<Halt>,
) {
    let mut worst = pairs.worst;
    if walls.worst.0 > worst.0 {
        worst = (walls.worst.0, walls.worst.1, u32::MAX - walls.worst.2);
    }
    let escapes = &walls.escapes;
    stats.max_overlap = worst;
    stats.max_overlap_run = stats.max_overlap_run.max(worst.0);
    stats.contacts_total += (contacts.pairs.len() + contacts.walls.len()) as u64;
    let step = clock.step;
    if let Some(&(_, wall)) = escapes.first()
        && halt.0.is_none()
    {
        halt.0 = Some(Failure::Escaped {
            step,
            ids: escapes.iter().map(|e| e.0).take(16).collect(),
            wall,
        });
    }
    if let Some((i, j)) = pairs.intersecting
        && settings.on_overlap == OverlapPolicy::Stop
        && halt.0.is_none()
    {
        halt.0 = Some(Failure::Intersecting { step, i, j });
    }
    if worst.0 > settings.max_overlap {
        let name = |k: u32| {
            if k > u32::MAX / 2 {
                format!("wall {}", u32::MAX - k)
            } else {
                format!("particle {k}")
            }
        };
        let failure = Failure::Overlap {
            step,
            overlap: worst.0,
            limit: settings.max_overlap,
            a: name(worst.1),
            b: name(worst.2),
        };
        match settings.on_overlap {
            OverlapPolicy::Stop => {
                if halt.0.is_none() {
                    halt.0 = Some(failure);
                }
            }
            OverlapPolicy::Warn => {
                if !stats.warned {
                    stats.warned = true;
                    eprintln!("warning: {failure}");
                }
            }
        }
    }
}
