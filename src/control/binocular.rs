//! Binocular eye-to-hand set-point control of a 3-DOF Cartesian robot (paper 002).
//!
//! Two fixed cameras see the end-effector point `r`; the measured output is
//! `y = G(r) ∈ R⁴` (pixel coordinates in camera 1 then camera 2). The target is given in image
//! space by an invariant target map (here: the centre of a quadrilateral table, the intersection
//! of the diagonals of its image, which perspective preserves), so `y = y*` implies `r = r*`
//! whatever the true camera model. The law is
//!
//! ```text
//! u = −η(y) · λ · Q · Jᵀ · ȳ,   ȳ = y − y*,   Q = (JᵀJ)⁻¹,
//! η = v_max / max(λ‖Q Jᵀ ȳ‖, v_max)
//! ```
//!
//! with `J = ∂G_q/∂r` evaluated at `G_q⁻¹(y)` (triangulation) for an *approximate* model `G_q`:
//! calibration errors change the path, not the end point, because the error is encoded in the
//! image. `η` caps the speed at `v_max` (paper's law has `λ = 1`).
//!
//! Before moving, the two detections are checked against the epipolar geometry of the pair
//! (`x₂ᵀ F x₁ = 0`, camera 1 = "current", camera 2 = "desired" in the crate's convention, F
//! estimated once from scene points): an inconsistent pair (a wrong detection in one image)
//! makes the law refuse to move, and a detection missing in either image stops the robot.

use nalgebra::{Isometry3, Matrix3, Matrix3x4, Matrix4x3, Point3, Vector3, Vector4};

pub use super::posed_camera::PosedCamera;
use crate::geometry::distances::{
    epipolar_line_current, epipolar_line_desired, point_line_distance,
};
use crate::{Error, Result};

/// A calibrated (or approximately calibrated) camera pair: the binocular model `G`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoModel {
    /// The two cameras, in the order of the pair's detections (camera 1 first).
    pub cameras: [PosedCamera; 2],
}

impl StereoModel {
    /// A pair whose optical centres are at least 1 mm apart; a zero baseline cannot triangulate.
    pub fn new(cameras: [PosedCamera; 2]) -> Result<Self> {
        let model = Self { cameras };
        let baseline_m = model.baseline_m();
        if !baseline_m.is_finite() || baseline_m < 1e-3 {
            return Err(Error::Degenerate(format!(
                "camera pair baseline is {baseline_m:.3e} m: the two optical centres coincide, \
                 so the pair cannot locate a point in depth"
            )));
        }
        for (n, c) in cameras.iter().enumerate() {
            let (fx, fy) = (c.intrinsics.fx, c.intrinsics.fy);
            if !(fx > 0.0 && fy > 0.0 && fx.is_finite() && fy.is_finite()) {
                return Err(Error::InvalidInput(format!(
                    "camera {} focal lengths must be positive, got fx={} fy={}",
                    n + 1,
                    fx,
                    fy
                )));
            }
        }
        Ok(model)
    }

    /// Distance between the two optical centres.
    pub fn baseline_m(&self) -> f64 {
        (self.cameras[0].centre_world() - self.cameras[1].centre_world()).norm()
    }

    /// `y = G(r)`: the point's pixels in both cameras, None if behind either.
    pub fn project(&self, point_world: &Point3<f64>) -> Option<Vector4<f64>> {
        let a = self.cameras[0].project(point_world)?;
        let b = self.cameras[1].project(point_world)?;
        Some(Vector4::new(a[0], a[1], b[0], b[1]))
    }

    /// `J = ∂G/∂r` (4×3) at a point; None when it is behind either camera.
    pub fn jacobian(&self, point_world: &Point3<f64>) -> Option<Matrix4x3<f64>> {
        let a = self.cameras[0].projection_jacobian(point_world)?;
        let b = self.cameras[1].projection_jacobian(point_world)?;
        Some(Matrix4x3::from_rows(&[
            a[0].transpose(),
            a[1].transpose(),
            b[0].transpose(),
            b[1].transpose(),
        ]))
    }

