//! The ParaView output read back by an independent reader (vtkio): each
//! frame holds what the state held, bit for bit (particles, shapes, walls,
//! contacts), and the collection names every frame's files.

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::DVec3;
use spherodem::scene::SceneFile;
use spherodem::sim::{Simulation, SimulationBuilder};
use spherodem::systems::record::record_vtk;
use spherodem::vtk::collection_path;
use vtkio::model::{Attribute, DataSet, UnstructuredGridPiece, Vtk};

/// Balls, rods and flakes poured into a cylinder onto a tilted plane.
const SCENE: &str = r#"(
    seed: 4,
    time_step: Critical(0.5),
    end: Steps(100000000),
    max_overlap: 5e-5,
    force_law: "linear",
    materials: [(name: "m", density: 2500.0, law: (kn: 1e4, restitution: 0.5, friction: 0.5))],
    species: [
        (name: "ball", material: "m", shape: Sphere(radius: 0.0008)),
        (name: "rod", material: "m", shape: EqualVolume(kind: Segment, l_over_r: 3.0, diameter: 0.0016)),
        (name: "flake", material: "m", shape: EqualVolume(kind: Triangle, l_over_r: 0.35, diameter: 0.0016)),
    ],
    sources: [(region: Cylinder(centre: (0.0, 0.0), radius: 0.005, bottom: 0.006, top: 0.012), rate: 1e9,
               count: 60, mix: [("ball", 1.0), ("rod", 1.0), ("flake", 1.0)], velocity: (0.0, 0.0, -1.0))],
    walls: [
        Cylinder(centre: (0.0, 0.0), radius: 0.008, floor: Some(0.0)),
        Plane(point: (0.0, 0.0, 0.002), normal: (0.0, 0.6, 0.8)),
    ],
)"#;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spherodem-vtk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn piece(path: &Path) -> UnstructuredGridPiece {
    let vtk = Vtk::import(path).unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
    match vtk.data {
        DataSet::UnstructuredGrid { pieces, .. } => {
            assert_eq!(pieces.len(), 1);
            pieces[0].load_piece_data(None).unwrap()
        }
        other => panic!("{}: not an unstructured grid: {other:?}", path.display()),
    }
}

fn array<T: vtkio::model::Scalar>(attributes: &[Attribute], name: &str) -> Vec<T> {
    let a = attributes
        .iter()
        .find(|a| a.name() == name)
        .unwrap_or_else(|| panic!("no array {name}"));
    match a {
        Attribute::DataArray(d) => d
            .data
            .clone()
            .into_vec()
            .unwrap_or_else(|| panic!("{name}: type")),
        _ => panic!("{name}: not a data array"),
    }
}

fn vectors(flat: Vec<f64>) -> Vec<DVec3> {
    flat.chunks(3)
        .map(|c| DVec3::new(c[0], c[1], c[2]))
        .collect()
}

fn cells(p: &UnstructuredGridPiece) -> (Vec<u64>, Vec<u64>) {
    p.cells.cell_verts.clone().into_xml()
}

