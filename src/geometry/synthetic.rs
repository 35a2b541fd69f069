//! Seeded synthetic two-view scenes with known K, R, t for tests, benches and peer comparisons.
//!
//! Motion convention: `X_desired = R · X_current + t` (`desired_from_current`), camera frame
//! x right, y down, z forward. Then E = \[t\]ₓ R, F = K⁻ᵀ E K⁻¹ (so `x_dᵀ F x_c = 0`), the epipole
//! in the desired image is K·t and the one in the current image K·Rᵀ·t.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

use super::camera::PinholeCamera;
use super::rng::CounterRng;

/// Relative pose of the desired camera with respect to the current one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Rotation R of `X_desired = R X_current + t`.
    pub rotation: Rotation3<f64>,
    /// Translation t of `X_desired = R X_current + t`, metres.
    pub translation: Vector3<f64>,
}

impl Motion {
    /// A planar robot motion: rotation `yaw_rad` about the camera y axis, translation (tx, 0, tz).
    pub fn planar(yaw_rad: f64, tx_m: f64, tz_m: f64) -> Self {
        Self {
            rotation: Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_rad),
            translation: Vector3::new(tx_m, 0.0, tz_m),
        }
    }

    /// A general motion: rotation `angle_rad` about `axis`, translation `t`.
    pub fn general(axis: Vector3<f64>, angle_rad: f64, t: Vector3<f64>) -> Self {
        Self {
            rotation: Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle_rad),
            translation: t,
        }
    }

    /// The essential matrix \[t\]ₓ R.
    pub fn essential(&self) -> Matrix3<f64> {
        self.translation.cross_matrix() * self.rotation.matrix()
    }

    /// The true F for camera `k` (same camera in both views), unit Frobenius norm.
    pub fn fundamental(&self, camera: &PinholeCamera) -> Matrix3<f64> {
        let ki = camera.k_inv();
        let f = ki.transpose() * self.essential() * ki;
        f / f.norm()
    }

    /// True epipole in the current image (unit homogeneous), K·Rᵀ·t.
    pub fn epipole_current(&self, camera: &PinholeCamera) -> Vector3<f64> {
        (camera.k() * self.rotation.inverse() * self.translation).normalize()
    }

    /// True epipole in the desired image (unit homogeneous), K·t.
    pub fn epipole_desired(&self, camera: &PinholeCamera) -> Vector3<f64> {
        (camera.k() * self.translation).normalize()
    }
}

/// Where scene points come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Structure {
    /// Depths uniform in [near, far] metres along rays through uniform pixels.
    Volume {
        /// Nearest depth (m).
        near_m: f64,
        /// Farthest depth (m).
        far_m: f64,
    },
    /// `on_plane` of the inliers on the plane n·X = d (current frame), the rest in the volume.
    DominantPlane {
        /// Normal n of the plane n·X = d (current camera frame; unit for d to be in metres).
        normal: Vector3<f64>,
        /// d of the plane n·X = d (m); pixels whose ray meets the plane behind the camera are
        /// redrawn.
        distance_m: f64,
        /// How many of the inliers lie on the plane (the first ones generated).
        on_plane: usize,
        /// Nearest depth of the off-plane points (m).
        near_m: f64,
        /// Farthest depth of the off-plane points (m).
        far_m: f64,
    },
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneSpec {
    /// Intrinsics of both views.
    pub camera: PinholeCamera,
    /// Motion from the current to the desired camera.
    pub motion: Motion,
    /// Where the inlier scene points lie.
    pub structure: Structure,
    /// Correspondences in all, inliers and outliers.
    pub num_points: usize,
    /// Fraction of correspondences replaced by random pairs (in [0, 1)).
    pub outlier_ratio: f64,
    /// Gaussian noise σ per coordinate, both images, pixels.
    pub noise_px: f64,
    /// Seed of every random draw: same spec, same pair.
    pub seed: u64,
}

/// A generated correspondence set with its ground truth.
#[derive(Debug, Clone)]
pub struct SyntheticPair {
    /// The spec it was generated from.
    pub spec: SceneSpec,
    /// Pixels in the current image (px), `current[i] ↔ desired[i]`, in a shuffled order.
    pub current: Vec<[f64; 2]>,
    /// The corresponding pixels in the desired image (px).
    pub desired: Vec<[f64; 2]>,
    /// Ground-truth label: generated from a scene point (true) or a random pair (false).
    pub is_inlier: Vec<bool>,
    /// Whether the scene point lies on the dominant plane (false for outliers).
    pub on_plane: Vec<bool>,
    /// The true F (`x_desiredᵀ F x_current = 0`), unit Frobenius norm, from the noise-free motion.
    pub f_true: Matrix3<f64>,
    /// True epipole in the current image (unit homogeneous): `F · e = 0`.
    pub epipole_current: Vector3<f64>,
    /// True epipole in the desired image (unit homogeneous): `Fᵀ · e = 0`.
    pub epipole_desired: Vector3<f64>,
}