    /// `G⁻¹(y)`: midpoint of the common perpendicular of the two rays of view.
    pub fn triangulate(&self, y: &Vector4<f64>) -> Result<Point3<f64>> {
        let c1 = self.cameras[0].centre_world();
        let c2 = self.cameras[1].centre_world();
        let d1 = self.cameras[0].ray_world([y[0], y[1]]);
        let d2 = self.cameras[1].ray_world([y[2], y[3]]);
        let w = c1 - c2;
        let b = d1.dot(&d2);
        let denom = 1.0 - b * b;
        if denom < 1e-12 {
            return Err(Error::Degenerate(
                "the two rays of view are parallel: the point cannot be triangulated".into(),
            ));
        }
        let d = d1.dot(&w);
        let e = d2.dot(&w);
        let s1 = (b * e - d) / denom;
        let s2 = (e - b * d) / denom;
        Ok(Point3::from(
            ((c1 + d1 * s1).coords + (c2 + d2 * s2).coords) * 0.5,
        ))
    }

    /// The fundamental matrix of the pair from its calibration, in the crate's order
    /// `x₂ᵀ F x₁ = 0` (camera 1 = current, camera 2 = desired): F = K₂⁻ᵀ \[t\]× R K₁⁻¹ with
    /// (R, t) the pose of camera 1 in camera 2's frame.
    pub fn fundamental(&self) -> Result<Matrix3<f64>> {
        let c2_from_c1 =
            self.cameras[1].camera_from_world * self.cameras[0].camera_from_world.inverse();
        fundamental_from_pose(
            &self.cameras[0].intrinsics.k(),
            &self.cameras[1].intrinsics.k(),
            &c2_from_c1,
        )
    }
}

/// `F = K₂⁻ᵀ [t]× R K₁⁻¹` for `x₂ᵀ F x₁ = 0`, with `second_from_first = (R, t)`.
pub fn fundamental_from_pose(
    k_first: &Matrix3<f64>,
    k_second: &Matrix3<f64>,
    second_from_first: &Isometry3<f64>,
) -> Result<Matrix3<f64>> {
    let t = second_from_first.translation.vector;
    if t.norm() < 1e-9 {
        return Err(Error::Degenerate(
            "zero baseline between the two cameras: the epipolar geometry is undefined".into(),
        ));
    }
    let r = second_from_first.rotation.to_rotation_matrix().into_inner();
    let essential = cross_matrix(&t) * r;
    let k1_inv = k_first
        .try_inverse()
        .ok_or_else(|| Error::InvalidInput("first camera matrix K is singular".into()))?;
    let k2_inv = k_second
        .try_inverse()
        .ok_or_else(|| Error::InvalidInput("second camera matrix K is singular".into()))?;
    Ok(k2_inv.transpose() * essential * k1_inv)
}

/// `[t]×`, the matrix of `v ↦ t × v`.
pub fn cross_matrix(t: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0)
}

/// Epipolar consistency of a pair (pixels): the larger of the two point-to-epipolar-line
/// distances, for `x₂ᵀ F x₁ = 0` (camera 1 = current, camera 2 = desired), through the
/// geometry module's epipolar lines.
pub fn epipolar_distance_px(f: &Matrix3<f64>, first: [f64; 2], second: [f64; 2]) -> f64 {
    let in_second = point_line_distance(&epipolar_line_desired(f, first), second);
    let in_first = point_line_distance(&epipolar_line_current(f, second), first);
    in_first.max(in_second)
}

