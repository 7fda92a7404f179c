//! Walls of any axis and moving walls against closed forms: a ball resting
//! in a tilted tube, a ball on a shaken floor leaving it at the phase where
//! the floor's downward acceleration passes g, a ball spun up by a rotating
//! drum to the drum's surface speed, a ball through a funnel; and a resumed
//! run of a shaken, spinning scene equal to an uninterrupted one.

use std::f64::consts::{PI, TAU};
use std::path::Path;

use glam::DVec3;
use spherodem::checkpoint::resume;
use spherodem::contact::linear::Linear;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

const R: f64 = 0.001;
const RHO: f64 = 2500.0;
const G: f64 = 9.81;

fn build(text: &str) -> Simulation {
    let file = SceneFile::parse(Path::new("walls.ron"), text).unwrap_or_else(|e| panic!("{e}"));
    SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"))
}

fn mass() -> f64 {
    RHO * 4.0 / 3.0 * PI * R.powi(3)
}

/// One ball (`particle`, a RON particle) with these walls, linear law.
fn one_ball(kn: f64, friction: f64, particle: &str, walls: &str) -> String {
    format!(
        r#"(
    time_step: Critical(0.2),
    end: Steps(100000000),
    max_overlap: 1e-4,
    force_law: "linear",
    materials: [(name: "m", density: {RHO}, law: (kn: {kn:e}, restitution: 0.5, friction: {friction}))],
    species: [(name: "ball", material: "m", shape: Sphere(radius: {R}))],
    particles: [{particle}],
    walls: [{walls}],
)"#
    )
}

#[test]
fn ball_rests_in_a_tilted_tube_at_the_static_overlap() {
    // A tube along (1, 1, 0): the lowest line is at z = −0.01.
    let kn = 1e4;
    let text = one_ball(
        kn,
        0.0,
        r#"(species: "ball", position: (0.0, 0.0, -0.009))"#,
        "Tube(point: (0.0, 0.0, 0.0), axis: (1.0, 1.0, 0.0), radius: 0.01)",
    );
    let mut sim = build(&text);
    sim.run(Some(40_000)).unwrap();
    let w = &sim.contacts().walls;
    assert_eq!(w.len(), 1);
    let want = mass() * G / kn;
    assert!(
        (w[0].overlap - want).abs() < 1e-3 * want,
        "overlap {} vs mg/k_n {want}",
        w[0].overlap
    );
    assert!((w[0].normal - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-9);
}

/// The first time a ball riding a floor shaken at `gamma` = Aω²/g leaves
/// it, within `periods` periods (None: it never does).
fn lift_off(gamma: f64, periods: f64) -> Option<f64> {
    let f = 50.0;
    let w = TAU * f;
    let a = gamma * G / (w * w);
    let kn = 1e5;
    // At rest on the floor, moving with it (the floor starts at phase 0,
    // rising at Aω).
    let z = R - mass() * G / kn;
    let text = one_ball(
        kn,
        0.5,
        &format!(
            r#"(species: "ball", position: (0.0, 0.0, {z:e}), velocity: (0.0, 0.0, {:e}))"#,
            a * w
        ),
        &format!(
            "Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0),
                   motion: Some(Shake(direction: (0.0, 0.0, 1.0), amplitude: {a:e}, frequency: {f})))"
        ),
    );
    let mut sim = build(&text);
    while sim.clock().time < periods / f {
        sim.step().unwrap();
        if sim.contacts().walls.is_empty() {
            return Some(sim.clock().time);
        }
    }
    None
}

#[test]
fn shaken_floor_throws_a_ball_where_its_acceleration_passes_g() {
    assert_eq!(lift_off(0.5, 2.0), None, "left a floor shaken at 0.5 g");
    let gamma: f64 = 2.0;
    let want = (1.0 / gamma).asin() / (TAU * 50.0);
    let got = lift_off(gamma, 1.0).expect("never left a floor shaken at 2 g");
    // The contact spring unloads over a fraction of its own period (64 µs).
    assert!(
        (got - want).abs() < 0.1e-3,
        "left at {got:e} s, closed form {want:e} s"
    );
}

