//! Epipole-based visual servoing of a nonholonomic (unicycle) camera-robot, after Mariottini,
//! Prattichizzo and Oriolo (paper 000), in three steps:
//!
//! 1. rotate on the spot until the auto-epipolar condition holds (all bitangents of the
//!    overlapped images meet in one point, i.e. the current and goal headings agree);
//! 2. input–output feedback linearisation on y1 = x of the current epipole and y2 = x of the
//!    desired epipole, with the decoupling matrix evaluated from the measured epipoles and a
//!    constant distance estimate d̂ > 0, tracking parabolas that reach zero at T_a and T_d;
//! 3. translate along the optical axis until the current features overlap the desired ones,
//!    steering by the epipoles while they are still measured (an addition to the paper, below).
//!
//! ## Epipole kinematics (derived here; the paper's printed formulas are garbled)
//!
//! Goal camera at the origin, current camera at (x, z) with heading φ (see `sim`), f the focal
//! length in pixels, epipole coordinates relative to the principal point. Write the current
//! centre as ρ·(sin γ, cos γ), ρ = d its distance to the goal. Then
//!
//! * y2 = f·x/z = f·tan γ (the current centre seen by the goal camera),
//! * y1 = f·(x cos φ − z sin φ)/(x sin φ + z cos φ) = f·tan(γ − φ) (the goal centre seen by the
//!   current camera),
//!
//! and with ẋ = v sin φ, ż = v cos φ, φ̇ = ω:
//!
//! * ẏ1 = −σ·y1·√(1 + y1²/f²)/d · v − (f + y1²/f) · ω,
//! * ẏ2 = −σ·y1·(1 + y2²/f²)/(d·√(1 + y1²/f²)) · v,
//!
//! where σ = sign cos(γ − φ) = −1 when the goal centre lies in front of the current camera (the
//! set-up of this law: the robot starts farther from the scene than the goal, facing it). So
//! ẏ = E(y1, y2, d)·(v, ω) with det E = (f + y1²/f)·E21 ∝ y1: E is singular when y1 = 0, which is
//! why y2 must reach zero first (T_a > T_d). With d replaced by d̂ the closed loop is
//! ζ̇1 = −k1 ζ1 + c·ζ2-terms, ζ̇2 = −k2 (d̂/d) ζ2 (+ a feed-forward mismatch that vanishes after
//! T_d): stable for every d̂ > 0, as the paper states.
//!
//! ## Steering in step 3 (not in the paper)
//!
//! The paper drives step 3 open loop in heading, so a heading error δ left by step 2 ends as a
//! lateral error d·δ (0.5° over 10 m is 9 cm). While the baseline still gives epipoles, the
//! heading relative to the goal is φ = atan(y2/f) − atan(y1/f), and the lateral offset over the
//! remaining distance is −y2/f. Steering toward the point of the goal's optical axis at a
//! fraction k of the remaining distance, φ* = atan(y2/(k f)), makes that ratio shrink like
//! |z|^(1/k − 1): with k = ½ the lateral offset falls like z² and the heading error like z.
//! Once the size error is below `axis_steer_until` the epipoles are too uncertain; the heading
//! is then held by the image shift of the current features against the desired ones (near the
//! goal the two images differ by little more than a yaw), which removes what epipole noise
//! left in the heading.

use super::measure::{autoepipolar_yaw, bitangents, epipoles, similarity_fit};
use super::{check_positive, Command, ControlOutput, Controller, Observation};
use crate::geometry::epipole::dehomogenize;
use crate::geometry::PinholeCamera;
use crate::{Error, Result};

