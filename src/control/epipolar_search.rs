//! Eye-in-hand / eye-to-hand epipolar-line search (paper 003).
//!
//! A pixel is picked in the fixed (eye-to-hand) camera's image. Its ray of view holds the
//! object; the search segment is the part of that ray between `near_m` and `near_m + length_m`
//! from the fixed camera. From the known calibration (fixed camera pose, mobile camera pose from
//! the robot's odometry) the epipolar line of the pick in the mobile (eye-in-hand) image is
//! `l = E x_f` with `E = [t]× R`, `(R, t)` = mobile_from_fixed, in normalised coordinates
//! (`F = K_m⁻ᵀ E K_f⁻¹` in pixels, `x_mᵀ F x_f = 0`).
//!
//! Control (eq. 5–7): primary task `e₁ = (ρ, θ − π/2)` (line centred and horizontal) with the
//! line interaction matrix `L₁`; secondary task: centre the image of the segment's first end
//! point, then the second (`e₂` = its normalised coordinates, `L₂` the point interaction
//! matrix), through the projector `P = I − L₁⁺L₁` so that it does not disturb the primary task:
//!
//! ```text
//! v = −λ₁ L₁⁺ e₁ − λ₂ P L₂⁺ e₂
//! ```
//!
//! An end point behind the camera, or more than 75° off its axis, has no usable `e₂`: the
//! camera first pans toward it about its y axis (through `P`, so the line stays centred), then
//! the point task takes over. This is needed when the search starts with the object (and
//! possibly the segment) out of view, the case the paper is for.
//!
//! While scanning, each view's matched features are projected onto the segment (closest point
//! between the pixel's ray and the segment) and chained into a [`DepthPosterior`]; the search
//! stops on its mass / entropy threshold once the whole segment has been seen.

use nalgebra::{Isometry3, Matrix2x6, Matrix3, Matrix6, Point3, Vector2, Vector3, Vector6};

use super::bayes_depth::{DepthLikelihood, DepthPosterior, DepthStop, DepthView};
use super::binocular::{cross_matrix, fundamental_from_pose};
use super::line_feature::{centred_horizontal_error, point_interaction, CameraLine, ImageLine};
use super::posed_camera::PosedCamera;
use crate::geometry::distances::point_line_distance;
use crate::geometry::PinholeCamera;
use crate::{Error, Result};

/// The calibrated two-camera system and the search segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchSetup {
    /// The fixed wide-angle camera that sees the workspace.
    pub fixed: PosedCamera,
    /// Intrinsics of the camera on the robot's end effector.
    pub mobile: PinholeCamera,
    /// Distance from the fixed camera to the segment's first end point, along the ray.
    pub segment_near_m: f64,
    /// Length of the search segment along the ray (m), from `segment_near_m` on.
    pub segment_length_m: f64,
}

/// Tuning of the search.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct SearchGains {
    /// λ₁ (s⁻¹): exponential rate of the line-centring task.
    pub primary_gain_per_s: f64,
    /// λ₂ (s⁻¹): rate of the end-point centring task.
    pub secondary_gain_per_s: f64,
    /// Bound on ‖e₁‖ that the scan must respect (the line stays centred within it).
    pub primary_threshold: f64,
    /// ‖e₁‖ below which the scan starts; below `primary_threshold` so that the small
    /// second-order disturbance of the first scan steps stays inside the bound.
    pub scan_start_threshold: f64,
    /// ‖e₂‖ (normalised units) at which an end point counts as centred.
    pub endpoint_threshold: f64,
    /// Caps on the screw (the whole screw is scaled, so the task directions are kept).
    pub max_linear_m_s: f64,
    /// Cap on the angular part of the screw (rad/s); `max_linear_m_s` caps the linear part (m/s).
    pub max_angular_rad_s: f64,
    /// Depth bins over the segment (paper: 50 over 1.5 m).
    pub bins: usize,
    /// Matches farther than this from the epipolar line (pixels) are ignored.
    pub search_band_px: f64,
    /// Give up after this many passes over the segment.
    pub max_sweeps: usize,
    /// Weight of a new sample in the low-pass estimate of the line drift (0: no
    /// feed-forward, 1: raw differences).
    pub drift_filter: f64,
}

