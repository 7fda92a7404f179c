//! Where a step's time goes: runs a scene's systems one by one and prints
//! µs per particle-step for each.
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
use bevy_ecs::schedule::{ScheduleLabel, SingleThreadedExecutor};
use bevy_ecs::system::ScheduleSystem;
use spherodem::checkpoint::resume;
use spherodem::contact::hertz_mindlin::HertzMindlin;
use spherodem::contact::linear::Linear;
use spherodem::scene::SceneFile;
use spherodem::sim::{SimulationBuilder, keep_workers};
use spherodem::systems::{broad_phase, forces, insert, integrate, narrow_phase};

fn alone<M>(system: impl IntoScheduleConfigs<ScheduleSystem, M>) -> Schedule {
    let mut s = Schedule::new(Alone);
    let _ = s.set_executor(SingleThreadedExecutor::new());
    s.add_systems(system);
    s
}

#[derive(ScheduleLabel, Debug, Clone, PartialEq, Eq, Hash)]
struct Alone;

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
    let (file, mut sim) = if path.extension().is_some_and(|e| e == "ckpt") {
        resume(&builder, path, None).unwrap_or_else(|e| panic!("{e}"))
    } else {
        let file = SceneFile::load(path).unwrap_or_else(|e| panic!("{e}"));
        let sim = builder.build(&file).unwrap_or_else(|e| panic!("{e}"));
        (file, sim)
    };
    let forces = match file.scene.force_law.as_str() {
        "linear" => alone(forces::forces::<Linear>),
        "hertz_mindlin" => alone(forces::forces::<HertzMindlin>),
        other => panic!("force law `{other}` is not built in"),
    };
    let mut systems = vec![
        ("insert", alone(insert::pour)),
        ("pose", alone(broad_phase::pose)),
        ("broad phase", alone(broad_phase::broad_phase)),
        ("narrow phase", alone(narrow_phase::narrow_phase)),
        ("walls", alone(narrow_phase::wall_contacts)),
        ("monitor", alone(narrow_phase::monitor)),
        ("forces", forces),
        ("translate", alone(integrate::translate)),
        ("rotate", alone(integrate::rotate)),
    ];
    if sim
        .world
        .contains_resource::<spherodem::resources::WallMotion>()
    {
        systems.insert(3, ("move walls", alone(narrow_phase::move_walls)));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    pool.install(|| {
        sim.run(Some(warmup)).unwrap_or_else(|f| panic!("{f}"));
        let mut seconds = vec![0.0; systems.len()];
        let mut particle_steps = 0.0;
        for _ in 0..steps {
            particle_steps += sim.particle_count() as f64;
            keep_workers(|| {
                for (k, (_, s)) in systems.iter_mut().enumerate() {
                    let start = Instant::now();
                    s.run(&mut sim.world);
                    seconds[k] += start.elapsed().as_secs_f64();
                }
            });
        }
        let mut total = 0.0;
        for ((name, _), s) in systems.iter().zip(&seconds) {
            let us = s * 1e6 / particle_steps;
            total += us;
            println!("{name:13} {us:.4}");
        }
        println!("{:13} {total:.4} us per particle-step", "total");
    });
}