/// Gains and timing of the three steps. Defaults chosen for the simulator's 2–6 m starts.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct NonholonomicEpipoleGains {
    /// Step 1: yaw rate per radian of remaining rotation (1/s).
    pub rotation_gain: f64,
    /// Step 1 ends when the yaw left to the auto-epipolar condition is below this (rad) for a
    /// few steps.
    pub autoepipolar_tolerance_rad: f64,
    /// Step 2: k1, convergence rate of the current-epipole error (1/s).
    pub epipole_current_gain: f64,
    /// Step 2: k2, convergence rate of the desired-epipole error (1/s).
    pub epipole_desired_gain: f64,
    /// Step 2: T_a, when the current epipole's desired trajectory reaches zero (s).
    pub time_current_s: f64,
    /// Step 2: T_d, when the desired epipole's desired trajectory reaches zero (s); T_a > T_d.
    pub time_desired_s: f64,
    /// Step 2, after T_d: the desired epipole's error is ignored within this band (px, ≥ 0).
    /// Once the robot is on the goal's axis, moving along it does not change y2, so a
    /// measurement bias of a pixel or two (far scenes) would otherwise drive it backwards
    /// without end; step 3's steering removes the lateral offset the band leaves.
    pub desired_epipole_band_px: f64,
    /// Step 2: constant estimate d̂ of the unknown distance to the goal (m).
    pub distance_estimate_m: f64,
    /// Step 2 ends after T_a once both (filtered) epipoles are within this (px)...
    pub epipole_tolerance_px: f64,
    /// ...or at T_a plus this (s), whichever comes first.
    pub settle_time_s: f64,
    /// Weight of a new current-epipole (and image-size) measurement in a first-order filter,
    /// (0, 1].
    pub epipole_filter: f64,
    /// Same for the desired epipole, filtered harder: with d̂ < d its loop is slow, and its
    /// noise, divided by a small y1 near the end of step 2, would shake the robot.
    pub desired_epipole_filter: f64,
    /// |y1| (px) below which the decoupling matrix is inverted with damping.
    pub singular_band_px: f64,
    /// Gate on a new epipole measurement (steps 2 and 3): one that moves either epipole by
    /// more than `epipole_gate_focal`·f + `epipole_gate_relative`·|filtered value| is taken for
    /// a wrong F (few inliers, a scene leaving the view: 2000 px off where the filter held
    /// −110) and skipped; the law acts on the filtered values meanwhile.
    pub epipole_gate_focal: f64,
    /// See `epipole_gate_focal`.
    pub epipole_gate_relative: f64,
    /// After this many skipped measurements in a row the filter restarts from the new one
    /// (the epipoles really moved).
    pub epipole_gate_patience: u32,
    /// Step 3: forward speed per unit of relative image-size error (m/s).
    pub translation_gain: f64,
    /// Step 3 ends when |1 − current size / desired size| is below this for a few steps.
    pub scale_tolerance: f64,
    /// Step 3: heading rate per radian of heading error relative to the steering target (1/s).
    pub axis_heading_gain: f64,
    /// Step 3: k, the fraction of the remaining distance at which the steering target lies on
    /// the goal's optical axis, (0, 1).
    pub axis_lookahead: f64,
    /// Step 3 steers by the epipoles while |relative size error| is above this (the epipoles
    /// degenerate as the baseline vanishes).
    pub axis_steer_until: f64,
    /// Speed cap (m/s).
    pub max_speed_mps: f64,
    /// Yaw rate cap (rad/s).
    pub max_yaw_rate_rps: f64,
}

impl Default for NonholonomicEpipoleGains {
    fn default() -> Self {
        Self {
            rotation_gain: 1.0,
            autoepipolar_tolerance_rad: 0.5f64.to_radians(),
            epipole_current_gain: 3.0,
            epipole_desired_gain: 3.0,
            time_current_s: 60.0,
            time_desired_s: 20.0,
            distance_estimate_m: 1.0,
            desired_epipole_band_px: 0.0,
            epipole_tolerance_px: 1.0,
            settle_time_s: 10.0,
            epipole_filter: 0.3,
            desired_epipole_filter: 0.1,
            singular_band_px: 3.0,
            epipole_gate_focal: 0.4,
            epipole_gate_relative: 0.75,
            epipole_gate_patience: 5,
            translation_gain: 2.0,
            scale_tolerance: 0.002,
            axis_heading_gain: 0.5,
            axis_lookahead: 0.5,
            axis_steer_until: 0.15,
            max_speed_mps: 0.8,
            max_yaw_rate_rps: 0.8,
        }
    }
}