impl Default for SearchGains {
    fn default() -> Self {
        Self {
            primary_gain_per_s: 1.0,
            secondary_gain_per_s: 0.8,
            primary_threshold: 0.01,
            scan_start_threshold: 0.005,
            endpoint_threshold: 0.02,
            max_linear_m_s: 0.15,
            max_angular_rad_s: 0.6,
            bins: 50,
            search_band_px: 12.0,
            max_sweeps: 4,
            drift_filter: 0.2,
        }
    }
}

/// Where the search is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum SearchPhase {
    /// Primary task only: bringing the epipolar line to the centre, horizontal.
    Centring,
    /// Secondary task on: centring the given end point (0 = near, 1 = far).
    Scanning {
        /// The end point being centred: 0 = near, 1 = far.
        endpoint: usize,
        /// Near-to-far sweeps completed before this one, from 0 up to `max_sweeps − 1`.
        sweep: usize,
    },
    /// Stopped: the posterior passed its threshold (or the sweeps ran out).
    Done {
        /// True when the stop rule was met, false when the sweeps ran out.
        converged: bool,
    },
}

/// What the robot measures at one step.
#[derive(Clone, Copy, Debug)]
pub struct SearchObservation<'a> {
    /// Mobile camera pose from the robot's odometry.
    pub mobile_from_world: Isometry3<f64>,
    /// The picked pixel in the fixed image (tracked, so it may move with the object).
    pub picked_px: [f64; 2],
    /// Pixels in the mobile image whose descriptors matched the picked patch.
    pub matches_px: &'a [[f64; 2]],
    /// Time since the previous observation (for the moving-pick feed-forward).
    pub dt_s: f64,
}

/// One output of the law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchOutput {
    /// Mobile camera velocity screw `(v, ω)` in the camera frame.
    pub screw: Vector6<f64>,
    /// The phase after this step.
    pub phase: SearchPhase,
    /// The pick's epipolar line in the mobile image (normalised coordinates, `sin θ ≥ 0`).
    pub line: ImageLine,
    /// Primary task error `e₁ = (ρ, θ − π/2)`: zero when the line is centred and horizontal.
    pub primary_error: [f64; 2],
    /// `e₂` when scanning.
    pub secondary_error: Option<[f64; 2]>,
    /// Whether this step's view was chained into the posterior.
    pub view_used: bool,
    /// Matches kept (inside the band, on the segment).
    pub matches_used: usize,
}

/// The search segment of a pick: its end points and unit direction (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchSegment {
    /// Near end point (world frame, m).
    pub near: Point3<f64>,
    /// Far end point (world frame, m).
    pub far: Point3<f64>,
    /// Unit direction of the ray, near to far (world frame).
    pub direction: Vector3<f64>,
    /// Length of the segment (m).
    pub length_m: f64,
}

impl SearchSegment {
    /// The point at `depth_m` along the segment from its near end (world frame).
    pub fn point_at(&self, depth_m: f64) -> Point3<f64> {
        self.near + self.direction * depth_m
    }
}

impl SearchSetup {
    /// Checks a pick: it must lie inside the fixed image.
    pub fn check_pick(&self, picked_px: [f64; 2]) -> Result<()> {
        if !(picked_px[0].is_finite() && picked_px[1].is_finite() && self.fixed.in_image(picked_px))
        {
            return Err(Error::InvalidInput(format!(
                "picked pixel ({:.1}, {:.1}) is outside the fixed camera's {}×{} image",
                picked_px[0],
                picked_px[1],
                self.fixed.intrinsics.width,
                self.fixed.intrinsics.height
            )));
        }
        Ok(())
    }

