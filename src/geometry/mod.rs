#![deny(unused_results)]
//! The pure geometry of spherosimplices: shapes, closest points of skeletons,
//! exact mass properties and covering spheres. Nothing here knows of the ECS,
//! the schedule or a scene.

pub mod closest;
pub mod covering;
pub mod mass;
pub mod shape;
pub mod walls;

pub use closest::{Closest, closest_points};
pub use covering::{CoveringSphere, cover_species};
pub use mass::MassProperties;
pub use shape::{ShapeError, Skeleton, SkeletonKind, Spherosimplex};