/// A 640×480 camera with f = 500 px, principal point at the image centre.
pub fn default_camera() -> PinholeCamera {
    PinholeCamera {
        fx: 500.0,
        fy: 500.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
    }
}

impl SceneSpec {
    /// A volume scene in front of the default camera, depths 2 to 10 m.
    pub fn new(motion: Motion, num_points: usize, outlier_ratio: f64, seed: u64) -> Self {
        Self {
            camera: default_camera(),
            motion,
            structure: Structure::Volume {
                near_m: 2.0,
                far_m: 10.0,
            },
            num_points,
            outlier_ratio,
            noise_px: 0.5,
            seed,
        }
    }

    /// Generates the scene. Points that leave the desired image or fall behind it are redrawn
    /// (up to a bounded number of attempts, after which fewer points are returned).
    pub fn generate(&self) -> SyntheticPair {
        let cam = self.camera;
        let mut rng = CounterRng::new(self.seed, 0x5ce7e);
        let num_outliers = (self.num_points as f64 * self.outlier_ratio).round() as usize;
        let num_inliers = self.num_points.saturating_sub(num_outliers);
        let (w, hgt) = (cam.width as f64, cam.height as f64);
        let uniform_pixel =
            |rng: &mut CounterRng| [rng.unit_f64() * (w - 1.0), rng.unit_f64() * (hgt - 1.0)];
        let mut current = Vec::with_capacity(self.num_points);
        let mut desired = Vec::with_capacity(self.num_points);
        let mut is_inlier = Vec::with_capacity(self.num_points);
        let mut on_plane = Vec::with_capacity(self.num_points);
        let r = self.motion.rotation;
        let t = self.motion.translation;
        let mut attempts = 0usize;
        while current.len() < num_inliers && attempts < 1000 * num_inliers.max(1) {
            attempts += 1;
            let px = uniform_pixel(&mut rng);
            let ray = Vector3::from(cam.unproject(px, 1.0));
            let (point, planar) = match self.structure {
                Structure::Volume { near_m, far_m } => {
                    (ray * (near_m + (far_m - near_m) * rng.unit_f64()), false)
                }
                Structure::DominantPlane {
                    normal,
                    distance_m,
                    on_plane: k,
                    near_m,
                    far_m,
                } => {
                    if current.len() < k {
                        let denom = normal.dot(&ray);
                        if denom.abs() < 1e-9 {
                            continue;
                        }
                        let s = distance_m / denom;
                        if !(s > 0.0) {
                            continue;
                        }
                        (ray * s, true)
                    } else {
                        (ray * (near_m + (far_m - near_m) * rng.unit_f64()), false)
                    }
                }
            };
            let q = r * point + t;
            let Some(pd) = cam.project([q[0], q[1], q[2]]) else {
                continue;
            };
            if !cam.contains(pd) {
                continue;
            }
            let n = self.noise_px;
            current.push([px[0] + n * rng.normal(), px[1] + n * rng.normal()]);
            desired.push([pd[0] + n * rng.normal(), pd[1] + n * rng.normal()]);
            is_inlier.push(true);
            on_plane.push(planar);
        }
        for _ in 0..num_outliers {
            current.push(uniform_pixel(&mut rng));
            desired.push(uniform_pixel(&mut rng));
            is_inlier.push(false);
            on_plane.push(false);
        }
        // Deterministic shuffle (Fisher–Yates) so that outliers are not grouped at the end.
        for i in (1..current.len()).rev() {
            let j = rng.below(i + 1);
            current.swap(i, j);
            desired.swap(i, j);
            is_inlier.swap(i, j);
            on_plane.swap(i, j);
        }
        SyntheticPair {
            spec: *self,
            current,
            desired,
            is_inlier,
            on_plane,
            f_true: self.motion.fundamental(&cam),
            epipole_current: self.motion.epipole_current(&cam),
            epipole_desired: self.motion.epipole_desired(&cam),
        }
    }
}

/// The named motions of the acceptance matrix.
pub fn named_motions() -> Vec<(&'static str, Motion)> {
    vec![
        ("forward", Motion::planar(0.0, 0.0, -0.6)),
        ("sideways", Motion::planar(0.0, 0.5, 0.0)),
        ("planar_turn", Motion::planar(0.15, 0.3, -0.4)),
        (
            "general",
            Motion::general(
                Vector3::new(0.3, 1.0, 0.2),
                0.2,
                Vector3::new(0.25, -0.15, 0.4),
            ),
        ),
    ]
}
