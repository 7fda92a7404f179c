//! Where a step's time goes: runs a scene and prints µs per particle-step
//! for each stage of its schedule, with the systems the schedule holds in
//! it (the engine's and any a plugin added), read from the schedule itself.
//! A probe system at the start of every stage, and one after the last,
//! stamps the time.
//!
//! `cargo run --release --example system_times -- SCENE.ron [WARMUP] [STEPS] [THREADS]`
//! (built-in force laws; defaults 500 and 1000 steps, one thread). A
//! checkpoint (`.ckpt`) in place of the scene starts from its state, as
//! `spherodem resume` does: the paper's pours mid-run. For the sphere bed:
//! `cargo run --release --example bed_scene -- benches/data/settled_8000.txt > bed.ron`
//! first.

use std::path::Path;
use std::time::Instant;

use bevy_ecs::prelude::*;
use bevy_ecs::schedule::SystemSet;
use spherodem::checkpoint::resume;
use spherodem::scene::SceneFile;
use spherodem::sim::{Builtin, SimulationBuilder, Stage, keep_workers};

/// When each stage of the current step started, and when the step ended.
#[derive(Resource, Default)]
struct Stamps([Option<Instant>; 7]);

/// A system's path without its modules: `forces<Linear>` for
/// `spherodem::systems::forces::forces<spherodem::contact::linear::Linear>`.
fn short(name: &str) -> String {
    let last = |path: &str| path.rsplit("::").next().unwrap_or(path).to_string();
    match name.split_once('<') {
        Some((base, generics)) => {
            format!("{}<{}>", last(base), last(generics.trim_end_matches('>')))
        }
        None => last(name),
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or_else(|| {
        eprintln!("usage: system_times SCENE.ron [WARMUP] [STEPS] [THREADS]");
        std::process::exit(2)
    });
    let number =
        |a: Option<String>, default: u64| a.map_or(default, |s| s.parse().expect("a number"));
    let (warmup, steps) = (number(args.next(), 500), number(args.next(), 1000));
    let threads = number(args.next(), 1) as usize;
    let path = Path::new(&path);
    let builder = SimulationBuilder::default();
    let (_, mut sim) = if path.extension().is_some_and(|e| e == "ckpt") {
        resume(&builder, path, None).unwrap_or_else(|e| panic!("{e}"))
    } else {
        let file = SceneFile::load(path).unwrap_or_else(|e| panic!("{e}"));
        let sim = builder.build(&file).unwrap_or_else(|e| panic!("{e}"));
        (file, sim)
    };
    sim.world.init_resource::<Stamps>();
    for (k, stage) in Stage::ALL.into_iter().enumerate() {
        let _ = sim.schedule_mut().add_systems(
            (move |mut t: ResMut<Stamps>| t.0[k] = Some(Instant::now()))
                .in_set(stage)
                .before(Builtin(stage)),
        );
    }
    // Added last to the last stage: after every other system.
    let _ = sim.add_systems(Stage::Record, |mut t: ResMut<Stamps>| {
        t.0[6] = Some(Instant::now())
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    pool.install(|| {
        sim.run(Some(warmup)).unwrap_or_else(|f| panic!("{f}"));
        let mut seconds = [0.0; 6];
        let mut particle_steps = 0.0;
        for _ in 0..steps {
            particle_steps += sim.particle_count() as f64;
            keep_workers(|| sim.step()).unwrap_or_else(|f| panic!("{f}"));
            let t = sim
                .world
                .resource::<Stamps>()
                .0
                .map(|t| t.expect("every probe ran"));
            for (k, s) in seconds.iter_mut().enumerate() {
                *s += (t[k + 1] - t[k]).as_secs_f64();
            }
        }
        let schedule = sim.schedule();
        let graph = schedule.graph();
        let mut total = 0.0;
        for (stage, s) in Stage::ALL.into_iter().zip(seconds) {
            let us = s * 1e6 / particle_steps;
            total += us;
            let members = graph.systems_in_set(stage.intern()).ok();
            // The stage's systems in the order they run, the probes left out.
            let names: Vec<String> = schedule
                .systems()
                .into_iter()
                .flatten()
                .filter(|(key, _)| members.is_some_and(|m| m.contains(key)))
                .map(|(_, s)| short(&s.name().to_string()))
                .filter(|n| !n.starts_with('{'))
                .collect();
            println!("{:13} {us:.4}  {}", format!("{stage:?}"), names.join(", "));
        }
        println!("{:13} {total:.4} us per particle-step", "total");
    });
}
