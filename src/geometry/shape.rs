//! Spherosimplex shapes: a skeleton (point, segment, triangle, tetrahedron)
//! swept by a ball of radius r. This module builds and validates shapes; it
//! never poses them (that is the engine's job) and never samples them.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::mass::MassProperties;

/// Why a shape was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ShapeError {
    /// The ball radius r must be finite and strictly positive.
    #[error("radius must be finite and > 0, got {0}")]
    Radius(f64),
    /// A size parameter (l, or a target diameter) must be finite and > 0.
    #[error("{name} must be finite and > 0, got {value}")]
    Size {
        /// Which parameter.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("skeleton vertex {0} is not finite")]
    NonFinite(usize),
    /// The skeleton has lower dimension than its kind: a zero-length segment,
    /// collinear triangle or flat tetrahedron. We reject instead of reducing so
    /// that a scene never silently changes a particle's kind.
    #[error("degenerate {kind}: {why}")]
    Degenerate {
        /// Skeleton kind.
        kind: SkeletonKind,
        /// What is degenerate.
        why: &'static str,
    },
}

/// The four kinds of skeleton.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SkeletonKind {
    /// A point: the particle is a sphere.
    Point,
    /// A segment: a spherosegment (spherocylinder, capsule).
    Segment,
    /// A triangle: a spherotriangle.
    Triangle,
    /// A tetrahedron: a spherotetrahedron.
    Tetrahedron,
}

impl SkeletonKind {
    /// Number of vertices of a skeleton of this kind.
    pub fn vertex_count(self) -> usize {
        match self {
            SkeletonKind::Point => 1,
            SkeletonKind::Segment => 2,
            SkeletonKind::Triangle => 3,
            SkeletonKind::Tetrahedron => 4,
        }
    }
}

impl std::fmt::Display for SkeletonKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self {
            SkeletonKind::Point => "point",
            SkeletonKind::Segment => "segment",
            SkeletonKind::Triangle => "triangle",
            SkeletonKind::Tetrahedron => "tetrahedron",
        };
        f.write_str(name)
    }
}

/// The skeleton s of a particle: a simplex, vertices in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Skeleton {
    /// A point.
    Point(DVec3),
    /// A segment.
    Segment([DVec3; 2]),
    /// A triangle.
    Triangle([DVec3; 3]),
    /// A tetrahedron.
    Tetrahedron([DVec3; 4]),
}

/// Relative size below which a skeleton counts as degenerate: the measure of
/// the simplex compared with its diameter to the power of its dimension.
const DEGENERACY: f64 = 1e-9;

impl Skeleton {
    /// Build a skeleton from 1 to 4 vertices.
    ///
    /// # Panics
    /// If `vertices` is empty or has more than four points (a caller bug).
    pub fn from_vertices(vertices: &[DVec3]) -> Skeleton {
        match *vertices {
            [a] => Skeleton::Point(a),
            [a, b] => Skeleton::Segment([a, b]),
            [a, b, c] => Skeleton::Triangle([a, b, c]),
            [a, b, c, d] => Skeleton::Tetrahedron([a, b, c, d]),
            _ => panic!("a skeleton has 1 to 4 vertices, got {}", vertices.len()),
        }
    }

    /// The kind of this skeleton.
    pub fn kind(&self) -> SkeletonKind {
        match self {
            Skeleton::Point(_) => SkeletonKind::Point,
            Skeleton::Segment(_) => SkeletonKind::Segment,
            Skeleton::Triangle(_) => SkeletonKind::Triangle,
            Skeleton::Tetrahedron(_) => SkeletonKind::Tetrahedron,
        }
    }

    /// The vertices, in order.
    pub fn vertices(&self) -> &[DVec3] {
        match self {
            Skeleton::Point(p) => std::slice::from_ref(p),
            Skeleton::Segment(v) => v,
            Skeleton::Triangle(v) => v,
            Skeleton::Tetrahedron(v) => v,
        }
    }

    fn vertices_mut(&mut self) -> &mut [DVec3] {
        match self {
            Skeleton::Point(p) => std::slice::from_mut(p),
            Skeleton::Segment(v) => v,
            Skeleton::Triangle(v) => v,
            Skeleton::Tetrahedron(v) => v,
        }
    }

    /// The skeleton with every vertex mapped by `f`.
    pub fn map(&self, f: impl Fn(DVec3) -> DVec3) -> Skeleton {
        let mut out = *self;
        for v in out.vertices_mut() {
            *v = f(*v);
        }
        out
    }

    /// Posed copy: rotated by `orientation`, then translated to `position`.
    pub fn posed(&self, position: DVec3, orientation: DQuat) -> Skeleton {
        self.map(|v| position + orientation * v)
    }

