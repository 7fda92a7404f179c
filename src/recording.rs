//! Recordings of a run for the rerun viewer (`.rrd`): every particle with its
//! true shape, the walls and pouring regions, and the scalars worth plotting,
//! on a simulated-time timeline and a step sequence. Logging is columnar: one
//! call per species and per scalar per frame, never one per particle. This
//! module only reads the simulation; it never changes it.
//!
//! Entity paths: `particles/<species>` (spheres as points with radii,
//! spherosegments as capsules, spherotriangles and spherotetrahedra as a
//! rounded mesh logged once and posed per instance), `walls/<k>`,
//! `sources/<k>`, and `plots/<name>` for scalars.

use std::path::Path;
use std::time::Duration;

use glam::{DQuat, DVec3, Vec3};
use re_sdk::{AsComponents, RecordingStream, RecordingStreamBuilder};
use re_sdk_types::archetypes::{
    Boxes3D, Capsules3D, InstancePoses3D, LineStrips3D, Mesh3D, Points3D, Scalars, Transform3D,
};
use re_sdk_types::components::Color;
use re_sdk_types::datatypes::{Quaternion, Rgba32};

use crate::components::SpeciesData;
use crate::geometry::Skeleton;
use crate::geometry::shape::rounded_mesh;
use crate::geometry::walls::Motion;
use crate::scene::{Region, Scene, WallSpec};
use bevy_ecs::world::World;

use crate::components::SpeciesTable;
use crate::resources::{Clock, Contacts, Settings, Stats};
use crate::sim::Particles;

/// The application id recordings carry.
pub const APP_ID: &str = "spherodem";

/// How particles are coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coloring {
    /// One colour per species.
    Species,
    /// By speed, blue (still) to red (the fastest of the frame).
    Speed,
}

/// A recording under way.
pub struct Recorder {
    stream: RecordingStream,
    every: u64,
    coloring: Coloring,
    frames: u64,
    last_step: Option<u64>,
    /// Walls that move: (entity index, motion), posed every frame.
    moving: Vec<(usize, Motion)>,
    /// How long the last flush may wait: unbounded for a file, a few
    /// seconds for a viewer that may never answer.
    flush_wait: Duration,
}

/// How long a recording streamed to a viewer waits for it at the end.
pub const VIEWER_WAIT: Duration = Duration::from_secs(10);

/// Why a recording could not start or write.
#[derive(Debug, thiserror::Error)]
#[error("recording: {0}")]
pub struct RecordingError(String);

fn v3(x: DVec3) -> Vec3 {
    x.as_vec3()
}

fn quat(q: DQuat) -> Quaternion {
    Quaternion::from_xyzw([q.x as f32, q.y as f32, q.z as f32, q.w as f32])
}

const PALETTE: [[u8; 3]; 8] = [
    [230, 159, 0],
    [86, 180, 233],
    [0, 158, 115],
    [240, 228, 66],
    [0, 114, 178],
    [213, 94, 0],
    [204, 121, 167],
    [120, 120, 120],
];

fn speed_color(s: f64, top: f64) -> Color {
    let t = if top > 0.0 {
        (s / top).clamp(0.0, 1.0)
    } else {
        0.0
    };
    Color::from_rgb((255.0 * t) as u8, 60, (255.0 * (1.0 - t)) as u8)
}

/// Whether the run's broad phase is the triangulation.
fn triangulated(world: &World) -> bool {
    world.resource::<crate::broad::ActiveBroadPhase>().0.name() == "triangulation"
}

impl Recorder {
    /// Start a recording written to `path`, incrementally.
    pub fn to_file(
        path: &Path,
        every: u64,
        coloring: Coloring,
    ) -> Result<Recorder, RecordingError> {
        let stream = RecordingStreamBuilder::new(APP_ID)
            .save(path)
            .map_err(|e| RecordingError(format!("{}: {e}", path.display())))?;
        Ok(Recorder::over(stream, every, coloring, Duration::MAX))
    }

    fn over(
        stream: RecordingStream,
        every: u64,
        coloring: Coloring,
        flush_wait: Duration,
    ) -> Recorder {
        Recorder {
            stream,
            every,
            coloring,
            frames: 0,
            last_step: None,
            moving: Vec::new(),
            flush_wait,
        }
    }

