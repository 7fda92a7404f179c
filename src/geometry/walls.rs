//! Walls: planes, cylinders and funnels, their prescribed rigid motions,
//! and the distances of points and posed skeletons to them.

use glam::{DQuat, DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::mass::any_perpendicular;

/// A wall, as the narrow phase sees it (at the current time, for a moving
/// wall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wall {
    /// Half-space {x : (x − point)·normal ≥ 0}.
    Plane {
        /// A point of the plane.
        point: DVec3,
        /// Unit inward normal.
        normal: DVec3,
    },
    /// Inside of the infinite cylinder of radius `radius` about the line
    /// through `centre` along `axis`.
    Cylinder {
        /// A point of the axis.
        centre: DVec3,
        /// Unit axis direction.
        axis: DVec3,
        /// Radius.
        radius: f64,
    },
    /// A thin conical shell, solid on both sides (a funnel or hopper): the
    /// surface swept around `axis` through `outlet` by the segment from
    /// radius `outlet_radius` at height 0 to `top_radius` at `height` along
    /// `axis`. Open at both ends.
    Funnel {
        /// Centre of the outlet circle.
        outlet: DVec3,
        /// Unit axis, from the outlet towards the wide end.
        axis: DVec3,
        /// Radius at the outlet.
        outlet_radius: f64,
        /// Radius at the wide end.
        top_radius: f64,
        /// Distance from the outlet to the wide end along `axis`.
        height: f64,
    },
}

impl Wall {
    /// This wall moved rigidly: rotated by `turn` about `centre`, then
    /// translated by `shift`.
    pub fn moved(&self, centre: DVec3, turn: DQuat, shift: DVec3) -> Wall {
        let at = |p: DVec3| centre + turn * (p - centre) + shift;
        match *self {
            Wall::Plane { point, normal } => Wall::Plane {
                point: at(point),
                normal: turn * normal,
            },
            Wall::Cylinder {
                centre: c,
                axis,
                radius,
            } => Wall::Cylinder {
                centre: at(c),
                axis: turn * axis,
                radius,
            },
            Wall::Funnel {
                outlet,
                axis,
                outlet_radius,
                top_radius,
                height,
            } => Wall::Funnel {
                outlet: at(outlet),
                axis: turn * axis,
                outlet_radius,
                top_radius,
                height,
            },
        }
    }
}

/// A wall's prescribed rigid motion (the wall is not pushed back by the
/// particles).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Motion {
    /// Rotation at `rate` rad/s (right-handed) about the line through
    /// `centre` along `axis`: a rotating drum, a stirrer.
    Spin {
        /// A point of the rotation axis.
        centre: DVec3,
        /// Axis direction (normalised when the scene is built).
        axis: DVec3,
        /// Angular speed, rad/s.
        rate: f64,
    },
    /// Translation by `amplitude`·sin(2π·`frequency`·t) along `direction`:
    /// a shaken box.
    Shake {
        /// Direction (normalised when the scene is built).
        direction: DVec3,
        /// Amplitude, m.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
    },
}

impl Motion {
    /// This motion with unit directions, as the engine uses it.
    pub fn normalised(self) -> Motion {
        match self {
            Motion::Spin { centre, axis, rate } => Motion::Spin {
                centre,
                axis: axis.normalize(),
                rate,
            },
            Motion::Shake {
                direction,
                amplitude,
                frequency,
            } => Motion::Shake {
                direction: direction.normalize(),
                amplitude,
                frequency,
            },
        }
    }

    /// At time `t`: (rotation centre, rotation, translation) carrying the
    /// wall from its scene pose, and (linear velocity, angular velocity)
    /// of the wall's material, about the same centre.
    pub fn at(&self, t: f64) -> ((DVec3, DQuat, DVec3), (DVec3, DVec3)) {
        match *self {
            Motion::Spin { centre, axis, rate } => (
                (centre, DQuat::from_axis_angle(axis, rate * t), DVec3::ZERO),
                (DVec3::ZERO, axis * rate),
            ),
            Motion::Shake {
                direction,
                amplitude,
                frequency,
            } => {
                let w = std::f64::consts::TAU * frequency;
                (
                    (
                        DVec3::ZERO,
                        DQuat::IDENTITY,
                        direction * amplitude * (w * t).sin(),
                    ),
                    (direction * amplitude * w * (w * t).cos(), DVec3::ZERO),
                )
            }
        }
    }
}