    /// The segment of the ray of view of a pick.
    pub fn segment(&self, picked_px: [f64; 2]) -> Result<SearchSegment> {
        self.check_pick(picked_px)?;
        if !(self.segment_length_m > 0.0 && self.segment_near_m >= 0.0) {
            return Err(Error::InvalidConfig(format!(
                "search segment must have positive length and non-negative near distance, got \
                 near {} m, length {} m",
                self.segment_near_m, self.segment_length_m
            )));
        }
        let centre = self.fixed.centre_world();
        let direction = self.fixed.ray_world(picked_px);
        Ok(SearchSegment {
            near: centre + direction * self.segment_near_m,
            far: centre + direction * (self.segment_near_m + self.segment_length_m),
            direction,
            length_m: self.segment_length_m,
        })
    }

    /// Essential matrix `E = [t]× R` (mobile_from_fixed = (R, t)), for `x_mᵀ E x_f = 0` in
    /// normalised coordinates. Zero baseline: error.
    pub fn essential(&self, mobile_from_world: &Isometry3<f64>) -> Result<Matrix3<f64>> {
        let mobile_from_fixed = mobile_from_world * self.fixed.camera_from_world.inverse();
        let t = mobile_from_fixed.translation.vector;
        if t.norm() < 1e-6 {
            return Err(Error::Degenerate(format!(
                "fixed and mobile optical centres are {:.1e} m apart: with a zero baseline the \
                 pick has no epipolar line",
                t.norm()
            )));
        }
        Ok(cross_matrix(&t) * mobile_from_fixed.rotation.to_rotation_matrix().into_inner())
    }

    /// Pixel fundamental matrix `F = K_m⁻ᵀ E K_f⁻¹` (`x_mᵀ F x_f = 0`).
    pub fn fundamental(&self, mobile_from_world: &Isometry3<f64>) -> Result<Matrix3<f64>> {
        let mobile_from_fixed = mobile_from_world * self.fixed.camera_from_world.inverse();
        fundamental_from_pose(
            &self.fixed.intrinsics.k(),
            &self.mobile.k(),
            &mobile_from_fixed,
        )
    }

    /// The epipolar line of a pick in the mobile image, normalised coordinates, `sin θ ≥ 0`.
    pub fn epipolar_line(
        &self,
        mobile_from_world: &Isometry3<f64>,
        picked_px: [f64; 2],
    ) -> Result<ImageLine> {
        self.check_pick(picked_px)?;
        let e = self.essential(mobile_from_world)?;
        let x_f = self.fixed.intrinsics.k_inv() * Vector3::new(picked_px[0], picked_px[1], 1.0);
        let l = e * x_f;
        let n = Vector2::new(l.x, l.y).norm();
        if n < 1e-12 * l.norm().max(1e-300) {
            return Err(Error::Degenerate(
                "the pick's ray passes through the mobile optical centre: no line".into(),
            ));
        }
        let sign = if l.y < 0.0 { -1.0 } else { 1.0 };
        Ok(ImageLine {
            rho: -sign * l.z / n,
            theta_rad: (sign * l.y / n).atan2(sign * l.x / n),
        })
    }
}

/// Depth along the segment of the point nearest to the ray of a mobile pixel (eq. 10–11 in
/// general position); None when the ray is parallel to the segment.
pub fn depth_on_segment(
    mobile: &PosedCamera,
    segment: &SearchSegment,
    pixel: [f64; 2],
) -> Option<f64> {
    let c = mobile.centre_world();
    let r = mobile.ray_world(pixel);
    let u = segment.direction;
    let w = segment.near - c;
    let b = u.dot(&r);
    let denom = 1.0 - b * b;
    if denom < 1e-9 {
        return None;
    }
    // Minimise ‖near + s u − (c + t r)‖ over s, t.
    let s = (b * w.dot(&r) - w.dot(&u)) / denom;
    s.is_finite().then_some(s)
}

/// An end point more than acos(PAN_COS) = 75° off the optical axis (or behind) is first
/// brought toward the axis by a pan (see [`EpipolarSearch::step`]).
const PAN_COS: f64 = 0.26;

