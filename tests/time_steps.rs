//! The time steps a scene gets, against their closed forms, and the overlap
//! limit of scenes without `max_overlap`:
//! - Hertz–Mindlin's Rayleigh step, T_R = π r √(ρ/G) / (0.1631 ν + 0.8766);
//! - its contact step at the scene's impact speed v: 2/ω at the tangent
//!   stiffness of Hertz's peak overlap δ = (15 m* v² / (16 E* √R*))^(2/5),
//!   with the rotating effective mass;
//! - the impact speed √(v₀² + 2 g H) of a pour;
//! - `Critical(f)` never depends on `max_overlap`;
//! - a scene of spheres may leave `max_overlap` out, one with another shape
//!   may not.

use std::f64::consts::PI;
use std::path::Path;
use std::process::Command;

use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

const HERTZ: &str = "(young: 1e8, poisson: 0.3, restitution: 1.0, friction: 0.0)";

fn build(text: &str) -> Result<Simulation, String> {
    let file = SceneFile::parse(Path::new("steps.ron"), text).map_err(|e| e.to_string())?;
    SimulationBuilder::default()
        .build(&file)
        .map_err(|e| e.to_string())
}

/// One ball of radius 1 mm at `speed` towards a rigid floor, no gravity.
fn ball(xi_m: &str, speed: f64) -> String {
    format!(
        "(time_step: Critical(0.2), end: Steps(10), {xi_m} force_law: \"hertz_mindlin\", gravity: (0.0, 0.0, 0.0),
          materials: [(name: \"m\", density: 2500.0, law: {HERTZ})],
          species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001))],
          particles: [(species: \"ball\", position: (0.0, 0.0, 0.002), velocity: (0.0, 0.0, {}))],
          walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
          rigid_walls: Some((friction: 0.0, restitution: 1.0)))",
        -speed
    )
}

fn close(got: f64, want: f64, what: &str) {
    assert!(
        (got / want - 1.0).abs() < 1e-12,
        "{what}: {got:e}, the closed form {want:e}"
    );
}

#[test]
fn hertz_steps_are_rayleighs_and_the_impacts() {
    let (r, rho, young, nu, v): (f64, f64, f64, f64, f64) = (0.001, 2500.0, 1e8, 0.3, 0.5);
    let sim = build(&ball("max_overlap: 5e-5,", v)).unwrap();
    let t = sim.time_steps();
    let shear = young / (2.0 * (1.0 + nu));
    let rayleigh = PI * r * (rho / shear).sqrt() / (0.1631 * nu + 0.8766);
    let (name, body) = t.body.unwrap();
    assert_eq!(name, "Rayleigh");
    close(body, rayleigh, "Rayleigh step");
    close(t.impact_speed, v, "impact speed");
    // Against the rigid floor: E* = E / (1 − ν²), m* = m, R* = r; a
    // sphere's rotating mass adds r²/I = 2.5/m to 1/m.
    let m = rho * 4.0 / 3.0 * PI * r.powi(3);
    let e_star = young / (1.0 - nu * nu);
    let peak = (15.0 * m * v * v / (16.0 * e_star * r.sqrt())).powf(0.4);
    let stiffness = 2.0 * e_star * (r * peak).sqrt();
    let contact = 2.0 / (stiffness * 3.5 / m).sqrt();
    close(t.contact, contact, "contact step");
    close(t.critical(), contact.min(rayleigh), "critical step");
    assert_eq!(sim.clock().dt, 0.2 * t.critical());
}

#[test]
fn critical_steps_do_not_depend_on_max_overlap() {
    let dt = |xi_m: &str| build(&ball(xi_m, 0.5)).unwrap().clock().dt;
    let reference = dt("max_overlap: 5e-5,");
    for xi_m in ["max_overlap: 1e-6,", "max_overlap: 2e-4,", ""] {
        assert_eq!(dt(xi_m).to_bits(), reference.to_bits(), "{xi_m}");
    }
}

/// A ball at rest in no gravity meets nothing: the contact step is
/// unbounded and Rayleigh's is the critical one.
#[test]
fn a_still_scene_takes_rayleighs_step() {
    let t = build(&ball("", 0.0)).unwrap().time_steps();
    assert_eq!(t.contact, f64::INFINITY);
    assert_eq!(t.critical(), t.body.unwrap().1);
}