#[test]
fn rotating_drum_spins_a_ball_to_its_surface_speed() {
    // A drum of radius 10 mm about x at 2 rad/s: surface speed 20 mm/s;
    // the ball, rolling in place at the bottom (on average over its
    // pendulum swings), spins at ω R / r = 20 rad/s about +x.
    let (radius, rate) = (0.01, 2.0);
    let z = -radius + R - mass() * G / 1e4;
    let spin =
        format!("motion: Some(Spin(centre: (0.0, 0.0, 0.0), axis: (1.0, 0.0, 0.0), rate: {rate}))");
    let text = one_ball(
        1e4,
        0.5,
        &format!(r#"(species: "ball", position: (0.0, 0.0, {z:e}))"#),
        &format!(
            "Tube(point: (0.0, 0.0, 0.0), axis: (1.0, 0.0, 0.0), radius: {radius}, {spin}),
             Plane(point: (-0.003, 0.0, 0.0), normal: (1.0, 0.0, 0.0), {spin}),
             Plane(point: (0.003, 0.0, 0.0), normal: (-1.0, 0.0, 0.0), {spin})"
        ),
    );
    let mut sim = build(&text);
    sim.run(Some(50_000)).unwrap();
    let (mut sum, mut n) = (0.0, 0.0);
    let steps = (2.0 / sim.clock().dt) as u64;
    for _ in 0..steps / 10 {
        sim.run(Some(10)).unwrap();
        sum += sim.particles().angular_velocity[0].x;
        n += 1.0;
    }
    let mean = sum / n;
    // The contact point is at the drum's radius less the overlap.
    let want = rate * radius / R;
    assert!(
        (mean - want).abs() < 0.01 * want,
        "mean spin {mean} rad/s vs {want}"
    );
    assert!(sim.particles_outside_walls().is_empty());
}

#[test]
fn ball_rolls_down_a_funnel_and_out_of_its_outlet() {
    // Outlet 3 mm at z = 10 mm widening to 20 mm at z = 30 mm, over a floor.
    let text = one_ball(
        1e4,
        0.3,
        r#"(species: "ball", position: (0.008, 0.0, 0.025))"#,
        "Funnel(outlet: (0.0, 0.0, 0.01), axis: (0.0, 0.0, 1.0), outlet_radius: 0.003,
                top_radius: 0.02, height: 0.02),
         Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))",
    );
    let mut sim = build(&text);
    let mut touched = false;
    let mut lowest_on_shell = f64::INFINITY;
    for _ in 0..(1.0 / sim.clock().dt) as u64 {
        sim.step().unwrap();
        for c in &sim.contacts().walls {
            if c.wall == 0 {
                touched = true;
                // The shell pushes the ball inwards and up.
                let p = sim.particles().position[0];
                let push = -c.normal;
                assert!(push.z > 0.0 && push.dot(DVec3::new(p.x, p.y, 0.0)) < 0.0);
                lowest_on_shell = lowest_on_shell.min(p.z);
            }
        }
    }
    assert!(touched, "never touched the funnel");
    let p = sim.particles().position[0];
    assert!(p.z < 0.0011, "not on the floor: {p}");
    assert!(lowest_on_shell > 0.01, "touched the shell below its outlet");
    assert_eq!(sim.contacts().walls.len(), 1);
}

#[test]
fn moving_walls_resume_bit_for_bit() {
    let text = r#"(
    time_step: Critical(0.3),
    end: Steps(30000),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 5000.0, restitution: 0.5, friction: 0.5))],
    species: [(name: "rod", material: "m", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002))],
    sources: [(region: Box(min: (-0.004, -0.004, 0.002), max: (0.004, 0.004, 0.012)), rate: 20000.0, count: 40, mix: [("rod", 1.0)])],
    walls: [Box(min: (-0.006, -0.006, 0.0), max: (0.006, 0.006, 0.02),
                motion: Some(Shake(direction: (0.0, 0.0, 1.0), amplitude: 0.0005, frequency: 40.0))),
            Tube(point: (0.0, 0.0, 0.0), axis: (0.0, 0.0, 1.0), radius: 0.0075,
                motion: Some(Spin(centre: (0.0, 0.0, 0.0), axis: (0.0, 0.0, 1.0), rate: 5.0)))],
)"#;
    let mut whole = build(text);
    whole.run(Some(30000)).unwrap();
    let path = std::env::temp_dir().join(format!("spherodem-walls-{}.ckpt", std::process::id()));
    let mut first = build(text);
    first.run(Some(15000)).unwrap();
    assert!(
        first
            .contact_states::<Linear>()
            .unwrap()
            .walls
            .iter()
            .any(|h| *h != DVec3::ZERO),
        "no wall contact history at the checkpoint"
    );
    first.write_checkpoint(&path).unwrap();
    let (_, mut second) = resume(&SimulationBuilder::default(), &path, None).unwrap();
    second.run(Some(15000)).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(
        whole.checkpoint() == second.checkpoint(),
        "resumed run differs"
    );
}

/// The wall contacts pass over a particle that is still within the room it
/// had from every wall when last measured. Dropping that room every step
/// (as a change of the walls does) must give the same wall contacts, bit
/// for bit, at every step of a pour of three shapes onto a tilted plane
/// inside a cylinder.
#[test]
fn wall_contacts_are_the_same_when_every_particle_is_measured_every_step() {
    use bevy_ecs::change_detection::DetectChangesMut;
    use spherodem::resources::Walls;
    let text = r#"(
    seed: 3,
    time_step: Critical(0.5),
    end: Steps(100000000),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 1e4, restitution: 0.5, friction: 0.5))],
    species: [
        (name: "ball", material: "m", shape: Sphere(radius: 0.0008)),
        (name: "rod", material: "m", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.0016)),
        (name: "flake", material: "m", shape: EqualVolume(kind: Triangle, l_over_r: 0.35, diameter: 0.0016)),
    ],
    sources: [(region: Cylinder(centre: (0.0, 0.0), radius: 0.007, bottom: 0.012, top: 0.025), rate: 1e9,
               count: 400, mix: [("ball", 1.0), ("rod", 1.0), ("flake", 1.0)], velocity: (0.0, 0.0, -1.0))],
    walls: [
        Cylinder(centre: (0.0, 0.0), radius: 0.009, floor: Some(0.0)),
        Plane(point: (0.0, 0.0, 0.002), normal: (0.0, 0.6, 0.8)),
    ],
)"#;
    let (mut kept, mut measured) = (build(text), build(text));
    let mut touching = 0;
    for _ in 0..14_000 {
        kept.step().unwrap();
        measured.world.resource_mut::<Walls>().set_changed();
        measured.step().unwrap();
        assert_eq!(
            kept.contacts().walls,
            measured.contacts().walls,
            "wall contacts differ at step {}",
            kept.clock().step
        );
        touching += kept.contacts().walls.len();
    }
    assert_eq!(kept.particles().position, measured.particles().position);
    assert!(
        touching > 100_000,
        "only {touching} wall contacts: nothing landed"
    );
}