impl NonholonomicEpipoleGains {
    /// Every gain > 0 and T_a > T_d (paper 000, Sec. III-B).
    pub fn validate(&self) -> Result<()> {
        check_positive(&[
            ("rotation_gain", self.rotation_gain),
            (
                "autoepipolar_tolerance_rad",
                self.autoepipolar_tolerance_rad,
            ),
            ("epipole_current_gain", self.epipole_current_gain),
            ("epipole_desired_gain", self.epipole_desired_gain),
            ("time_current_s", self.time_current_s),
            ("time_desired_s", self.time_desired_s),
            ("distance_estimate_m", self.distance_estimate_m),
            ("epipole_tolerance_px", self.epipole_tolerance_px),
            ("settle_time_s", self.settle_time_s),
            ("epipole_filter", self.epipole_filter),
            ("desired_epipole_filter", self.desired_epipole_filter),
            ("singular_band_px", self.singular_band_px),
            ("epipole_gate_focal", self.epipole_gate_focal),
            ("epipole_gate_relative", self.epipole_gate_relative),
            ("translation_gain", self.translation_gain),
            ("scale_tolerance", self.scale_tolerance),
            ("axis_heading_gain", self.axis_heading_gain),
            ("axis_lookahead", self.axis_lookahead),
            ("axis_steer_until", self.axis_steer_until),
            ("max_speed_mps", self.max_speed_mps),
            ("max_yaw_rate_rps", self.max_yaw_rate_rps),
        ])?;
        if !(self.desired_epipole_band_px >= 0.0 && self.desired_epipole_band_px.is_finite()) {
            return Err(Error::InvalidConfig(format!(
                "desired_epipole_band_px must be finite and >= 0, got {}",
                self.desired_epipole_band_px
            )));
        }
        if self.axis_lookahead >= 1.0 {
            return Err(Error::InvalidConfig(format!(
                "axis_lookahead must be in (0, 1), got {}: at 1 or more the lateral offset does \
                 not shrink faster than the distance",
                self.axis_lookahead
            )));
        }
        if self.epipole_filter > 1.0 || self.desired_epipole_filter > 1.0 {
            return Err(Error::InvalidConfig(format!(
                "epipole filters must be in (0, 1], got {} and {}",
                self.epipole_filter, self.desired_epipole_filter
            )));
        }
        if self.time_current_s <= self.time_desired_s {
            return Err(Error::InvalidConfig(format!(
                "T_a = {} s must be greater than T_d = {} s: the current epipole must reach zero \
                 after the desired one (paper 000), because the decoupling matrix is singular \
                 when the current epipole's x-coordinate is zero",
                self.time_current_s, self.time_desired_s
            )));
        }
        Ok(())
    }
}

/// The decoupling matrix E with ẏ = E·(v, ω), from the epipole x-coordinates (px, relative to
/// the principal point), the focal length (px) and the distance to the goal (m);
/// `goal_ahead` says the goal centre lies in front of the current camera.
pub fn decoupling_matrix(
    y1: f64,
    y2: f64,
    focal_px: f64,
    distance_m: f64,
    goal_ahead: bool,
) -> [[f64; 2]; 2] {
    let sigma = if goal_ahead { -1.0 } else { 1.0 };
    let a1 = (1.0 + (y1 / focal_px).powi(2)).sqrt();
    let a2 = 1.0 + (y2 / focal_px).powi(2);
    [
        [
            -sigma * y1 * a1 / distance_m,
            -(focal_px + y1 * y1 / focal_px),
        ],
        [-sigma * y1 * a2 / (distance_m * a1), 0.0],
    ]
}

/// Parabola from y0 at t = 0 to 0 at t = T (zero slope there), then 0: value and rate.
pub fn parabolic_reference(y0: f64, period_s: f64, t_s: f64) -> (f64, f64) {
    if t_s >= period_s {
        return (0.0, 0.0);
    }
    let r = t_s / period_s - 1.0;
    (y0 * r * r, 2.0 * y0 * r / period_s)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    Rotate { settled: u32 },
    Epipoles { start_s: f64, y1_0: f64, y2_0: f64 },
    Translate { settled: u32 },
    Done,
}

