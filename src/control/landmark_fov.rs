//! Landmark-in-view servoing of a unicycle (paper 004): a switched controller that drives along
//! approximate T-curves (the landmark held on one image edge) around an annulus centred on a
//! planar landmark, then regulates the radius on the goal's radial line and finishes with a
//! local image-based feedback.
//!
//! Geometry (derived here; the paper's printed formulas are garbled). Frames are the goal
//! camera's (x right, y down, z forward). The landmark is a planar set of points in the
//! horizontal plane y = `plane_height_m` (below the level optical axis, so it is seen from the
//! whole annulus and the homography never degenerates). Its centre L, in the floor plane, is
//! reconstructed from the goal image. The polar state about L is
//!   robot position = L + r·(−sin θ, −cos θ),   heading ψ (0 = the goal's heading),
//! so the goal is (r*, 0, 0) with r* = |L|. The landmark centre's bearing (positive: to the
//! right in the image) is β = θ − ψ, and for a unicycle moving forward at v:
//!   ṙ = −v cos β,   θ̇ = v sin β / r,   β̇ = v sin β / r − ω.
//! So θ decreases when driving backward with the landmark on the right edge or forward with it
//! on the left edge (mirrored for θ < 0): the paper's modes 2 and 4.
//!
//! Pose: the homography between the current and goal images (4-point DLT of
//! `geometry::homography`) decomposed with K and the known plane, H_{goal→current} ∝
//! K (R − R p nᵀ/d) K⁻¹ with n = (0, 1, 0), then refined (3-DoF Gauss–Newton on the reprojection
//! error). A point that disagrees is a false match: it is dropped (leave-one-out refit) and its
//! pixel replaced by its reprojection for the vision laws; when no consistent fit exists the law
//! coasts on its own odometry (the commands it sent).
//!
//! Feature mode. A landmark seen through a real front end is not four identified corners but
//! hundreds of texture features, a different subset at every step, some of them false matches,
//! each with a sub-pixel goal position that moves from step to step (the refinement). So when
//! the first observation holds more than `FEW_POINTS` matches the law pairs nothing by
//! identity: every match's goal pixel is back-projected onto the known plane, which gives its
//! landmark point directly, and the pose is a robust fit over all of them (Huber IRLS from the
//! homography's decomposition, the odometry prediction and, when many matches disagree, the
//! cheapest of `SAMPLED_SEEDS` deterministic 4-point samples; the lowest truncated-quadratic
//! cost wins); features off by more than `FEATURE_OUTLIER_PX` are false matches. The landmark
//! the law knows is a model of such points, one per goal-image cell, grown from every step's
//! trusted features; its centre L (fixed at the first step) is the middle of its 5–95 %
//! extent. The extreme points of the field-of-view constraints are robust extremes: the model
//! reprojected with the pose estimate, `EXTREME_QUANTILE` of it left beyond each, so one stray
//! point cannot move them and a part of the landmark that has left the image still counts
//! where it is. The final image feedback averages (current − goal) over the trusted features.

use std::collections::BTreeSet;

use nalgebra::{Matrix3, Vector3};

pub use super::planar::PlanarPose;
use super::planar::{integrate_unicycle, wrap_angle};
use super::{check_positive, Command, ControlOutput, Controller, Observation};
use crate::geometry::homography;
use crate::geometry::PinholeCamera;
use crate::{Error, Result};

/// Gains and limits (the paper's λ_v, λ_ω, ε and margins a).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkFovGains {
    /// λ_v (1/s): radial speed per metre of radius error.
    pub lambda_v: f64,
    /// ε_v (m/s): speed offset so the annulus boundaries are reached in finite time.
    pub epsilon_v: f64,
    /// λ_ω (1/s): yaw rate per radian of edge-point bearing error.
    pub lambda_omega: f64,
    /// ε_ω (rad/s): yaw-rate offset of the rotation modes.
    pub epsilon_omega: f64,
    /// a (px): the edge points are held this far inside the left/right image border.
    pub margin_px: f64,
    /// Mode 5: bearing correction per radian of polar-angle error.
    pub k_theta: f64,
    /// Final image-based feedback gain (1/s).
    pub k_image: f64,
    /// Annulus: r_max = this × r* (the paper uses 2).
    pub r_max_factor: f64,
    /// Speed cap (m/s).
    pub max_speed_mps: f64,
    /// Yaw rate cap (rad/s).
    pub max_yaw_rate_rps: f64,
}

impl Default for LandmarkFovGains {
    fn default() -> Self {
        Self {
            lambda_v: 0.5,
            epsilon_v: 0.04,
            lambda_omega: 3.0,
            epsilon_omega: 0.02,
            margin_px: 50.0,
            k_theta: 3.0,
            k_image: 0.8,
            r_max_factor: 2.0,
            max_speed_mps: 0.3,
            max_yaw_rate_rps: 0.8,
        }
    }
}

impl LandmarkFovGains {
    /// Checks that every gain is finite and > 0 and that `r_max_factor` > 1; `Error::InvalidConfig`
    /// otherwise.
    pub fn validate(&self) -> Result<()> {
        check_positive(&[
            ("lambda_v", self.lambda_v),
            ("epsilon_v", self.epsilon_v),
            ("lambda_omega", self.lambda_omega),
            ("epsilon_omega", self.epsilon_omega),
            ("margin_px", self.margin_px),
            ("k_theta", self.k_theta),
            ("k_image", self.k_image),
            ("max_speed_mps", self.max_speed_mps),
            ("max_yaw_rate_rps", self.max_yaw_rate_rps),
        ])?;
        if !(self.r_max_factor.is_finite() && self.r_max_factor > 1.0) {
            return Err(Error::InvalidConfig(format!(
                "r_max_factor must be > 1 (r_max > r_min = r*), got {}",
                self.r_max_factor
            )));
        }
        Ok(())
    }
}

/// The switched controller's modes (the paper's five, plus the final image-based feedback).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// 1: rotate in place until the landmark is on the edge used for driving backward.
    RotateToBackEdge,
    /// 2: drive backward toward r_max, steering to hold that edge.
    DriveBackward,
    /// 3: rotate in place until the landmark is on the other edge.
    RotateToForwardEdge,
    /// 4: drive forward toward r_min, steering to hold that edge.
    DriveForward,
    /// 5: on the radial line θ = θ*: face the landmark and regulate r to r*.
    Radial,
    /// Final local image-based feedback on the landmark's image.
    ImageFeedback,
    /// Finished: the landmark's image is at its goal; commands zero.
    Done,
}

