//! The wet-grain law (`"capillary"`): a liquid bridge that acts across a
//! gap and ruptures at its critical distance, against Willett et al.'s
//! closed form F(S) = 2π R γ cos θ / (1 + 1.05 Ŝ + 2.5 Ŝ²), Ŝ = S √(R/V),
//! and Lian et al.'s S_c = (1 + θ/2) V^(1/3):
//! - a ball pulled away from a fixed one loses exactly the bridge's work
//!   ∫₀^S_c F dS of kinetic energy, every written force is F at its gap, and
//!   past S_c it flies free;
//! - a ball approaching from afar feels nothing before it touches;
//! - a run resumed from a checkpoint taken while bridges hold ends in the
//!   bits of the uninterrupted run.

mod common;
use common::Shared;

use std::f64::consts::PI;
use std::path::Path;

use glam::DVec3;
use spherodem::checkpoint::resume;
use spherodem::contact::capillary::Capillary;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};
use spherodem::systems::record::record_contacts;

const R: f64 = 0.001;
const GAMMA: f64 = 0.072;
const THETA: f64 = 0.2;
const VOLUME: f64 = 1e-11;

fn wet(particles: &str, extra: &str) -> String {
    format!(
        "(time_step: Seconds(1e-7), end: Steps(100000000), force_law: \"capillary\", gravity: (0.0, 0.0, 0.0),
          materials: [(name: \"wet glass\", density: 2500.0,
                       law: (kn: 5000.0, restitution: 1.0, surface_tension: {GAMMA}, contact_angle: {THETA}, bridge_volume: {VOLUME}))],
          species: [(name: \"ball\", material: \"wet glass\", shape: Sphere(radius: {R}))],
          particles: [{particles}], {extra})"
    )
}

fn build(text: &str) -> Simulation {
    let file = SceneFile::parse(Path::new("wet.ron"), text).unwrap();
    SimulationBuilder::default().build(&file).unwrap()
}

/// Willett's force at gap `s` for two balls of radius R (R* = R/2, so
/// Willett's R is the balls').
fn willett(s: f64) -> f64 {
    let hat = s * (R / VOLUME).sqrt();
    2.0 * PI * R * GAMMA * THETA.cos() / (1.0 + 1.05 * hat + 2.5 * hat * hat)
}

fn rupture() -> f64 {
    (1.0 + 0.5 * THETA) * VOLUME.cbrt()
}

#[test]
fn a_ball_pulled_away_loses_the_bridges_work() {
    let v = 0.1;
    let mut sim = build(&wet(
        &format!(
            "(species: \"ball\", position: (0.0, 0.0, 0.0), fixed: true),
             (species: \"ball\", position: ({}, 0.0, 0.0), velocity: ({v}, 0.0, 0.0))",
            2.0 * R - 1e-12
        ),
        "",
    ));
    let out = Shared::default();
    record_contacts(&mut sim, 1, Box::new(out.clone()));
    let mass = sim.species()[0].mass;
    let s_c = rupture();
    let mut rows = 0;
    let mut last_gap = 0.0;
    loop {
        sim.step().unwrap();
        let gap = sim.particles().position[1].x - 2.0 * R;
        if gap > 2.0 * s_c {
            break;
        }
        let text = String::from_utf8(std::mem::take(&mut *out.0.lock().unwrap())).unwrap();
        for line in text.lines().filter(|l| l.contains(",pair,")) {
            let c: Vec<f64> = line
                .split(',')
                .skip(5)
                .map(|x| x.parse().unwrap())
                .collect();
            // The row's gap is the step's start, its force the bridge's there.
            let (overlap, f_n) = (c[6], c[7]);
            if overlap < 0.0 {
                let want = -willett(-overlap);
                assert!(
                    (f_n / want - 1.0).abs() < 1e-12,
                    "at a gap of {:e} m: {f_n:e} N, Willett's {want:e} N",
                    -overlap
                );
                assert!(-overlap <= s_c);
                rows += 1;
                last_gap = -overlap;
            }
        }
    }
    assert!(rows > 1000, "{rows} steps across the gap");
    assert!(
        last_gap > s_c - v * 2e-7,
        "the bridge held to {last_gap:e} m, S_c is {s_c:e} m"
    );
    // Simpson's rule over [0, S_c] in 20 000 intervals.
    let n = 20_000;
    let h = s_c / n as f64;
    let work = (0..=n)
        .map(|k| {
            let w = if k == 0 || k == n {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            w * willett(k as f64 * h)
        })
        .sum::<f64>()
        * h
        / 3.0;
    let after = sim.particles().velocity[1];
    let lost = 0.5 * mass * (v * v - after.length_squared());
    assert!(
        (lost / work - 1.0).abs() < 2e-3,
        "kinetic energy lost {lost:e} J, the bridge's work {work:e} J"
    );
    assert_eq!(after.y, 0.0);
    assert!(sim.contacts().pairs.is_empty(), "ruptured");
}

#[test]
fn a_ball_from_afar_feels_nothing_before_it_touches() {
    let v = 0.1;
    let start = 2.0 * R + 0.5 * rupture();
    let mut sim = build(&wet(
        &format!(
            "(species: \"ball\", position: (0.0, 0.0, 0.0), fixed: true),
             (species: \"ball\", position: ({start}, 0.0, 0.0), velocity: ({}, 0.0, 0.0))",
            -v
        ),
        "",
    ));
    let mut in_range = 0;
    loop {
        sim.step().unwrap();
        let p = sim.particles();
        if p.position[1].x <= 2.0 * R {
            break;
        }
        assert_eq!(p.velocity[1].x, -v, "pulled before touching");
        in_range += !sim.contacts().pairs.is_empty() as u32;
    }
    assert!(in_range > 100, "the pair was seen across the gap");
}

#[test]
fn a_resumed_wet_run_ends_in_the_uninterrupted_runs_bits() {
    let text = wet(
        "",
        "sources: [(region: Box(min: (-0.004, -0.004, 0.001), max: (0.004, 0.004, 0.009)),
                    rate: 1e6, count: 40, mix: [(\"ball\", 1.0)], velocity: (0.0, 0.0, -0.5))],
          walls: [Box(min: (-0.005, -0.005, 0.0), max: (0.005, 0.005, 0.02))],
          gravity: (0.0, 0.0, -9.81)",
    );
    let text = text
        .replace("gravity: (0.0, 0.0, 0.0),", "")
        .replace("Seconds(1e-7)", "Critical(0.2)");
    let dir = std::env::temp_dir().join(format!("spherodem-wet-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("wet.ron");
    std::fs::write(&scene, &text).unwrap();
    let file = SceneFile::load(&scene).unwrap();
    let mut whole = SimulationBuilder::default().build(&file).unwrap();
    whole.run(Some(60_000)).unwrap();
    let mut first = SimulationBuilder::default().build(&file).unwrap();
    first.run(Some(30_000)).unwrap();
    let bridges = first
        .contact_states::<Capillary>()
        .unwrap()
        .pairs
        .iter()
        .filter(|w| w.bridge)
        .count();
    assert!(bridges > 5, "{bridges} bridges at the checkpoint");
    let gaps = first
        .contacts()
        .pairs
        .iter()
        .filter(|c| c.overlap < 0.0)
        .count();
    assert!(gaps > 0, "no bridge across a gap at the checkpoint");
    let ckpt = dir.join("wet.ckpt");
    first.write_checkpoint(&ckpt).unwrap();
    let (_, mut second) = resume(&SimulationBuilder::default(), &ckpt, None).unwrap();
    second.run(Some(30_000)).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let (a, b) = (whole.particles(), second.particles());
    let bits = |v: &[DVec3]| {
        v.iter()
            .flat_map(|x| x.to_array())
            .map(f64::to_bits)
            .collect::<Vec<_>>()
    };
    assert_eq!(a.id, b.id);
    assert_eq!(bits(&a.position), bits(&b.position));
    assert_eq!(bits(&a.velocity), bits(&b.velocity));
    assert_eq!(bits(&a.angular_momentum), bits(&b.angular_momentum));
}

/// The broad phases reach across the range: a wet pour of balls and rods
/// (whose covering spheres are rebuilt for their grown shapes) runs to the
/// same bits with the grid, the regular triangulation and all pairs, so
/// each found the same pairs at every step, gaps included.
#[test]
fn every_broad_phase_finds_the_pairs_across_the_gap() {
    let run = |broad: &str| {
        let text = format!(
            "(time_step: Critical(0.2), end: Steps(15000), max_overlap: 5e-5, force_law: \"capillary\", seed: 3,
              materials: [(name: \"wet glass\", density: 2500.0,
                           law: (kn: 5000.0, restitution: 0.5, friction: 0.4, surface_tension: {GAMMA}, bridge_volume: {VOLUME}))],
              species: [(name: \"ball\", material: \"wet glass\", shape: Sphere(radius: {R})),
                        (name: \"rod\", material: \"wet glass\", shape: Regular(kind: Segment, l: 0.0015, radius: 0.0007))],
              sources: [(region: Box(min: (-0.004, -0.004, 0.002), max: (0.004, 0.004, 0.008)),
                         rate: 1e6, count: 40, mix: [(\"ball\", 0.5), (\"rod\", 1.0)], velocity: (0.0, 0.0, -0.5))],
              walls: [Box(min: (-0.005, -0.005, 0.0), max: (0.005, 0.005, 0.02))],
              broad_phase: {broad})"
        );
        let mut sim = build(&text);
        let mut gaps = 0;
        while sim.clock().step < sim.end_step() {
            sim.step().unwrap();
            gaps += sim
                .contacts()
                .pairs
                .iter()
                .filter(|c| c.overlap < 0.0)
                .count();
        }
        let p = sim.particles();
        let bits: Vec<u64> = p
            .position
            .iter()
            .chain(&p.velocity)
            .flat_map(|x| x.to_array())
            .map(f64::to_bits)
            .collect();
        (bits, gaps)
    };
    let (grid, gaps) = run("Grid()");
    assert!(gaps > 1000, "{gaps} pair-steps across a gap");
    assert!(
        grid == run("Triangulation()").0,
        "the triangulation differs"
    );
    assert!(grid == run("AllPairs").0, "all pairs differ");
}
