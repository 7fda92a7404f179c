//! A grain settling in a viscous fluid: the user's plugin of `drag.rs` adds
//! a linear drag F = −c v and logs the fastest grain's speed each step; the
//! speed tends to the terminal m g / c.
//!
//! Run: `cargo run --release --example fluid_drag`

mod drag;

use std::path::Path;

use drag::{DragPlugin, SpeedLog};
use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

const SCENE: &str = r#"(
    time_step: Seconds(2e-5), end: Time(0.5), max_overlap: 5e-5, force_law: "linear",
    gravity: (0.0, 0.0, -9.81),
    materials: [(name: "glass", density: 2500.0, law: (kn: 5000.0, restitution: 0.5))],
    species: [(name: "grain", material: "glass", shape: Sphere(radius: 0.001))],
    particles: [(species: "grain", position: (0.0, 0.0, 0.0))],
)"#;

fn main() {
    let c = 1e-4;
    let log = SpeedLog::default();
    let builder = SimulationBuilder::default().add_plugin(DragPlugin {
        c,
        log: log.clone(),
    });
    let file = SceneFile::parse(Path::new("fluid_drag.ron"), SCENE).expect("the scene parses");
    let mut sim = builder.build(&file).expect("the scene builds");
    sim.run(None).expect("the run ends");
    let mass = sim.species()[0].mass;
    let terminal = mass * 9.81 / c;
    println!("step,time,speed,closed_form");
    for row in log.0.lock().expect("the log").iter().step_by(2500) {
        let closed = terminal * (1.0 - (-c * row.time / mass).exp());
        println!(
            "{},{:.4},{:.6},{:.6}",
            row.step, row.time, row.speed, closed
        );
    }
    println!("terminal speed m g / c = {terminal:.6} m/s");
}