    /// Largest distance from the origin of the body frame to a vertex.
    pub fn extent(&self) -> f64 {
        self.vertices()
            .iter()
            .map(|v| v.length())
            .fold(0.0, f64::max)
    }

    /// Refuse non-finite vertices and skeletons of lower dimension than their
    /// kind (see [`ShapeError::Degenerate`]).
    pub fn validate(&self) -> Result<(), ShapeError> {
        let v = self.vertices();
        if let Some(i) = v.iter().position(|p| !p.is_finite()) {
            return Err(ShapeError::NonFinite(i));
        }
        let diameter = v
            .iter()
            .flat_map(|a| v.iter().map(move |b| (*a - *b).length()))
            .fold(0.0, f64::max);
        let kind = self.kind();
        let degenerate = |why| Err(ShapeError::Degenerate { kind, why });
        match *self {
            Skeleton::Point(_) => Ok(()),
            Skeleton::Segment(_) if diameter == 0.0 => degenerate("zero length"),
            Skeleton::Segment(_) => Ok(()),
            Skeleton::Triangle([a, b, c]) => {
                let area2 = (b - a).cross(c - a).length();
                if area2 <= DEGENERACY * diameter * diameter {
                    degenerate("collinear vertices")
                } else {
                    Ok(())
                }
            }
            Skeleton::Tetrahedron([a, b, c, d]) => {
                let vol6 = (b - a).cross(c - a).dot(d - a).abs();
                if vol6 <= DEGENERACY * diameter.powi(3) {
                    degenerate("coplanar vertices")
                } else {
                    Ok(())
                }
            }
        }
    }

    /// Segment of half-length `l` along the body z axis, centred at the origin.
    pub fn regular_segment(l: f64) -> Skeleton {
        Skeleton::Segment([DVec3::new(0.0, 0.0, -l), DVec3::new(0.0, 0.0, l)])
    }

    /// Equilateral triangle in the body xy plane, centroid at the origin,
    /// `l` the distance from the centroid to each vertex.
    pub fn regular_triangle(l: f64) -> Skeleton {
        let at = |k: f64| {
            let a = std::f64::consts::TAU * k / 3.0;
            DVec3::new(l * a.cos(), l * a.sin(), 0.0)
        };
        Skeleton::Triangle([at(0.0), at(1.0), at(2.0)])
    }

    /// Regular tetrahedron, centroid at the origin, `l` the distance from the
    /// centroid to each vertex (circumradius).
    pub fn regular_tetrahedron(l: f64) -> Skeleton {
        let s = l / 3f64.sqrt();
        Skeleton::Tetrahedron([
            DVec3::new(s, s, s),
            DVec3::new(s, -s, -s),
            DVec3::new(-s, s, -s),
            DVec3::new(-s, -s, s),
        ])
    }

    /// The regular skeleton of `kind` with size parameter `l` (ignored for a
    /// point): half-length of a segment, circumradius of a triangle or
    /// tetrahedron.
    pub fn regular(kind: SkeletonKind, l: f64) -> Skeleton {
        match kind {
            SkeletonKind::Point => Skeleton::Point(DVec3::ZERO),
            SkeletonKind::Segment => Skeleton::regular_segment(l),
            SkeletonKind::Triangle => Skeleton::regular_triangle(l),
            SkeletonKind::Tetrahedron => Skeleton::regular_tetrahedron(l),
        }
    }
}

/// A spherosimplex: skeleton ⊕ ball of radius r, in its body frame (mass
/// centre at the origin, axes along principal axes of inertia: those of the
/// input frame when it is already principal, as for every regular shape),
/// with its exact mass properties per unit density.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spherosimplex {
    skeleton: Skeleton,
    radius: f64,
    volume: f64,
    /// Principal second moments of volume (inertia per unit density), in the
    /// body frame.
    principal_inertia: DVec3,
}

impl Spherosimplex {
    /// Build a spherosimplex from a skeleton given in any frame. The result is
    /// re-expressed in its principal body frame; [`Spherosimplex::with_frame`]
    /// gives the rotation and offset from the input frame.
    pub fn new(skeleton: Skeleton, radius: f64) -> Result<Spherosimplex, ShapeError> {
        Ok(Spherosimplex::with_frame(skeleton, radius)?.0)
    }