/// Invariant target map: the image of the centre of a planar quadrilateral (a table) from the
/// images of its four corners, in order around the table. The 3-D centre of a parallelogram is
/// the intersection of its diagonals; perspective maps lines to lines and keeps incidence, so
/// the intersection of the imaged diagonals is the image of the centre in any pinhole camera.
pub fn table_centre_image(corners: &[Option<[f64; 2]>; 4], camera: usize) -> Result<[f64; 2]> {
    let mut c = [[0.0; 2]; 4];
    for (i, corner) in corners.iter().enumerate() {
        c[i] = corner.ok_or_else(|| {
            Error::InvalidInput(format!(
                "target feature (table corner {i}) is not visible in camera {}: the target \
                 cannot be located in image space",
                camera + 1
            ))
        })?;
    }
    let h = |p: [f64; 2]| Vector3::new(p[0], p[1], 1.0);
    let diagonal_a = h(c[0]).cross(&h(c[2]));
    let diagonal_b = h(c[1]).cross(&h(c[3]));
    let centre = diagonal_a.cross(&diagonal_b);
    let scale = centre.z;
    let size = diagonal_a.norm() * diagonal_b.norm();
    if scale.abs() <= 1e-12 * size.max(1e-300) {
        return Err(Error::Degenerate(format!(
            "the imaged table diagonals are parallel in camera {}: no centre",
            camera + 1
        )));
    }
    Ok([centre.x / scale, centre.y / scale])
}

/// Tuning of the binocular law.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct BinocularGains {
    /// λ: exponential rate of the unsaturated law (paper: 1 s⁻¹).
    pub gain_per_s: f64,
    /// Speed cap `v_max` of the saturation η.
    pub max_speed_m_s: f64,
    /// Largest epipolar distance (pixels) for a pair of detections to count as one point.
    pub epipolar_tolerance_px: f64,
}

impl Default for BinocularGains {
    fn default() -> Self {
        Self {
            gain_per_s: 1.0,
            max_speed_m_s: 0.2,
            epipolar_tolerance_px: 2.0,
        }
    }
}

/// What the law decided at one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum BinocularStatus {
    /// Both detections present and consistent: moving.
    Moving,
    /// The end effector is not detected in at least one camera: the robot stops.
    EndEffectorLost,
    /// The two detections violate the epipolar constraint: refuse to move.
    InconsistentDetections,
}

/// One output of the law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BinocularCommand {
    /// End-effector velocity `u` (world frame, m/s).
    pub velocity_m_s: Vector3<f64>,
    /// The law's phase at this step.
    pub status: BinocularStatus,
    /// ‖ȳ‖ (pixels), NaN when a detection is missing.
    pub image_error_px: f64,
    /// Epipolar distance of the detections (pixels), NaN when a detection is missing.
    pub epipolar_distance_px: f64,
    /// η ∈ (0, 1]: 1 when the speed is not capped.
    pub saturation: f64,
}

impl BinocularCommand {
    fn stopped(status: BinocularStatus, image_error_px: f64, epipolar_distance_px: f64) -> Self {
        Self {
            velocity_m_s: Vector3::zeros(),
            status,
            image_error_px,
            epipolar_distance_px,
            saturation: 1.0,
        }
    }
}

/// The law of paper 002 with its epipolar consistency guard.
#[derive(Clone, Debug)]
pub struct BinocularServo {
    /// The camera model the law believes (possibly only approximate).
    pub model: StereoModel,
    /// Fundamental matrix of the pair (`x₂ᵀ F x₁ = 0`), estimated once from scene points.
    pub fundamental: Matrix3<f64>,
    /// The law's gains.
    pub gains: BinocularGains,
}

impl BinocularServo {
    /// The law for a model, a pair fundamental matrix and gains: `Error::InvalidConfig` unless
    /// every gain is positive, `Error::InvalidInput` if the matrix is zero or not finite.
    pub fn new(
        model: StereoModel,
        fundamental: Matrix3<f64>,
        gains: BinocularGains,
    ) -> Result<Self> {
        if !(gains.gain_per_s > 0.0
            && gains.max_speed_m_s > 0.0
            && gains.epipolar_tolerance_px > 0.0)
        {
            return Err(Error::InvalidConfig(format!(
                "binocular gains must be positive: {gains:?}"
            )));
        }
        if fundamental.iter().any(|v| !v.is_finite()) || fundamental.norm() == 0.0 {
            return Err(Error::InvalidInput(
                "fundamental matrix is zero or not finite".into(),
            ));
        }
        Ok(Self {
            model,
            fundamental,
            gains,
        })
    }

