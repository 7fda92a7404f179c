//! Whole-engine physics against closed forms: head-on impacts, resting
//! overlap, oblique frictional impact, conservation laws, and a free
//! asymmetric spinning body.

mod common;

use std::f64::consts::PI;
use std::path::Path;

use glam::{DQuat, DVec3};
use spherodem::contact::damping_ratio;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};
use spherodem::systems::integrate::free_rotation;

fn build(text: &str) -> Simulation {
    let file = SceneFile::parse(Path::new("test.ron"), text).unwrap_or_else(|e| panic!("{e}"));
    SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"))
}

const R: f64 = 0.001;
const RHO: f64 = 2500.0;
const KN: f64 = 1e4;

fn sphere_mass() -> f64 {
    RHO * 4.0 / 3.0 * PI * R.powi(3)
}

/// Two spheres approaching head-on at ±v along x, no gravity.
fn head_on(e: f64, dt: f64) -> Simulation {
    build(&format!(
        "(time_step: Seconds({dt:e}), end: Steps(1000000), max_overlap: 1e-4, gravity: (0.0, 0.0, 0.0),
          force_law: \"linear\",
          materials: [(name: \"m\", density: {RHO}, law: (kn: {KN}, restitution: {e}))],
          species: [(name: \"s\", material: \"m\", shape: Sphere(radius: {R}))],
          particles: [
            (species: \"s\", position: (-0.00101, 0.0, 0.0), velocity: (0.5, 0.0, 0.0)),
            (species: \"s\", position: (0.00101, 0.0, 0.0), velocity: (-0.5, 0.0, 0.0)),
          ])"
    ))
}

/// Run until the spheres separate after a contact: (rebound speed ratio,
/// contact duration).
fn collide(sim: &mut Simulation) -> (f64, f64) {
    let before = sim.particles().velocity[1].x - sim.particles().velocity[0].x;
    let mut touching = 0u64;
    let mut seen = false;
    loop {
        sim.step().unwrap();
        let c = !sim.contacts().pairs.is_empty();
        if c {
            touching += 1;
            seen = true;
        } else if seen {
            break;
        }
        assert!(sim.clock().step < 1_000_000, "no rebound");
    }
    let after = sim.particles().velocity[1].x - sim.particles().velocity[0].x;
    (-after / before, touching as f64 * sim.clock().dt)
}

#[test]
fn head_on_impact_restitution_and_duration() {
    let e = 0.7;
    let m_eff = sphere_mass() / 2.0;
    let zeta = damping_ratio(e);
    let omega = (KN / m_eff).sqrt();
    let duration = PI / (omega * (1.0 - zeta * zeta).sqrt());
    let mut sim = head_on(e, duration / 2000.0);
    let (ratio, t) = collide(&mut sim);
    assert!((ratio - e).abs() < 1e-3, "restitution {ratio} vs {e}");
    assert!(
        (t - duration).abs() < 0.01 * duration,
        "duration {t} vs {duration}"
    );
}

#[test]
fn elastic_impact_keeps_kinetic_energy() {
    let m_eff = sphere_mass() / 2.0;
    let duration = PI / (KN / m_eff).sqrt();
    let mut sim = head_on(1.0, duration / 2000.0);
    let before = sim.kinetic_energy();
    let _ = collide(&mut sim);
    let after = sim.kinetic_energy();
    assert!(
        ((after - before) / before).abs() < 1e-6,
        "{before} -> {after}"
    );
}

fn resting(
    shape: &str,
    friction: f64,
    x0: (f64, f64, f64),
    v0: (f64, f64, f64),
    gravity: f64,
    steps: u64,
) -> Simulation {
    build(&format!(
        "(time_step: Critical(0.2), end: Steps({steps}), max_overlap: 1e-4, gravity: (0.0, 0.0, {gravity}),
          force_law: \"linear\",
          materials: [(name: \"m\", density: {RHO}, law: (kn: {KN}, restitution: 0.3, friction: {friction}))],
          species: [(name: \"s\", material: \"m\", shape: {shape})],
          walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
          particles: [(species: \"s\", position: {x0:?}, velocity: {v0:?})])"
    ))
}

#[test]
fn sphere_settles_to_weight_over_stiffness() {
    let mut sim = resting(
        &format!("Sphere(radius: {R})"),
        0.0,
        (0.0, 0.0, R * 1.001),
        (0.0, 0.0, 0.0),
        -9.81,
        60_000,
    );
    sim.run(None).unwrap();
    let overlap = R - sim.particles().position[0].z;
    let expect = sphere_mass() * 9.81 / KN;
    assert!(
        (overlap - expect).abs() < 1e-6 * expect,
        "{overlap} vs {expect}"
    );
}

/// A spherosegment a billionth of its radius long behaves as the sphere,
/// step for step, through bounces off and rolling on a fixed ball of five
/// times its radius, with friction. (A segment of exactly zero length is
/// refused as degenerate by the shape constructor. Against a wall it would
/// not: each of its two vertices meets the wall, as each end of a rod
/// lying on a floor does.)
#[test]
fn vanishing_spherosegment_moves_as_the_sphere() {
    let on_a_ball = |shape: &str| {
        build(&format!(
            "(time_step: Critical(0.2), end: Steps(100000000), max_overlap: 1e-4, gravity: (0.0, 0.0, -9.81),
              force_law: \"linear\",
              materials: [(name: \"m\", density: {RHO}, law: (kn: {KN}, restitution: 0.3, friction: 0.4))],
              species: [(name: \"s\", material: \"m\", shape: {shape}),
                        (name: \"big\", material: \"m\", shape: Sphere(radius: {}))],
              particles: [(species: \"big\", position: (0.0, 0.0, 0.0), fixed: true),
                          (species: \"s\", position: (0.0, 0.0, {}), velocity: (0.03, 0.01, -0.2))])",
            5.0 * R,
            6.5 * R
        ))
    };
    // The small one is particle 1.
    let small = |sim: &Simulation| {
        let p = sim.particles();
        p.position[p.id.iter().position(|&i| i == 1).unwrap()]
    };
    let mut ball = on_a_ball(&format!("Sphere(radius: {R})"));
    let mut rod = on_a_ball(&format!(
        "Regular(kind: Segment, l: {:e}, radius: {R})",
        1e-9 * R
    ));
    assert!((ball.clock().dt - rod.clock().dt).abs() < 1e-9 * ball.clock().dt);
    let mut worst: f64 = 0.0;
    let mut touching = 0;
    for _ in 0..20_000 {
        ball.step().unwrap();
        rod.step().unwrap();
        worst = worst.max((small(&ball) - small(&rod)).length());
        touching += ball.contacts().pairs.len();
    }
    // The rod is heavier by its cylinder, a relative 1.5e-9: over a bouncing,
    // rolling path of millimetres that moves it by ~1e-11 m.
    assert!(worst < 1e-6 * R, "deviation {worst:e} m");
    // It bounced, then rolled down the ball: the check was not vacuous.
    assert!(touching > 2000, "in contact for {touching} steps only");
    let x = small(&ball);
    assert!(x.x.hypot(x.y) > R, "it stayed on top, at {x}");
}

/// A vector as RON writes it.
fn ron_vec(v: DVec3) -> String {
    format!("({:e}, {:e}, {:e})", v.x, v.y, v.z)
}

/// Spheres (`particles`, RON) on the floor with rolling friction μ_r
/// (friction 0.5, restitution 0.3), after `seconds`.
fn rolling(mu_r: f64, particles: &str, seconds: f64) -> Simulation {
    let mut sim = build(&format!(
        "(time_step: Seconds(2e-6), end: Time({seconds}), max_overlap: 1e-4, gravity: (0.0, 0.0, -9.81),
          force_law: \"linear\",
          materials: [(name: \"m\", density: {RHO}, rolling_friction: {mu_r},
                       law: (kn: {KN}, restitution: 0.3, friction: 0.5))],
          species: [(name: \"s\", material: \"m\", shape: Sphere(radius: {R}))],
          walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
          particles: [{particles}])"
    ));
    sim.run(None).unwrap();
    sim
}

/// A sphere resting on the floor with rolling friction μ_r, set moving at
/// `v0` and `w0`, after `seconds`.
fn rolling_on_the_floor(mu_r: f64, v0: DVec3, w0: DVec3, seconds: f64) -> Simulation {
    let z = R - sphere_mass() * 9.81 / KN;
    let (v, w) = (ron_vec(v0), ron_vec(w0));
    rolling(
        mu_r,
        &format!(
            "(species: \"s\", position: (0.0, 0.0, {z}), velocity: {v}, angular_velocity: {w})"
        ),
        seconds,
    )
}

/// Spin about the contact normal meets no tangential force; rolling
/// friction stops it at the constant rate μ_r m g R / I = 2.5 μ_r g / R, and
/// then holds it at rest (the viscous part: no chattering).
#[test]
fn rolling_friction_stops_a_twisting_sphere_at_the_closed_form_rate() {
    let (mu_r, w0) = (0.05, 20.0);
    let rate = 2.5 * mu_r * 9.81 / R;
    let half = rolling_on_the_floor(mu_r, DVec3::ZERO, DVec3::new(0.0, 0.0, w0), 0.008);
    let w = half.particles().angular_velocity[0].z;
    let expect = w0 - rate * 0.008;
    assert!((w - expect).abs() < 1e-3 * expect, "ω {w} vs {expect}");
    let late = rolling_on_the_floor(mu_r, DVec3::ZERO, DVec3::new(0.0, 0.0, w0), 0.03);
    let w = late.particles().angular_velocity[0];
    assert!(w.length() < 1e-6, "still turning at {w} rad/s");
    // Without rolling friction the spin is kept.
    let free = rolling_on_the_floor(0.0, DVec3::ZERO, DVec3::new(0.0, 0.0, w0), 0.03);
    let w = free.particles().angular_velocity[0].z;
    assert!((w - w0).abs() < 1e-9 * w0, "ω {w} without rolling friction");
}

/// A sphere spinning about the vertical on top of another, which rests on
/// the floor: the pair's rolling friction μ_r m g R/2 (lever arms R and R)
/// slows the top one at 1.25 μ_r g / R, and the floor's, twice as strong a
/// cap under twice the weight, holds the bottom one.
#[test]
fn rolling_friction_between_two_spheres_slows_the_top_one() {
    let (mu_r, w0, t) = (0.05, 20.0, 0.008);
    let rest = sphere_mass() * 9.81 / KN;
    let sim = rolling(
        mu_r,
        &format!(
            "(species: \"s\", position: (0.0, 0.0, {z0})),
             (species: \"s\", position: (0.0, 0.0, {z1}), angular_velocity: (0.0, 0.0, {w0}))",
            z0 = R - 2.0 * rest,
            z1 = 3.0 * R - 3.0 * rest,
        ),
        t,
    );
    let w = sim.particles().angular_velocity[1].z;
    let expect = w0 - 1.25 * mu_r * 9.81 / R * t;
    assert!((w - expect).abs() < 1e-3 * expect, "top ω {w} vs {expect}");
    // Held by the viscous part: it creeps at 16 dt (μ_r m g R/2) / I, 0.02 rad/s.
    let below = sim.particles().angular_velocity[0].z;
    let creep = 16.0 * 2e-6 * 1.25 * mu_r * 9.81 / R;
    assert!(
        below.abs() < 1.1 * creep,
        "bottom ω {below} vs creep {creep}"
    );
}

/// A sphere rolling without slipping on a plane under a rolling torque
/// μ_r m g R decelerates at μ_r g m R² / (I + m R²) = (5/7) μ_r g.
#[test]
fn rolling_friction_slows_a_rolling_sphere_at_five_sevenths_mu_r_g() {
    let (mu_r, v0, t) = (0.05, 0.1, 0.1);
    let w0 = DVec3::new(0.0, v0 / R, 0.0);
    let sim = rolling_on_the_floor(mu_r, DVec3::new(v0, 0.0, 0.0), w0, t);
    let v = sim.particles().velocity[0].x;
    let expect = v0 - 5.0 / 7.0 * mu_r * 9.81 * t;
    assert!((v - expect).abs() < 1e-3 * expect, "v {v} vs {expect}");
    // Still rolling, not sliding: the contact point is at rest.
    let w = sim.particles().angular_velocity[0].y;
    assert!((w * R - v).abs() < 1e-3 * v, "ωR {} vs v {v}", w * R);
    let free = rolling_on_the_floor(0.0, DVec3::new(v0, 0.0, 0.0), w0, t);
    let v = free.particles().velocity[0].x;
    assert!((v - v0).abs() < 1e-6 * v0, "v {v} without rolling friction");
}

#[test]
fn oblique_impact_in_gross_sliding() {
    // Stiff enough that the overlap (3e-6 m) leaves the lever arm R to 0.3 %.
    let (mu, e, vn, vt, kn) = (0.3, 0.9, 1.0, 4.0, 1e6);
    let mut sim = build(&format!(
        "(time_step: Seconds(2e-8), end: Steps(100000), max_overlap: 2e-4, gravity: (0.0, 0.0, 0.0),
          force_law: \"linear\",
          materials: [(name: \"m\", density: {RHO}, law: (kn: {kn}, restitution: {e}, friction: {mu}))],
          species: [(name: \"s\", material: \"m\", shape: Sphere(radius: {R}))],
          walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
          particles: [(species: \"s\", position: (0.0, 0.0, {z}), velocity: ({vt}, 0.0, {mvn}))])",
        z = R * 1.0001,
        mvn = -vn
    ));
    let mut seen = false;
    loop {
        sim.step().unwrap();
        let c = !sim.contacts().walls.is_empty();
        if c {
            seen = true;
        } else if seen {
            break;
        }
    }
    let v = sim.particles().velocity[0];
    let w = sim.particles().angular_velocity[0];
    let dvt = v.x - vt;
    let expect = -mu * (1.0 + e) * vn;
    assert!(
        (dvt - expect).abs() < 0.01 * expect.abs(),
        "Δv_t {dvt} vs {expect}"
    );
    // Friction at the bottom pushes −x: the torque, and the spin, are +y.
    let spin = w.y;
    let expect_spin = 2.5 * mu * (1.0 + e) * vn / R;
    assert!(
        (spin - expect_spin).abs() < 0.01 * expect_spin,
        "spin {spin} vs {expect_spin}"
    );
    assert!((v.z - e * vn).abs() < 0.01 * e * vn, "rebound {}", v.z);
}

/// Many mixed particles colliding with no gravity and no walls: linear and
/// angular momentum are conserved to round-off over 10⁴ steps.
#[test]
fn momentum_and_angular_momentum_are_conserved() {
    let shapes = [
        "Sphere(radius: 0.001)",
        "EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002)",
        "EqualVolume(kind: Triangle, l_over_r: 0.3, diameter: 0.002)",
        "EqualVolume(kind: Tetrahedron, l_over_r: 0.6, diameter: 0.002)",
    ];
    let species: Vec<String> = shapes
        .iter()
        .enumerate()
        .map(|(k, s)| format!("(name: \"s{k}\", material: \"m\", shape: {s})"))
        .collect();
    let mut particles = Vec::new();
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                let x = DVec3::new(i as f64, j as f64, k as f64) * 0.005;
                let v = DVec3::new(rnd(), rnd(), rnd()) * 1.0 - x.normalize_or_zero() * 1.0;
                let w = DVec3::new(rnd(), rnd(), rnd()) * 200.0;
                particles.push(format!(
                    "(species: \"s{}\", position: ({}, {}, {}), velocity: ({}, {}, {}), angular_velocity: ({}, {}, {}), orientation: ({}, {}, {}, {}))",
                    (i + j + k) % 4, x.x, x.y, x.z, v.x, v.y, v.z, w.x, w.y, w.z, 1.0, rnd(), rnd(), rnd()
                ));
            }
        }
    }
    let mut sim = build(&format!(
        "(time_step: Critical(0.3), end: Steps(10000), max_overlap: 5e-5, gravity: (0.0, 0.0, 0.0), on_overlap: Warn,
          force_law: \"linear\",
          materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: 0.6, friction: 0.4))],
          species: [{}], particles: [{}])",
        species.join(","),
        particles.join(",")
    ));
    let (p0, l0) = (sim.momentum(), sim.angular_momentum());
    let b = sim.particles();
    let scale_p: f64 = (0..b.len())
        .map(|i| sim.species()[b.species[i] as usize].mass * b.velocity[i].length())
        .sum();
    let scale_l: f64 = (0..b.len())
        .map(|i| {
            sim.species()[b.species[i] as usize].mass
                * b.position[i].length()
                * b.velocity[i].length()
                + b.angular_momentum[i].length()
        })
        .sum();
    let mut contacts = 0;
    for _ in 0..10_000 {
        sim.step().unwrap();
        contacts += sim.contacts().pairs.len();
    }
    assert!(
        contacts > 1000,
        "too few collisions ({contacts}) to test anything"
    );
    let (p1, l1) = (sim.momentum(), sim.angular_momentum());
    assert!(
        (p1 - p0).length() < 1e-12 * scale_p,
        "momentum drift {}",
        (p1 - p0).length() / scale_p
    );
    assert!(
        (l1 - l0).length() < 1e-12 * scale_l,
        "angular momentum drift {}",
        (l1 - l0).length() / scale_l
    );
}

/// A free asymmetric body spinning fast keeps |L| exactly and its energy
/// within a bounded error over 10⁶ steps.
#[test]
fn free_asymmetric_spin_is_bounded_over_a_million_steps() {
    let inertia = DVec3::new(1.0, 2.0, 3.5) * 1e-10;
    // Close to the unstable intermediate axis: the hardest case.
    let l_world = DVec3::new(0.05, 1.0, 0.02) * 1e-7;
    let energy = |q: DQuat| {
        let l = q.inverse() * l_world;
        0.5 * (l * l / inertia).element_sum()
    };
    let omega = (l_world.length() / inertia.x).max(1.0);
    let dt = 0.01 / omega;
    let mut q = DQuat::from_axis_angle(DVec3::new(0.3, 0.2, 0.9).normalize(), 0.4);
    let e0 = energy(q);
    let mut worst: f64 = 0.0;
    for _ in 0..1_000_000 {
        q = free_rotation(q, l_world, inertia, dt);
        worst = worst.max(((energy(q) - e0) / e0).abs());
    }
    assert!(worst < 1e-3, "energy error {worst}");
    assert!((q.length() - 1.0).abs() < 1e-12);
}

/// A free symmetric top (a rod's moments) against an independent
/// integration of dq/dt = ½ ω q, ω = R I⁻¹ Rᵀ L, by RK4 with a step 100×
/// smaller: the orientations agree to 1e-9 after many turns, and the energy
/// is kept to round-off.
#[test]
fn free_symmetric_top_is_exact() {
    let inertia = DVec3::new(2.0, 2.0, 0.5) * 1e-10;
    let l_world = DVec3::new(0.3, -0.4, 1.0) * 1e-8;
    let q0 = DQuat::from_axis_angle(DVec3::new(0.1, 0.9, 0.3).normalize(), 1.2);
    let omega_of = |q: DQuat| q * ((q.inverse() * l_world) / inertia);
    let rate = |q: DQuat| {
        let w = omega_of(q);
        DQuat::from_xyzw(w.x, w.y, w.z, 0.0) * q * 0.5
    };
    let turn = 2.0 * std::f64::consts::PI / omega_of(q0).length();
    let (steps, dt) = (2000, 0.01 * turn);
    let mut q = q0;
    for _ in 0..steps {
        q = free_rotation(q, l_world, inertia, dt);
    }
    let h = dt / 100.0;
    let mut r = q0;
    for _ in 0..steps * 100 {
        let k1 = rate(r);
        let k2 = rate(r + k1 * (0.5 * h));
        let k3 = rate(r + k2 * (0.5 * h));
        let k4 = rate(r + k3 * h);
        r = (r + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)).normalize();
    }
    // q and −q are the same rotation.
    let gap = (q - r).length().min((q + r).length());
    assert!(gap < 1e-9, "orientation off by {gap:e} after 20 turns");
    let energy = |q: DQuat| {
        let l = q.inverse() * l_world;
        0.5 * (l * l / inertia).element_sum()
    };
    let drift = ((energy(q) - energy(q0)) / energy(q0)).abs();
    assert!(drift < 1e-12, "energy drift {drift:e}");
}

/// Hertz–Mindlin: an elastic head-on impact keeps its energy and lasts the
/// closed-form Hertz time 2.868 (m*² / (R*² E*² v))^{1/5}; with damping the
/// rebound follows the restitution coefficient to a few per cent (the
/// damping of Tsuji et al. reproduces e only approximately).
#[test]
fn hertz_head_on_impact() {
    let (young, nu, v) = (1e7, 0.3, 0.5);
    let run = |e: f64| {
        let mut sim = build(&format!(
            "(time_step: Seconds(1e-8), end: Steps(1000000), max_overlap: 1e-4, gravity: (0.0, 0.0, 0.0),
              force_law: \"hertz_mindlin\",
              materials: [(name: \"m\", density: {RHO}, law: (young: {young}, poisson: {nu}, restitution: {e}))],
              species: [(name: \"s\", material: \"m\", shape: Sphere(radius: {R}))],
              particles: [
                (species: \"s\", position: (-0.0010001, 0.0, 0.0), velocity: ({v}, 0.0, 0.0)),
                (species: \"s\", position: (0.0010001, 0.0, 0.0), velocity: (-{v}, 0.0, 0.0)),
              ])"
        ));
        let ke = sim.kinetic_energy();
        let (ratio, t) = collide(&mut sim);
        (ratio, t, sim.kinetic_energy() / ke)
    };
    let e_star = young / (2.0 * (1.0 - nu * nu));
    let (m_star, r_star) = (sphere_mass() / 2.0, R / 2.0);
    let closed = 2.868 * (m_star * m_star / (r_star * e_star * e_star * 2.0 * v)).powf(0.2);
    let (ratio, t, kept) = run(1.0);
    assert!((kept - 1.0).abs() < 1e-6, "energy kept {kept}");
    assert!((ratio - 1.0).abs() < 1e-6);
    assert!(
        (t - closed).abs() < 0.01 * closed,
        "duration {t:e} vs {closed:e}"
    );
    let (ratio, _, _) = run(0.7);
    assert!((ratio - 0.7).abs() < 0.05, "restitution {ratio}");
}

/// A trace row is one state: its angular velocity is the one the dynamics
/// derive from that step's angular momentum and orientation (the bodies'
/// `angular_velocity` after the next step's posing), not the step
/// before's. A tumbling rod (asymmetric spin) and a ball whose spin the
/// floor's friction changes every step, traced every step.
#[test]
fn trace_rows_hold_one_state() {
    use common::Shared;
    let mut sim = build(
        "(time_step: Critical(0.2), end: Steps(400), max_overlap: 5e-5, force_law: \"linear\",
          materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5, friction: 0.5))],
          species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001)),
                    (name: \"rod\", material: \"m\", shape: Regular(kind: Segment, l: 0.002, radius: 0.0005))],
          particles: [(species: \"ball\", position: (0.0, 0.0, 0.00101), velocity: (0.0, 0.0, -0.3), angular_velocity: (0.0, 300.0, 0.0)),
                      (species: \"rod\", position: (0.01, 0.0, 0.01), angular_velocity: (3.0, 50.0, 7.0))],
          walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
          output: (every: 1, trace: [0, 1]))",
    );
    let out = Shared::default();
    sim.set_trace_output(Box::new(out.clone())).unwrap();
    let mut changed = 0;
    let mut last: Option<(Vec<Vec<f64>>, Vec<DQuat>)> = None;
    for _ in 0..200 {
        let before = posed_spin(&sim);
        sim.step().unwrap();
        let b = sim.particles();
        if let Some((rows, orientations)) = last.take() {
            // This step posed the last step's state: the angular velocity
            // its forces used is what the last rows should hold.
            let posed = posed_spin(&sim);
            for row in &rows {
                let (id, q) = (row[2] as usize, orientations[row[2] as usize]);
                let got = DVec3::new(row[13], row[14], row[15]);
                let want = posed[id];
                assert!(
                    (got - want).length() <= 1e-12 * want.length(),
                    "step {}, particle {id}: traced ω {got}, the dynamics' {want}",
                    row[0]
                );
                let traced = DQuat::from_xyzw(row[7], row[8], row[9], row[6]);
                assert!(
                    traced.dot(q).abs() > 1.0 - 1e-12,
                    "step {}: orientation",
                    row[0]
                );
                changed += usize::from(want != before[id]);
            }
        }
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        let mut rows: Vec<Vec<f64>> = text
            .lines()
            .rev()
            .take(2)
            .map(|r| r.split(',').map(|x| x.parse().unwrap()).collect())
            .collect();
        rows.reverse();
        assert!(rows.iter().all(|r| r[0] as u64 == sim.clock().step));
        last = Some((rows, b.orientation.clone()));
    }
    assert!(
        changed > 100,
        "the angular velocities changed only {changed} times"
    );
}

/// `trace: All` writes a row per particle at each output step, poured
/// ones as they come, each the state's (the text reads back bit for bit).
#[test]
fn a_trace_of_all_follows_every_particle() {
    use common::Shared;
    let mut sim = build(
        "(seed: 2, time_step: Critical(0.2), end: Steps(100000), max_overlap: 5e-5, force_law: \"linear\",
          materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5, friction: 0.5))],
          species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001))],
          particles: [(species: \"ball\", position: (0.0, 0.0, 0.00101))],
          sources: [(region: Box(min: (-0.01, -0.01, 0.01), max: (0.01, 0.01, 0.02)), rate: 20000.0, count: 30,
                     mix: [(\"ball\", 1.0)])],
          walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
          output: (every: 50, trace: All))",
    );
    let out = Shared::default();
    sim.set_trace_output(Box::new(out.clone())).unwrap();
    let mut seen = 0;
    for _ in 0..40 {
        sim.run(Some(50)).unwrap();
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        let rows: Vec<Vec<&str>> = text
            .lines()
            .filter(|r| r.split(',').next() == Some(&sim.clock().step.to_string()))
            .map(|r| r.split(',').collect())
            .collect();
        let p = sim.particles();
        assert_eq!(rows.len(), p.len(), "step {}", sim.clock().step);
        for (k, row) in rows.iter().enumerate() {
            assert_eq!(row[2].parse::<u32>().unwrap(), p.id[k]);
            let x: Vec<f64> = row[3..6].iter().map(|v| v.parse().unwrap()).collect();
            assert_eq!(x, p.position[k].to_array().to_vec(), "particle {}", p.id[k]);
        }
        seen = seen.max(rows.len());
    }
    assert_eq!(seen, 31, "the pour's 30 and the explicit one");
}

/// The angular velocities the last step's forces used.
fn posed_spin(sim: &Simulation) -> Vec<DVec3> {
    sim.world
        .resource::<spherodem::posed::Posed>()
        .angular_velocity
        .clone()
}

/// A traced sphere's orientation turns with its spin, though nothing else
/// in a scene of spheres depends on it: a frictionless ball spinning at
/// 100 rad/s about z for 1000 steps has turned by 100 t rad.
#[test]
fn a_traced_sphere_turns() {
    let mut sim = build(
        "(time_step: Seconds(1e-5), end: Steps(1000), max_overlap: 5e-5, force_law: \"linear\", gravity: (0.0, 0.0, 0.0),
          materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
          species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001))],
          particles: [(species: \"ball\", position: (0.0, 0.0, 0.01), angular_velocity: (0.0, 0.0, 100.0))],
          output: (every: 100, trace: [0]))",
    );
    sim.run(None).unwrap();
    let (axis, angle) = sim.particles().orientation[0].to_axis_angle();
    let t = sim.clock().time;
    assert!(
        (angle - 100.0 * t).abs() < 1e-9,
        "turned {angle} rad in {t} s"
    );
    assert!((axis - DVec3::Z).length() < 1e-9, "about {axis}");
}

/// A ball dropped on a rigid floor with Hertz–Mindlin, e = 1, no gravity:
/// the peak overlap and the contact time are Hertz's for E* = E/(1 − ν²)
/// and m* = m, R* = R (δ = (15 m v² / (16 E* √R))^(2/5),
/// t_c = 2.8683 (m² / (E*² R v))^(1/5)), at `Critical(0.1)` (38 steps a
/// contact; at `Critical(0.2)`, 19 steps, the sampled peak is 1.9e-3 short:
/// tests/impact_benchmarks.rs). A floor of the grain's own material is half
/// as stiff: its contact lasts 2^(2/5) longer.
#[test]
fn hertz_ball_on_a_rigid_floor_matches_the_closed_form() {
    let (r, v, young, nu, density) = (0.001, 0.5, 1e8, 0.3, 2500.0);
    let drop = |walls: &str| {
        let mut sim = build(&format!(
            "(time_step: Critical(0.1), end: Steps(1000000), max_overlap: 5e-5, force_law: \"hertz_mindlin\",
              gravity: (0.0, 0.0, 0.0),
              materials: [(name: \"m\", density: {density}, law: (young: {young}, poisson: {nu}, restitution: 1.0, friction: 0.0))],
              species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: {r}))],
              particles: [(species: \"ball\", position: (0.0, 0.0, {}), velocity: (0.0, 0.0, {}))],
              walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))], {walls})",
            r * 1.0001,
            -v
        ));
        let (mut peak, mut steps, mut touched) = (0.0f64, 0u64, false);
        loop {
            sim.step().unwrap();
            let overlap = r - sim.particles().position[0].z;
            if overlap > 0.0 {
                touched = true;
                steps += 1;
                peak = peak.max(overlap);
            } else if touched {
                return (peak, steps as f64 * sim.clock().dt, sim.clock().dt);
            }
        }
    };
    let m = density * 4.0 / 3.0 * PI * r.powi(3);
    let e_star = young / (1.0 - nu * nu);
    let peak = (15.0 * m * v * v / (16.0 * e_star * r.sqrt())).powf(0.4);
    let time = 2.8683 * (m * m / (e_star * e_star * r * v)).powf(0.2);
    let (got_peak, got_time, dt) = drop("rigid_walls: Some((friction: 0.0, restitution: 1.0))");
    assert!(
        (got_peak / peak - 1.0).abs() < 1e-3,
        "peak overlap {got_peak:e} m, Hertz's {peak:e}"
    );
    // The contact is counted in whole steps.
    assert!(
        (got_time / time - 1.0).abs() < 1e-3 + dt / time,
        "contact time {got_time:e} s, Hertz's {time:e}"
    );
    let (_, soft_time, _) = drop("");
    assert!(
        (soft_time / got_time / 2f64.powf(0.4) - 1.0).abs() < 0.05,
        "a floor of the grain's material: {soft_time:e} s against rigid {got_time:e} s"
    );
}

/// A small ball dropped on a fixed big one bounces as off a rigid obstacle
/// of the big one's material: exactly as off a floor of that material (the
/// same law, stiffness and effective mass, the small ball's), at the
/// rebound e v; and the fixed ball does not move, to the bit.
#[test]
fn a_ball_bounces_off_a_fixed_ball_as_off_a_floor() {
    let (r, big, v, e) = (0.0005, 0.005, 0.3, 0.5);
    let run = |obstacle: &str, walls: &str| {
        let mut sim = build(&format!(
            "(time_step: Critical(0.1), end: Steps(1000000), max_overlap: 5e-5, force_law: \"linear\",
              gravity: (0.0, 0.0, 0.0),
              materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: {e}, friction: 0.3))],
              species: [(name: \"small\", material: \"m\", shape: Sphere(radius: {r})),
                        (name: \"big\", material: \"m\", shape: Sphere(radius: {big}))],
              particles: [(species: \"small\", position: (0.0, 0.0, {}), velocity: (0.0, 0.0, {})), {obstacle}],
              walls: [{walls}],
              output: (trace: [0]))",
            r * 1.001,
            -v
        ));
        let start = sim.particles().clone();
        let mut touched = false;
        loop {
            sim.step().unwrap();
            let c = sim.contacts();
            let touching = !c.pairs.is_empty() || !c.walls.is_empty();
            touched |= touching;
            if touched && !touching {
                return (sim.particles().velocity[0], start, sim.particles().clone());
            }
        }
    };
    let (off_ball, before, after) = run(
        "(species: \"big\", position: (0.0, 0.0, -0.005), fixed: true)",
        "",
    );
    let (off_floor, _, _) = run("", "Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))");
    assert_eq!(after.position[1], before.position[1]);
    assert_eq!(after.orientation[1], before.orientation[1]);
    assert_eq!(after.velocity[1], DVec3::ZERO);
    assert!(
        (off_ball - off_floor).length() <= 1e-9 * v,
        "off the fixed ball {off_ball}, off the floor {off_floor}"
    );
    assert!(
        (off_ball.z / (e * v) - 1.0).abs() < 0.02,
        "rebound {}",
        off_ball.z
    );
}
