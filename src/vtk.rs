//! ParaView output: every k steps, the particles, their true shapes, the
//! walls and the contacts as VTK XML unstructured grids (`.vtu`, arrays in
//! VTK's inline binary form: base64 of a UInt64 byte count and the little
//! endian values), and a `.pvd` collection that ParaView opens as one time
//! series of four parts. For `output: (vtk: "out/frame", every: k)`:
//!
//! - `out/frame.pvd`, rewritten (atomically) at each frame, so that a run
//!   stopped at any point leaves a collection of the frames written;
//! - `out/frame_<step>_particles.vtu`: a vertex per particle at its mass
//!   centre, with its `id`, `species`, `radius` (of its rounding),
//!   `velocity`, `angular_velocity`, `orientation` (w, x, y, z) and `axis`
//!   (its body x axis: a rod's direction): ParaView's Glyph filter draws
//!   spheres from it;
//! - `out/frame_<step>_shapes.vtu` (scenes with other shapes than
//!   spheres): each such particle's rounded mesh, posed, its triangles
//!   carrying `id` and `species`;
//! - `out/frame_<step>_walls.vtu`: the walls as polygons where they are at
//!   that step, planes and cylinders cut to the particles' box grown by a
//!   fifth; `wall` is a wall's index, as errors and the contact output
//!   name it;
//! - `out/frame_<step>_contacts.vtu`: a line per contact (centre to centre,
//!   or centre to the contact point on a wall) with `kind` (0 pair, 1
//!   wall), `a`, `b` (ids; a wall's index for b), `overlap`, `normal`
//!   (a to b), `fn` and `ft`, the normal and tangential parts of the force a
//!   exerts on b: the step's contacts, found on the positions it started
//!   from.
//!
//! No file is read back; an error stops the writing and is reported by
//! the runner.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use bevy_ecs::prelude::*;
use glam::DVec3;

use crate::components::{SpeciesData, SpeciesTable};
use crate::geometry::shape::rounded_mesh;
use crate::geometry::walls::Wall;
use crate::resources::{Clock, Contacts};
use crate::trace::Traced;

/// A mesh: its points and triangles.
type Mesh = (Vec<DVec3>, Vec<[u32; 3]>);

/// Where the ParaView output goes and how often
/// (`systems::record::record_vtk`).
#[derive(Resource)]
pub struct VtkOutput {
    /// Interval in steps.
    pub every: u64,
    /// The path before `.pvd` and `_<step>_<part>.vtu`.
    prefix: PathBuf,
    /// Each species' rounded mesh in its body frame (none for spheres).
    meshes: Vec<Option<Mesh>>,
    /// The frames written: time and file name of each part.
    frames: Vec<(f64, Vec<(usize, String)>)>,
    /// The first write error, if any (reported by the runner).
    pub error: Option<String>,
}

/// The parts of a frame, in the collection's part numbers.
const PARTS: [&str; 4] = ["particles", "shapes", "walls", "contacts"];

impl VtkOutput {
    /// The output to `prefix`'s files every `every` steps, for these
    /// species (their meshes made once).
    pub fn new(prefix: &Path, every: u64, species: &[SpeciesData]) -> VtkOutput {
        let meshes = species
            .iter()
            .map(|s| {
                (s.shape.skeleton().vertices().len() > 1)
                    .then(|| rounded_mesh(s.shape.skeleton(), s.shape.radius(), 1))
            })
            .collect();
        VtkOutput {
            every: every.max(1),
            prefix: prefix.to_path_buf(),
            meshes,
            frames: Vec::new(),
            error: None,
        }
    }

    /// Write the frame of this state (module documentation), keeping the
    /// first error.
    pub fn frame(
        &mut self,
        clock: &Clock,
        rows: &Traced,
        species: &SpeciesTable,
        (contacts, walls): (&Contacts, &[Wall]),
    ) {
        if self.error.is_some() {
            return;
        }
        let mut grids = vec![(0, particle_grid(rows, species))];
        if self.meshes.iter().any(Option::is_some) {
            grids.push((1, shape_grid(rows, &self.meshes)));
        }
        grids.push((2, wall_grid(walls, rows, species)));
        grids.push((3, contact_grid(contacts, rows)));
        if let Err(e) = self.write_frame(clock.step, clock.time, &grids) {
            self.error = Some(e);
        }
    }
}