    /// `u` from the end-effector detections in both cameras and the image-space target `y*`.
    pub fn command(
        &self,
        end_effector: [Option<[f64; 2]>; 2],
        target: &Vector4<f64>,
    ) -> BinocularCommand {
        let (Some(a), Some(b)) = (end_effector[0], end_effector[1]) else {
            return BinocularCommand::stopped(BinocularStatus::EndEffectorLost, f64::NAN, f64::NAN);
        };
        let y = Vector4::new(a[0], a[1], b[0], b[1]);
        let error = y - target;
        let epipolar_px = epipolar_distance_px(&self.fundamental, a, b);
        if epipolar_px.is_nan() || epipolar_px > self.gains.epipolar_tolerance_px {
            return BinocularCommand::stopped(
                BinocularStatus::InconsistentDetections,
                error.norm(),
                epipolar_px,
            );
        }
        let direction = self
            .model
            .triangulate(&y)
            .ok()
            .and_then(|r_hat| self.model.jacobian(&r_hat))
            .and_then(|j| pseudo_inverse_times(&j, &error));
        let Some(step) = direction else {
            return BinocularCommand::stopped(
                BinocularStatus::InconsistentDetections,
                error.norm(),
                epipolar_px,
            );
        };
        let unsaturated = step * self.gains.gain_per_s;
        let vmax = self.gains.max_speed_m_s;
        let eta = vmax / unsaturated.norm().max(vmax);
        BinocularCommand {
            velocity_m_s: -unsaturated * eta,
            status: BinocularStatus::Moving,
            image_error_px: error.norm(),
            epipolar_distance_px: epipolar_px,
            saturation: eta,
        }
    }
}

