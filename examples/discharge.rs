//! A hopper's discharge: runs a scene and prints, every INTERVAL seconds of
//! simulated time, how many particles are in it, how many have left
//! through its sinks, and the flow into them over the interval (particles
//! and kg per second).
//!
//! `cargo run --release --example discharge -- scenes/hopper_discharge.ron 0.05`

use std::path::Path;

use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 2 {
        eprintln!("usage: discharge SCENE.ron INTERVAL");
        std::process::exit(2);
    }
    let number = |s: &str| -> f64 {
        s.parse().unwrap_or_else(|_| {
            eprintln!("{s}: not a number");
            std::process::exit(2)
        })
    };
    let interval = number(&args[1]);
    let file = SceneFile::load(Path::new(&args[0])).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let mut sim = SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2)
        });
    println!("time_s,particles,left,flow_per_s,flow_kg_per_s");
    let mut before = (0, 0.0);
    let mut next = interval;
    loop {
        let steps = 1000.min(sim.end_step() - sim.clock().step);
        sim.run(Some(steps)).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(1)
        });
        let done = sim.clock().step >= sim.end_step();
        let t = sim.clock().time;
        if t >= next || done {
            let left = sim.sinks().iter().fold((0, 0.0), |(n, m), s| {
                (n + s.removed.count, m + s.removed.mass)
            });
            let flow = (left.0 - before.0) as f64 / interval;
            let mass_flow = (left.1 - before.1) / interval;
            println!(
                "{t:.3},{},{},{flow:.0},{mass_flow:.3e}",
                sim.particle_count(),
                left.0
            );
            before = left;
            next += interval;
        }
        if done {
            break;
        }
    }
}