#[test]
fn frames_hold_the_state_and_the_collection_names_them() {
    let file = SceneFile::parse(Path::new("vtk.ron"), SCENE).unwrap();
    let mut sim: Simulation = SimulationBuilder::default().build(&file).unwrap();
    let prefix = scratch("frame");
    record_vtk(&mut sim, &prefix, 4000);
    sim.run(Some(20000)).unwrap();
    assert!(sim.particle_count() == 60);
    let step = sim.clock().step;
    let part = |name: &str| scratch(&format!("frame_{step:010}_{name}.vtu"));

    // Particles: positions, ids, species and velocities as the state's.
    let p = piece(&part("particles"));
    let state = sim.particles();
    let points = vectors(p.points.clone().into_vec().unwrap());
    assert_eq!(points, state.position);
    assert_eq!(array::<u32>(&p.data.point, "id"), state.id);
    let kinds: Vec<u32> = state.species.iter().map(|&k| u32::from(k)).collect();
    assert_eq!(array::<u32>(&p.data.point, "species"), kinds);
    assert_eq!(vectors(array(&p.data.point, "velocity")), state.velocity);
    let spin = vectors(array(&p.data.point, "angular_velocity"));
    for (a, b) in spin.iter().zip(&state.angular_velocity) {
        assert!((*a - *b).length() <= 1e-12 * b.length().max(1e-300));
    }
    let q: Vec<f64> = array(&p.data.point, "orientation");
    assert_eq!(q.len(), 4 * state.len());
    assert_eq!(cells(&p).0.len(), state.len());

    // Shapes: each rod and flake's mesh, 80 triangles, around its centre.
    let s = piece(&part("shapes"));
    let others = state.species.iter().filter(|&&k| k != 0).count();
    assert!(others > 10);
    let ids: Vec<u32> = array(&s.data.cell, "id");
    assert_eq!(ids.len(), 80 * others);
    let mesh = vectors(s.points.clone().into_vec().unwrap());
    let (connectivity, _) = cells(&s);
    for (c, id) in connectivity.chunks(3).zip(&ids) {
        let k = state.id.iter().position(|i| i == id).unwrap();
        let reach = sim.species()[state.species[k] as usize].bounding_radius;
        for &v in c {
            assert!((mesh[v as usize] - state.position[k]).length() <= reach * (1.0 + 1e-9));
        }
    }

    // Walls: the tilted plane's polygon lies in it; the cylinder's points
    // on its radius.
    let w = piece(&part("walls"));
    let wall: Vec<u32> = array(&w.data.cell, "wall");
    let points = vectors(w.points.clone().into_vec().unwrap());
    let (connectivity, offsets) = cells(&w);
    let mut start = 0;
    for (end, &k) in offsets.iter().zip(&wall) {
        for &v in &connectivity[start as usize..*end as usize] {
            let x = points[v as usize];
            let off = match k {
                0 => (x.x.hypot(x.y) - 0.008).abs(),
                1 => x.z.abs(),
                2 => (x - DVec3::new(0.0, 0.0, 0.002))
                    .dot(DVec3::new(0.0, 0.6, 0.8))
                    .abs(),
                _ => panic!("wall {k}"),
            };
            assert!(off < 1e-12, "wall {k}: a point {off:e} m off it");
        }
        start = *end;
    }
    assert_eq!(wall.iter().filter(|&&k| k == 0).count(), 48);
    assert!(wall.contains(&1) && wall.contains(&2));

    // Contacts: each pair and wall contact with its bodies and forces.
    let c = piece(&part("contacts"));
    let contacts = sim.contacts();
    let n = contacts.pairs.len() + contacts.walls.len();
    assert!(
        contacts.pairs.len() > 5 && !contacts.walls.is_empty(),
        "{} pairs, {} wall contacts",
        contacts.pairs.len(),
        contacts.walls.len()
    );
    let kind: Vec<u32> = array(&c.data.cell, "kind");
    assert_eq!(kind.len(), n);
    let (a, b): (Vec<u32>, Vec<u32>) = (array(&c.data.cell, "a"), array(&c.data.cell, "b"));
    let f_n: Vec<f64> = array(&c.data.cell, "fn");
    let normal = vectors(array(&c.data.cell, "normal"));
    for (k, x) in contacts.pairs.iter().enumerate() {
        assert_eq!(
            (kind[k], a[k], b[k]),
            (0, state.id[x.i as usize], state.id[x.j as usize])
        );
        assert_eq!(f_n[k], contacts.forces[k].dot(x.normal));
        assert_eq!(normal[k], x.normal);
    }
    let pairs = contacts.pairs.len();
    for (k, x) in contacts.walls.iter().enumerate() {
        assert_eq!((kind[pairs + k], b[pairs + k]), (1, x.wall));
        assert_eq!(f_n[pairs + k], x.force.dot(x.normal));
    }
    let pushing = f_n.iter().filter(|&&f| f > 0.0).count();
    assert!(pushing > n / 2, "{pushing} of {n} contacts push");

    // The collection: the start and five frames, of four parts, each file
    // there.
    let pvd = std::fs::read_to_string(collection_path(&prefix)).unwrap();
    let files: Vec<&str> = pvd
        .split("file=\"")
        .skip(1)
        .map(|s| &s[..s.find('"').unwrap()])
        .collect();
    assert_eq!(files.len(), 6 * 4);
    for f in &files {
        assert!(scratch(f).exists(), "{f}");
    }
    assert!(pvd.contains(&format!("timestep=\"{:e}\"", sim.clock().time)));
}

/// `--vtk` writes the series from the command line and the run's last line
/// says where.
#[test]
fn cli_writes_a_paraview_series() {
    let scene = scratch("cli.ron");
    std::fs::write(
        &scene,
        SCENE.replace("end: Steps(100000000)", "end: Steps(300)"),
    )
    .unwrap();
    let prefix = scratch("cli");
    let o = Command::new(env!("CARGO_BIN_EXE_spherodem"))
        .args([
            "run".as_ref(),
            scene.as_os_str(),
            "--vtk".as_ref(),
            prefix.as_os_str(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let pvd = collection_path(&prefix);
    assert!(
        err.lines()
            .last()
            .unwrap()
            .contains(&pvd.display().to_string()),
        "{err}"
    );
    // The start, then none before the default interval of 1000 steps.
    let text = std::fs::read_to_string(&pvd).unwrap();
    assert_eq!(text.matches("<DataSet").count(), 4, "{text}");
}