/// A rod lying flat on a floor, spun about the vertical: it rests on both
/// ends (two wall contacts, each carrying m g / 2), and sliding friction at
/// the two ends brakes it at the closed-form rate α = μ m g l / I (l the
/// skeleton's half-length, I the transverse moment), so that it has half
/// its spin at t = ω₀ I / (2 μ m g l) and none after twice that. With one
/// contact point per wall a flat rod balances on its middle, where the
/// spin slides nothing: it would turn for good.
#[test]
fn rod_flat_on_a_floor_stands_on_both_ends_and_friction_stops_its_spin() {
    let (r, l, kn, mu, w0) = (0.001, 0.003, 1e4, 0.3, 20.0);
    let rod = |z: f64, spin: f64| {
        format!(
            r#"(
    gravity: (0.0, 0.0, -{G}),
    time_step: Critical(0.2),
    end: Steps(100000000),
    max_overlap: 1e-4,
    force_law: "linear",
    materials: [(name: "m", density: {RHO}, law: (kn: {kn:e}, restitution: 0.5, friction: {mu}, gamma_t: 5000.0))],
    species: [(name: "rod", material: "m", shape: Vertices(vertices: [(-{l}, 0.0, 0.0), ({l}, 0.0, 0.0)], radius: {r}))],
    particles: [(species: "rod", position: (0.0, 0.0, {z:e}), angular_velocity: (0.0, 0.0, {spin}))],
    walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
)"#
        )
    };
    let probe = build(&rod(r, 0.0));
    let species = &probe.species()[0];
    let (m, inertia) = (species.mass, species.inertia.max_element());
    // At its static overlap from the start: each end carries m g / 2.
    let mut sim = build(&rod(r - m * G / (2.0 * kn), w0));
    let half = w0 * inertia / (2.0 * mu * m * G * l);
    let dt = sim.clock().dt;
    let steps = (half / dt).round() as u64;
    sim.run(Some(steps)).unwrap();
    let walls = &sim.contacts().walls;
    assert_eq!(walls.len(), 2, "{walls:?}");
    for c in walls {
        assert!(
            (c.force.z + m * G / 2.0).abs() < 1e-3 * m * G,
            "an end carries {:e} N, not m g / 2 = {:e} N",
            -c.force.z,
            m * G / 2.0
        );
    }
    let spin = sim.particles().angular_velocity[0].z;
    let t = sim.clock().time;
    let expected = w0 - mu * m * G * l / inertia * t;
    assert!(
        (spin - expected).abs() < 5e-3 * w0,
        "spin {spin} rad/s at t = {t:e} s, not {expected} (ω₀ = {w0})"
    );
    sim.run(Some(3 * steps)).unwrap();
    let spin = sim.particles().angular_velocity[0].length();
    assert!(spin < 1e-3 * w0, "still turning at {spin} rad/s");
}

/// A flake dropped flat onto a floor comes to rest: each of its three
/// vertices meets the floor, so its weight is shared and nothing rocks it.
#[test]
fn flake_dropped_flat_on_a_floor_comes_to_rest() {
    let text = format!(
        r#"(
    gravity: (0.0, 0.0, -{G}),
    time_step: Critical(0.2),
    end: Steps(100000000),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "m", density: {RHO}, law: (kn: 1e4, restitution: 0.5, friction: 0.5, gamma_t: 5000.0))],
    species: [(name: "flake", material: "m", shape: Regular(kind: Triangle, l: 0.002, radius: 0.0008))],
    particles: [(species: "flake", position: (0.0, 0.0, 0.001), velocity: (0.0, 0.0, -0.3))],
    walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
)"#
    );
    let mut sim = build(&text);
    let steps = (0.1 / sim.clock().dt) as u64;
    sim.run(Some(steps)).unwrap();
    assert_eq!(sim.contacts().walls.len(), 3);
    let p = sim.particles();
    let (v, w) = (p.velocity[0].length(), p.angular_velocity[0].length());
    assert!(
        v < 1e-6 && w < 1e-4,
        "still moving: v = {v:e} m/s, ω = {w:e} rad/s"
    );
}