/// The search law with its depth posterior.
#[derive(Clone, Debug)]
pub struct EpipolarSearch {
    /// Where the fixed and mobile cameras are and how far the segment reaches.
    pub setup: SearchSetup,
    /// The law's gains.
    pub gains: SearchGains,
    /// How a matched depth updates the posterior.
    pub likelihood: DepthLikelihood,
    /// When the search stops.
    pub stop: DepthStop,
    phase: SearchPhase,
    posterior: DepthPosterior,
    /// Posterior after each chained view, for plots.
    history: Vec<Vec<f64>>,
    /// Previous pick, to estimate how fast the object's motion moves the line.
    last_pick: Option<[f64; 2]>,
    /// Low-pass estimate of `∂e₁/∂t` due to the object's motion alone.
    line_drift: Vector2<f64>,
}

impl EpipolarSearch {
    /// The law for a pick (pixel in the fixed image), in its centring phase with a uniform
    /// posterior over `gains.bins` bins. Errors: the pick outside the fixed image or an unusable
    /// segment, gains or likelihood.
    pub fn new(
        setup: SearchSetup,
        gains: SearchGains,
        likelihood: DepthLikelihood,
        stop: DepthStop,
        picked_px: [f64; 2],
    ) -> Result<Self> {
        setup.segment(picked_px)?;
        if !(gains.primary_gain_per_s > 0.0
            && gains.secondary_gain_per_s > 0.0
            && gains.primary_threshold > 0.0
            && gains.scan_start_threshold > 0.0
            && gains.scan_start_threshold <= gains.primary_threshold
            && gains.endpoint_threshold > 0.0
            && gains.max_linear_m_s > 0.0
            && gains.max_angular_rad_s > 0.0
            && (0.0..=1.0).contains(&gains.drift_filter))
        {
            return Err(Error::InvalidConfig(format!(
                "search gains and thresholds must be positive: {gains:?}"
            )));
        }
        if !(likelihood.sigma_m > 0.0
            && likelihood.object_matches_per_view > 0.0
            && likelihood.false_matches_per_view > 0.0
            && likelihood.view_weight > 0.0)
        {
            return Err(Error::InvalidConfig(format!(
                "depth likelihood parameters must be positive: {likelihood:?}"
            )));
        }
        let posterior = DepthPosterior::uniform(gains.bins, setup.segment_length_m)?;
        Ok(Self {
            setup,
            gains,
            likelihood,
            stop,
            phase: SearchPhase::Centring,
            posterior,
            history: Vec::new(),
            last_pick: None,
            line_drift: Vector2::zeros(),
        })
    }

    /// The current phase.
    pub fn phase(&self) -> SearchPhase {
        self.phase
    }

    /// The depth posterior so far.
    pub fn posterior(&self) -> &DepthPosterior {
        &self.posterior
    }

    /// The posterior after each chained view (views × bins).
    pub fn history(&self) -> &[Vec<f64>] {
        &self.history
    }