/// Distance of point `p` to a wall's surface, signed (negative beyond a
/// plane or outside a cylinder; a funnel's shell is solid on both sides, so
/// never negative), and the unit normal from `p` towards the surface.
#[inline]
pub fn point_to_wall(wall: &Wall, p: DVec3) -> (f64, DVec3) {
    // The component of x across a unit axis, and its length.
    let across = |x: DVec3, axis: DVec3| x - axis * x.dot(axis);
    match *wall {
        Wall::Plane { point, normal } => ((p - point).dot(normal), -normal),
        Wall::Cylinder {
            centre,
            axis,
            radius,
        } => {
            let radial = across(p - centre, axis);
            let len = radial.length();
            let normal = if len > 0.0 {
                radial / len
            } else {
                any_perpendicular(axis)
            };
            (radius - len, normal)
        }
        Wall::Funnel {
            outlet,
            axis,
            outlet_radius,
            top_radius,
            height,
        } => {
            // In the meridian half-plane of p: (ρ, s) against the segment
            // from (outlet_radius, 0) to (top_radius, height).
            let rel = p - outlet;
            let s = rel.dot(axis);
            let radial = across(rel, axis);
            let rho = radial.length();
            let e = if rho > 0.0 {
                radial / rho
            } else {
                any_perpendicular(axis)
            };
            let (a, b) = (
                DVec2::new(outlet_radius, 0.0),
                DVec2::new(top_radius, height),
            );
            let ab = b - a;
            let here = DVec2::new(rho, s);
            let t = ((here - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
            let gap = a + ab * t - here;
            let d = gap.length();
            let normal = if d > 0.0 {
                (e * gap.x + axis * gap.y) / d
            } else {
                // On the shell: its normal, towards the axis side.
                let n = DVec2::new(ab.y, -ab.x).normalize();
                e * n.x + axis * n.y
            };
            (d, normal)
        }
    }
}

/// How far point `p` may move and stay certainly further than `margin` > 0
/// from a wall's surface on its inner side, `None` when it is not certainly
/// that far now (the caller then measures). Told without a square root when
/// `None`. The room is less a relative 1e-9 of the lengths involved, far
/// above the rounding of the test, so that a point within it of `p` would
/// pass the same test.
#[inline]
pub fn clearance(wall: &Wall, p: DVec3, margin: f64) -> Option<f64> {
    let l1 = |v: DVec3| v.abs().element_sum();
    match *wall {
        Wall::Plane { point, normal } => {
            let gap = (p - point).dot(normal) - margin;
            (gap > 0.0).then(|| gap - 1e-9 * (l1(p) + l1(point) + margin))
        }
        Wall::Cylinder {
            centre,
            axis,
            radius,
        } => {
            let rel = p - centre;
            let radial = rel - axis * rel.dot(axis);
            // Inside radius − margin by a relative 1e-9, for rounding.
            let inner = (radius - margin) * (1.0 - 1e-9);
            let len2 = radial.length_squared();
            (inner > 0.0 && len2 < inner * inner)
                .then(|| inner - len2.sqrt() - 1e-9 * (l1(p) + l1(centre) + radius))
        }
        Wall::Funnel { .. } => None,
    }
}

/// Signed distance of a posed skeleton to a wall's surface: its closest
/// vertex's (exact for planes and the inside of cylinders, whose distance
/// is concave along the skeleton; a funnel's shell is curved on both sides,
/// and a skeleton straddling its rim is measured at its vertices).
#[inline]
pub fn wall_distance(wall: &Wall, v: &[DVec3]) -> f64 {
    v.iter()
        .map(|p| point_to_wall(wall, *p).0)
        .fold(f64::INFINITY, f64::min)
}
