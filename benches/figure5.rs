//! The paper's figure 5 and its inset: the wall time of one DEM iteration
//! against the number of particles while the four paper scenes pour, and the
//! triangulation's edges against its covering spheres.
//!
//! Each scene pours with the grid broad phase (the same contacts, faster:
//! `tests/engine_broad_phase.rs` proves the two broad phases find the same
//! set). At every 100 particles poured the run switches to the triangulation
//! broad phase for 400 iterations (built at the switch in one untimed
//! iteration, then kept and repaired), times them on one thread (the
//! paper's average), reads the triangulation's edges, and switches back to a
//! fresh grid. The time index is the time per iteration divided by that of
//! experiment 4 (1000 spherosegments, l/r = 6) at 1000 particles, as in the
//! paper.
//!
//!   cargo bench --bench figure5
//!
//! writes `target/figure5/figure5.csv`, `figure5.png` (time index against
//! particles, with each experiment's least-squares line) and
//! `figure5_edges.png` (edges against covering spheres), and prints each
//! line's slope and R² and the edges per covering sphere.
//! `SPHERODEM_FIG5_ITERATIONS` changes the 400.

#[path = "support/plot.rs"]
mod plot;

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use plot::{Series, chart, linear_fit};
use spherodem::broad::ActiveBroadPhase;
use spherodem::broad::{BroadPhase, Grid};
use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;
use spherodem::triangulation::TriangulationBroadPhase;

/// One measurement: particles (mean over the window), covering spheres,
/// triangulation edges (mean), seconds per iteration.
#[derive(Debug, Clone, Copy)]
struct Point {
    particles: f64,
    spheres: f64,
    edges: f64,
    seconds: f64,
}

fn swap(sim: &mut spherodem::sim::Simulation, to: Box<dyn BroadPhase>) {
    sim.world.resource_mut::<ActiveBroadPhase>().0 = to;
}

/// Pour scene `n` and measure at every 100 particles.
fn experiment(root: &Path, n: u32, iterations: u64) -> Vec<Point> {
    let path = root.join(format!("scenes/paper_exp{n}.ron"));
    let text = std::fs::read_to_string(&path).unwrap();
    let file = SceneFile::parse(&path, &text).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| panic!("{e}"));
    // The scene's own grid skin: 10 % of the smallest covering sphere.
    let skin = 0.1
        * sim
            .species()
            .iter()
            .flat_map(|s| s.covering.iter().map(|c| c.radius))
            .fold(f64::INFINITY, f64::min);
    let total = file.scene.sources.iter().map(|s| s.count).sum::<u64>() as usize;
    let mut points = Vec::new();
    let mut next = 100;
    while next <= total {
        while sim.particle_count() < next {
            sim.step().unwrap_or_else(|e| panic!("exp. {n}: {e}"));
        }
        swap(&mut sim, Box::new(TriangulationBroadPhase::default()));
        // One untimed iteration builds the first triangulation's buffers.
        sim.step().unwrap();
        let (mut particles, mut spheres, mut edges) = (0.0, 0.0, 0.0);
        let start = Instant::now();
        for _ in 0..iterations {
            sim.step().unwrap_or_else(|e| panic!("exp. {n}: {e}"));
            let b = sim.particles();
            particles += b.len() as f64;
            spheres += b
                .species
                .iter()
                .map(|&s| sim.species()[s as usize].covering.len())
                .sum::<usize>() as f64;
            edges += sim.stats().broad.edges as f64;
        }
        let seconds = start.elapsed().as_secs_f64() / iterations as f64;
        let k = iterations as f64;
        let p = Point {
            particles: particles / k,
            spheres: spheres / k,
            edges: edges / k,
            seconds,
        };
        eprintln!(
            "exp. {n}: {:6.1} particles, {:7.1} spheres, {:.2} edges/sphere, {:8.1} us/iteration",
            p.particles,
            p.spheres,
            p.edges / p.spheres,
            p.seconds * 1e6
        );
        points.push(p);
        swap(&mut sim, Box::new(Grid::new(skin)));
        next += 100;
    }
    points
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else to parse.
    let iterations = std::env::var("SPHERODEM_FIG5_ITERATIONS")
        .map(|s| s.parse().expect("SPHERODEM_FIG5_ITERATIONS: a count"))
        .unwrap_or(400);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = root.join("target/figure5");
    std::fs::create_dir_all(&out).unwrap();
    plot::register_font();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let runs: Vec<(u32, Vec<Point>)> = pool.install(|| {
        (1..=4)
            .map(|n| (n, experiment(root, n, iterations)))
            .collect()
    });
    let unit = runs[3]
        .1
        .last()
        .expect("exp. 4 measured at 1000 particles")
        .seconds;
    let mut csv = String::from(
        "experiment,particles,covering_spheres,edges,edges_per_sphere,us_per_iteration,time_index\n",
    );
    let mut series = Vec::new();
    let mut inset = Vec::new();
    println!(
        "| experiment | slope (time index per 1000 particles) | R² | edges per covering sphere (end of pour) |"
    );
    println!("|---|---|---|---|");
    for (n, points) in &runs {
        for p in points {
            writeln!(
                csv,
                "{n},{:.1},{:.1},{:.1},{:.4},{:.3},{:.5}",
                p.particles,
                p.spheres,
                p.edges,
                p.edges / p.spheres,
                p.seconds * 1e6,
                p.seconds / unit
            )
            .unwrap();
        }
        let xy: Vec<(f64, f64)> = points
            .iter()
            .map(|p| (p.particles, p.seconds / unit))
            .collect();
        let fit = linear_fit(&xy);
        let last = points.last().unwrap();
        println!(
            "| {n} | {:.3} | {:.4} | {:.2} |",
            fit.slope * 1000.0,
            fit.r2,
            last.edges / last.spheres
        );
        let ends = [xy[0].0, xy[xy.len() - 1].0];
        series.push(Series {
            name: format!("exp. {n}"),
            points: xy,
            joined: false,
        });
        series.push(Series {
            name: format!(
                "fit: slope {:.3}/1000, R² {:.3}",
                fit.slope * 1000.0,
                fit.r2
            ),
            points: ends
                .iter()
                .map(|&x| (x, fit.intercept + fit.slope * x))
                .collect(),
            joined: true,
        });
        inset.push(Series {
            name: format!("exp. {n}"),
            points: points.iter().map(|p| (p.spheres, p.edges)).collect(),
            joined: false,
        });
    }
    std::fs::write(out.join("figure5.csv"), csv).unwrap();
    chart(
        &out.join("figure5.png"),
        "Time per DEM iteration while pouring (triangulation broad phase)",
        ("particles", "time index (exp. 4 at 1000 particles = 1)"),
        &series,
        true,
        false,
    )
    .unwrap();
    chart(
        &out.join("figure5_edges.png"),
        "Triangulation edges against covering spheres",
        ("covering spheres", "edges"),
        &inset,
        false,
        false,
    )
    .unwrap();
    println!("wrote {}", out.display());
}