    /// Stream to a running viewer (`rerun` listening on its default port).
    pub fn connect(every: u64, coloring: Coloring) -> Result<Recorder, RecordingError> {
        let stream = RecordingStreamBuilder::new(APP_ID)
            .connect_grpc()
            .map_err(|e| RecordingError(e.to_string()))?;
        Ok(Recorder::over(stream, every, coloring, VIEWER_WAIT))
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    fn log<A: AsComponents>(&self, path: &str, value: &A) -> Result<(), RecordingError> {
        self.stream
            .log(path, value)
            .map_err(|e| RecordingError(e.to_string()))
    }

    fn log_static<A: AsComponents>(&self, path: &str, value: &A) -> Result<(), RecordingError> {
        self.stream
            .log_static(path, value)
            .map_err(|e| RecordingError(e.to_string()))
    }

    /// The static geometry: walls, pouring regions, and each mesh species'
    /// rounded mesh (posed per frame).
    pub fn log_scene(&mut self, scene: &Scene, world: &World) -> Result<(), RecordingError> {
        let extent = Particles::of(world)
            .position
            .iter()
            .map(|p| p.abs().max_element())
            .fold(0.02, f64::max);
        // A circle of radius r about `axis` through `c`.
        let circle = |c: DVec3, axis: DVec3, r: f64| -> Vec<Vec3> {
            let a = crate::geometry::mass::any_perpendicular(axis);
            let b = axis.cross(a);
            (0..=64)
                .map(|i| {
                    let t = std::f64::consts::TAU * i as f64 / 64.0;
                    v3(c + (a * t.cos() + b * t.sin()) * r)
                })
                .collect()
        };
        self.moving.clear();
        for (k, w) in scene.walls.iter().enumerate() {
            let path = format!("walls/{k}");
            let motion = match *w {
                WallSpec::Box { min, max, motion } => {
                    self.log_static(
                        &path,
                        &Boxes3D::from_mins_and_sizes([v3(min)], [v3(max - min)]),
                    )?;
                    motion
                }
                WallSpec::Cylinder {
                    centre,
                    radius,
                    floor,
                    motion,
                } => {
                    let z0 = floor.unwrap_or(0.0);
                    let c = DVec3::new(centre.0, centre.1, z0);
                    let strips = vec![
                        circle(c, DVec3::Z, radius),
                        circle(c + DVec3::Z * 2.0 * radius, DVec3::Z, radius),
                    ];
                    self.log_static(&path, &LineStrips3D::new(strips))?;
                    motion
                }
                WallSpec::Tube {
                    point,
                    axis,
                    radius,
                    motion,
                } => {
                    let axis = axis.normalize();
                    let strips: Vec<Vec<Vec3>> = [-1.0, 0.0, 1.0]
                        .iter()
                        .map(|s| circle(point + axis * (s * radius), axis, radius))
                        .collect();
                    self.log_static(&path, &LineStrips3D::new(strips))?;
                    motion
                }
                WallSpec::Funnel {
                    outlet,
                    axis,
                    outlet_radius,
                    top_radius,
                    height,
                    motion,
                } => {
                    let axis = axis.normalize();
                    let top = outlet + axis * height;
                    let mut strips = vec![
                        circle(outlet, axis, outlet_radius),
                        circle(top, axis, top_radius),
                    ];
                    let a = crate::geometry::mass::any_perpendicular(axis);
                    let b = axis.cross(a);
                    for i in 0..8 {
                        let t = std::f64::consts::TAU * i as f64 / 8.0;
                        let e = a * t.cos() + b * t.sin();
                        strips.push(vec![
                            v3(outlet + e * outlet_radius),
                            v3(top + e * top_radius),
                        ]);
                    }
                    self.log_static(&path, &LineStrips3D::new(strips))?;
                    motion
                }
                WallSpec::Plane {
                    point,
                    normal,
                    motion,
                } => {
                    let n = normal.normalize();
                    let a = crate::geometry::mass::any_perpendicular(n);
                    let b = n.cross(a);
                    let s = extent;
                    let corners: Vec<Vec3> = [
                        (-1.0, -1.0),
                        (1.0, -1.0),
                        (1.0, 1.0),
                        (-1.0, 1.0),
                        (-1.0, -1.0),
                    ]
                    .iter()
                    .map(|&(x, y)| v3(point + (a * x + b * y) * s))
                    .collect();
                    self.log_static(&path, &LineStrips3D::new([corners]))?;
                    motion
                }
            };
            if let Some(m) = motion {
                self.moving.push((k, m.normalised()));
            }
        }
        let grey = Color::from_rgb(90, 90, 90);
        for (k, s) in scene.sources.iter().enumerate() {
            let path = format!("sources/{k}");
            match s.region {
                Region::Box { min, max } => self.log_static(
                    &path,
                    &Boxes3D::from_mins_and_sizes([v3(min)], [v3(max - min)]).with_colors([grey]),
                )?,
                Region::Cylinder {
                    centre,
                    radius,
                    bottom,
                    top,
                } => {
                    let (b, t) = (
                        DVec3::new(centre.0, centre.1, bottom),
                        DVec3::new(centre.0, centre.1, top),
                    );
                    let strips = [circle(b, DVec3::Z, radius), circle(t, DVec3::Z, radius)];
                    self.log_static(&path, &LineStrips3D::new(strips).with_colors([grey]))?
                }
            }
        }
        self.send_layout(scene, world)?;
        for (k, s) in world.resource::<SpeciesTable>().0.iter().enumerate() {
            if matches!(
                s.shape.skeleton(),
                Skeleton::Triangle(_) | Skeleton::Tetrahedron(_)
            ) {
                let (points, faces) = rounded_mesh(s.shape.skeleton(), s.shape.radius(), 2);
                let points: Vec<Vec3> = points.into_iter().map(v3).collect();
                let c = PALETTE[k % PALETTE.len()];
                let mesh = Mesh3D::new(points)
                    .with_triangle_indices(faces)
                    .with_albedo_factor(Rgba32::from_rgb(c[0], c[1], c[2]));
                self.log_static(&format!("particles/{}", s.name), &mesh)?;
            }
        }
        Ok(())
    }

    /// Whether the current step is a frame.
    pub fn due(&self, step: u64) -> bool {
        step.is_multiple_of(self.every)
    }

    /// One frame: every particle by species, and the scalars. A second call
    /// at the same step writes nothing.
    pub fn frame(
        &mut self,
        world: &World,
        wall_seconds_per_step: f64,
    ) -> Result<(), RecordingError> {
        let clock = *world.resource::<Clock>();
        if self.last_step == Some(clock.step) {
            return Ok(());
        }
        self.last_step = Some(clock.step);
        self.stream.set_time_sequence("step", clock.step as i64);
        self.stream.set_duration_secs("sim_time", clock.time);
        for &(k, m) in &self.moving {
            // The wall's points x go to c + R (x − c) + shift.
            let ((c, turn, shift), _) = m.at(clock.time);
            let t = c + shift - turn * c;
            self.log(
                &format!("walls/{k}"),
                &Transform3D::from_translation_rotation(v3(t), quat(turn)),
            )?;
        }
        let b = Particles::of(world);
        let species = &world.resource::<SpeciesTable>().0;
        let top_speed = b.velocity.iter().map(|v| v.length()).fold(0.0, f64::max);
        for (k, s) in species.iter().enumerate() {
            let ids: Vec<usize> = (0..b.len())
                .filter(|&i| b.species[i] as usize == k)
                .collect();
            let path = format!("particles/{}", s.name);
            let colors: Vec<Color> = match self.coloring {
                Coloring::Species => {
                    let c = PALETTE[k % PALETTE.len()];
                    vec![Color::from_rgb(c[0], c[1], c[2]); ids.len()]
                }
                Coloring::Speed => ids
                    .iter()
                    .map(|&i| speed_color(b.velocity[i].length(), top_speed))
                    .collect(),
            };
            self.log_species(&path, s, &ids, &b, colors)?;
        }
        let c = world.resource::<Contacts>();
        let stats = world.resource::<Stats>();
        let mean_overlap = c.mean_overlap();
        let limit = world.resource::<Settings>().max_overlap.depth;
        let triangulation = triangulated(world);
        for (name, value) in [
            ("kinetic_energy", b.kinetic_energy(species)),
            ("contacts", (c.pairs.len() + c.walls.len()) as f64),
            ("mean_overlap_over_xi_m", mean_overlap / limit),
            ("max_overlap_over_xi_m", stats.max_overlap.0 / limit),
            ("candidate_pairs", stats.candidates as f64),
            ("broad_phase_rebuilds", stats.broad.rebuilds as f64),
            ("triangulation_edges", stats.broad.edges as f64),
            ("triangulation_flips", stats.broad.flips as f64),
            ("wall_seconds_per_step", wall_seconds_per_step),
        ] {
            if name.starts_with("triangulation") && !triangulation {
                continue;
            }
            self.log(&format!("plots/{name}"), &Scalars::single(value))?;
        }
        // The scene's measures, one plot each (the stress by its pressure).
        if let Some(m) = world.get_resource::<crate::measure::Measures>() {
            for (k, last) in m.last.iter().enumerate() {
                use crate::measure::Value;
                let (name, value) = match last.value {
                    Value::Packing { fraction, .. } => ("packing_fraction", fraction),
                    Value::Coordination { mean, .. } => ("coordination", mean),
                    Value::Stress { pressure, .. } => ("pressure", pressure),
                    Value::Flow { mass, .. } => ("mass_through", mass),
                };
                self.log(
                    &format!("plots/measures/{k}_{name}"),
                    &Scalars::single(value),
                )?;
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// The viewer's layout: the 3D view takes three quarters of the
    /// window (the side panels folded), the plots share a column beside it, one view per kind of
    /// quantity, and only the plots the scene has (the triangulation's
    /// with its broad phase, the measures with some).
    fn send_layout(&self, scene: &Scene, world: &World) -> Result<(), RecordingError> {
        use re_sdk::blueprint::components::PanelState;
        use re_sdk::blueprint::{
            Blueprint, BlueprintActivation, BlueprintOpts, BlueprintPanel, ContainerLike,
            Horizontal, SelectionPanel, Spatial3DView, TimeSeriesView, Vertical,
        };
        let plots = |name: &str, paths: &[&str]| -> ContainerLike {
            TimeSeriesView::new(name)
                .with_contents(paths.iter().map(|p| format!("+ /plots/{p}")))
                .into()
        };
        let mut column = vec![
            plots("kinetic energy (J)", &["kinetic_energy"]),
            plots("contacts", &["contacts"]),
            plots(
                "overlap / ξ_m",
                &["mean_overlap_over_xi_m", "max_overlap_over_xi_m"],
            ),
        ];
        if triangulated(world) {
            column.push(plots(
                "triangulation",
                &[
                    "triangulation_edges",
                    "triangulation_flips",
                    "broad_phase_rebuilds",
                ],
            ));
        } else {
            column.push(plots(
                "broad phase",
                &["candidate_pairs", "broad_phase_rebuilds"],
            ));
        }
        if !scene.measures.is_empty() {
            column.push(plots("measures", &["measures/**"]));
        }
        column.push(plots("wall time per step (s)", &["wall_seconds_per_step"]));
        let grains = Spatial3DView::new("grains")
            .with_origin("/")
            .with_contents(["+ /**", "- /plots/**"]);
        let layout = Horizontal::new([grains.into(), Vertical::new(column).into()])
            .with_column_shares([3.0, 1.0]);
        self.stream
            .send_blueprint_opts(&BlueprintOpts {
                // The side panels folded: the window is the grains' and
                // the plots'.
                blueprint: Blueprint::new(layout)
                    .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
                    .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed)),
                activation: BlueprintActivation::default(),
            })
            .map_err(|e| RecordingError(e.to_string()))
    }

    fn log_species(
        &self,
        path: &str,
        s: &SpeciesData,
        ids: &[usize],
        b: &Particles,
        colors: Vec<Color>,
    ) -> Result<(), RecordingError> {
        let r = s.shape.radius() as f32;
        match s.shape.skeleton() {
            Skeleton::Point(_) => {
                let points = Points3D::new(ids.iter().map(|&i| v3(b.position[i])))
                    .with_radii(std::iter::repeat_n(r, ids.len()))
                    .with_colors(colors);
                self.log(path, &points)
            }
            Skeleton::Segment([p0, p1]) => {
                let ends = |p: &DVec3| -> Vec<Vec3> {
                    ids.iter()
                        .map(|&i| v3(b.position[i] + b.orientation[i] * *p))
                        .collect()
                };
                let capsules = Capsules3D::from_endpoints_and_radii(
                    ends(p0),
                    ends(p1),
                    std::iter::repeat_n(r, ids.len()),
                )
                .with_colors(colors);
                self.log(path, &capsules)
            }
            _ => {
                let poses = InstancePoses3D::new()
                    .with_translations(ids.iter().map(|&i| v3(b.position[i])))
                    .with_quaternions(ids.iter().map(|&i| quat(b.orientation[i])));
                self.log(path, &poses)
            }
        }
    }

    /// Flush everything written so far to its sink.
    pub fn flush(&self) -> Result<(), RecordingError> {
        self.stream
            .flush_with_timeout(self.flush_wait)
            .map_err(|e| RecordingError(e.to_string()))
    }
}