/// `Q Jᵀ ȳ = (JᵀJ)⁻¹ Jᵀ ȳ`; None when J has lost rank.
fn pseudo_inverse_times(j: &Matrix4x3<f64>, error: &Vector4<f64>) -> Option<Vector3<f64>> {
    let jt: Matrix3x4<f64> = j.transpose();
    let q = (jt * j).try_inverse()?;
    let v = q * (jt * error);
    v.iter().all(|x| x.is_finite()).then_some(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(eye: [f64; 3]) -> PosedCamera {
        PosedCamera::looking_at(
            crate::geometry::PinholeCamera::new(800.0, 800.0, 319.5, 239.5, 640, 480).unwrap(),
            Point3::from(eye),
            Point3::new(0.0, 0.0, 0.0),
            Vector3::z(),
        )
        .unwrap()
    }

    fn rig() -> StereoModel {
        StereoModel::new([camera([-0.4, -1.2, 0.8]), camera([0.5, -1.1, 0.9])]).unwrap()
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let model = rig();
        let r = Point3::new(0.05, -0.1, 0.12);
        let j = model.jacobian(&r).unwrap();
        let h = 1e-6;
        for k in 0..3 {
            let mut dp = Vector3::zeros();
            dp[k] = h;
            let fd =
                (model.project(&(r + dp)).unwrap() - model.project(&(r - dp)).unwrap()) / (2.0 * h);
            assert!(
                (fd - j.column(k)).norm() < 1e-4,
                "column {k}: {fd} vs {}",
                j.column(k)
            );
        }
    }

    #[test]
    fn triangulation_inverts_projection() {
        let model = rig();
        let r = Point3::new(-0.12, 0.07, 0.2);
        let back = model.triangulate(&model.project(&r).unwrap()).unwrap();
        assert!((back - r).norm() < 1e-9);
    }

    #[test]
    fn calibrated_fundamental_has_crate_order() {
        let model = rig();
        let f = model.fundamental().unwrap();
        let p = Point3::new(0.1, 0.2, -0.05);
        let (a, b) = (
            model.cameras[0].project(&p).unwrap(),
            model.cameras[1].project(&p).unwrap(),
        );
        let x1 = Vector3::new(a[0], a[1], 1.0);
        let x2 = Vector3::new(b[0], b[1], 1.0);
        assert!((x2.transpose() * f * x1)[0].abs() < 1e-9 * f.norm() * 1e6);
        assert!(epipolar_distance_px(&f, a, b) < 1e-6);
        // The transposed matrix is not a valid F for this order.
        assert!(epipolar_distance_px(&f.transpose(), a, b) > 1.0);
    }

    #[test]
    fn zero_baseline_is_rejected() {
        let c = camera([0.0, -1.0, 0.5]);
        assert!(matches!(
            StereoModel::new([c, c]),
            Err(Error::Degenerate(_))
        ));
    }

    #[test]
    fn table_centre_is_projective_invariant() {
        let model = rig();
        let corners = [
            Point3::new(-0.3, -0.2, 0.0),
            Point3::new(0.3, -0.2, 0.0),
            Point3::new(0.3, 0.25, 0.0),
            Point3::new(-0.3, 0.25, 0.0),
        ];
        let centre = Point3::new(0.0, 0.025, 0.0);
        for (n, cam) in model.cameras.iter().enumerate() {
            let imaged = corners.map(|c| cam.project(&c));
            let got = table_centre_image(&imaged, n).unwrap();
            let want = cam.project(&centre).unwrap();
            assert!((got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9);
        }
        let mut hidden = corners.map(|c| model.cameras[0].project(&c));
        hidden[2] = None;
        assert!(matches!(
            table_centre_image(&hidden, 0),
            Err(Error::InvalidInput(_))
        ));
    }

    /// Closed loop on the exact model, pure math: the image error decays at rate λ once the
    /// speed is no longer capped, and the end point is the target.
    #[test]
    fn exact_model_converges_exponentially() {
        let model = rig();
        let gains = BinocularGains {
            gain_per_s: 2.0,
            ..BinocularGains::default()
        };
        let servo = BinocularServo::new(model, model.fundamental().unwrap(), gains).unwrap();
        let target_world = Point3::new(0.02, 0.03, 0.1);
        let target = model.project(&target_world).unwrap();
        let mut r = Point3::new(-0.2, 0.15, 0.3);
        let dt = 0.01;
        let mut errors = Vec::new();
        for _ in 0..800 {
            let y = model.project(&r).unwrap();
            let cmd = servo.command([Some([y[0], y[1]]), Some([y[2], y[3]])], &target);
            assert_eq!(cmd.status, BinocularStatus::Moving);
            assert!(cmd.velocity_m_s.norm() <= gains.max_speed_m_s * (1.0 + 1e-12));
            if cmd.saturation == 1.0 {
                errors.push(cmd.image_error_px);
            }
            r += cmd.velocity_m_s * dt;
        }
        assert!(
            (r - target_world).norm() < 1e-6,
            "final error {}",
            (r - target_world).norm()
        );
        // Discrete rate of the unsaturated phase: −ln(1 − λ dt)/dt ≈ λ.
        let (a, b) = (errors[10], errors[110]);
        let rate = (a / b).ln() / (100.0 * dt);
        let expected = -(1.0 - gains.gain_per_s * dt).ln() / dt;
        assert!(
            (rate - expected).abs() < 0.05 * expected,
            "rate {rate} vs {expected}"
        );
    }

    #[test]
    fn lost_or_inconsistent_detection_stops() {
        let model = rig();
        let servo = BinocularServo::new(
            model,
            model.fundamental().unwrap(),
            BinocularGains::default(),
        )
        .unwrap();
        let target = model.project(&Point3::new(0.0, 0.0, 0.1)).unwrap();
        let y = model.project(&Point3::new(0.1, 0.1, 0.2)).unwrap();
        let lost = servo.command([Some([y[0], y[1]]), None], &target);
        assert_eq!(lost.status, BinocularStatus::EndEffectorLost);
        assert_eq!(lost.velocity_m_s, Vector3::zeros());
        // Camera 2's detection moved 30 px off the epipolar line: a wrong detection.
        let f = model.fundamental().unwrap();
        let line = f * Vector3::new(y[0], y[1], 1.0);
        let n = nalgebra::Vector2::new(line.x, line.y).normalize();
        let wrong = [y[2] + 30.0 * n.x, y[3] + 30.0 * n.y];
        let cmd = servo.command([Some([y[0], y[1]]), Some(wrong)], &target);
        assert_eq!(cmd.status, BinocularStatus::InconsistentDetections);
        assert_eq!(cmd.velocity_m_s, Vector3::zeros());
        assert!(cmd.epipolar_distance_px >= 29.0);
    }
}
