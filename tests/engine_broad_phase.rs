//! The grid broad phase against the all-pairs oracle and the triangulation
//! against the grid, every step of a 1000-particle mixed-shape pour; the
//! triangulation's edges against brute force over intersecting covering
//! spheres; the triangulation's kept pair list against one read and
//! filtered afresh (a pour, and spheres jumping about); and bitwise
//! determinism across thread counts.

use std::path::Path;

use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};

fn pour(broad_phase: &str, count: u64) -> Simulation {
    pour_of(
        broad_phase,
        count,
        "(\"ball\", 1.0), (\"rod\", 1.0), (\"flake\", 1.0), (\"chip\", 1.0)",
    )
}

/// [`pour`] of the species mix `mix`.
fn pour_of(broad_phase: &str, count: u64, mix: &str) -> Simulation {
    let text = format!(
        "(seed: 3, time_step: Critical(0.5), end: Steps(100000), max_overlap: 5e-5,
          force_law: \"linear\",
          materials: [(name: \"m\", density: 2500.0, law: (kn: 20000.0, restitution: 0.5, friction: 0.5))],
          species: [
            (name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001)),
            (name: \"rod\", material: \"m\", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.002)),
            (name: \"flake\", material: \"m\", shape: EqualVolume(kind: Triangle, l_over_r: 0.3, diameter: 0.002)),
            (name: \"chip\", material: \"m\", shape: EqualVolume(kind: Tetrahedron, l_over_r: 0.6, diameter: 0.002)),
          ],
          sources: [(region: Box(min: (-0.04, -0.04, 0.0005), max: (0.04, 0.04, 0.006)), rate: 1e9, count: {count},
                     mix: [{mix}], velocity: (0.0, 0.0, -1.5))],
          walls: [Box(min: (-0.04, -0.04, 0.0), max: (0.04, 0.04, 0.06))],
          broad_phase: {broad_phase})"
    );
    let file = SceneFile::parse(Path::new("pour.ron"), &text).unwrap();
    SimulationBuilder::default().build(&file).unwrap()
}

/// Step two simulations of the same pour with different broad phases and
/// assert, every step, equal contact sets and equal trajectories; returns
/// the number of contacts seen.
fn same_contacts(a: &mut Simulation, b: &mut Simulation, steps: usize) -> usize {
    let mut total = 0;
    for _ in 0..steps {
        a.step().unwrap();
        b.step().unwrap();
        let x: Vec<(u32, u32)> = a.contacts().pairs.iter().map(|c| (c.i, c.j)).collect();
        let y: Vec<(u32, u32)> = b.contacts().pairs.iter().map(|c| (c.i, c.j)).collect();
        assert_eq!(x, y, "contact sets differ at step {}", a.clock().step);
        assert_eq!(a.particles().position, b.particles().position);
        total += x.len();
    }
    total
}

#[test]
fn grid_finds_exactly_the_all_pairs_contacts() {
    let (mut grid, mut oracle) = (pour("Grid()", 1000), pour("AllPairs", 1000));
    let total = same_contacts(&mut grid, &mut oracle, 1000);
    assert_eq!(grid.particle_count(), 1000);
    assert!(
        total > 10_000,
        "only {total} contacts: the pour did not collide"
    );
}

/// A cubic lattice of `side`³ grains of `species` (cycled through), `spacing`
/// apart, in a box that holds them, each with a pseudo-random orientation,
/// velocity (up to 1.5 m/s along each axis) and spin: a crowd that collides
/// from the first steps, with friction. Every shape's bounding ball is
/// 1 mm in radius: a lattice 2 mm apart is dense.
fn lattice(species: &[&str], side: usize, spacing: f64) -> Simulation {
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut unit = move || {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut particles = String::new();
    for k in 0..side * side * side {
        let (x, y, z) = (k % side, k / side % side, k / (side * side));
        let at = |c: usize| (c as f64 + 0.5) * spacing;
        let q = [unit(), unit(), unit(), unit()];
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        particles.push_str(&format!(
            "(species: \"{}\", position: ({}, {}, {}), orientation: ({}, {}, {}, {}), \
             velocity: ({}, {}, {}), angular_velocity: ({}, {}, {})),\n",
            species[k % species.len()],
            at(x),
            at(y),
            at(z),
            q[0] / norm,
            q[1] / norm,
            q[2] / norm,
            q[3] / norm,
            1.5 * unit(),
            1.5 * unit(),
            1.5 * unit(),
            300.0 * unit(),
            300.0 * unit(),
            300.0 * unit(),
        ));
    }
    let edge = side as f64 * spacing;
    // Only the species used: a scene with any other shape than spheres
    // takes the general paths.
    let kinds: String = species
        .iter()
        .map(|name| {
            let shape = match *name {
                "ball" => "Sphere(radius: 0.001)",
                "rod" => "Regular(kind: Segment, l: 0.0006, radius: 0.0004)",
                "flake" => "Regular(kind: Triangle, l: 0.0006, radius: 0.0004)",
                "chip" => "Regular(kind: Tetrahedron, l: 0.0005, radius: 0.0005)",
                other => panic!("no species {other}"),
            };
            format!("(name: \"{name}\", material: \"m\", shape: {shape}),")
        })
        .collect();
    let text = format!(
        "(seed: 3, time_step: Critical(0.5), end: Steps(100000), max_overlap: 5e-5,
          force_law: \"linear\",
          materials: [(name: \"m\", density: 2500.0, law: (kn: 20000.0, restitution: 0.5, friction: 0.5))],
          species: [{kinds}],
          particles: [{particles}],
          walls: [Box(min: (0.0, 0.0, 0.0), max: ({edge}, {edge}, {edge}))],
          broad_phase: Grid())"
    );
    let file = SceneFile::parse(Path::new("lattice.ron"), &text).unwrap();
    SimulationBuilder::default().build(&file).unwrap()
}

/// Bitwise the same trajectories on 1, 2 and 4 threads, for a crowd of four
/// shapes and for one of spheres only (which has its own parallel narrow
/// phase, and tasks of MIN_LEN where the mixed crowd's are smaller), both
/// with contacts enough for more than two tasks, so that every stage is cut.
#[test]
fn results_do_not_depend_on_the_thread_count() {
    // Touching their six neighbours where they are spheres. Spheres in
    // tasks of MIN_LEN: enough of them for four ranges of MIN_LEN bodies in
    // the force sums; the mixed crowd in tasks of SHAPE_CANDIDATES and
    // SHAPE_PARTICLES (256 bodies).
    let spacing = 2.0e-3 * (1.0 - 5e-6);
    same_on_any_thread_count(&["ball"], 17, spacing, 2 * 1024);
    same_on_any_thread_count(&["ball", "rod", "flake", "chip"], 12, spacing, 100);
}

fn same_on_any_thread_count(species: &[&str], side: usize, spacing: f64, least: usize) {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = lattice(species, side, spacing);
            let mut contacts = 0;
            for _ in 0..150 {
                sim.step().unwrap();
                contacts = contacts.max(sim.contacts().pairs.len());
            }
            let b = sim.particles();
            (
                b.position.clone(),
                b.velocity.clone(),
                b.angular_momentum.clone(),
                b.orientation.clone(),
                contacts,
            )
        })
    };
    let one = run(1);
    assert!(one.4 > least, "{species:?}: at most {} contacts", one.4);
    let two = run(2);
    assert!(one == two, "trajectories differ between 1 and 2 threads");
    assert_eq!(one, run(2), "two runs on 2 threads differ");
    assert!(one == run(4), "trajectories differ between 1 and 4 threads");
}

/// The triangulation broad phase yields exactly the grid's contact set at
/// every step of a mixed-shape pour (both narrow-phased): the paper's claim
/// that intersecting particles are joined by an edge of the triangulation,
/// with the spheres themselves repaired every step and with the default
/// skin (grown spheres, particles moved once they have gone half of it).
#[test]
fn triangulation_finds_exactly_the_grid_contacts() {
    for broad in ["Triangulation(skin: 0.0)", "Triangulation()"] {
        let (mut grid, mut tri) = (pour("Grid()", 1000), pour(broad, 1000));
        let total = same_contacts(&mut grid, &mut tri, 1000);
        assert!(total > 10_000, "{broad}: only {total} contacts");
    }
}

/// The paper's claim at the level of spheres, every 100 steps of the pour:
/// every pair of intersecting covering spheres of two particles has that
/// pair of particles joined by some edge of the kept triangulation (its
/// candidate pairs), checked by brute force over all sphere pairs. (A given
/// intersecting sphere pair need not be an edge itself when a sibling
/// sphere dominates it: the guarantee is per particle pair.)
#[test]
fn intersecting_spheres_have_their_particles_joined() {
    let mut tri = pour("Triangulation(skin: 0.0)", 1000);
    let mut sphere_pairs = 0usize;
    for round in 0..10 {
        tri.run(Some(100)).unwrap();
        let posed = tri.world.resource::<spherodem::posed::Posed>();
        let candidates = &tri.world.resource::<spherodem::resources::Candidates>().0;
        let n = posed.sphere_centres.len();
        let owner = &posed.sphere_owner;
        for a in 0..n {
            for b in a + 1..n {
                let (i, j) = (owner[a], owner[b]);
                let reach = posed.sphere_radii[a] + posed.sphere_radii[b];
                if i == j
                    || (posed.sphere_centres[a] - posed.sphere_centres[b]).length_squared()
                        >= reach * reach
                {
                    continue;
                }
                sphere_pairs += 1;
                assert!(
                    candidates.binary_search(&(i.min(j), i.max(j))).is_ok(),
                    "round {round}: particles {i} and {j} intersect but share no edge"
                );
            }
        }
    }
    assert!(
        sphere_pairs > 1000,
        "only {sphere_pairs} intersecting sphere pairs"
    );
}

/// The triangulation broad phase applies a repair's edge changes to its
/// pair list, and with a skin tests again only the pairs that are new or
/// have a particle placed; at every step of a pour that list must be the
/// one read and filtered afresh from the repaired triangulation (a copy
/// restored from the same state reads and filters it afresh).
#[test]
fn pair_list_updates_match_a_fresh_reading() {
    for skin in [0.0, 1e-4] {
        pair_list_updates_with(skin);
    }
}

fn pair_list_updates_with(skin: f64) {
    use spherodem::broad::BroadPhase;
    use spherodem::triangulation::TriangulationBroadPhase;
    let mut sim = pour("Grid()", 1000);
    let mut kept = TriangulationBroadPhase::new(skin);
    let mut pairs = Vec::new();
    let mut applied = 0;
    for step in 0..400 {
        sim.step().unwrap();
        let posed = sim.world.resource::<spherodem::posed::Posed>().clone();
        let bounding = sim.world.resource::<spherodem::broad::Bounding>().0.clone();
        let centres = sim.particles().position.clone();
        let mut fresh = TriangulationBroadPhase::new(skin);
        fresh.restore_state(&kept.save_state()).unwrap();
        let mut again = pairs.clone();
        let flips = kept.counters().flips;
        kept.update(&posed, &centres, &bounding, &mut pairs);
        fresh.update(&posed, &centres, &bounding, &mut again);
        assert_eq!(pairs, again, "skin {skin}, step {step}");
        assert_eq!(
            kept.counters().edges,
            fresh.counters().edges,
            "skin {skin}, step {step}"
        );
        if kept.counters().flips > flips {
            applied += 1;
        }
    }
    assert!(
        applied > 50,
        "skin {skin}: only {applied} of 400 steps had flips"
    );
}

/// A monolayer of balls at rest on a floor: every covering sphere is
/// coplanar, which no 3D triangulation of the spheres alone can hold. The
/// enclosing points make it one; its contacts are the grid's and its
/// candidates far fewer than all pairs.
#[test]
fn coplanar_monolayer_triangulates() {
    let layer = |broad_phase: &str| {
        let mut particles = String::new();
        for i in 0..12 {
            for j in 0..12 {
                // Rows overlap by 10 µm along x; rows 1 µm apart along y.
                let (x, y) = (0.00199 * i as f64 - 0.00003 * j as f64, 0.002001 * j as f64);
                particles += &format!("(species: \"ball\", position: ({x}, {y}, 0.001)),");
            }
        }
        let text = format!(
            "(time_step: Critical(0.5), end: Steps(100), max_overlap: 5e-5, force_law: \"linear\",
              materials: [(name: \"m\", density: 2500.0, law: (kn: 20000.0, restitution: 0.5, friction: 0.5))],
              species: [(name: \"ball\", material: \"m\", shape: Sphere(radius: 0.001))],
              particles: [{particles}],
              walls: [Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
              broad_phase: {broad_phase})"
        );
        let file = SceneFile::parse(Path::new("layer.ron"), &text).unwrap();
        SimulationBuilder::default().build(&file).unwrap()
    };
    let (mut grid, mut tri) = (layer("Grid()"), layer("Triangulation()"));
    let total = same_contacts(&mut grid, &mut tri, 100);
    assert!(total > 1000, "only {total} contacts");
    let pairs = tri.stats().candidates;
    assert!(pairs < 144 * 8, "{pairs} candidate pairs for 144 balls");
}

/// With a skin the filter tests again only the pairs that are new or have
/// a particle placed. When particles jump away, two that stayed where they
/// were can become joined (a larger sphere that covered the lens of theirs
/// is gone), and must then be tested, not taken as they were. Spheres of
/// four sizes in a box, a tenth of them jumping anywhere in it each step:
/// the pair list must be the one filtered afresh by a copy.
#[test]
fn filtered_pairs_follow_jumps_like_a_fresh_filter() {
    use glam::DVec3;
    use rand::{Rng, SeedableRng};
    use spherodem::broad::BroadPhase;
    use spherodem::posed::Posed;
    use spherodem::triangulation::TriangulationBroadPhase;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    let n = 400;
    let place =
        |rng: &mut rand_pcg::Pcg64| DVec3::new(rng.random(), rng.random(), rng.random()) * 0.02;
    let radii: Vec<f64> = (0..n)
        .map(|i| [0.4e-3, 0.8e-3, 1.2e-3, 2.5e-3][i % 4])
        .collect();
    let mut centres: Vec<DVec3> = (0..n).map(|_| place(&mut rng)).collect();
    let skin = 0.5e-3;
    let mut kept = TriangulationBroadPhase::new(skin);
    let mut pairs = Vec::new();
    let mut candidates = 0;
    for step in 0..150 {
        if step > 0 {
            for _ in 0..n / 10 {
                let i = rng.random_range(0..n);
                centres[i] = place(&mut rng);
            }
        }
        let posed = Posed {
            vertices: Vec::new(),
            stride: 0,
            sphere_centres: centres.clone(),
            sphere_radii: radii.clone(),
            sphere_owner: (0..n as u32).collect(),
            first: (0..=n as u32).collect(),
            angular_velocity: Vec::new(),
        };
        let mut fresh = TriangulationBroadPhase::new(skin);
        fresh.restore_state(&kept.save_state()).unwrap();
        let mut again = pairs.clone();
        kept.update(&posed, &centres, &radii, &mut pairs);
        fresh.update(&posed, &centres, &radii, &mut again);
        assert_eq!(pairs, again, "step {step}");
        candidates += pairs.len();
    }
    assert!(candidates > 150 * n / 2, "only {candidates} candidates");
}
