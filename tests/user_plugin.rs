//! The user's plugin of `examples/fluid_drag` (a linear drag and its own
//! output, public API only), run end to end: a grain falling from rest in
//! the fluid reaches the closed form v(t) = (m g / c)(1 − e^(−c t / m)).

#[path = "../examples/fluid_drag/drag.rs"]
mod drag;

use std::path::Path;

use drag::{DragPlugin, SpeedLog};
use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

fn fall(c: f64, end: f64) -> (f64, Vec<drag::SpeedRow>, f64, u64) {
    let scene = format!(
        r#"(time_step: Seconds(2e-5), end: Time({end}), max_overlap: 5e-5, force_law: "linear",
            gravity: (0.0, 0.0, -9.81),
            materials: [(name: "glass", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
            species: [(name: "grain", material: "glass", shape: Sphere(radius: 0.001))],
            particles: [(species: "grain", position: (0.0, 0.0, 0.0))])"#
    );
    let log = SpeedLog::default();
    let builder = SimulationBuilder::default().add_plugin(DragPlugin {
        c,
        log: log.clone(),
    });
    let file = SceneFile::parse(Path::new("drag.ron"), &scene).unwrap();
    let mut sim = builder.build(&file).unwrap();
    sim.run(None).unwrap();
    let v = sim.particles().velocity[0];
    assert!(
        v.x == 0.0 && v.y == 0.0,
        "the drag keeps the fall vertical: {v}"
    );
    let rows = log.0.lock().unwrap().clone();
    (sim.species()[0].mass, rows, -v.z, sim.clock().step)
}

/// The speed after 5 relaxation times m/c is the closed form's within
/// 1e-3 (the integrator's first-order error, dt/(2τ) = 1e-4 of it), and the
/// discrete solution of the explicit kick, v_n = v_t (1 − (1 − c dt / m)^n),
/// within 1e-12: the drag acts each step on the step's velocity, once.
#[test]
fn a_grain_in_a_fluid_falls_at_the_terminal_speed() {
    let c = 1e-4;
    let (mass, rows, v, steps) = fall(c, 0.5);
    let (g, dt) = (9.81, 2e-5);
    let terminal = mass * g / c;
    let t = steps as f64 * dt;
    let closed = terminal * (1.0 - (-c * t / mass).exp());
    assert!(
        (v - closed).abs() <= 1e-3 * closed,
        "v = {v}, closed form {closed}, terminal {terminal}"
    );
    let discrete = terminal * (1.0 - (1.0 - c * dt / mass).powi(steps as i32));
    assert!(
        (v - discrete).abs() <= 1e-12 * discrete,
        "v = {v}, discrete solution {discrete}"
    );
    assert!(v > 0.99 * terminal && v < terminal);
    // The plugin's own output: one row a step, the grain's speed.
    assert_eq!(rows.len() as u64, steps);
    assert!(
        rows.windows(2)
            .all(|w| w[1].step == w[0].step + 1 && w[1].speed > w[0].speed)
    );
    let last = rows.last().unwrap();
    assert_eq!((last.id, last.step), (0, steps));
    assert_eq!(last.speed, v);
}

/// Without drag the plugin's absence is the free fall: the same scene with
/// c = 0 falls at g t.
#[test]
fn no_drag_is_a_free_fall() {
    let (_, _, v, steps) = fall(0.0, 0.1);
    let gt = 9.81 * steps as f64 * 2e-5;
    assert!((v - gt).abs() <= 1e-12 * gt, "{v} against {gt}");
}