    /// One control step.
    pub fn step(&mut self, obs: &SearchObservation<'_>) -> Result<SearchOutput> {
        let segment = self.setup.segment(obs.picked_px)?;
        let mobile = PosedCamera::new(self.setup.mobile, obs.mobile_from_world);
        // Measured line from the calibration (E = [t]×R); L₁ from the same 3-D line.
        let line = self
            .setup
            .epipolar_line(&obs.mobile_from_world, obs.picked_px)?;
        let fixed_centre_in_mobile = obs.mobile_from_world * self.setup.fixed.centre_world();
        let camera_line = CameraLine {
            point: fixed_centre_in_mobile,
            direction: obs.mobile_from_world * segment.direction,
        };
        let (_, l1) = camera_line.interaction()?;
        let e1 = centred_horizontal_error(&line);
        let e1_norm = Vector2::new(e1[0], e1[1]).norm();
        let l1_pinv = pseudo_inverse_2x6(&l1)
            .ok_or_else(|| Error::Degenerate("the line interaction matrix has lost rank".into()))?;
        // A moving object moves its ray, hence the line, at a rate the camera motion did not
        // cause: estimate it by re-evaluating the previous pick from the current pose, and
        // cancel it (v = −L⁺(λ e + ∂ê/∂t)), so the centring does not lag behind the object.
        if let Some(prev) = self.last_pick {
            if obs.dt_s > 0.0 && prev != obs.picked_px {
                if let Ok(prev_line) = self.setup.epipolar_line(&obs.mobile_from_world, prev) {
                    let p = centred_horizontal_error(&prev_line);
                    let drift = Vector2::new(e1[0] - p[0], e1[1] - p[1]) / obs.dt_s;
                    self.line_drift += (drift - self.line_drift) * self.gains.drift_filter;
                }
            }
        }
        self.last_pick = Some(obs.picked_px);
        let primary = -(l1_pinv
            * (Vector2::new(e1[0], e1[1]) * self.gains.primary_gain_per_s + self.line_drift));

        if self.phase == SearchPhase::Centring && e1_norm < self.gains.scan_start_threshold {
            self.phase = SearchPhase::Scanning {
                endpoint: 0,
                sweep: 0,
            };
        }
        let mut out = SearchOutput {
            screw: primary,
            phase: self.phase,
            line,
            primary_error: e1,
            secondary_error: None,
            view_used: false,
            matches_used: 0,
        };
        match self.phase {
            SearchPhase::Done { .. } => {
                out.screw = Vector6::zeros();
                return Ok(out);
            }
            SearchPhase::Centring => {}
            SearchPhase::Scanning { endpoint, sweep } => {
                // Chain this view into the depth posterior.
                let used = self.chain_view(&mobile, &segment, obs)?;
                out.view_used = true;
                out.matches_used = used;
                if self.stop.reached(&self.posterior) {
                    self.phase = SearchPhase::Done { converged: true };
                    out.phase = self.phase;
                    out.screw = Vector6::zeros();
                    return Ok(out);
                }
                let target = if endpoint == 0 {
                    segment.near
                } else {
                    segment.far
                };
                let p = obs.mobile_from_world * target;
                let projector = Matrix6::identity() - l1_pinv * l1;
                if p.z <= PAN_COS * p.coords.norm() {
                    // The end point is behind the camera or far to its side, where e₂ = (x/z,
                    // y/z) is undefined or meaningless: pan toward it about the camera's y
                    // axis (the epipolar plane's normal once the line is centred and
                    // horizontal, so the pan keeps the line), through the projector, at the
                    // angular cap; the point task takes over once it is in front.
                    out.secondary_error = None;
                    let toward = if p.x < 0.0 { -1.0 } else { 1.0 };
                    let pan = Vector6::new(0.0, 0.0, 0.0, 0.0, toward, 0.0)
                        * self.gains.max_angular_rad_s;
                    out.screw += projector * pan;
                    out.screw = saturate(
                        out.screw,
                        self.gains.max_linear_m_s,
                        self.gains.max_angular_rad_s,
                    );
                    return Ok(out);
                }
                let (x, y) = (p.x / p.z, p.y / p.z);
                let e2 = Vector2::new(x, y);
                out.secondary_error = Some([x, y]);
                let l2 = point_interaction(x, y, p.z);
                if let Some(l2_pinv) = pseudo_inverse_2x6(&l2) {
                    out.screw -= projector * l2_pinv * e2 * self.gains.secondary_gain_per_s;
                }
                if e2.norm() < self.gains.endpoint_threshold {
                    self.phase = match endpoint {
                        0 => SearchPhase::Scanning { endpoint: 1, sweep },
                        _ if sweep + 1 >= self.gains.max_sweeps => {
                            SearchPhase::Done { converged: false }
                        }
                        _ => SearchPhase::Scanning {
                            endpoint: 0,
                            sweep: sweep + 1,
                        },
                    };
                }
            }
        }
        out.screw = saturate(
            out.screw,
            self.gains.max_linear_m_s,
            self.gains.max_angular_rad_s,
        );
        Ok(out)
    }

