//! A hopper's discharge: runs a scene and prints, every INTERVAL seconds of
//! simulated time, how many particles are in it, how many are below HEIGHT
//! (the outlet), and the flow through it over the interval.
//!
//! `cargo run --release --example discharge -- scenes/hopper_discharge.ron 0.03 0.05`

use std::path::Path;

use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 {
        eprintln!("usage: discharge SCENE.ron HEIGHT INTERVAL");
        std::process::exit(2);
    }
    let number = |s: &str| -> f64 {
        s.parse().unwrap_or_else(|_| {
            eprintln!("{s}: not a number");
            std::process::exit(2)
        })
    };
    let (height, interval) = (number(&args[1]), number(&args[2]));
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
    println!("time_s,particles,below,flow_per_s");
    let mut before = 0;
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
            let b = sim.particles();
            let below = b.position.iter().filter(|p| p.z < height).count();
            let flow = (below - before.min(below)) as f64 / interval;
            println!("{t:.3},{},{below},{flow:.0}", b.len());
            before = below;
            next += interval;
        }
        if done {
            break;
        }
    }
}