/// The `.pvd` collection a prefix writes.
pub fn collection_path(prefix: &Path) -> PathBuf {
    let mut name = prefix.as_os_str().to_owned();
    name.push(".pvd");
    PathBuf::from(name)
}

impl VtkOutput {
    /// Write a frame's grids and the collection with it.
    fn write_frame(&mut self, step: u64, time: f64, grids: &[(usize, Grid)]) -> Result<(), String> {
        let stem = self
            .prefix
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let folder = self.prefix.parent().unwrap_or(Path::new(""));
        let mut files = Vec::new();
        for (part, grid) in grids {
            let name = format!("{stem}_{step:010}_{}.vtu", PARTS[*part]);
            let path = folder.join(&name);
            std::fs::write(&path, grid.xml()).map_err(|e| format!("{}: {e}", path.display()))?;
            files.push((*part, name));
        }
        self.frames.push((time, files));
        let mut pvd = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, files) in &self.frames {
            for (part, name) in files {
                let _ = writeln!(
                    pvd,
                    "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"{part}\" name=\"{}\" file=\"{name}\"/>",
                    PARTS[*part]
                );
            }
        }
        pvd.push_str("  </Collection>\n</VTKFile>\n");
        let path = collection_path(&self.prefix);
        crate::checkpoint::write_atomic(&path, pvd.as_bytes())
            .map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// The values of one data array.
enum Values {
    F64(Vec<f64>),
    U32(Vec<u32>),
    I64(Vec<i64>),
    U8(Vec<u8>),
}

/// A named data array of `components` values per point or cell.
struct Array {
    name: &'static str,
    components: usize,
    values: Values,
}

impl Array {
    fn vectors(name: &'static str, v: impl Iterator<Item = DVec3>) -> Array {
        Array {
            name,
            components: 3,
            values: Values::F64(v.flat_map(|x| x.to_array()).collect()),
        }
    }

    fn scalars(name: &'static str, v: impl Iterator<Item = f64>) -> Array {
        Array {
            name,
            components: 1,
            values: Values::F64(v.collect()),
        }
    }

    fn ids(name: &'static str, v: impl Iterator<Item = u32>) -> Array {
        Array {
            name,
            components: 1,
            values: Values::U32(v.collect()),
        }
    }

