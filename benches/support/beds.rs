//! Scenes for the speed comparisons: the settled sphere beds of
//! `benches/data/settled_N.txt` under the model of `benches/data/params.txt`
//! (and tiled copies of them), a settled bed of spherosegments and one of
//! spherotetrahedra.

use std::fmt::Write;
use std::path::Path;

/// The beds' model: LAMMPS gran/hooke/history with these constants.
const MODEL: &str = r#"time_step: Seconds(1e-5),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "glass", density: 2500.0, law: (kn: 5000.0, kt: 1428.5714285714287, gamma_n: 6970.0, gamma_t: 3485.0, friction: 0.5))],"#;

/// The numbers of each line of `path` that has any.
fn rows(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|line| {
            line.split_whitespace()
                .map(|v| {
                    v.parse()
                        .unwrap_or_else(|e| panic!("{}: {v}: {e}", path.display()))
                })
                .collect()
        })
        .collect()
}

/// A scene of 2 mm spheres under the beds' model with LAMMPS's 0.2 mm
/// neighbour skin: `particles` (RON entries) within `walls`.
fn sphere_scene(particles: &str, walls: &str, steps: u64) -> String {
    format!(
        "(\n    {MODEL}\n    end: Steps({steps}),\n    species: [(name: \"ball\", material: \"glass\", shape: Sphere(radius: 0.001))],\n    particles: [\n{particles}    ],\n    walls: [{walls}],\n    broad_phase: Grid(skin: 0.0002),\n)\n"
    )
}

/// The radius of the cylinder a settled bed of `n` spheres fills: 10 mm
/// sqrt(n/1000).
fn bed_radius(n: usize) -> f64 {
    0.010 * (n as f64 / 1000.0).sqrt()
}

/// A settled bed of N spheres of diameter 2 mm in a cylinder of diameter
/// 20 mm sqrt(N/1000), read from `positions`.
pub fn sphere_bed(positions: &Path, steps: u64) -> String {
    let bed = rows(positions);
    let mut particles = String::new();
    for p in &bed {
        writeln!(
            particles,
            "        (species: \"ball\", position: ({}, {}, {})),",
            p[0], p[1], p[2]
        )
        .unwrap();
    }
    let radius = bed_radius(bed.len());
    let walls = format!("Cylinder(centre: (0.0, 0.0), radius: {radius}, floor: Some(0.0))");
    sphere_scene(&particles, &walls, steps)
}

/// The side of the box the settled spherotetrahedra were poured into, m: a
/// lattice of 20 × 20 of them 2.35 mm apart (`benches/data/README.md`).
const TETRAHEDRA_BOX: f64 = 0.047;

/// The settled bed of 8000 spherotetrahedra of
/// `benches/data/settled_tetrahedra_8000.txt` (the paper's, l/r = 0.6, the
/// volume of a 2 mm sphere; x y z, m, and the orientation's w x y z per
/// line), in the box they were poured into, under the model of the sphere
/// beds.
pub fn tetrahedron_bed(steps: u64) -> String {
    let poses =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/data/settled_tetrahedra_8000.txt");
    let mut particles = String::new();
    for v in rows(&poses) {
        writeln!(
            particles,
            "        (species: \"tetrahedron\", position: ({}, {}, {}), orientation: ({}, {}, {}, {})),",
            v[0], v[1], v[2], v[3], v[4], v[5], v[6]
        )
        .unwrap();
    }
    let side = TETRAHEDRA_BOX;
    format!(
        "(\n    {MODEL}\n    end: Steps({steps}),\n    species: [(name: \"tetrahedron\", material: \"glass\", shape: EqualVolume(kind: Tetrahedron, l_over_r: 0.6, diameter: 0.002))],\n    particles: [\n{particles}    ],\n    walls: [Box(min: (0.0, 0.0, 0.0), max: ({side}, {side}, 1.0))],\n    broad_phase: Grid(),\n)\n"
    )
}

/// `tiles` copies of the settled bed of `positions` side by side on a
/// square grid (each in its own place, a sphere's diameter apart) on one
/// floor, for the scaling runs past the beds LAMMPS is timed on (10⁶ and
/// 10⁷ spheres): the model and broad phase of [`sphere_bed`], the beds'
/// cylinders left out (their outer spheres lean on nothing, so a tile's
/// rim slumps slowly, over far more steps than a scaling run takes).
pub fn tiled_bed(positions: &Path, tiles: usize, steps: u64) -> String {
    let bed = rows(positions);
    let pitch = 2.0 * bed_radius(bed.len()) + 0.002;
    let side = (tiles as f64).sqrt().ceil() as usize;
    let mut particles = String::with_capacity(tiles * bed.len() * 64);
    for t in 0..tiles {
        let (ox, oy) = ((t % side) as f64 * pitch, (t / side) as f64 * pitch);
        for p in &bed {
            writeln!(
                particles,
                "(species:\"ball\",position:({:.9},{:.9},{:.9})),",
                p[0] + ox,
                p[1] + oy,
                p[2]
            )
            .unwrap();
        }
    }
    let floor = "Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))";
    sphere_scene(&particles, floor, steps)
}

/// `layers` layers of spherosegments (l/r = 3, the volume of a 2 mm
/// sphere) lying along x, side by side, each layer shifted by half a rod
/// over the one below, in a box that fits them: a crystal bed that settles
/// in a few hundred steps. `per_side` rods along y, `per_row` along x.
/// The broad phase keeps the engine's default skin, a tenth of the
/// smallest covering sphere. The sphere beds take LAMMPS's 0.2 mm, which is
/// 35 % of a rod's radius: with it the rods' narrow phase had 2.6 times the
/// candidates (58 178 against 22 420) and cost 0.26 against 0.17 µs per
/// particle-step, the same contacts and the same state bit for bit.
pub fn rod_bed(per_row: usize, per_side: usize, layers: usize, steps: u64) -> String {
    let r = 0.000_566_516_334_942_704_7;
    let l = 3.0 * r;
    let (dx, dy, dz) = (2.0 * (l + r) * 1.02, 2.0 * r * 1.02, 2.0 * r * 1.001);
    let mut particles = String::new();
    for k in 0..layers {
        let shift = if k % 2 == 0 { 0.0 } else { 0.5 * dx };
        for j in 0..per_side {
            for i in 0..per_row {
                let x = (i as f64 + 0.5) * dx + shift;
                let y = (j as f64 + 0.5) * dy;
                let z = r * 1.0005 + k as f64 * dz;
                writeln!(particles, "        (species: \"rod\", position: ({x}, {y}, {z}), orientation: (0.7071067811865476, 0.0, 0.7071067811865476, 0.0)),").unwrap();
            }
        }
    }
    let (x1, y1) = ((per_row as f64 + 0.5) * dx, per_side as f64 * dy);
    format!(
        "(\n    {MODEL}\n    end: Steps({steps}),\n    species: [(name: \"rod\", material: \"glass\", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002))],\n    particles: [\n{particles}    ],\n    walls: [Box(min: (0.0, 0.0, 0.0), max: ({x1}, {y1}, 1.0))],\n    broad_phase: Grid(),\n)\n"
    )
}