    /// Projects this view's matches onto the segment and updates the posterior; returns how
    /// many matches were used.
    fn chain_view(
        &mut self,
        mobile: &PosedCamera,
        segment: &SearchSegment,
        obs: &SearchObservation<'_>,
    ) -> Result<usize> {
        let f = self.setup.fundamental(&obs.mobile_from_world)?;
        let line_px = f * Vector3::new(obs.picked_px[0], obs.picked_px[1], 1.0);
        let mut depths = Vec::new();
        for m in obs.matches_px {
            if point_line_distance(&line_px, *m) > self.gains.search_band_px {
                continue;
            }
            if let Some(d) = depth_on_segment(mobile, segment, *m) {
                if (0.0..=segment.length_m).contains(&d) {
                    depths.push(d);
                }
            }
        }
        let seen = (0..self.posterior.bins())
            .map(|i| {
                mobile
                    .observe(&segment.point_at(self.posterior.bin_centre_m(i)))
                    .is_some()
            })
            .collect();
        let used = depths.len();
        self.posterior.update(
            &DepthView {
                seen,
                matched_depths_m: depths,
            },
            &self.likelihood,
        )?;
        self.history.push(self.posterior.probabilities().to_vec());
        Ok(used)
    }
}

/// `Lᵀ (L Lᵀ)⁻¹` of a full-row-rank 2×6 matrix.
fn pseudo_inverse_2x6(l: &Matrix2x6<f64>) -> Option<nalgebra::Matrix6x2<f64>> {
    let llt = l * l.transpose();
    let inv = llt.try_inverse()?;
    let p = l.transpose() * inv;
    p.iter().all(|v| v.is_finite()).then_some(p)
}

