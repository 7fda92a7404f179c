//! Scenes for the speed comparisons: the settled sphere beds of
//! `benches/data/settled_N.txt` under the model of `benches/data/params.txt`,
//! and a settled bed of spherosegments.

use std::fmt::Write;
use std::path::Path;

/// The beds' model: LAMMPS gran/hooke/history with these constants.
const MODEL: &str = r#"time_step: Seconds(1e-5),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "glass", density: 2500.0, law: (kn: 5000.0, kt: 1428.5714285714287, gamma_n: 6970.0, gamma_t: 3485.0, friction: 0.5))],"#;

/// A settled bed of N spheres of diameter 2 mm in a cylinder of diameter
/// 20 mm sqrt(N/1000), read from `positions`.
pub fn sphere_bed(positions: &Path, steps: u64) -> String {
    let text = std::fs::read_to_string(positions)
        .unwrap_or_else(|e| panic!("{}: {e}", positions.display()));
    let mut particles = String::new();
    let mut n = 0;
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let xyz: Vec<&str> = line.split_whitespace().collect();
        writeln!(
            particles,
            "        (species: \"ball\", position: ({}, {}, {})),",
            xyz[0], xyz[1], xyz[2]
        )
        .unwrap();
        n += 1;
    }
    let radius = 0.010 * (n as f64 / 1000.0).sqrt();
    format!(
        "(\n    {MODEL}\n    end: Steps({steps}),\n    species: [(name: \"ball\", material: \"glass\", shape: Sphere(radius: 0.001))],\n    particles: [\n{particles}    ],\n    walls: [Cylinder(centre: (0.0, 0.0), radius: {radius}, floor: Some(0.0))],\n    broad_phase: Grid(skin: 0.0002),\n)\n"
    )
}

/// A settled bed of spherotetrahedra (the paper's, l/r = 0.6, the volume
/// of a 2 mm sphere) read from `poses` (x y z, m, and the orientation's
/// w x y z per line), in the box they were poured into (its sides at 0 and
/// `side` m), under the model of the sphere beds.
pub fn tetrahedron_bed(poses: &Path, side: f64, steps: u64) -> String {
    let text =
        std::fs::read_to_string(poses).unwrap_or_else(|e| panic!("{}: {e}", poses.display()));
    let mut particles = String::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let v: Vec<&str> = line.split_whitespace().collect();
        writeln!(
            particles,
            "        (species: \"tetrahedron\", position: ({}, {}, {}), orientation: ({}, {}, {}, {})),",
            v[0], v[1], v[2], v[3], v[4], v[5], v[6]
        )
        .unwrap();
    }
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
    let text = std::fs::read_to_string(positions)
        .unwrap_or_else(|e| panic!("{}: {e}", positions.display()));
    let bed: Vec<[f64; 3]> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|line| {
            let mut xyz = line.split_whitespace().map(|v| v.parse::<f64>().unwrap());
            [(); 3].map(|_| xyz.next().unwrap())
        })
        .collect();
    let radius = 0.010 * (bed.len() as f64 / 1000.0).sqrt();
    let pitch = 2.0 * radius + 0.002;
    let side = (tiles as f64).sqrt().ceil() as usize;
    let mut particles = String::with_capacity(tiles * bed.len() * 64);
    for t in 0..tiles {
        let (ox, oy) = ((t % side) as f64 * pitch, (t / side) as f64 * pitch);
        for [x, y, z] in &bed {
            writeln!(
                particles,
                "(species:\"ball\",position:({:.9},{:.9},{:.9})),",
                x + ox,
                y + oy,
                z
            )
            .unwrap();
        }
    }
    format!(
        "(\n    {MODEL}\n    end: Steps({steps}),\n    species: [(name: \"ball\", material: \"glass\", shape: Sphere(radius: 0.001))],\n    particles: [\n{particles}    ],\n    walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],\n    broad_phase: Grid(skin: 0.0002),\n)\n"
    )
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