    /// `<DataArray>` with the values in VTK's inline binary form.
    fn xml(&self, out: &mut String) {
        let (kind, mut bytes) = match &self.values {
            Values::F64(v) => ("Float64", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Values::U32(v) => ("UInt32", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Values::I64(v) => ("Int64", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Values::U8(v) => ("UInt8", v.clone()),
        };
        let mut block = (bytes.len() as u64).to_le_bytes().to_vec();
        block.append(&mut bytes);
        let _ = writeln!(
            out,
            "        <DataArray type=\"{kind}\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"binary\">{}</DataArray>",
            self.name,
            self.components,
            base64::engine::general_purpose::STANDARD.encode(block)
        );
    }
}

/// An unstructured grid: points, cells and their data.
#[derive(Default)]
struct Grid {
    points: Vec<DVec3>,
    /// Each cell's point indices and VTK cell type.
    cells: Vec<(Vec<i64>, u8)>,
    point_data: Vec<Array>,
    cell_data: Vec<Array>,
}

/// VTK cell types.
const VERTEX: u8 = 1;
const LINE: u8 = 3;
const TRIANGLE: u8 = 5;
const POLYGON: u8 = 7;

impl Grid {
    /// Add a cell of these new points.
    fn cell(&mut self, points: impl IntoIterator<Item = DVec3>, kind: u8) {
        let first = self.points.len() as i64;
        self.points.extend(points);
        self.cells
            .push(((first..self.points.len() as i64).collect(), kind));
    }

    /// The `.vtu` document.
    fn xml(&self) -> String {
        let mut out = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n",
        );
        let _ = writeln!(
            out,
            "    <Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
            self.points.len(),
            self.cells.len()
        );
        for (tag, data) in [
            ("PointData", &self.point_data),
            ("CellData", &self.cell_data),
        ] {
            let _ = writeln!(out, "      <{tag}>");
            data.iter().for_each(|a| a.xml(&mut out));
            let _ = writeln!(out, "      </{tag}>");
        }
        out.push_str("      <Points>\n");
        Array::vectors("Points", self.points.iter().copied()).xml(&mut out);
        out.push_str("      </Points>\n      <Cells>\n");
        let connectivity = self
            .cells
            .iter()
            .flat_map(|c| c.0.iter().copied())
            .collect();
        let offsets = self
            .cells
            .iter()
            .scan(0i64, |end, c| {
                *end += c.0.len() as i64;
                Some(*end)
            })
            .collect();
        for (name, values) in [
            ("connectivity", Values::I64(connectivity)),
            ("offsets", Values::I64(offsets)),
            (
                "types",
                Values::U8(self.cells.iter().map(|c| c.1).collect()),
            ),
        ] {
            Array {
                name,
                components: 1,
                values,
            }
            .xml(&mut out);
        }
        out.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
        out
    }
}

/// A vertex per particle, with its state.
fn particle_grid(p: &Traced, species: &SpeciesTable) -> Grid {
    let mut g = Grid::default();
    for &x in p.position {
        g.cell([x], VERTEX);
    }
    let spin = (0..p.id.len()).map(|i| {
        let q = p.orientation[i];
        q * ((q.inverse() * p.angular_momentum[i]) / species.0[usize::from(p.species[i])].inertia)
    });
    g.point_data = vec![
        Array::ids("id", p.id.iter().copied()),
        Array::ids("species", p.species.iter().map(|&k| u32::from(k))),
        Array::scalars(
            "radius",
            p.species
                .iter()
                .map(|&k| species.0[usize::from(k)].shape.radius()),
        ),
        Array::vectors("velocity", p.velocity.iter().copied()),
        Array::vectors("angular_velocity", spin),
        Array {
            name: "orientation",
            components: 4,
            values: Values::F64(
                p.orientation
                    .iter()
                    .flat_map(|q| [q.w, q.x, q.y, q.z])
                    .collect(),
            ),
        },
        Array::vectors("axis", p.orientation.iter().map(|q| *q * DVec3::X)),
    ];
    g
}

/// Each non-sphere particle's rounded mesh, posed.
fn shape_grid(p: &Traced, meshes: &[Option<Mesh>]) -> Grid {
    let mut g = Grid::default();
    let (mut ids, mut kinds) = (Vec::new(), Vec::new());
    for i in 0..p.id.len() {
        let Some((points, faces)) = &meshes[usize::from(p.species[i])] else {
            continue;
        };
        let (x, q) = (p.position[i], p.orientation[i]);
        for f in faces {
            g.cell(f.iter().map(|&k| x + q * points[k as usize]), TRIANGLE);
            ids.push(p.id[i]);
            kinds.push(u32::from(p.species[i]));
        }
    }
    g.cell_data = vec![
        Array::ids("id", ids.into_iter()),
        Array::ids("species", kinds.into_iter()),
    ];
    g
}

/// Facets around a circle: a wall of revolution drawn with this many.
const FACETS: usize = 48;

/// The walls as polygons, the unbounded ones cut to the particles' box
/// grown by a fifth (and by two of the largest particles).
fn wall_grid(walls: &[Wall], p: &Traced, species: &SpeciesTable) -> Grid {
    let (mut lo, mut hi) = p
        .position
        .iter()
        .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(*x), hi.max(*x))
        });
    if p.position.is_empty() {
        (lo, hi) = (DVec3::splat(-1e-3), DVec3::splat(1e-3));
    }
    let widest = species
        .0
        .iter()
        .map(|s| s.bounding_radius)
        .fold(0.0, f64::max);
    let grow = (hi - lo) * 0.2 + DVec3::splat(2.0 * widest);
    let (lo, hi) = (lo - grow, hi + grow);
    let mut g = Grid::default();
    let mut index = Vec::new();
    for (w, wall) in walls.iter().enumerate() {
        let before = g.cells.len();
        match *wall {
            Wall::Plane { point, normal } => {
                let corners = plane_in_box(point, normal, lo, hi);
                if corners.len() >= 3 {
                    g.cell(corners, POLYGON);
                }
            }
            Wall::Cylinder {
                centre,
                axis,
                radius,
            } => {
                let along = box_corners(lo, hi).map(|c| (c - centre).dot(axis));
                let (a, b) = along
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
                        (a.min(*t), b.max(*t))
                    });
                surface_of_revolution(&mut g, centre, axis, (a, radius), (b, radius));
            }
            Wall::Funnel {
                outlet,
                axis,
                outlet_radius,
                top_radius,
                height,
            } => surface_of_revolution(
                &mut g,
                outlet,
                axis,
                (0.0, outlet_radius),
                (height, top_radius),
            ),
        }
        index.extend(std::iter::repeat_n(w as u32, g.cells.len() - before));
    }
    g.cell_data = vec![Array::ids("wall", index.into_iter())];
    g
}

