//! The rendering camera: pinhole intrinsics and a world pose.

use super::scene::{add, cross, dot, norm, scale, sub};
use crate::geometry::PinholeCamera;
use crate::{Error, Result};

/// Largest image side the renderer accepts (keeps pixel indices and coordinates exact in f32).
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// A posed pinhole camera. Camera frame x right, y down, z forward; a world point P is at
/// `R·(P − C)` in the camera frame and projects to `(fx·X/Z + cx, fy·Y/Z + cy)`, pixel (0, 0)
/// being the centre of the top-left pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderCamera {
    /// Intrinsics and image size (px).
    pub intrinsics: PinholeCamera,
    /// R: camera_from_world.
    pub rotation_camera_from_world: [[f64; 3]; 3],
    /// C, in world metres.
    pub camera_centre_world: [f64; 3],
}

fn transpose(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut t = [[0.0; 3]; 3];
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            t[j][i] = *v;
        }
    }
    t
}

fn mul(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

impl RenderCamera {
    /// From the camera's orientation in the world (columns: the camera's x, y, z axes in world
    /// coordinates) and its centre.
    pub fn new(
        intrinsics: PinholeCamera,
        rotation_world_from_camera: [[f64; 3]; 3],
        camera_centre_world: [f64; 3],
    ) -> Result<Self> {
        let camera = Self {
            intrinsics,
            rotation_camera_from_world: transpose(rotation_world_from_camera),
            camera_centre_world,
        };
        camera.validate()?;
        Ok(camera)
    }

    /// A level camera at `centre_world` whose optical axis has heading `heading_rad` about the
    /// vertical y axis: 0 looks along +z, positive turns toward +x (`sim::PlanarPose`'s
    /// convention, whose `camera_from_world` this reproduces for a centre at y = 0).
    pub fn from_heading(
        intrinsics: PinholeCamera,
        centre_world: [f64; 3],
        heading_rad: f64,
    ) -> Result<Self> {
        let (s, c) = heading_rad.sin_cos();
        let camera = Self {
            intrinsics,
            rotation_camera_from_world: [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]],
            camera_centre_world: centre_world,
        };
        camera.validate()?;
        Ok(camera)
    }

    /// A camera at `eye` looking at `target`, image "up" as close to `up_world` as possible
    /// (in this crate's y-down world, up is (0, −1, 0)).
    pub fn look_at(
        intrinsics: PinholeCamera,
        eye: [f64; 3],
        target: [f64; 3],
        up_world: [f64; 3],
    ) -> Result<Self> {
        let f = sub(target, eye);
        let right = cross(f, up_world);
        let (nf, nr) = (norm(f), norm(right));
        if !(nf > 1e-12 && nr > 1e-12 * nf * norm(up_world)) {
            return Err(Error::InvalidInput(format!(
                "look_at needs eye ≠ target and a view direction not along up \
                 (eye {eye:?}, target {target:?}, up {up_world:?})"
            )));
        }
        let z = scale(f, 1.0 / nf);
        let x = scale(right, 1.0 / nr);
        let y = cross(z, x);
        let camera = Self {
            intrinsics,
            rotation_camera_from_world: [x, y, z],
            camera_centre_world: eye,
        };
        camera.validate()?;
        Ok(camera)
    }

    /// Intrinsics in range (finite, focal lengths in [1e-3, 1e7] px, |principal point| ≤ 1e7,
    /// size 1..=8192 per side), a finite rotation orthonormal within 1e-6 with det +1, a finite
    /// centre.
    pub fn validate(&self) -> Result<()> {
        let k = &self.intrinsics;
        if !(k.fx >= 1e-3 && k.fx <= 1e7 && k.fy >= 1e-3 && k.fy <= 1e7) {
            return Err(Error::InvalidInput(format!(
                "focal lengths must be in [1e-3, 1e7] px, got fx={}, fy={}",
                k.fx, k.fy
            )));
        }
        if !(k.cx.abs() <= 1e7 && k.cy.abs() <= 1e7) {
            return Err(Error::InvalidInput(format!(
                "principal point must be finite and within ±1e7 px, got ({}, {})",
                k.cx, k.cy
            )));
        }
        let sides = 1..=MAX_IMAGE_SIDE;
        if !(sides.contains(&k.width) && sides.contains(&k.height)) {
            return Err(Error::InvalidInput(format!(
                "image size must be 1..={MAX_IMAGE_SIDE} per side, got {}x{}",
                k.width, k.height
            )));
        }
        let r = &self.rotation_camera_from_world;
        if !r.iter().flatten().all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "camera rotation must be finite, got {r:?}"
            )));
        }
        for i in 0..3 {
            for j in 0..3 {
                let expected = if i == j { 1.0 } else { 0.0 };
                if !((dot(r[i], r[j]) - expected).abs() <= 1e-6) {
                    return Err(Error::InvalidInput(format!(
                        "camera rotation must be orthonormal, got {r:?}"
                    )));
                }
            }
        }
        if !(dot(cross(r[0], r[1]), r[2]) > 0.0) {
            return Err(Error::InvalidInput(format!(
                "camera rotation must be proper (det +1), got {r:?}"
            )));
        }
        if !self.camera_centre_world.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "camera centre must be finite, got {:?}",
                self.camera_centre_world
            )));
        }
        Ok(())
    }

    /// A world point in the camera frame.
    pub fn camera_from_world(&self, world: [f64; 3]) -> [f64; 3] {
        mul(
            &self.rotation_camera_from_world,
            sub(world, self.camera_centre_world),
        )
    }

    /// A camera-frame point in the world.
    pub fn world_from_camera(&self, camera: [f64; 3]) -> [f64; 3] {
        add(
            mul(&transpose(self.rotation_camera_from_world), camera),
            self.camera_centre_world,
        )
    }

    /// Pixel of a world point; `None` behind the camera (z ≤ 0). Not limited to the image.
    pub fn project(&self, world: [f64; 3]) -> Option<[f64; 2]> {
        self.intrinsics.project(self.camera_from_world(world))
    }

    /// The world point at `depth` (along the optical axis) that projects to `pixel`: with a
    /// depth from [`super::render_cpu_depth`], the surface point seen there.
    pub fn unproject(&self, pixel: [f64; 2], depth: f64) -> [f64; 3] {
        self.world_from_camera(self.intrinsics.unproject(pixel, depth))
    }
}