impl Mode {
    /// Short human-readable name, numbered as in the paper (for logs and plots).
    pub fn name(self) -> &'static str {
        match self {
            Mode::RotateToBackEdge => "1 rotate to back edge",
            Mode::DriveBackward => "2 drive backward",
            Mode::RotateToForwardEdge => "3 rotate to forward edge",
            Mode::DriveForward => "4 drive forward",
            Mode::Radial => "5 radial",
            Mode::ImageFeedback => "5b image feedback",
            Mode::Done => "done",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Edge {
    Left,
    Right,
}

/// The landmark as the law knows it: points in the goal frame, its goal image, its centre.
#[derive(Debug, Clone)]
struct Landmark {
    desired: Vec<[f64; 2]>,
    points: Vec<[f64; 3]>,
    centre_xz: (f64, f64),
    r_goal: f64,
    /// Mean (v − c_y)/Z over the goal image: px of vertical image motion per metre forward.
    v_per_metre: f64,
    /// Texture features (feature mode, see the module notes) rather than a few identified
    /// points.
    features: bool,
    /// Feature mode: the goal-image cells (`MODEL_CELL_PX`) that already hold a model point.
    cells: BTreeSet<(i64, i64)>,
}

/// A first observation of at most this many matches is a landmark identified point by point
/// (the paper's four corners); one of more is texture features (feature mode).
const FEW_POINTS: usize = 6;
/// Feature mode: reprojection error (px) above which a feature is taken for a false match.
const FEATURE_OUTLIER_PX: f64 = 4.0;
/// Feature mode: Huber scale (px) of the robust pose fit.
const FEATURE_HUBER_PX: f64 = 1.5;
/// Feature mode: the fewest trusted features, and the smallest trusted fraction, for a pose.
const MIN_FEATURE_INLIERS: usize = 6;
const MIN_FEATURE_INLIER_FRACTION: f64 = 0.4;
/// Feature mode: fraction of the model's reprojected points left beyond each robust extreme.
const EXTREME_QUANTILE: f64 = 0.02;
/// Feature mode: side (px) of the goal-image cells of which each holds one model point.
const MODEL_CELL_PX: f64 = 2.0;
/// Feature mode: the most model points kept.
const MAX_MODEL_POINTS: usize = 5000;

/// Feature mode: minimal (4-point) samples drawn when the first fits leave many outliers.
const SAMPLED_SEEDS: u64 = 64;

/// The `k`-th deterministic sample of 4 distinct indices below `n` (n ≥ 4).
fn minimal_sample(n: usize, k: u64) -> [usize; 4] {
    let mut z =
        k.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (n as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let mut next = || {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((x ^ (x >> 31)) % n as u64) as usize
    };
    let mut sample = [0; 4];
    let mut filled = 0;
    while filled < 4 {
        let i = next();
        if !sample[..filled].contains(&i) {
            sample[filled] = i;
            filled += 1;
        }
    }
    sample
}

/// One step's features (feature mode): back-projected goal pixels and what was seen.
#[derive(Debug, Clone, Default)]
struct Features {
    points: Vec<[f64; 3]>,
    current: Vec<[f64; 2]>,
    desired: Vec<[f64; 2]>,
    /// Depth (m) of each point in the goal camera.
    goal_depth: Vec<f64>,
}

/// What a step measured: identified points, or features.
enum Measured {
    Points(Vec<Option<[f64; 2]>>),
    Features(Features),
}

impl Measured {
    fn len(&self) -> usize {
        match self {
            Measured::Points(m) => m.iter().filter(|m| m.is_some()).count(),
            Measured::Features(f) => f.points.len(),
        }
    }
}

/// An extreme landmark point of the image: its column and its range (m) from the camera.
#[derive(Debug, Clone, Copy)]
struct Extreme {
    u: f64,
    range_m: f64,
}

/// The value at quantile `q` (0..=1) of `sorted` (ascending, not empty), by rank.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let k = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[k.min(sorted.len() - 1)]
}

/// Reprojection error (px) above which a point is taken for a false match.
const OUTLIER_PX: f64 = 35.0;
/// Weight of the vision pose against the odometry prediction at each step.
const POSE_GAIN: f64 = 0.15;
/// Steps the law may coast on odometry before it gives up.
const MAX_COAST_STEPS: usize = 20;
/// |u − target| (px) that ends a rotation mode.
const EDGE_TOLERANCE_PX: f64 = 2.0;

/// Paper 004's landmark-in-view controller. Needs K and the height of the landmark plane.
#[derive(Debug, Clone)]
pub struct LandmarkFov {
    gains: LandmarkFovGains,
    camera: PinholeCamera,
    plane_height_m: f64,
    landmark: Option<Landmark>,
    mode: Mode,
    /// +1 when θ must decrease to θ* = 0, −1 when it must increase.
    direction: f64,
    pose: Option<PlanarPose>,
    last_command: Command,
    coast_steps: usize,
    image_error_filtered: Option<(f64, f64)>,
    image_feedback_time_s: f64,
    outliers_rejected: usize,
    started: bool,
    /// Worst reprojection error (px) of the last accepted pose fit.
    fit_worst_px: f64,
    /// Last fit made without the prediction's gate, and how many in a row agreed.
    last_free_fit: Option<PlanarPose>,
    free_fit_agreements: usize,
}

impl LandmarkFov {
    /// `plane_height_m`: the landmark plane y = h in the goal frame (h > 0: below the camera).
    pub fn new(
        gains: LandmarkFovGains,
        camera: PinholeCamera,
        plane_height_m: f64,
    ) -> Result<Self> {
        gains.validate()?;
        if !(plane_height_m.is_finite() && plane_height_m.abs() > 1e-3) {
            return Err(Error::InvalidConfig(format!(
                "the landmark plane must be off the camera's height (|h| > 1 mm), got {plane_height_m} m"
            )));
        }
        Ok(Self {
            gains,
            camera,
            plane_height_m,
            landmark: None,
            mode: Mode::Done,
            direction: 1.0,
            pose: None,
            last_command: Command::ZERO,
            coast_steps: 0,
            image_error_filtered: None,
            image_feedback_time_s: 0.0,
            outliers_rejected: 0,
            started: false,
            fit_worst_px: f64::NAN,
            last_free_fit: None,
            free_fit_agreements: 0,
        })
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The pose estimate of the last step (goal frame).
    pub fn pose_estimate(&self) -> Option<PlanarPose> {
        self.pose
    }

    /// Total number of correspondences rejected as false matches so far.
    pub fn outliers_rejected(&self) -> usize {
        self.outliers_rejected
    }

    /// The point of the landmark plane that goal pixel `d` shows, and its goal depth.
    fn back_project(&self, d: [f64; 2]) -> Option<([f64; 3], f64)> {
        let ray = self.camera.unproject(d, 1.0);
        if !(ray[1] * self.plane_height_m > 1e-6) {
            return None;
        }
        let depth = self.plane_height_m / ray[1];
        Some(([ray[0] * depth, self.plane_height_m, depth], depth))
    }

    /// The goal-image cell of a model point.
    fn model_cell(d: [f64; 2]) -> (i64, i64) {
        (
            (d[0] / MODEL_CELL_PX).floor() as i64,
            (d[1] / MODEL_CELL_PX).floor() as i64,
        )
    }

    /// Feature mode: the landmark from the first step's features. Goal pixels above the
    /// horizon are no landmark point and are left out.
    fn learn_features(&self, desired: &[[f64; 2]]) -> Result<Landmark> {
        let mut cells = BTreeSet::new();
        let (mut kept, mut points) = (Vec::new(), Vec::new());
        for d in desired {
            if let Some((p, _)) = self.back_project(*d) {
                if cells.insert(Self::model_cell(*d)) {
                    kept.push(*d);
                    points.push(p);
                }
            }
        }
        if points.len() < 4 {
            return Err(Error::InvalidInput(format!(
                "the goal image shows {} landmark features below the horizon; the homography \
                 needs 4",
                points.len()
            )));
        }
        let sorted = |k: usize| {
            let mut v: Vec<f64> = points.iter().map(|p: &[f64; 3]| p[k]).collect();
            v.sort_by(f64::total_cmp);
            v
        };
        let (xs, zs) = (sorted(0), sorted(2));
        let mid = |v: &[f64]| 0.5 * (quantile(v, 0.05) + quantile(v, 0.95));
        let (cx, cz) = (mid(&xs), mid(&zs));
        let v_per_metre = kept
            .iter()
            .zip(&points)
            .map(|(d, p)| (d[1] - self.camera.cy) / p[2])
            .sum::<f64>()
            / points.len() as f64;
        Ok(Landmark {
            desired: kept,
            points,
            centre_xz: (cx, cz),
            r_goal: cx.hypot(cz),
            v_per_metre,
            features: true,
            cells,
        })
    }

    /// Reconstructs the landmark from its goal image: back-projection onto the known plane.
    fn learn_landmark(&self, desired: &[[f64; 2]]) -> Result<Landmark> {
        // A front end hands over the matches of many texture features (a pipeline at least
        // its minimum, 8), a point sensor at most one match per landmark point.
        if desired.len() > FEW_POINTS {
            return self.learn_features(desired);
        }
        let mut unique: Vec<[f64; 2]> = Vec::new();
        for d in desired {
            if unique
                .iter()
                .all(|u| (u[0] - d[0]).hypot(u[1] - d[1]) > 1.0)
            {
                unique.push(*d);
            }
        }
        if unique.len() < 4 {
            return Err(Error::InvalidInput(format!(
                "the goal image shows {} distinct landmark points; the homography needs 4",
                unique.len()
            )));
        }
        let mut points = Vec::with_capacity(unique.len());
        let mut v_per_metre = 0.0;
        for d in &unique {
            let ray = self.camera.unproject(*d, 1.0);
            if ray[1] * self.plane_height_m <= 1e-6 {
                return Err(Error::Degenerate(format!(
                    "goal pixel ({:.1}, {:.1}) is not on the landmark plane's side of the horizon",
                    d[0], d[1]
                )));
            }
            let depth = self.plane_height_m / ray[1];
            points.push([ray[0] * depth, self.plane_height_m, depth]);
            v_per_metre += (d[1] - self.camera.cy) / depth / unique.len() as f64;
        }
        let n = points.len() as f64;
        let cx = points.iter().map(|p| p[0]).sum::<f64>() / n;
        let cz = points.iter().map(|p| p[2]).sum::<f64>() / n;
        Ok(Landmark {
            desired: unique,
            points,
            centre_xz: (cx, cz),
            r_goal: cx.hypot(cz),
            v_per_metre,
            features: false,
            cells: BTreeSet::new(),
        })
    }

    fn project(&self, pose: &PlanarPose, point: [f64; 3]) -> Option<[f64; 2]> {
        let c = pose.camera_from_world(point);
        if c[2] < 0.05 {
            return None;
        }
        self.camera.project(c)
    }

    /// Homography (current → goal image) decomposed with K and the plane y = h into a pose.
    fn pose_from_homography(&self, h_desired_from_current: &Matrix3<f64>) -> Option<PlanarPose> {
        let k = self.camera.k();
        let g = self.camera.k_inv() * h_desired_from_current.try_inverse()? * k;
        let col = |j: usize| Vector3::new(g[(0, j)], g[(1, j)], g[(2, j)]);
        let scale = 0.5 * (col(0).norm() + col(2).norm()) * g[(1, 1)].signum();
        if scale.is_nan() || scale.abs() <= 1e-12 {
            return None;
        }
        let g = g / scale;
        let c = 0.5 * (g[(0, 0)] + g[(2, 2)]);
        let s = 0.5 * (g[(2, 0)] - g[(0, 2)]);
        let heading = s.atan2(c);
        let (s, c) = heading.sin_cos();
        let d = self.plane_height_m;
        let (tx, tz) = (-d * g[(0, 1)], -d * g[(2, 1)]);
        Some(PlanarPose::new(c * tx + s * tz, -s * tx + c * tz, heading))
    }

    /// Gauss–Newton on (x, z, heading) over the given landmark indices; returns the pose and
    /// every point's reprojection error (NaN where not measured).
    fn refine(
        &self,
        start: PlanarPose,
        points: &[[f64; 3]],
        measured: &[Option<[f64; 2]>],
        used: &[usize],
    ) -> Option<(PlanarPose, Vec<f64>)> {
        let residuals = |p: &PlanarPose| -> Option<Vec<f64>> {
            let mut r = Vec::with_capacity(2 * used.len());
            for &i in used {
                let px = self.project(p, points[i])?;
                let m = measured[i]?;
                r.push(px[0] - m[0]);
                r.push(px[1] - m[1]);
            }
            Some(r)
        };
        let mut pose = start;
        for _ in 0..8 {
            let r0 = residuals(&pose)?;
            let steps = [1e-6, 1e-6, 1e-7];
            let mut jac = vec![[0.0; 3]; r0.len()];
            for (k, h) in steps.iter().enumerate() {
                let mut p = pose;
                match k {
                    0 => p.x_m += h,
                    1 => p.z_m += h,
                    _ => p.heading_rad += h,
                }
                let r1 = residuals(&p)?;
                for (row, (a, b)) in jac.iter_mut().zip(r1.iter().zip(&r0)) {
                    row[k] = (a - b) / h;
                }
            }
            let mut jtj = Matrix3::<f64>::zeros();
            let mut jtr = Vector3::<f64>::zeros();
            for (row, r) in jac.iter().zip(&r0) {
                for a in 0..3 {
                    jtr[a] += row[a] * r;
                    for b in 0..3 {
                        jtj[(a, b)] += row[a] * row[b];
                    }
                }
            }
            for a in 0..3 {
                jtj[(a, a)] *= 1.0 + 1e-9;
            }
            let delta = jtj.try_inverse()? * jtr;
            pose.x_m -= delta[0];
            pose.z_m -= delta[1];
            pose.heading_rad -= delta[2];
            if delta.norm() < 1e-10 {
                break;
            }
        }
        let errors = (0..points.len())
            .map(|i| match (measured[i], self.project(&pose, points[i])) {
                (Some(m), Some(p)) => (p[0] - m[0]).hypot(p[1] - m[1]),
                _ => f64::NAN,
            })
            .collect();
        Some((pose, errors))
    }

    /// Pose estimate and the set of points trusted; `None` when nothing consistent exists.
    fn estimate_pose(
        &mut self,
        measured: &[Option<[f64; 2]>],
        predicted: Option<PlanarPose>,
        extra_seeds: &[PlanarPose],
    ) -> Option<(PlanarPose, Vec<bool>)> {
        let lm = self.landmark.as_ref()?;
        let visible: Vec<usize> = (0..measured.len())
            .filter(|&i| measured[i].is_some())
            .collect();
        let mut seeds: Vec<PlanarPose> = predicted
            .into_iter()
            .chain(extra_seeds.iter().copied())
            .collect();
        if visible.len() >= 4 {
            let cur: Vec<[f64; 2]> = visible.iter().filter_map(|&i| measured[i]).collect();
            let des: Vec<[f64; 2]> = visible.iter().map(|&i| lm.desired[i]).collect();
            if let Some(p) = homography::dlt(&cur, &des, None)
                .ok()
                .and_then(|h| self.pose_from_homography(&h))
            {
                seeds.insert(0, p);
            }
        }
        let consistent =
            |errors: &[f64], used: &[usize]| used.iter().all(|&i| errors[i] <= OUTLIER_PX);
        // All visible points first, then each leave-one-out subset (at least 3 points).
        let mut subsets: Vec<Vec<usize>> = vec![visible.clone()];
        if visible.len() >= 4 {
            for skip in 0..visible.len() {
                subsets.push(
                    visible
                        .iter()
                        .copied()
                        .filter(|&i| i != visible[skip])
                        .collect(),
                );
            }
        }
        // The subset whose fit is tightest wins; the full set is preferred when it fits.
        let mut chosen: Option<(PlanarPose, Vec<f64>, f64, usize)> = None;
        for (k, used) in subsets.iter().enumerate().filter(|(_, s)| s.len() >= 3) {
            for seed in &seeds {
                if let Some((pose, errors)) = self.refine(*seed, &lm.points, measured, used) {
                    let worst = used.iter().map(|&i| errors[i]).fold(0.0, f64::max);
                    let near_prediction = predicted.is_none_or(|p| {
                        p.distance_to(&pose) < 0.25
                            && wrap_angle(p.heading_rad - pose.heading_rad).abs() < 0.2
                    });
                    if near_prediction && chosen.as_ref().is_none_or(|c| worst < c.2) {
                        chosen = Some((pose, errors, worst, k));
                    }
                }
            }
            if k == 0 && chosen.as_ref().is_some_and(|c| c.2 <= OUTLIER_PX) {
                break;
            }
        }
        let (pose, errors, worst, k) = chosen?;
        self.fit_worst_px = worst;
        if !consistent(&errors, &subsets[k]) {
            return None;
        }
        let trusted: Vec<bool> = (0..measured.len())
            .map(|i| subsets[k].contains(&i) || errors[i] <= OUTLIER_PX)
            .collect();
        Some((pose, trusted))
    }

    /// Feature mode: Huber IRLS (Gauss–Newton on x, z, heading) of the pose that projects
    /// `points` to `pixels`, from `start`; returns the pose and every point's reprojection
    /// error (∞ behind the camera). Residuals beyond 3× `FEATURE_OUTLIER_PX` weigh nothing
    /// after the first iterations.
    fn robust_fit(
        &self,
        start: PlanarPose,
        points: &[[f64; 3]],
        pixels: &[[f64; 2]],
    ) -> Option<(PlanarPose, Vec<f64>)> {
        let residual = |p: &PlanarPose, i: usize| -> Option<[f64; 2]> {
            let px = self.project(p, points[i])?;
            Some([px[0] - pixels[i][0], px[1] - pixels[i][1]])
        };
        let steps = [1e-6, 1e-6, 1e-7];
        let mut pose = start;
        for iteration in 0..12 {
            let mut jtj = Matrix3::<f64>::zeros();
            let mut jtr = Vector3::<f64>::zeros();
            let mut used = 0;
            for i in 0..points.len() {
                let Some(r0) = residual(&pose, i) else {
                    continue;
                };
                let norm = r0[0].hypot(r0[1]);
                if iteration >= 3 && norm > 3.0 * FEATURE_OUTLIER_PX {
                    continue;
                }
                let w = if norm <= FEATURE_HUBER_PX {
                    1.0
                } else {
                    FEATURE_HUBER_PX / norm
                };
                let mut jac = [[0.0; 3]; 2];
                let mut ok = true;
                for (k, h) in steps.iter().enumerate() {
                    let mut p = pose;
                    match k {
                        0 => p.x_m += h,
                        1 => p.z_m += h,
                        _ => p.heading_rad += h,
                    }
                    match residual(&p, i) {
                        Some(r1) => {
                            jac[0][k] = (r1[0] - r0[0]) / h;
                            jac[1][k] = (r1[1] - r0[1]) / h;
                        }
                        None => ok = false,
                    }
                }
                if !ok {
                    continue;
                }
                used += 1;
                for (row, r) in jac.iter().zip(r0) {
                    for a in 0..3 {
                        jtr[a] += w * row[a] * r;
                        for b in 0..3 {
                            jtj[(a, b)] += w * row[a] * row[b];
                        }
                    }
                }
            }
            if used < 3 {
                return None;
            }
            for a in 0..3 {
                jtj[(a, a)] *= 1.0 + 1e-9;
            }
            let delta = jtj.try_inverse()? * jtr;
            pose.x_m -= delta[0];
            pose.z_m -= delta[1];
            pose.heading_rad -= delta[2];
            if !delta.iter().all(|d| d.is_finite()) {
                return None;
            }
            if delta.norm() < 1e-10 {
                break;
            }
        }
        let errors = (0..points.len())
            .map(|i| residual(&pose, i).map_or(f64::INFINITY, |r| r[0].hypot(r[1])))
            .collect();
        Some((pose, errors))
    }

    /// Feature mode: the pose and the trusted features; `None` when nothing consistent exists.
    fn estimate_features(
        &mut self,
        features: &Features,
        predicted: Option<PlanarPose>,
        extra_seeds: &[PlanarPose],
    ) -> Option<(PlanarPose, Vec<bool>)> {
        let n = features.points.len();
        let mut seeds: Vec<PlanarPose> = predicted
            .into_iter()
            .chain(extra_seeds.iter().copied())
            .collect();
        if n >= 4 {
            if let Some(p) = homography::dlt(&features.current, &features.desired, None)
                .ok()
                .and_then(|h| self.pose_from_homography(&h))
            {
                seeds.insert(0, p);
            }
        }
        // The lowest truncated-quadratic cost (MSAC) wins.
        let cost_of = |errors: &[f64]| -> f64 {
            errors
                .iter()
                .map(|e| e.min(FEATURE_OUTLIER_PX).powi(2))
                .sum()
        };
        let near_prediction = |pose: &PlanarPose| {
            predicted.is_none_or(|p| {
                p.distance_to(pose) < 0.25
                    && wrap_angle(p.heading_rad - pose.heading_rad).abs() < 0.2
            })
        };
        let mut chosen: Option<(PlanarPose, Vec<f64>, f64)> = None;
        let consider = |chosen: &mut Option<(PlanarPose, Vec<f64>, f64)>, seed: PlanarPose| {
            if let Some((pose, errors)) = self.robust_fit(seed, &features.points, &features.current)
            {
                let cost = cost_of(&errors);
                if near_prediction(&pose) && chosen.as_ref().is_none_or(|c| cost < c.2) {
                    *chosen = Some((pose, errors, cost));
                }
            }
        };
        for seed in &seeds {
            consider(&mut chosen, *seed);
        }
        // Many false matches (the pipeline hands over every match when its estimate fails):
        // seeds from minimal samples too, the few cheapest at their own pose refined.
        let inlier_fraction = |c: &(PlanarPose, Vec<f64>, f64)| {
            c.1.iter().filter(|e| **e <= FEATURE_OUTLIER_PX).count() as f64 / n as f64
        };
        if n >= 8 && chosen.as_ref().is_none_or(|c| inlier_fraction(c) < 0.6) {
            let mut sampled: Vec<(f64, PlanarPose)> = Vec::new();
            for k in 0..SAMPLED_SEEDS {
                let sample = minimal_sample(n, k);
                let cur: Vec<[f64; 2]> = sample.iter().map(|&i| features.current[i]).collect();
                let des: Vec<[f64; 2]> = sample.iter().map(|&i| features.desired[i]).collect();
                let Some(seed) = homography::dlt(&cur, &des, None)
                    .ok()
                    .and_then(|h| self.pose_from_homography(&h))
                else {
                    continue;
                };
                let errors: Vec<f64> = (0..n)
                    .map(|i| {
                        self.project(&seed, features.points[i])
                            .map_or(f64::INFINITY, |p| {
                                (p[0] - features.current[i][0]).hypot(p[1] - features.current[i][1])
                            })
                    })
                    .collect();
                sampled.push((cost_of(&errors), seed));
            }
            sampled.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (_, seed) in sampled.into_iter().take(4) {
                consider(&mut chosen, seed);
            }
        }
        let (pose, errors, _) = chosen?;
        let trusted: Vec<bool> = errors.iter().map(|e| *e <= FEATURE_OUTLIER_PX).collect();
        let count = trusted.iter().filter(|t| **t).count();
        self.fit_worst_px = errors
            .iter()
            .copied()
            .filter(|e| *e <= FEATURE_OUTLIER_PX)
            .fold(0.0, f64::max);
        if count < MIN_FEATURE_INLIERS || (count as f64) < MIN_FEATURE_INLIER_FRACTION * n as f64 {
            return None;
        }
        Some((pose, trusted))
    }

    fn estimate(
        &mut self,
        measured: &Measured,
        predicted: Option<PlanarPose>,
        extra_seeds: &[PlanarPose],
    ) -> Option<(PlanarPose, Vec<bool>)> {
        match measured {
            Measured::Points(m) => self.estimate_pose(m, predicted, extra_seeds),
            Measured::Features(f) => self.estimate_features(f, predicted, extra_seeds),
        }
    }

    /// Feature mode: the robust extremes (leftmost, rightmost) of the model seen from `pose`.
    fn feature_extremes(&self, lm: &Landmark, pose: &PlanarPose) -> Option<(Extreme, Extreme)> {
        let mut seen: Vec<(f64, f64)> = lm
            .points
            .iter()
            .filter_map(|&p| {
                let c = pose.camera_from_world(p);
                self.project(pose, p).map(|px| (px[0], c[0].hypot(c[2])))
            })
            .collect();
        if seen.is_empty() {
            return None;
        }
        seen.sort_by(|a, b| a.0.total_cmp(&b.0));
        let k = ((EXTREME_QUANTILE * seen.len() as f64).floor() as usize).min(seen.len() - 1);
        let at = |i: usize| Extreme {
            u: seen[i].0,
            range_m: seen[i].1,
        };
        Some((at(k), at(seen.len() - 1 - k)))
    }

    /// Yaw rate holding a point at `target` bearing: feedforward of its drift plus feedback.
    fn hold_bearing(&self, v: f64, bearing: f64, range_m: f64, target: f64) -> f64 {
        v * bearing.sin() / range_m.max(0.1) + self.gains.lambda_omega * (bearing - target)
    }
}

/// Bearing (rad, positive right) of a pixel column.
fn bearing_of(camera: &PinholeCamera, u: f64) -> f64 {
    ((u - camera.cx) / camera.fx).atan()
}

impl Controller for LandmarkFov {
    fn step(&mut self, observation: &Observation, dt_s: f64) -> Result<ControlOutput> {
        let g = self.gains;
        if self.landmark.is_none() {
            self.landmark = Some(self.learn_landmark(&observation.desired)?);
        }
        let lm = self
            .landmark
            .clone()
            .ok_or_else(|| Error::Degenerate("no landmark".into()))?;
        let n = lm.points.len();
        let measured = if lm.features {
            // Each match's goal pixel gives its landmark point (the known plane).
            let mut f = Features::default();
            for (c, d) in observation.current.iter().zip(&observation.desired) {
                if let Some((p, depth)) = self.back_project(*d) {
                    f.points.push(p);
                    f.current.push(*c);
                    f.desired.push(*d);
                    f.goal_depth.push(depth);
                }
            }
            Measured::Features(f)
        } else {
            // Identify each match by its goal pixel (the landmark's points are few and
            // distinct).
            let mut measured: Vec<Option<[f64; 2]>> = vec![None; n];
            for (c, d) in observation.current.iter().zip(&observation.desired) {
                if let Some(i) =
                    (0..n).find(|&i| (lm.desired[i][0] - d[0]).hypot(lm.desired[i][1] - d[1]) < 1.0)
                {
                    measured[i] = Some(*c);
                }
            }
            Measured::Points(measured)
        };
        let visible = measured.len();
        let mut signals: Vec<(&'static str, f64)> =
            vec![("landmark_points_visible", visible as f64)];
        let needed = if lm.features { 4 } else { 3 };
        if visible < needed {
            self.pose = None;
            return Ok(ControlOutput::halt(
                if lm.features {
                    format!(
                        "landmark lost: {visible} of its features in the image, the pose needs \
                         {needed}"
                    )
                } else {
                    format!("landmark lost: {visible} of {n} points in the image, the pose needs 3")
                },
                signals,
            ));
        }
        let predicted = self.pose.map(|p| {
            integrate_unicycle(
                p,
                self.last_command.forward_mps,
                self.last_command.yaw_rate_rps,
                dt_s,
            )
        });
        let mut estimate = self.estimate(&measured, predicted, &[]);
        // A fit free of the prediction's gate, to acquire the first pose and to recover when the
        // prediction went wrong: it counts only when two consecutive ones agree.
        let mut fresh = false;
        if estimate.is_none() || !self.started {
            let extra: Vec<PlanarPose> = predicted.into_iter().chain(self.last_free_fit).collect();
            let free = self.estimate(&measured, None, &extra);
            let agrees = match (&free, self.last_free_fit) {
                (Some((p, _)), Some(q)) => {
                    p.distance_to(&q) < 0.15
                        && wrap_angle(p.heading_rad - q.heading_rad).abs() < 0.05
                }
                _ => false,
            };
            self.last_free_fit = free.as_ref().map(|f| f.0);
            self.free_fit_agreements = if agrees {
                self.free_fit_agreements + 1
            } else {
                0
            };
            let confirmed = self.free_fit_agreements >= 2;
            if !self.started && !confirmed {
                // No pose yet: stand still until a few views agree.
                self.coast_steps += 1;
                if self.coast_steps > 3 * MAX_COAST_STEPS {
                    return Ok(ControlOutput::halt(
                        format!(
                            "no consistent pose from the landmark's image in {} steps \
                             (too many false matches)",
                            self.coast_steps
                        ),
                        signals,
                    ));
                }
                self.last_command = Command::ZERO;
                signals.push(("coasting", 1.0));
                return Ok(ControlOutput {
                    command: Command::ZERO,
                    signals,
                    halt: None,
                });
            }
            if confirmed && (estimate.is_none() || !self.started) {
                estimate = free;
                fresh = true;
            }
        }
        let slots = match &measured {
            Measured::Points(_) => n,
            Measured::Features(f) => f.points.len(),
        };
        let (pose, trusted) = match estimate {
            Some(found) => {
                self.coast_steps = 0;
                self.outliers_rejected += visible - found.1.iter().filter(|t| **t).count();
                found
            }
            None => {
                self.coast_steps += 1;
                match predicted {
                    Some(p) if self.coast_steps <= MAX_COAST_STEPS => (p, vec![false; slots]),
                    _ => {
                        return Ok(ControlOutput::halt(
                            format!(
                                "no pose consistent with the landmark's image for {} steps \
                                 (too many false matches)",
                                self.coast_steps
                            ),
                            signals,
                        ))
                    }
                }
            }
        };
        // Fuse with odometry (the law's own commands): the single-frame pose of a small
        // landmark is noisy, mostly in θ; the prediction is not.
        let pose = match predicted {
            Some(p) if self.coast_steps == 0 && !fresh => PlanarPose::new(
                p.x_m + POSE_GAIN * (pose.x_m - p.x_m),
                p.z_m + POSE_GAIN * (pose.z_m - p.z_m),
                p.heading_rad + POSE_GAIN * wrap_angle(pose.heading_rad - p.heading_rad),
            ),
            _ => pose,
        };
        self.pose = Some(pose);
        let first_step = !self.started;
        self.started = true;

        // Polar state about the landmark centre.
        let (lx, lz) = lm.centre_xz;
        let (qx, qz) = (pose.x_m - lx, pose.z_m - lz);
        let r = qx.hypot(qz);
        let theta_goal = lx.atan2(lz);
        let theta = wrap_angle((-qx).atan2(-qz) - theta_goal);
        let beta_centre = wrap_angle((-qx).atan2(-qz) - pose.heading_rad);
        let r_min = lm.r_goal;
        let r_max = g.r_max_factor * lm.r_goal;

        // The extreme landmark points (u1 rightmost, u2 leftmost), and the pairs (current,
        // goal pixel) of the final image feedback with the image motion per metre forward.
        let (left, right, pairs, v_per_metre) = match &measured {
            Measured::Points(measured) => {
                // Image points: measured where trusted, reprojected otherwise.
                let pixels: Vec<[f64; 2]> = (0..n)
                    .map(|i| match measured[i] {
                        Some(m) if trusted[i] => m,
                        _ => self
                            .project(&pose, lm.points[i])
                            .unwrap_or([self.camera.cx, self.camera.cy]),
                    })
                    .collect();
                let range_of = |i: usize| {
                    let c = pose.camera_from_world(lm.points[i]);
                    c[0].hypot(c[2])
                };
                let extreme = |i: usize| Extreme {
                    u: pixels[i][0],
                    range_m: range_of(i),
                };
                let right = (0..n)
                    .max_by(|&a, &b| pixels[a][0].total_cmp(&pixels[b][0]))
                    .unwrap_or(0);
                let left = (0..n)
                    .min_by(|&a, &b| pixels[a][0].total_cmp(&pixels[b][0]))
                    .unwrap_or(0);
                let pairs: Vec<([f64; 2], [f64; 2])> = (0..n)
                    .filter(|&i| measured[i].is_some() && trusted[i])
                    .map(|i| (pixels[i], lm.desired[i]))
                    .collect();
                (extreme(left), extreme(right), pairs, lm.v_per_metre)
            }
            Measured::Features(f) => {
                let centre = Extreme {
                    u: self.camera.cx,
                    range_m: r,
                };
                let (left, right) = self
                    .feature_extremes(&lm, &pose)
                    .unwrap_or((centre, centre));
                let used: Vec<usize> = (0..f.points.len()).filter(|&i| trusted[i]).collect();
                let pairs = used.iter().map(|&i| (f.current[i], f.desired[i])).collect();
                let v_per_metre = if used.is_empty() {
                    lm.v_per_metre
                } else {
                    used.iter()
                        .map(|&i| (f.desired[i][1] - self.camera.cy) / f.goal_depth[i])
                        .sum::<f64>()
                        / used.len() as f64
                };
                (left, right, pairs, v_per_metre)
            }
        };
        let u_right_target = self.camera.width as f64 - 0.5 - g.margin_px;
        let u_left_target = g.margin_px - 0.5;

        if first_step {
            self.direction = if theta >= 0.0 { 1.0 } else { -1.0 };
            self.mode = if theta.abs() < 2e-3 {
                Mode::Radial
            } else if r >= r_max {
                Mode::RotateToForwardEdge
            } else {
                Mode::RotateToBackEdge
            };
        }
        let (back_edge, forward_edge) = if self.direction > 0.0 {
            (Edge::Right, Edge::Left)
        } else {
            (Edge::Left, Edge::Right)
        };
        let edge_point = |edge: Edge| match edge {
            Edge::Right => (right, u_right_target),
            Edge::Left => (left, u_left_target),
        };
        let crossed = self.direction * theta <= 0.0;

        // Switching surfaces (paper 004, Fig. 5).
        let edge_error = |edge: Edge| {
            let (e, t) = edge_point(edge);
            e.u - t
        };
        self.mode = match self.mode {
            Mode::RotateToBackEdge if edge_error(back_edge).abs() < EDGE_TOLERANCE_PX => {
                Mode::DriveBackward
            }
            Mode::RotateToForwardEdge if edge_error(forward_edge).abs() < EDGE_TOLERANCE_PX => {
                Mode::DriveForward
            }
            Mode::DriveBackward | Mode::DriveForward if crossed => Mode::Radial,
            Mode::DriveBackward if r >= r_max => Mode::RotateToForwardEdge,
            Mode::DriveForward if r <= r_min => Mode::RotateToBackEdge,
            m => m,
        };

        // Near θ*, cap the speed so that one step moves θ by at most a fraction of its error.
        let theta_cap = |v: f64| {
            let per_mps = beta_centre.sin().abs() * dt_s / r.max(0.1);
            let cap = (0.3 * theta.abs() + 2e-4) / per_mps.max(1e-9);
            v.clamp(-cap, cap)
        };
        let mut command = Command::ZERO;
        match self.mode {
            Mode::RotateToBackEdge | Mode::RotateToForwardEdge => {
                let edge = if self.mode == Mode::RotateToBackEdge {
                    back_edge
                } else {
                    forward_edge
                };
                let (e, target) = edge_point(edge);
                let bearing = bearing_of(&self.camera, e.u);
                let target_bearing = bearing_of(&self.camera, target);
                let w = self.hold_bearing(0.0, bearing, e.range_m, target_bearing);
                command.yaw_rate_rps = w + g.epsilon_omega * w.signum();
            }
            Mode::DriveBackward | Mode::DriveForward => {
                let (edge, v) = if self.mode == Mode::DriveBackward {
                    (
                        back_edge,
                        -(g.lambda_v * (r_max - r).max(0.0) + g.epsilon_v),
                    )
                } else {
                    (
                        forward_edge,
                        g.lambda_v * (r - r_min).max(0.0) + g.epsilon_v,
                    )
                };
                let v = theta_cap(v.clamp(-g.max_speed_mps, g.max_speed_mps));
                let (e, target) = edge_point(edge);
                let bearing = bearing_of(&self.camera, e.u);
                command.forward_mps = v;
                command.yaw_rate_rps =
                    self.hold_bearing(v, bearing, e.range_m, bearing_of(&self.camera, target));
            }
            Mode::Radial => {
                let e_r = r - lm.r_goal;
                let mut v = (g.lambda_v * e_r).clamp(-g.max_speed_mps, g.max_speed_mps);
                if e_r.abs() > 0.01 {
                    v += 0.25 * g.epsilon_v * e_r.signum();
                }
                // Steer slightly off the landmark so that θ keeps shrinking while r is regulated.
                let target = (-g.k_theta * theta * e_r.signum()).clamp(-0.1, 0.1);
                // Face the landmark first (the paper: rotate until φ = 0, then drive): turning
                // while driving would carry the robot off the radial line.
                if (beta_centre - target).abs() > 0.05 {
                    v = 0.0;
                }
                command.forward_mps = v;
                command.yaw_rate_rps = self.hold_bearing(v, beta_centre, r, target);
                if (r - lm.r_goal).abs() < 0.005 && (beta_centre - target).abs() < 0.01 {
                    self.mode = Mode::ImageFeedback;
                    self.image_feedback_time_s = 0.0;
                    self.image_error_filtered = None;
                }
            }
            Mode::ImageFeedback => {
                if !pairs.is_empty() {
                    let m = pairs.len() as f64;
                    let mut e = (0.0, 0.0);
                    for (c, d) in &pairs {
                        e.0 += (c[0] - d[0]) / m;
                        e.1 += (c[1] - d[1]) / m;
                    }
                    let f = self
                        .image_error_filtered
                        .map_or(e, |p| (0.8 * p.0 + 0.2 * e.0, 0.8 * p.1 + 0.2 * e.1));
                    self.image_error_filtered = Some(f);
                    signals.push(("image_error_u_px", e.0));
                    signals.push(("image_error_v_px", e.1));
                    command.yaw_rate_rps = g.k_image * e.0 / self.camera.fx;
                    command.forward_mps = -g.k_image * e.1 / v_per_metre;
                    self.image_feedback_time_s += dt_s;
                    if self.image_feedback_time_s > 1.5 && f.0.abs() < 0.3 && f.1.abs() < 0.3 {
                        self.mode = Mode::Done;
                        command = Command::ZERO;
                    }
                }
            }
            Mode::Done => {}
        }
        let command = command.saturated(g.max_speed_mps, g.max_yaw_rate_rps);
        self.last_command = command;

        // Feature mode: the trusted features of a vision fit extend the model.
        if let (Measured::Features(f), Some(model)) = (&measured, self.landmark.as_mut()) {
            if self.coast_steps == 0 {
                for i in (0..f.points.len()).filter(|&i| trusted[i]) {
                    if model.points.len() >= MAX_MODEL_POINTS {
                        break;
                    }
                    if model.cells.insert(Self::model_cell(f.desired[i])) {
                        model.points.push(f.points[i]);
                        model.desired.push(f.desired[i]);
                    }
                }
            }
            signals.push(("model_points", model.points.len() as f64));
        }

        signals.extend([
            ("r_est_m", r),
            ("theta_est_deg", theta.to_degrees()),
            ("psi_est_deg", pose.heading_rad.to_degrees()),
            ("e_r_m", r - lm.r_goal),
            ("e_theta_deg", theta.to_degrees()),
            ("u1_rightmost_px", right.u),
            ("u2_leftmost_px", left.u),
            ("u_right_margin_px", u_right_target),
            ("u_left_margin_px", u_left_target),
            ("r_min_m", r_min),
            ("r_max_m", r_max),
            ("coasting", (self.coast_steps > 0) as u8 as f64),
            ("fit_worst_px", self.fit_worst_px),
            ("outliers_rejected", self.outliers_rejected as f64),
        ]);
        Ok(ControlOutput {
            command,
            signals,
            halt: None,
        })
    }

    fn phase(&self) -> &'static str {
        if self.started {
            self.mode.name()
        } else {
            "0 acquire"
        }
    }

    fn finished(&self) -> bool {
        self.started && self.mode == Mode::Done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four horizontal-plane points seen from the goal and from `pose`, exactly.
    fn views(law: &LandmarkFov, pose: &PlanarPose) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
        let h = law.plane_height_m;
        let pts = [
            [-0.25, h, 0.95],
            [0.25, h, 0.95],
            [0.25, h, 1.45],
            [-0.25, h, 1.45],
        ];
        let goal = PlanarPose::default();
        let des = pts
            .iter()
            .map(|p| law.project(&goal, *p).unwrap())
            .collect();
        let cur = pts.iter().map(|p| law.project(pose, *p).unwrap()).collect();
        (cur, des)
    }

    #[test]
    fn homography_decomposition_recovers_the_pose() {
        let camera = PinholeCamera::new(380.0, 380.0, 319.5, 239.5, 640, 480).unwrap();
        let law = LandmarkFov::new(LandmarkFovGains::default(), camera, 0.3).unwrap();
        for truth in [
            PlanarPose::new(0.3, -0.4, 0.2),
            PlanarPose::new(-1.1, 0.5, 1.0),
            PlanarPose::new(0.0, 0.0, 0.0),
            PlanarPose::new(1.5, 1.9, -2.0),
        ] {
            let (cur, des) = views(&law, &truth);
            let h = homography::dlt(&cur, &des, None).unwrap();
            let pose = law.pose_from_homography(&h).unwrap();
            assert!(pose.distance_to(&truth) < 1e-8, "{pose:?} vs {truth:?}");
            assert!(wrap_angle(pose.heading_rad - truth.heading_rad).abs() < 1e-9);
        }
    }

    #[test]
    fn a_false_match_is_rejected_and_the_pose_kept() {
        let camera = PinholeCamera::new(380.0, 380.0, 319.5, 239.5, 640, 480).unwrap();
        let mut law = LandmarkFov::new(LandmarkFovGains::default(), camera, 0.3).unwrap();
        let truth = PlanarPose::new(-0.6, -0.3, 0.4);
        let (mut cur, des) = views(&law, &truth);
        law.landmark = Some(law.learn_landmark(&des).unwrap());
        cur[2] = [100.0, 400.0];
        let measured: Vec<Option<[f64; 2]>> = cur.iter().copied().map(Some).collect();
        let (pose, trusted) = law.estimate_pose(&measured, None, &[]).unwrap();
        assert_eq!(trusted, vec![true, true, false, true]);
        assert!(pose.distance_to(&truth) < 1e-6);
    }

    /// A textured landmark: a grid of floor points seen from the goal and from `pose`, every
    /// third current pixel (from the 10th on) replaced by a false match.
    fn feature_views(law: &LandmarkFov, pose: &PlanarPose) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
        let h = law.plane_height_m;
        let goal = PlanarPose::default();
        let (mut cur, mut des) = (Vec::new(), Vec::new());
        for i in 0..15 {
            for j in 0..15 {
                let p = [-0.3 + 0.04 * i as f64, h, 0.9 + 0.04 * j as f64];
                let (Some(d), Some(c)) = (law.project(&goal, p), law.project(pose, p)) else {
                    continue;
                };
                let k = des.len();
                des.push(d);
                cur.push(if k >= 10 && k.is_multiple_of(3) {
                    [(37 * k % 600) as f64, (53 * k % 200 + 250) as f64]
                } else {
                    c
                });
            }
        }
        (cur, des)
    }

    #[test]
    fn texture_features_give_the_pose_despite_false_matches() {
        let camera = PinholeCamera::new(380.0, 380.0, 319.5, 239.5, 640, 480).unwrap();
        let mut law = LandmarkFov::new(LandmarkFovGains::default(), camera, 0.3).unwrap();
        let truth = PlanarPose::new(-0.2, -0.3, 0.15);
        let (cur, des) = feature_views(&law, &truth);
        let lm = law.learn_landmark(&des).unwrap();
        assert!(lm.features && lm.points.len() == des.len());
        // The 5–95 % middle of the grid is its centre.
        assert!((lm.centre_xz.0 - -0.02).abs() < 0.02 && (lm.centre_xz.1 - 1.18).abs() < 0.02);
        law.landmark = Some(lm.clone());
        let mut features = Features::default();
        for (c, d) in cur.iter().zip(&des) {
            let (p, depth) = law.back_project(*d).unwrap();
            features.points.push(p);
            features.current.push(*c);
            features.desired.push(*d);
            features.goal_depth.push(depth);
        }
        let (pose, trusted) = law.estimate_features(&features, None, &[]).unwrap();
        assert!(pose.distance_to(&truth) < 1e-6, "{pose:?}");
        assert!(wrap_angle(pose.heading_rad - truth.heading_rad).abs() < 1e-6);
        let false_matches = (0..des.len()).filter(|&k| k >= 10 && k.is_multiple_of(3));
        assert!(false_matches.clone().all(|k| !trusted[k]));
        assert_eq!(
            trusted.iter().filter(|t| **t).count(),
            des.len() - false_matches.count()
        );
        // The robust extremes are the model's, seen from the pose, with 2 % left beyond.
        let (left, right) = law.feature_extremes(&lm, &truth).unwrap();
        let mut us: Vec<f64> = lm
            .points
            .iter()
            .map(|p| law.project(&truth, *p).unwrap()[0])
            .collect();
        us.sort_by(f64::total_cmp);
        let beyond = (0.02 * us.len() as f64).floor() as usize;
        assert_eq!(left.u, us[beyond]);
        assert_eq!(right.u, us[us.len() - 1 - beyond]);
    }

    #[test]
    fn bad_configuration_is_rejected() {
        let camera = PinholeCamera::new(380.0, 380.0, 319.5, 239.5, 640, 480).unwrap();
        let gains = LandmarkFovGains {
            epsilon_v: -0.1,
            ..Default::default()
        };
        assert!(LandmarkFov::new(gains, camera, 0.3).is_err());
        assert!(LandmarkFov::new(LandmarkFovGains::default(), camera, 0.0).is_err());
    }
}
