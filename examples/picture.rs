//! A picture of a bed without a viewer or a GPU: runs a scene to its end
//! and draws every grain in its true shape, seen from the side (along −y,
//! the nearest grains last and lightest), into a PNG.
//!
//! `cargo run --release --example picture -- scenes/quickstart.ron docs/quickstart.png`

use std::path::Path;

use glam::DVec3;
use plotters::prelude::*;
use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

/// Colours of the species, in their order in the scene.
const COLOURS: [(u8, u8, u8); 6] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scene, png] = &args[..] else {
        eprintln!("usage: picture SCENE.ron OUT.png");
        std::process::exit(2)
    };
    let file = SceneFile::load(Path::new(scene)).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let mut sim = SimulationBuilder::default()
        .build(&file)
        .unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2)
        });
    if let Err(f) = sim.run(None) {
        eprintln!("{f}");
        std::process::exit(1)
    }
    // Each grain as the balls of radius r swept along sample points of its
    // skeleton (vertices, edge points and face points): its silhouette.
    let mut grains: Vec<(Vec<DVec3>, f64, usize)> = Vec::new();
    let b = sim.particles();
    for i in 0..b.len() {
        let species = &sim.species()[usize::from(b.species[i])];
        let v: Vec<DVec3> = species
            .shape
            .skeleton()
            .vertices()
            .iter()
            .map(|x| b.position[i] + b.orientation[i] * *x)
            .collect();
        let r = species.shape.radius();
        grains.push((samples(&v, r), r, usize::from(b.species[i])));
    }
    let (lo, hi) = grains
        .iter()
        .flat_map(|(points, r, _)| points.iter().map(move |p| (*p, *r)))
        .fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), (p, r)| (lo.min(p - r), hi.max(p + r)),
        );
    let scale = 700.0 / (hi.x - lo.x).max(hi.z - lo.z);
    let (w, h) = (
        ((hi.x - lo.x) * scale) as u32 + 40,
        ((hi.z - lo.z) * scale) as u32 + 40,
    );
    // Far grains first: a larger y is further from a viewer looking along +y.
    let mean_y = |points: &[DVec3]| points.iter().map(|p| p.y).sum::<f64>() / points.len() as f64;
    grains.sort_by(|a, b| mean_y(&b.0).total_cmp(&mean_y(&a.0)));
    let root = BitMapBackend::new(png, (w, h)).into_drawing_area();
    root.fill(&WHITE).expect("a white canvas");
    let depth = (hi.y - lo.y).max(f64::MIN_POSITIVE);
    let pixel = |p: DVec3| {
        (
            ((p.x - lo.x) * scale) as i32 + 20,
            ((hi.z - p.z) * scale) as i32 + 20,
        )
    };
    for (points, r, s) in &grains {
        let near = 1.0 - (mean_y(points) - lo.y) / depth;
        let (cr, cg, cb) = COLOURS[s % COLOURS.len()];
        let shade = |c: u8| (f64::from(c) * (0.45 + 0.55 * near)) as u8;
        let fill = RGBColor(shade(cr), shade(cg), shade(cb));
        let radius = (r * scale).max(1.0) as u32;
        // The silhouette's outline, then its inside over it.
        for p in points {
            root.draw(&Circle::new(
                pixel(*p),
                radius + 1,
                RGBColor(30, 30, 30).filled(),
            ))
            .expect("an outline drawn");
        }
        for p in points {
            root.draw(&Circle::new(pixel(*p), radius, fill.filled()))
                .expect("a grain drawn");
        }
    }
    root.present().expect("the picture written");
    println!("{png}: {} grains at t = {:.3} s", b.len(), sim.clock().time);
}

/// Points of the simplex with vertices `v`, no more than about r/2 apart:
/// the vertices, points along each edge and, for triangles and tetrahedra,
/// points inside each face.
fn samples(v: &[DVec3], r: f64) -> Vec<DVec3> {
    let mut out = v.to_vec();
    let steps = |a: DVec3, b: DVec3| ((a - b).length() / (0.5 * r)).ceil().max(1.0) as usize;
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            let n = steps(v[i], v[j]);
            out.extend((1..n).map(|k| v[i].lerp(v[j], k as f64 / n as f64)));
            for k in j + 1..v.len() {
                let n = steps(v[i], v[j]).max(steps(v[i], v[k]));
                for a in 1..n {
                    for c in 1..n - a {
                        let (s, t) = (a as f64 / n as f64, c as f64 / n as f64);
                        out.push(v[i] + (v[j] - v[i]) * s + (v[k] - v[i]) * t);
                    }
                }
            }
        }
    }
    out
}