    /// As [`Spherosimplex::new`], also returning the body frame in the input
    /// frame: `input_point = centre + rotation * body_point`.
    pub fn with_frame(
        skeleton: Skeleton,
        radius: f64,
    ) -> Result<(Spherosimplex, DVec3, DQuat), ShapeError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(ShapeError::Radius(radius));
        }
        skeleton.validate()?;
        let props = MassProperties::of(&skeleton, radius);
        let centre = props.centre;
        let i = props.inertia;
        let off = i.x_axis.y.abs().max(i.x_axis.z.abs()).max(i.y_axis.z.abs());
        let trace = i.x_axis.x + i.y_axis.y + i.z_axis.z;
        // A skeleton already given in a principal frame keeps its axes (so
        // that a regular segment stays along z and a triangle in xy, as
        // documented); otherwise the frame turns onto the principal axes.
        let (moments, rotation) = if off <= 1e-12 * trace {
            (
                DVec3::new(i.x_axis.x, i.y_axis.y, i.z_axis.z),
                DQuat::IDENTITY,
            )
        } else {
            let (moments, axes) = props.principal();
            (moments, DQuat::from_mat3(&axes).normalize())
        };
        let inverse = rotation.inverse();
        let body = skeleton.map(|v| inverse * (v - centre));
        let shape = Spherosimplex {
            skeleton: body,
            radius,
            volume: props.volume,
            principal_inertia: moments,
        };
        Ok((shape, centre, rotation))
    }

    /// The regular shape of `kind` with size `l` and radius `r` (see
    /// [`Skeleton::regular`]).
    pub fn regular(kind: SkeletonKind, l: f64, r: f64) -> Result<Spherosimplex, ShapeError> {
        if kind != SkeletonKind::Point && !(l.is_finite() && l > 0.0) {
            return Err(ShapeError::Size {
                name: "l",
                value: l,
            });
        }
        Spherosimplex::new(Skeleton::regular(kind, l), r)
    }

    /// The regular shape of `kind` with elongation `l_over_r` (l / r) scaled
    /// so its volume equals that of a sphere of diameter `d`. The paper's
    /// experiments use d = 2 mm (eight times the volume of a 1 mm sphere).
    pub fn regular_with_volume_of_sphere(
        kind: SkeletonKind,
        l_over_r: f64,
        d: f64,
    ) -> Result<Spherosimplex, ShapeError> {
        if !(d.is_finite() && d > 0.0) {
            return Err(ShapeError::Size {
                name: "d",
                value: d,
            });
        }
        if kind != SkeletonKind::Point && !(l_over_r.is_finite() && l_over_r > 0.0) {
            return Err(ShapeError::Size {
                name: "l/r",
                value: l_over_r,
            });
        }
        let unit = MassProperties::of(&Skeleton::regular(kind, l_over_r), 1.0).volume;
        let target = std::f64::consts::PI * d * d * d / 6.0;
        let r = (target / unit).cbrt();
        Spherosimplex::regular(kind, l_over_r * r, r)
    }

    /// The skeleton in the body frame.
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// The radius r.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The volume (exact).
    pub fn volume(&self) -> f64 {
        self.volume
    }

    /// Principal moments of inertia per unit density (multiply by density for
    /// kg·m²), about the body axes.
    pub fn principal_inertia(&self) -> DVec3 {
        self.principal_inertia
    }

    /// The body-frame inertia tensor per unit density (diagonal).
    pub fn inertia(&self) -> DMat3 {
        DMat3::from_diagonal(self.principal_inertia)
    }

    /// Radius of the smallest ball about the mass centre containing the shape.
    pub fn bounding_radius(&self) -> f64 {
        self.skeleton.extent() + self.radius
    }
}

/// A closed mesh of skeleton ⊕ B(0, r) in the body frame: a subdivided
/// icosahedron of directions u mapped to the support point argmax_v(v·u) + r u.
pub fn rounded_mesh(
    skeleton: &Skeleton,
    r: f64,
    subdivisions: usize,
) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut dirs: Vec<DVec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut cache = std::collections::HashMap::new();
        let mut mid = |a: u32, b: u32, dirs: &mut Vec<DVec3>| {
            *cache.entry((a.min(b), a.max(b))).or_insert_with(|| {
                dirs.push((dirs[a as usize] + dirs[b as usize]).normalize());
                (dirs.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let (ab, bc, ca) = (
                mid(a, b, &mut dirs),
                mid(b, c, &mut dirs),
                mid(c, a, &mut dirs),
            );
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    let vertices = skeleton.vertices();
    let points = dirs
        .iter()
        .map(|u| {
            let top = vertices
                .iter()
                .copied()
                .max_by(|a, b| a.dot(*u).total_cmp(&b.dot(*u)))
                .expect("a skeleton has vertices");
            top + *u * r
        })
        .collect();
    (points, faces)
}
