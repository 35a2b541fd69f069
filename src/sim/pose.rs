//! Planar pose of a camera-carrying base in the goal camera's frame (defined in `control`,
//! where the laws use it for odometry).

pub use crate::control::planar::{wrap_angle, PlanarPose};