/// Scales the whole screw so that neither the linear nor the angular part exceeds its cap.
fn saturate(screw: Vector6<f64>, max_linear: f64, max_angular: f64) -> Vector6<f64> {
    let lin = Vector3::new(screw[0], screw[1], screw[2]).norm();
    let ang = Vector3::new(screw[3], screw[4], screw[5]).norm();
    let scale = 1.0f64
        .min(max_linear / lin.max(1e-300))
        .min(max_angular / ang.max(1e-300));
    screw * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> SearchSetup {
        let fixed = PosedCamera::looking_at(
            PinholeCamera::from_hfov(100f64.to_radians(), 640, 480).unwrap(),
            Point3::new(0.0, -0.8, 1.6),
            Point3::new(0.0, 0.6, 0.0),
            Vector3::z(),
        )
        .unwrap();
        SearchSetup {
            fixed,
            mobile: PinholeCamera::from_hfov(60f64.to_radians(), 640, 480).unwrap(),
            segment_near_m: 0.8,
            segment_length_m: 1.5,
        }
    }

    fn mobile_pose() -> Isometry3<f64> {
        PosedCamera::looking_at(
            setup().mobile,
            Point3::new(0.9, 0.2, 0.6),
            Point3::new(0.0, 0.5, 0.3),
            Vector3::z(),
        )
        .unwrap()
        .camera_from_world
    }

    #[test]
    fn essential_line_is_the_image_of_the_ray() {
        let s = setup();
        let pose = mobile_pose();
        let pick = [300.0, 260.0];
        let from_e = s.epipolar_line(&pose, pick).unwrap();
        let seg = s.segment(pick).unwrap();
        let from_ray = CameraLine {
            point: pose * seg.near,
            direction: pose * seg.direction,
        }
        .image()
        .unwrap();
        assert!((from_e.rho - from_ray.rho).abs() < 1e-9);
        assert!((from_e.theta_rad - from_ray.theta_rad).abs() < 1e-9);
        // The pixel F has the crate's order: the image of any ray point lies on F·x_f.
        let f = s.fundamental(&pose).unwrap();
        let mobile = PosedCamera::new(s.mobile, pose);
        let p = mobile.project(&seg.point_at(0.7)).unwrap();
        let l = f * Vector3::new(pick[0], pick[1], 1.0);
        assert!(point_line_distance(&l, p) < 1e-6);
        // Depth of a ray point's image is its depth on the segment.
        assert!((depth_on_segment(&mobile, &seg, p).unwrap() - 0.7).abs() < 1e-9);
    }

    #[test]
    fn bad_picks_and_zero_baseline_are_errors() {
        let s = setup();
        assert!(matches!(
            s.segment([-5.0, 10.0]),
            Err(Error::InvalidInput(_))
        ));
        assert!(matches!(
            s.segment([10.0, 480.0]),
            Err(Error::InvalidInput(_))
        ));
        let same_place = s.fixed.camera_from_world;
        assert!(matches!(
            s.epipolar_line(&same_place, [320.0, 240.0]),
            Err(Error::Degenerate(_))
        ));
    }

    /// Pure-math closed loop: centring decays at rate λ₁, the scan keeps the line centred.
    #[test]
    fn primary_decays_and_scan_keeps_it() {
        let s = setup();
        let gains = SearchGains::default();
        let mut law = EpipolarSearch::new(
            s,
            gains,
            DepthLikelihood::default(),
            DepthStop::default(),
            [300.0, 260.0],
        )
        .unwrap();
        let mut world_from_mobile = mobile_pose().inverse();
        let dt = 0.02;
        let mut centring = Vec::new();
        let mut max_during_scan: f64 = 0.0;
        let mut reached_far = false;
        for _ in 0..20000 {
            let obs = SearchObservation {
                mobile_from_world: world_from_mobile.inverse(),
                picked_px: [300.0, 260.0],
                matches_px: &[],
                dt_s: dt,
            };
            let out = law.step(&obs).unwrap();
            let e = Vector2::new(out.primary_error[0], out.primary_error[1]).norm();
            match out.phase {
                SearchPhase::Centring => centring.push(e),
                SearchPhase::Scanning { endpoint, .. } => {
                    max_during_scan = max_during_scan.max(e);
                    reached_far |= endpoint == 1;
                }
                SearchPhase::Done { .. } => break,
            }
            let v = out.screw * dt;
            let motion = Isometry3::from_parts(
                nalgebra::Translation3::new(v[0], v[1], v[2]),
                nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(v[3], v[4], v[5])),
            );
            world_from_mobile *= motion;
        }
        assert!(centring.len() > 20, "{}", centring.len());
        assert!(reached_far);
        assert_eq!(law.phase(), SearchPhase::Done { converged: false });
        assert!(
            max_during_scan < gains.primary_threshold,
            "{max_during_scan}"
        );
        let n = centring.len();
        let rate = (centring[n / 2] / centring[n - 2]).ln() / ((n - 2 - n / 2) as f64 * dt);
        assert!(rate > 0.8 * gains.primary_gain_per_s, "rate {rate}");
    }

    /// An end point behind the camera is no error: the camera pans toward it about its y axis
    /// at the angular cap, through the projector (the line's error does not change to first
    /// order), until the point task can take over.
    #[test]
    fn end_point_behind_the_camera_is_reached_by_a_pan() {
        let s = setup();
        let pick = [300.0, 260.0];
        let seg = s.segment(pick).unwrap();
        // On the segment's far side, looking along the ray away from the fixed camera: the
        // near end point is behind.
        let eye = seg.point_at(1.2) + Vector3::new(0.4, 0.0, 0.1);
        let pose = PosedCamera::looking_at(
            s.mobile,
            eye,
            seg.point_at(1.5) + seg.direction,
            Vector3::z(),
        )
        .unwrap()
        .camera_from_world;
        assert!((pose * seg.near).z < 0.0);
        let mut law = EpipolarSearch::new(
            s,
            SearchGains::default(),
            DepthLikelihood::default(),
            DepthStop::default(),
            pick,
        )
        .unwrap();
        law.phase = SearchPhase::Scanning {
            endpoint: 0,
            sweep: 0,
        };
        let out = law
            .step(&SearchObservation {
                mobile_from_world: pose,
                picked_px: pick,
                matches_px: &[],
                dt_s: 0.02,
            })
            .unwrap();
        assert!(out.secondary_error.is_none());
        assert!(matches!(
            out.phase,
            SearchPhase::Scanning { endpoint: 0, .. }
        ));
        let near = pose * seg.near;
        // The pan turns toward the point (ż = ω_y·x > 0) and respects the cap.
        assert!(out.screw[4] * near.x > 0.0, "{:?}", out.screw);
        let w = Vector3::new(out.screw[3], out.screw[4], out.screw[5]).norm();
        assert!(w <= SearchGains::default().max_angular_rad_s * (1.0 + 1e-9));
    }
}