/// The box's eight corners.
fn box_corners(lo: DVec3, hi: DVec3) -> [DVec3; 8] {
    std::array::from_fn(|k| {
        DVec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// The polygon where a plane cuts a box: the points where it crosses the
/// box's edges, in order around their centre.
fn plane_in_box(point: DVec3, normal: DVec3, lo: DVec3, hi: DVec3) -> Vec<DVec3> {
    let c = box_corners(lo, hi);
    let d = c.map(|x| (x - point).dot(normal));
    let mut cut = Vec::new();
    for a in 0..8 {
        for bit in [1, 2, 4] {
            let b = a | bit;
            if b == a {
                continue;
            }
            if (d[a] <= 0.0) != (d[b] <= 0.0) {
                let t = d[a] / (d[a] - d[b]);
                cut.push(c[a] + (c[b] - c[a]) * t);
            }
        }
    }
    if cut.len() < 3 {
        return Vec::new();
    }
    let mid = cut.iter().copied().sum::<DVec3>() / cut.len() as f64;
    let u = normal.any_orthonormal_vector();
    let v = normal.cross(u);
    cut.sort_by(|a, b| {
        let (ea, eb) = (*a - mid, *b - mid);
        ea.dot(v)
            .atan2(ea.dot(u))
            .total_cmp(&eb.dot(v).atan2(eb.dot(u)))
    });
    cut
}

/// The quads of a surface of revolution about `axis` through `origin`,
/// from (distance along the axis, radius) `a` to `b`.
fn surface_of_revolution(g: &mut Grid, origin: DVec3, axis: DVec3, a: (f64, f64), b: (f64, f64)) {
    let u = axis.any_orthonormal_vector();
    let v = axis.cross(u);
    let at = |k: usize, (s, r): (f64, f64)| {
        let phi = std::f64::consts::TAU * k as f64 / FACETS as f64;
        origin + axis * s + (u * phi.cos() + v * phi.sin()) * r
    };
    for k in 0..FACETS {
        g.cell([at(k, a), at(k + 1, a), at(k + 1, b), at(k, b)], POLYGON);
    }
}

/// A line per contact, with its force.
fn contact_grid(c: &Contacts, p: &Traced) -> Grid {
    let mut g = Grid::default();
    let (mut kind, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new());
    let (mut overlap, mut normal, mut f_n, mut f_t) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut add =
        |g: &mut Grid, ends: [DVec3; 2], k: u32, ab: (u32, u32), n: DVec3, o: f64, f: DVec3| {
            g.cell(ends, LINE);
            kind.push(k);
            a.push(ab.0);
            b.push(ab.1);
            overlap.push(o);
            normal.push(n);
            let along = f.dot(n);
            f_n.push(along);
            f_t.push(f - n * along);
        };
    for (k, f) in c.pairs.iter().zip(&c.forces) {
        let (i, j) = (k.i as usize, k.j as usize);
        let ends = [p.position[i], p.position[j]];
        add(&mut g, ends, 0, (p.id[i], p.id[j]), k.normal, k.overlap, *f);
    }
    for k in &c.walls {
        let i = k.i as usize;
        let ends = [p.position[i], k.point];
        add(
            &mut g,
            ends,
            1,
            (p.id[i], k.wall),
            k.normal,
            k.overlap,
            k.force,
        );
    }
    g.cell_data = vec![
        Array::ids("kind", kind.into_iter()),
        Array::ids("a", a.into_iter()),
        Array::ids("b", b.into_iter()),
        Array::scalars("overlap", overlap.into_iter()),
        Array::vectors("normal", normal.into_iter()),
        Array::scalars("fn", f_n.into_iter()),
        Array::vectors("ft", f_t.into_iter()),
    ];
    g
}