/// Grains poured at 0.3 m/s from a region whose top is 40 mm above the
/// floor reach √(0.3² + 2 g 0.04).
#[test]
fn a_pours_impact_speed_adds_the_fall() {
    let sim = build(
        "(time_step: Critical(0.2), end: Steps(10), force_law: \"linear\",
          materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
          species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001))],
          sources: [(region: Cylinder(centre: (0.0, 0.0), radius: 0.008, bottom: 0.03, top: 0.04),
                     rate: 100.0, count: 10, mix: [(\"ball\", 1.0)], velocity: (0.0, 0.0, -0.3))],
          walls: [Cylinder(centre: (0.0, 0.0), radius: 0.01, floor: Some(0.0))])",
    )
    .unwrap();
    let t = sim.time_steps();
    close(
        t.impact_speed,
        (0.09f64 + 2.0 * 9.81 * 0.04).sqrt(),
        "impact speed",
    );
    // The linear law has no body step; its contact step is the critical one.
    assert_eq!(t.body, None);
    assert_eq!(t.critical(), t.contact);
}

/// Spheres of radii 1 and 2 mm without `max_overlap`: the run stops only
/// past r_a + r_b − √(r_a² + r_b²) of the smallest pair (2 − √2 mm), and a
/// rod needs `max_overlap`.
#[test]
fn spheres_may_leave_max_overlap_out() {
    let scene = |shape: &str| {
        format!(
            "(time_step: Critical(0.2), end: Time(0.1), force_law: \"linear\",
              materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
              species: [(name: \"small\", material: \"m\", shape: Sphere(radius: 0.001)),
                        (name: \"big\", material: \"m\", shape: {shape})],
              particles: [(species: \"small\", position: (0.0, 0.0, 0.0011)),
                          (species: \"big\", position: (0.0, 0.0, 0.0045))],
              walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))])"
        )
    };
    let mut sim = build(&scene("Sphere(radius: 0.002)")).unwrap();
    let limit = sim.overlap_limit();
    assert!(!limit.given);
    close(limit.depth, 0.002 - 2f64.sqrt() * 0.001, "limit");
    sim.run(None).unwrap();
    let c = sim.contacts();
    assert!(
        c.walls.len() == 1 && c.pairs.len() == 1,
        "the big ball rests on the small one, the small one on the floor"
    );
    let e = build(&scene(
        "EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.004)",
    ))
    .err()
    .unwrap();
    assert!(
        e.contains("max_overlap") && e.contains("`big` is not a sphere"),
        "{e}"
    );
}

/// `check` prints the steps and the overlap limit.
#[test]
fn check_prints_the_time_steps() {
    let dir = std::env::temp_dir().join(format!("spherodem-steps-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ball.ron");
    std::fs::write(&path, ball("", 0.5)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .arg("check")
        .arg(&path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("time steps: contact") && text.contains("at the impact speed 0.500 m/s"),
        "{text}"
    );
    assert!(text.contains("Rayleigh"), "{text}");
    assert!(text.contains("overlaps: no max_overlap"), "{text}");
}

/// A wall is named as the scene has it: a ball overlapping the floor of a
/// box (the scene's second wall, made of six planes) names `walls[1]` and
/// the part, not the engine's own count of planes.
#[test]
fn walls_are_named_by_their_place_in_the_scene() {
    let e = build(
        "(time_step: Critical(0.2), end: Steps(10), force_law: \"linear\",
          materials: [(name: \"m\", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
          species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001))],
          particles: [(species: \"ball\", position: (0.0, 0.0, 0.0002))],
          walls: [Plane(point: (0.0, 0.0, -1.0), normal: (0.0, 0.0, 1.0)),
                  Box(min: (-0.01, -0.01, 0.0), max: (0.01, 0.01, 0.02))])",
    )
    .err()
    .unwrap();
    assert!(
        e.contains("overlaps walls[1] (part ") && e.contains(" of 6)"),
        "{e}"
    );
}
