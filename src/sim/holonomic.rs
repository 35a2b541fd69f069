//! Holonomic planar base kinematics (defined in `control::planar`).

pub use crate::control::planar::integrate_holonomic as integrate;
