//! A calibrated camera at a known pose: the pinhole intrinsics plus `camera_from_world`.
//! Both manipulator laws reason with it (the fixed cameras, the mobile camera's odometry).

use nalgebra::{Isometry3, Point3, Vector3};

use crate::geometry::PinholeCamera;

/// A pinhole camera at a known pose in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PosedCamera {
    /// Pinhole intrinsics (px).
    pub intrinsics: PinholeCamera,
    /// Transform from world to camera coordinates (camera x right, y down, z forward; m).
    pub camera_from_world: Isometry3<f64>,
}

impl PosedCamera {
    /// A camera from its intrinsics and pose.
    pub fn new(intrinsics: PinholeCamera, camera_from_world: Isometry3<f64>) -> Self {
        Self {
            intrinsics,
            camera_from_world,
        }
    }

    /// A camera at `eye` whose optical axis points at `target`, image x axis horizontal
    /// (perpendicular to `up`) and image y axis pointing down (against `up`). None when the
    /// view direction is parallel to `up`.
    pub fn looking_at(
        intrinsics: PinholeCamera,
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
    ) -> Option<Self> {
        let z = (target - eye).try_normalize(1e-12)?;
        let x = z.cross(&up).try_normalize(1e-9)?;
        let y = z.cross(&x);
        let rotation = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_rows(&[
            x.transpose(),
            y.transpose(),
            z.transpose(),
        ]));
        let rotation = nalgebra::UnitQuaternion::from_rotation_matrix(&rotation);
        let camera_from_world = Isometry3::from_parts(
            nalgebra::Translation3::from(-(rotation * eye.coords)),
            rotation,
        );
        Some(Self::new(intrinsics, camera_from_world))
    }

    /// Optical centre in the world frame.
    pub fn centre_world(&self) -> Point3<f64> {
        self.camera_from_world.inverse() * Point3::origin()
    }

    /// Pixel of a world point, or None when it is not in front of the camera. Pixels outside
    /// the image are still returned; see [`PosedCamera::in_image`].
    pub fn project(&self, point_world: &Point3<f64>) -> Option<[f64; 2]> {
        let p = self.camera_from_world * point_world;
        if p.z <= 1e-9 {
            return None;
        }
        self.intrinsics.project([p.x, p.y, p.z])
    }

    /// Pixel of a world point when it is in front and on the sensor.
    pub fn observe(&self, point_world: &Point3<f64>) -> Option<[f64; 2]> {
        self.project(point_world).filter(|p| self.in_image(*p))
    }

    /// Whether a pixel lies on the sensor.
    pub fn in_image(&self, pixel: [f64; 2]) -> bool {
        self.intrinsics.contains(pixel)
    }

    /// ∂pixel/∂point_world (rows u then v); None behind the camera.
    pub fn projection_jacobian(&self, point_world: &Point3<f64>) -> Option<[Vector3<f64>; 2]> {
        let p = self.camera_from_world * point_world;
        if p.z <= 1e-9 {
            return None;
        }
        let m = self
            .camera_from_world
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let row = |i: usize| Vector3::new(m[(i, 0)], m[(i, 1)], m[(i, 2)]);
        let (i_axis, j_axis, k_axis) = (row(0), row(1), row(2));
        let du = (i_axis - k_axis * (p.x / p.z)) * (self.intrinsics.fx / p.z);
        let dv = (j_axis - k_axis * (p.y / p.z)) * (self.intrinsics.fy / p.z);
        Some([du, dv])
    }

    /// Unit direction (world frame) of the ray of view through a pixel.
    pub fn ray_world(&self, pixel: [f64; 2]) -> Vector3<f64> {
        self.camera_from_world.inverse().rotation * self.intrinsics.bearing(pixel)
    }
}