/// The three-step law. It uses the camera intrinsics it is given (possibly wrong, to test
/// robustness), never the true pose.
#[derive(Debug, Clone)]
pub struct NonholonomicEpipole {
    gains: NonholonomicEpipoleGains,
    camera: PinholeCamera,
    step: Step,
    size_error: Option<f64>,
    last_epipoles: Option<(f64, f64)>,
    /// Epipole measurements skipped in a row by the gate.
    gated_in_a_row: u32,
    steps_taken: u64,
    seed: u64,
}

impl NonholonomicEpipole {
    /// The law in its first step (rotation). `camera` is the intrinsics the law believes; `seed`
    /// seeds its RANSAC fits of F (varied per step). `Error::InvalidConfig` if the gains do not
    /// validate.
    pub fn new(gains: NonholonomicEpipoleGains, camera: PinholeCamera, seed: u64) -> Result<Self> {
        gains.validate()?;
        Ok(Self::new_unchecked(gains, camera, seed))
    }

    /// Skips `validate`: only for showing what happens when the paper's conditions are broken
    /// (T_a ≤ T_d drives the decoupling matrix singular before step 2 ends).
    pub fn new_unchecked(
        gains: NonholonomicEpipoleGains,
        camera: PinholeCamera,
        seed: u64,
    ) -> Self {
        Self {
            gains,
            camera,
            step: Step::Rotate { settled: 0 },
            size_error: None,
            last_epipoles: None,
            gated_in_a_row: 0,
            steps_taken: 0,
            seed,
        }
    }

    /// Whether step 3 still steers by the epipoles (before its first size measurement, or while
    /// the size error is above `axis_steer_until`).
    fn steering(&self) -> bool {
        matches!(self.step, Step::Translate { .. })
            && self
                .size_error
                .is_none_or(|e| e.abs() > self.gains.axis_steer_until)
    }

    fn epipole_x(&self, obs: &Observation) -> Option<(f64, f64)> {
        let e = epipoles(&obs.current, &obs.desired, self.seed ^ self.steps_taken)?;
        let c = dehomogenize(&e.current)?;
        let d = dehomogenize(&e.desired)?;
        Some((c[0] - self.camera.cx, d[0] - self.camera.cx))
    }
}

