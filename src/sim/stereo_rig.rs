//! Two fixed cameras watching a Cartesian robot (eye-to-hand), the table that defines the
//! target, noisy detections, and the approximate camera model a controller is given.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::control::binocular::{PosedCamera, StereoModel};
use crate::geometry::rng::CounterRng;
use crate::geometry::PinholeCamera;
use crate::Result;

/// The rig of the scenario: two 640×480 cameras (f = 800 px), 1.2 m apart, 1.75 m from the
/// workspace, looking at it from the front and above.
pub fn default_rig() -> Result<StereoModel> {
    let intrinsics = PinholeCamera::new(800.0, 800.0, 319.5, 239.5, 640, 480)?;
    let look = Point3::new(0.0, 0.0, 0.15);
    let camera = |eye: Point3<f64>| {
        PosedCamera::looking_at(intrinsics, eye, look, Vector3::z())
            .ok_or_else(|| crate::Error::InvalidConfig("camera looks straight up or down".into()))
    };
    StereoModel::new([
        camera(Point3::new(-0.6, -1.4, 1.0))?,
        camera(Point3::new(0.6, -1.4, 1.0))?,
    ])
}

/// How far the controller's camera model is from the truth.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ModelError {
    /// Factor on each camera's focal lengths.
    pub focal_scale: [f64; 2],
    /// Each camera's orientation is turned by this angle about a seeded random axis.
    pub rotation_error_rad: f64,
    /// Factor on the baseline (camera 2 moves along the line joining the centres).
    pub baseline_scale: f64,
}

impl ModelError {
    /// No error: the law's model is the true rig.
    pub fn exact() -> Self {
        Self {
            focal_scale: [1.0, 1.0],
            rotation_error_rad: 0.0,
            baseline_scale: 1.0,
        }
    }

    /// The approximate model: focal lengths off by 10 %, each camera's orientation off
    /// by 3°, baseline off by 5 %.
    pub fn approximate() -> Self {
        Self {
            focal_scale: [1.1, 0.9],
            rotation_error_rad: 3f64.to_radians(),
            baseline_scale: 1.05,
        }
    }

    /// The model the controller believes: the true rig with these errors.
    pub fn apply(&self, truth: &StereoModel, seed: u64) -> Result<StereoModel> {
        let mut rng = CounterRng::new(seed, 0x6d6f_6465_6c65_7272);
        let c1 = truth.cameras[0].centre_world();
        let c2 = truth.cameras[1].centre_world();
        let c2_model = c1 + (c2 - c1) * self.baseline_scale;
        let mut cameras = truth.cameras;
        for (n, cam) in cameras.iter_mut().enumerate() {
            cam.intrinsics.fx *= self.focal_scale[n];
            cam.intrinsics.fy *= self.focal_scale[n];
            let axis = random_unit(&mut rng);
            let turn = UnitQuaternion::from_scaled_axis(axis * self.rotation_error_rad);
            let rotation = turn * cam.camera_from_world.rotation;
            let centre = if n == 0 { c1 } else { c2_model };
            cam.camera_from_world =
                Isometry3::from_parts(Translation3::from(-(rotation * centre.coords)), rotation);
        }
        StereoModel::new(cameras)
    }
}

/// A uniformly distributed unit vector.
pub fn random_unit(rng: &mut CounterRng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        if let Some(u) = v.try_normalize(1e-9) {
            return u;
        }
    }
}

/// A rectangular table whose centre is the target; corners in order around it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Table {
    /// The four corners, in order around the table (world frame, m).
    pub corners: [Point3<f64>; 4],
}

impl Table {
    /// A 0.5 m × 0.4 m table top at height 0, centred at `centre`.
    pub fn centred_at(centre: Point3<f64>) -> Self {
        let (hx, hy) = (0.25, 0.2);
        let c = |dx: f64, dy: f64| Point3::new(centre.x + dx, centre.y + dy, centre.z);
        Self {
            corners: [c(-hx, -hy), c(hx, -hy), c(hx, hy), c(-hx, hy)],
        }
    }

    /// The centre of the table: the mean of its corners (world frame, m).
    pub fn centre(&self) -> Point3<f64> {
        Point3::from(
            (self.corners[0].coords
                + self.corners[1].coords
                + self.corners[2].coords
                + self.corners[3].coords)
                * 0.25,
        )
    }
}

/// Detection of a point in one camera: its projection plus Gaussian pixel noise, or None when
/// it is behind the camera or off the sensor.
pub fn detect(
    camera: &PosedCamera,
    point: &Point3<f64>,
    noise_px: f64,
    rng: &mut CounterRng,
) -> Option<[f64; 2]> {
    let p = camera.observe(point)?;
    Some([
        p[0] + noise_px * rng.normal(),
        p[1] + noise_px * rng.normal(),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn approximate_model_has_the_stated_errors() {
        let truth = default_rig().unwrap();
        let model = ModelError::approximate().apply(&truth, 7).unwrap();
        assert!((model.baseline_m() / truth.baseline_m() - 1.05).abs() < 1e-9);
        for n in 0..2 {
            let (t, m) = (&truth.cameras[n], &model.cameras[n]);
            let angle = t
                .camera_from_world
                .rotation
                .angle_to(&m.camera_from_world.rotation);
            assert!((angle - 3f64.to_radians()).abs() < 1e-9);
            assert!((m.intrinsics.fx / t.intrinsics.fx - [1.1, 0.9][n]).abs() < 1e-12);
        }
        let exact = ModelError::exact().apply(&truth, 7).unwrap();
        let p = Point3::new(0.1, 0.0, 0.2);
        assert!((exact.project(&p).unwrap() - truth.project(&p).unwrap()).norm() < 1e-9);
    }

    #[test]
    fn workspace_and_table_are_in_view() {
        let rig = default_rig().unwrap();
        let table = Table::centred_at(Point3::new(0.03, 0.02, 0.0));
        for cam in &rig.cameras {
            for c in &table.corners {
                assert!(cam.observe(c).is_some());
            }
            for corner in [
                [-0.3, -0.3, 0.0],
                [0.3, 0.3, 0.4],
                [-0.3, 0.3, 0.4],
                [0.3, -0.3, 0.0],
            ] {
                assert!(cam.observe(&Point3::from(corner)).is_some(), "{corner:?}");
            }
        }
    }
}
