//! A 6-DOF camera on a robot's end effector, driven by a velocity screw `(v, ω)` expressed in
//! the camera frame, and the fixed wide-angle camera that sees the whole workspace.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::control::posed_camera::PosedCamera;
use crate::geometry::PinholeCamera;
use crate::Result;

/// The eye-in-hand camera: its intrinsics and where the robot holds it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FreeCamera {
    /// Pinhole intrinsics (px).
    pub intrinsics: PinholeCamera,
    /// Pose of the camera in the world (camera x right, y down, z forward; m).
    pub world_from_camera: Isometry3<f64>,
}

impl FreeCamera {
    /// The same camera as a [`PosedCamera`] (`camera_from_world`).
    pub fn posed(&self) -> PosedCamera {
        PosedCamera::new(self.intrinsics, self.world_from_camera.inverse())
    }

    /// Applies the screw for `dt_s`: the camera frame moves by the SE(3) exponential of
    /// `(v, ω)·dt` taken in its own frame, so a fixed point seen from the camera moves as
    /// `Ẋ = −v − ω × X`, the convention of the interaction matrices.
    pub fn apply_screw(&mut self, screw: &Vector6<f64>, dt_s: f64) {
        self.world_from_camera *= se3_exp(screw, dt_s);
    }

    /// Optical centre (world frame, m).
    pub fn centre_world(&self) -> Point3<f64> {
        self.world_from_camera * Point3::origin()
    }
}

/// `exp((v, ω)·dt)` as an isometry (exact for a screw held constant over the step).
pub fn se3_exp(screw: &Vector6<f64>, dt_s: f64) -> Isometry3<f64> {
    let v = Vector3::new(screw[0], screw[1], screw[2]) * dt_s;
    let w = Vector3::new(screw[3], screw[4], screw[5]) * dt_s;
    let angle = w.norm();
    let rotation = UnitQuaternion::from_scaled_axis(w);
    // Left Jacobian of SO(3): translation of the exponential.
    let translation = if angle < 1e-9 {
        v + w.cross(&v) * 0.5
    } else {
        let a = (1.0 - angle.cos()) / (angle * angle);
        let b = (angle - angle.sin()) / (angle * angle * angle);
        v + w.cross(&v) * a + w.cross(&w.cross(&v)) * b
    };
    Isometry3::from_parts(Translation3::from(translation), rotation)
}

/// The fixed eye-to-hand camera of the search scenario: wide angle (100° horizontal),
/// 640×480, 1.3 m above the floor, looking down at the workspace.
pub fn fixed_wide_camera() -> Result<PosedCamera> {
    let intrinsics = PinholeCamera::from_hfov(100f64.to_radians(), 640, 480)?;
    PosedCamera::looking_at(
        intrinsics,
        Point3::new(0.0, -0.8, 1.3),
        Point3::new(0.0, 0.8, 0.0),
        Vector3::z(),
    )
    .ok_or_else(|| crate::Error::InvalidConfig("fixed camera looks straight down".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn screw_moves_points_as_the_interaction_convention_says() {
        let intrinsics = PinholeCamera::from_hfov(1.0, 640, 480).unwrap();
        let mut cam = FreeCamera {
            intrinsics,
            world_from_camera: Isometry3::translation(0.1, 0.2, -1.0),
        };
        let p = Point3::new(0.3, -0.1, 0.5);
        let before = cam.world_from_camera.inverse() * p;
        let screw = Vector6::new(0.1, -0.2, 0.05, 0.3, -0.1, 0.2);
        let dt = 1e-5;
        cam.apply_screw(&screw, dt);
        let after = cam.world_from_camera.inverse() * p;
        let v = Vector3::new(screw[0], screw[1], screw[2]);
        let w = Vector3::new(screw[3], screw[4], screw[5]);
        let expected = -v - w.cross(&before.coords);
        assert!(((after - before) / dt - expected).norm() < 1e-4);
        // A pure rotation keeps the centre; a full turn comes back.
        let mut spin = cam;
        let c0 = spin.centre_world();
        spin.apply_screw(
            &Vector6::new(0.0, 0.0, 0.0, 0.0, std::f64::consts::TAU, 0.0),
            1.0,
        );
        assert!((spin.centre_world() - c0).norm() < 1e-12);
    }
}