impl Controller for NonholonomicEpipole {
    fn step(&mut self, obs: &Observation, _dt_s: f64) -> Result<ControlOutput> {
        self.steps_taken += 1;
        let g = self.gains;
        let f = self.camera.fx;
        let mut signals: Vec<(&'static str, f64)> = Vec::new();
        if obs.current.len() < 8 {
            return Ok(ControlOutput::halt(
                format!("only {} matches, F needs 8", obs.current.len()),
                signals,
            ));
        }
        // Epipoles are needed at the end of step 1, during step 2 and in step 3 until the size
        // error falls below `axis_steer_until` (F degenerates as the baseline vanishes). They
        // are low-pass filtered: the law's bandwidth (k1, k2 ~ 3/s) is far below the 10 Hz
        // measurement noise.
        let steering = self.steering();
        let measured = match self.step {
            Step::Rotate { .. } | Step::Epipoles { .. } => self.epipole_x(obs),
            Step::Translate { .. } if steering => self.epipole_x(obs),
            _ => None,
        };
        if let Some((y1, y2)) = measured {
            let (a1, a2) = (g.epipole_filter, g.desired_epipole_filter);
            let gate = |y: f64, p: f64| {
                (y - p).abs() > g.epipole_gate_focal * f + g.epipole_gate_relative * p.abs()
            };
            let filtered = match (self.step, self.last_epipoles) {
                (Step::Epipoles { .. } | Step::Translate { .. }, Some((p1, p2))) => {
                    if (gate(y1, p1) || gate(y2, p2))
                        && self.gated_in_a_row < g.epipole_gate_patience
                    {
                        self.gated_in_a_row += 1;
                        (p1, p2)
                    } else if self.gated_in_a_row >= g.epipole_gate_patience {
                        self.gated_in_a_row = 0;
                        (y1, y2)
                    } else {
                        self.gated_in_a_row = 0;
                        (p1 + a1 * (y1 - p1), p2 + a2 * (y2 - p2))
                    }
                }
                _ => (y1, y2),
            };
            self.last_epipoles = Some(filtered);
            signals.push(("epipole_current_x_px", y1));
            signals.push(("epipole_desired_x_px", y2));
            signals.push(("epipole_current_filtered_px", filtered.0));
            signals.push(("epipole_desired_filtered_px", filtered.1));
            signals.push(("epipole_gated", f64::from(self.gated_in_a_row)));
        }
        let mut command = Command::ZERO;
        let size = (obs.image_width, obs.image_height);
        match self.step {
            Step::Rotate { settled } => {
                if let Some(b) = bitangents(&obs.current, &obs.desired) {
                    signals.push(("bitangent_determinant_cost", b.determinant_cost()));
                }
                let centre = [self.camera.cx, self.camera.cy];
                let Some((yaw, residual, _)) =
                    autoepipolar_yaw(&obs.current, &obs.desired, size, f, centre, 0.9)
                else {
                    return Ok(ControlOutput::halt("bitangents undefined", signals));
                };
                signals.push(("bitangent_residual", residual));
                signals.push(("autoepipolar_yaw_deg", yaw.to_degrees()));
                command.yaw_rate_rps = g.rotation_gain * yaw;
                let settled = if yaw.abs() < g.autoepipolar_tolerance_rad {
                    settled + 1
                } else {
                    0
                };
                self.step = Step::Rotate { settled };
                if settled >= 3 {
                    if let Some((y1, y2)) = measured {
                        self.step = Step::Epipoles {
                            start_s: obs.time_s,
                            y1_0: y1,
                            y2_0: y2,
                        };
                        command = Command::ZERO;
                    }
                }
            }
            Step::Epipoles {
                start_s,
                y1_0,
                y2_0,
            } => {
                let t = obs.time_s - start_s;
                let Some((y1, y2)) = self.last_epipoles else {
                    return Ok(ControlOutput::halt("no epipoles", signals));
                };
                let (r1, r1_rate) = parabolic_reference(y1_0, g.time_current_s, t);
                let (r2, r2_rate) = parabolic_reference(y2_0, g.time_desired_s, t);
                signals.push(("epipole_current_reference_px", r1));
                signals.push(("epipole_desired_reference_px", r2));
                let nu1 = r1_rate - g.epipole_current_gain * (y1 - r1);
                let mut e2 = y2 - r2;
                if t >= g.time_desired_s {
                    e2 = e2.signum() * (e2.abs() - g.desired_epipole_band_px).max(0.0);
                }
                let nu2 = r2_rate - g.epipole_desired_gain * e2;
                let e = decoupling_matrix(y1, y2, f, g.distance_estimate_m, true);
                let det = e[0][0] * e[1][1] - e[0][1] * e[1][0];
                signals.push(("decoupling_det", det));
                // E = [[e11, e12], [e21, 0]]: v from the second row, ω from the first. Near
                // y1 = 0 (the end of step 2) e21 → 0 and noise in y2 would command huge speeds:
                // a damped inverse e21/(e21² + ε²), ε = e21 at |y1| = singular_band_px, keeps v
                // bounded there and is the exact inverse elsewhere.
                let eps =
                    decoupling_matrix(g.singular_band_px, y2, f, g.distance_estimate_m, true)[1][0];
                let v = nu2 * e[1][0] / (e[1][0] * e[1][0] + eps * eps);
                let w = (nu1 - e[0][0] * v) / e[0][1];
                command.forward_mps = v;
                command.yaw_rate_rps = w;
                if !v.is_finite() || !w.is_finite() {
                    return Ok(ControlOutput::halt(
                        "decoupling matrix singular (current epipole at zero)",
                        signals,
                    ));
                }
                let within = y1.abs() < g.epipole_tolerance_px && y2.abs() < g.epipole_tolerance_px;
                if t >= g.time_current_s && (within || t >= g.time_current_s + g.settle_time_s) {
                    self.step = Step::Translate { settled: 0 };
                    command = Command::ZERO;
                }
            }
            Step::Translate { settled } => {
                let Some((scale, shift)) = similarity_fit(&obs.current, &obs.desired) else {
                    return Ok(ControlOutput::halt(
                        "features too few to measure size",
                        signals,
                    ));
                };
                let raw = 1.0 - scale;
                let error = match self.size_error {
                    Some(prev) => prev + g.desired_epipole_filter * (raw - prev),
                    None => raw,
                };
                self.size_error = Some(error);
                signals.push(("size_error", raw));
                signals.push(("size_error_filtered", error));
                command.forward_mps = g.translation_gain * error;
                if let (true, Some(_), Some((y1, y2))) = (steering, measured, self.last_epipoles) {
                    let heading = (y2 / f).atan() - (y1 / f).atan();
                    let target = (y2 / (g.axis_lookahead * f)).atan();
                    signals.push(("heading_estimate_deg", heading.to_degrees()));
                    signals.push(("heading_target_deg", target.to_degrees()));
                    command.yaw_rate_rps = -g.axis_heading_gain * (heading - target);
                } else if !steering {
                    // Near the goal the images differ by little more than a yaw: the fit's
                    // shift, less what the scale moves the principal point by, is −f·tan φ
                    // (plus a parallax of f·x/Z that vanishes with the lateral offset x).
                    let heading = (((1.0 - scale) * self.camera.cx - shift[0]) / f).atan();
                    signals.push(("heading_estimate_deg", heading.to_degrees()));
                    command.yaw_rate_rps = -g.axis_heading_gain * heading;
                }
                let settled = if error.abs() < g.scale_tolerance {
                    settled + 1
                } else {
                    0
                };
                self.step = Step::Translate { settled };
                if settled >= 10 {
                    self.step = Step::Done;
                    command = Command::ZERO;
                }
            }
            Step::Done => {}
        }
        Ok(ControlOutput {
            command: command.saturated(g.max_speed_mps, g.max_yaw_rate_rps),
            signals,
            halt: None,
        })
    }

    fn phase(&self) -> &'static str {
        match self.step {
            Step::Rotate { .. } => "1 rotate to auto-epipolar",
            Step::Epipoles { .. } => "2 epipole feedback linearisation",
            Step::Translate { .. } => "3 translate along optical axis",
            Step::Done => "done",
        }
    }

