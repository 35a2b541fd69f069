//! Unicycle kinematics: ẋ = v sin θ, ż = v cos θ, θ̇ = ω (defined in `control::planar`).

pub use crate::control::planar::integrate_unicycle as integrate;