    fn finished(&self) -> bool {
        self.step == Step::Done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact projections of a fixed 3-D point set for a camera at (x, z) with heading φ (the
    /// optical axis turned toward +x), goal camera at the origin.
    fn observe(points: &[[f64; 3]], camera: &PinholeCamera, pose: [f64; 3], t: f64) -> Observation {
        let project = |[x, z, phi]: [f64; 3], p: &[f64; 3]| {
            let (dx, dz) = (p[0] - x, p[2] - z);
            let xc = dx * phi.cos() - dz * phi.sin();
            let zc = dx * phi.sin() + dz * phi.cos();
            [
                camera.fx * xc / zc + camera.cx,
                camera.fy * p[1] / zc + camera.cy,
            ]
        };
        Observation {
            time_s: t,
            current: points.iter().map(|p| project(pose, p)).collect(),
            desired: points.iter().map(|p| project([0.0; 3], p)).collect(),
            image_width: camera.width,
            image_height: camera.height,
        }
    }

    /// Runs step 3 alone from `pose` (exact measurements, Euler unicycle at 10 Hz) and returns
    /// the final pose.
    fn translate_from(pose: [f64; 3], gains: NonholonomicEpipoleGains) -> [f64; 3] {
        let camera = PinholeCamera::new(500.0, 500.0, 319.5, 239.5, 640, 480).unwrap();
        let mut state = 0x1234_5678_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let points: Vec<[f64; 3]> = (0..60)
            .map(|_| [6.0 * next() - 3.0, 3.0 * next() - 1.5, 3.0 + 6.0 * next()])
            .collect();
        let mut law = NonholonomicEpipole::new(gains, camera, 7).unwrap();
        law.step = Step::Translate { settled: 0 };
        let (dt, mut p) = (0.1, pose);
        for k in 0..3000 {
            let out = law
                .step(&observe(&points, &camera, p, k as f64 * dt), dt)
                .unwrap();
            if law.finished() {
                break;
            }
            let c = out.command;
            p = [
                p[0] + c.forward_mps * p[2].sin() * dt,
                p[1] + c.forward_mps * p[2].cos() * dt,
                p[2] + c.yaw_rate_rps * dt,
            ];
        }
        assert!(law.finished(), "step 3 did not finish");
        p
    }

    /// Step 2 leaves a lateral offset and a heading error; the paper's open-loop translation
    /// keeps the heading and ends off the goal by d·δ, step 3's steering ends on it.
    #[test]
    fn step_3_steering_removes_what_step_2_left() {
        let start = [0.05, -4.0, 0.8f64.to_radians()];
        let steered = translate_from(start, NonholonomicEpipoleGains::default());
        let lateral = steered[0].hypot(steered[1]);
        assert!(lateral < 0.015, "steered: {steered:?}");
        assert!(steered[2].to_degrees().abs() < 0.1, "steered: {steered:?}");
        // Without it (a gain so small the heading does not move), the offset stays.
        let open = translate_from(
            start,
            NonholonomicEpipoleGains {
                axis_heading_gain: 1e-9,
                ..NonholonomicEpipoleGains::default()
            },
        );
        assert!(open[0].abs() > 0.08, "open loop: {open:?}");
    }

    /// One step-2 frame whose correspondences are scrambled (a wrong F, as a scene leaving the
    /// view gives) moves neither filtered epipole nor the command; a lasting change is taken
    /// after `epipole_gate_patience` frames.
    #[test]
    fn a_wild_epipole_measurement_is_gated() {
        let camera = PinholeCamera::new(500.0, 500.0, 319.5, 239.5, 640, 480).unwrap();
        let points: Vec<[f64; 3]> = (0..60)
            .map(|i| {
                let u = (i as f64 * 0.618_034).fract();
                let v = (i as f64 * 0.414_214).fract();
                let w = (i as f64 * 0.732_051).fract();
                [6.0 * u - 3.0, 3.0 * v - 1.5, 3.0 + 6.0 * w]
            })
            .collect();
        let pose = [1.0, -3.0, 10f64.to_radians()];
        let mut law =
            NonholonomicEpipole::new(NonholonomicEpipoleGains::default(), camera, 3).unwrap();
        law.step = Step::Epipoles {
            start_s: 0.0,
            y1_0: 0.0,
            y2_0: 0.0,
        };
        let clean = observe(&points, &camera, pose, 0.1);
        law.step(&clean, 0.1).unwrap();
        let before = law.last_epipoles.unwrap();
        let reference = law.clone().step(&clean, 0.1).unwrap().command;
        // The current view paired with a view 2 m to its side: a consistent F whose epipoles
        // are thousands of pixels out.
        let phi = pose[2];
        let aside = [
            pose[0] + 2.0 * phi.cos() + 0.05 * phi.sin(),
            pose[1] - 2.0 * phi.sin() + 0.05 * phi.cos(),
            phi,
        ];
        let mut wild = clean.clone();
        wild.desired = observe(&points, &camera, aside, 0.1).current;
        let gated = law.step(&wild, 0.1).unwrap().command;
        assert_eq!(law.gated_in_a_row, 1, "the wild frame was not gated");
        assert_eq!(
            law.last_epipoles,
            Some(before),
            "the wild frame moved the filter"
        );
        assert!(
            (gated.forward_mps - reference.forward_mps).abs() < 1e-9
                && (gated.yaw_rate_rps - reference.yaw_rate_rps).abs() < 1e-9,
            "gated {gated:?}, clean {reference:?}"
        );
        // A lasting change: after the patience runs out the filter restarts from it.
        for _ in 0..law.gains.epipole_gate_patience {
            law.step(&wild, 0.1).unwrap();
        }
        assert_ne!(law.last_epipoles, Some(before));
    }
}
