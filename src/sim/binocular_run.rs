//! Closed loop of the binocular eye-to-hand law (paper 002) on the simulated rig.
//!
//! The law sees only noisy detections: the end effector and the table corners projected into
//! the two true cameras with pixel noise; it reasons with an approximate model of the rig and
//! with a fundamental matrix estimated once from scene points. The true position is used to
//! score the run only. Pixel mode (`BinocularScenario::pixels`) is in `binocular_pixels`.

use nalgebra::{Point3, Vector3, Vector4};

use super::cartesian::{CartesianRobot, Workspace};
use super::stereo_rig::{default_rig, detect, ModelError, Table};
use crate::control::binocular::{
    table_centre_image, BinocularGains, BinocularServo, BinocularStatus, StereoModel,
};
use crate::geometry::rng::CounterRng;
use crate::{Error, Result};

/// A time window during which something happens to one camera's view of the end effector.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CameraEvent {
    /// The camera affected: 0 or 1.
    pub camera: usize,
    /// Start of the window (s since the run's start, inclusive).
    pub from_s: f64,
    /// End of the window (s, exclusive).
    pub to_s: f64,
}

impl CameraEvent {
    pub(crate) fn active(&self, t: f64, camera: usize) -> bool {
        camera == self.camera && t >= self.from_s && t < self.to_s
    }
}

/// One binocular run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BinocularScenario {
    /// Seed of every random draw: the model error's axis, the scene points of the pair's F,
    /// the start (when not given) and the detection noise.
    pub seed: u64,
    /// How far the law's camera model is from the true rig.
    pub model_error: ModelError,
    /// σ of the detections (pixels, each coordinate).
    pub noise_px: f64,
    /// Control period (s).
    pub dt_s: f64,
    /// Length of the run (s).
    pub duration_s: f64,
    /// The law's gains.
    pub gains: BinocularGains,
    /// Start position; None draws one in the workspace from the seed.
    pub start: Option<[f64; 3]>,
    /// Centre of the table (the target).
    pub table_centre: [f64; 3],
    /// The end effector is hidden from one camera during this window.
    pub occlusion: Option<CameraEvent>,
    /// One camera reports a wrong blob (30 px off) during this window.
    pub wrong_detection: Option<CameraEvent>,
    /// Scene points used to estimate the fundamental matrix of the pair.
    pub scene_points: usize,
    /// Pixel mode: the detections come from rendered images of both fixed cameras.
    pub pixels: Option<super::pixel_scenarios::PixelOptions>,
}

impl Default for BinocularScenario {
    fn default() -> Self {
        Self {
            seed: 1,
            model_error: ModelError::exact(),
            noise_px: 0.05,
            dt_s: 0.02,
            duration_s: 12.0,
            gains: BinocularGains::default(),
            start: None,
            table_centre: [0.03, 0.02, 0.0],
            occlusion: None,
            wrong_detection: None,
            scene_points: 80,
            pixels: None,
        }
    }
}

/// The robot's workspace (starts are drawn in it).
pub const WORKSPACE: Workspace = Workspace {
    min: [-0.3, -0.3, 0.0],
    max: [0.3, 0.3, 0.4],
};

/// One recorded step.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BinocularStep {
    /// Time since the start (s).
    pub t_s: f64,
    /// End-effector position at the step's start (world frame, m).
    pub position_m: [f64; 3],
    /// Commanded velocity `u` (world frame, m/s).
    pub velocity_m_s: [f64; 3],
    /// ‖u‖ (m/s).
    pub speed_m_s: f64,
    /// True 3-D distance to the target (scoring only).
    pub position_error_m: f64,
    /// ‖ȳ‖ as the law measured it.
    pub image_error_px: f64,
    /// Epipolar distance of the two detections (px); NaN when one is missing.
    pub epipolar_distance_px: f64,
    /// The law's saturation η ∈ (0, 1]: 1 when the speed is not capped.
    pub saturation: f64,
    /// What the law did at this step.
    pub status: BinocularStatus,
}

/// What a run achieved.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BinocularSummary {
    /// Scenario name (`binocular-eye-to-hand`).
    pub scenario: &'static str,
    /// Seed of the run.
    pub seed: u64,
    /// Start position (world frame, m).
    pub start_m: [f64; 3],
    /// Target: the table centre (world frame, m).
    pub target_m: [f64; 3],
    /// True distance to the target at the end (m; scoring only).
    pub final_position_error_m: f64,
    /// The final error this run is judged by: 0.1 mm from points, twice that from pixels.
    pub tolerance_m: f64,
    /// Whether the final position error is within `tolerance_m`.
    pub converged: bool,
    /// Rate of the exponential fitted to the position error over the unsaturated phase.
    pub convergence_rate_per_s: f64,
    /// R² of that fit (1 = a perfect exponential).
    pub convergence_fit_r2: f64,
    /// Largest commanded speed over the run (m/s).
    pub max_speed_m_s: f64,
    /// The law's speed cap `v_max` (m/s).
    pub speed_limit_m_s: f64,
    /// Control steps run.
    pub steps: usize,
    /// Steps stopped because the end effector was not detected in a camera.
    pub stopped_steps: usize,
    /// Steps refused because the detections broke the epipolar constraint.
    pub refused_steps: usize,
    /// Inliers of the fundamental matrix estimated from scene points (points mode; pixel
    /// mode reports the inliers of the pair's F as `mean_inliers`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fundamental_points: Option<usize>,
    /// The law's model error (as in the scenario).
    pub model_error: ModelError,
    /// σ of the simulated detections (points mode; 0 in pixel mode, which has none).
    pub noise_px: f64,
    /// "points" (projected points with noise) or "pixels" (rendered images only).
    pub sensing: &'static str,
    /// Pixel mode's figures at the top level: the keys every pixel-mode summary has
    /// (`backend`, `image_size`, `steps_per_second`, `mean_matches`, `mean_inliers`,
    /// `frames_rendered`, `stage_ms`) and this scenario's own; absent in points mode.
    #[serde(flatten)]
    pub pixels: Option<super::binocular_pixels::BinocularPixelFigures>,
}

/// A finished binocular run.
#[derive(Clone, Debug, PartialEq)]
pub struct BinocularRun {
    /// Every step, in order.
    pub steps: Vec<BinocularStep>,
    /// What the run achieved.
    pub summary: BinocularSummary,
    /// Pixel mode with `keep_every`: the kept steps' frames and detections, for pictures.
    pub pictures: Option<super::manip_pictures::BinocularPictures>,
}

/// A start in the workspace at least 10 cm from the target.
pub fn draw_start(seed: u64, target: &Point3<f64>) -> Point3<f64> {
    let mut rng = CounterRng::new(seed, 0x0073_7461_7274);
    loop {
        let p = WORKSPACE.lerp([rng.unit_f64(), rng.unit_f64(), rng.unit_f64()]);
        if (p - target).norm() >= 0.1 {
            return p;
        }
    }
}

/// Share of the scene-point matches that pair a point with the wrong one (the estimator's
/// RANSAC must reject them).
pub const SCENE_FALSE_MATCHES: f64 = 0.15;

/// The fundamental matrix of the true pair from noisy detections of scene points (some of
/// them mismatched), with the number of inliers it rests on.
pub fn estimate_pair_fundamental(
    truth: &StereoModel,
    points: usize,
    noise_px: f64,
    seed: u64,
) -> Result<(nalgebra::Matrix3<f64>, usize)> {
    let mut rng = CounterRng::new(seed, 0x6675_6e64);
    let mut first = Vec::new();
    let mut second = Vec::new();
    for _ in 0..points {
        let p = Point3::new(
            -0.6 + 1.2 * rng.unit_f64(),
            -0.6 + 1.2 * rng.unit_f64(),
            -0.1 + 0.8 * rng.unit_f64(),
        );
        let a = detect(&truth.cameras[0], &p, noise_px, &mut rng);
        let b = detect(&truth.cameras[1], &p, noise_px, &mut rng);
        if let (Some(a), Some(b)) = (a, b) {
            first.push(a);
            second.push(b);
        }
    }
    // Mismatch a share of the pairs: camera 2's detection of another point.
    let n = second.len();
    for i in 0..n {
        if rng.unit_f64() < SCENE_FALSE_MATCHES {
            let j = rng.below(n);
            if j != i {
                second[i] = second[j];
            }
        }
    }
    super::pair_fundamental::estimate(&first, &second, seed)
}

/// The final position error a points-mode run must reach (pixel mode: twice this).
pub const POINTS_TOLERANCE_M: f64 = 1e-4;

/// Runs the loop.
pub fn run_binocular(s: &BinocularScenario) -> Result<BinocularRun> {
    if let Some(pixel) = &s.pixels {
        return super::binocular_pixels::run(s, pixel);
    }
    if !(s.dt_s > 0.0 && s.duration_s > 0.0 && s.noise_px >= 0.0) {
        return Err(Error::InvalidConfig(format!(
            "dt, duration must be positive and noise non-negative: dt {} s, duration {} s, \
             noise {} px",
            s.dt_s, s.duration_s, s.noise_px
        )));
    }
    let truth = default_rig()?;
    let model = s.model_error.apply(&truth, s.seed)?;
    let (fundamental, fundamental_points) =
        estimate_pair_fundamental(&truth, s.scene_points, s.noise_px, s.seed)?;
    let servo = BinocularServo::new(model, fundamental, guard_for_noise(&s.gains, s.noise_px))?;
    let table = Table::centred_at(Point3::from(s.table_centre));
    let target_world = table.centre();
    let start = s
        .start
        .map(Point3::from)
        .unwrap_or_else(|| draw_start(s.seed, &target_world));
    let mut robot = CartesianRobot::new(start);
    let mut rng = CounterRng::new(s.seed, 0x6465_7465_6374);
    let n_steps = (s.duration_s / s.dt_s).round() as usize;
    let mut steps = Vec::with_capacity(n_steps);
    for k in 0..n_steps {
        let t = k as f64 * s.dt_s;
        // Target in image space from the table corners seen now (invariant target map).
        let mut target = Vector4::zeros();
        for (n, cam) in truth.cameras.iter().enumerate() {
            let corners = table.corners.map(|c| detect(cam, &c, s.noise_px, &mut rng));
            let centre = table_centre_image(&corners, n)?;
            target[2 * n] = centre[0];
            target[2 * n + 1] = centre[1];
        }
        let mut detections =
            [0, 1].map(|n| detect(&truth.cameras[n], &robot.position, s.noise_px, &mut rng));
        inject_camera_events(s, t, &mut detections);
        let cmd = servo.command(detections, &target);
        let u: Vector3<f64> = cmd.velocity_m_s;
        steps.push(BinocularStep {
            t_s: t,
            position_m: [robot.position.x, robot.position.y, robot.position.z],
            velocity_m_s: [u.x, u.y, u.z],
            speed_m_s: u.norm(),
            position_error_m: (robot.position - target_world).norm(),
            image_error_px: cmd.image_error_px,
            epipolar_distance_px: cmd.epipolar_distance_px,
            saturation: cmd.saturation,
            status: cmd.status,
        });
        robot.step(&u, s.dt_s);
    }
    let final_error = (robot.position - target_world).norm();
    let summary = summarise(
        s,
        &steps,
        start,
        target_world,
        final_error,
        fundamental_points,
    );
    Ok(BinocularRun {
        steps,
        summary,
        pictures: None,
    })
}

/// The scenario's camera events at time `t_s`: an occluded camera loses its end-effector
/// detection, a wrong one moves it by (+30, −20) px. Both sensing modes apply them the same way.
pub(crate) fn inject_camera_events(
    s: &BinocularScenario,
    t_s: f64,
    detections: &mut [Option<[f64; 2]>; 2],
) {
    for (n, d) in detections.iter_mut().enumerate() {
        if s.occlusion.is_some_and(|e| e.active(t_s, n)) {
            *d = None;
        }
        if let (Some(e), Some(p)) = (s.wrong_detection, d.as_mut()) {
            if e.active(t_s, n) {
                p[0] += 30.0;
                p[1] -= 20.0;
            }
        }
    }
}

/// The summary of a run (points mode; pixel mode adds its figures).
pub(crate) fn summarise(
    s: &BinocularScenario,
    steps: &[BinocularStep],
    start: Point3<f64>,
    target_world: Point3<f64>,
    final_error: f64,
    fundamental_points: usize,
) -> BinocularSummary {
    let (rate, r2) = fit_convergence(steps, final_error);
    let tolerance_m = if s.pixels.is_some() {
        2.0 * POINTS_TOLERANCE_M
    } else {
        POINTS_TOLERANCE_M
    };
    let count = |status| steps.iter().filter(|s| s.status == status).count();
    BinocularSummary {
        scenario: "binocular-eye-to-hand",
        seed: s.seed,
        start_m: [start.x, start.y, start.z],
        target_m: [target_world.x, target_world.y, target_world.z],
        final_position_error_m: final_error,
        tolerance_m,
        converged: final_error <= tolerance_m,
        convergence_rate_per_s: rate,
        convergence_fit_r2: r2,
        max_speed_m_s: steps.iter().map(|s| s.speed_m_s).fold(0.0, f64::max),
        speed_limit_m_s: s.gains.max_speed_m_s,
        steps: steps.len(),
        stopped_steps: count(BinocularStatus::EndEffectorLost),
        refused_steps: count(BinocularStatus::InconsistentDetections),
        fundamental_points: Some(fundamental_points),
        model_error: s.model_error,
        noise_px: s.noise_px,
        sensing: "points",
        pixels: None,
    }
}

/// Exponential rate fitted (least squares on ln error) to the unsaturated, moving steps whose
/// error is well above the noise floor; (NaN, NaN) when fewer than 5 such steps exist.
fn fit_convergence(steps: &[BinocularStep], final_error: f64) -> (f64, f64) {
    let floor = (20.0 * final_error).max(2e-4);
    let samples: Vec<(f64, f64)> = steps
        .iter()
        .filter(|s| {
            s.status == BinocularStatus::Moving && s.saturation >= 1.0 && s.position_error_m > floor
        })
        .map(|s| (s.t_s, s.position_error_m.ln()))
        .collect();
    let (rate, r2) = fit_line(&samples);
    (-rate, r2)
}

/// Detections off by more than this many σ of their noise break the epipolar guard: each of
/// the two has σ, so their epipolar distance has about √2·σ, and 5σ keeps the guard at 3.5
/// of its σ (a true pair is refused once in several thousand steps; a wrong detection is off
/// by tens of pixels).
pub const GUARD_NOISE_SIGMAS: f64 = 5.0;

/// The gains with the epipolar guard's tolerance at least [`GUARD_NOISE_SIGMAS`] times the
/// detection noise: a fixed 2 px refused 97 of 600 steps at 1 px noise and 307 at 2 px.
pub fn guard_for_noise(gains: &BinocularGains, noise_px: f64) -> BinocularGains {
    let mut g = *gains;
    g.epipolar_tolerance_px = g.epipolar_tolerance_px.max(GUARD_NOISE_SIGMAS * noise_px);
    g
}

/// Least-squares slope and R² of y against x; NaN for fewer than 5 points.
pub fn fit_line(samples: &[(f64, f64)]) -> (f64, f64) {
    if samples.len() < 5 {
        return (f64::NAN, f64::NAN);
    }
    let n = samples.len() as f64;
    let mx = samples.iter().map(|s| s.0).sum::<f64>() / n;
    let my = samples.iter().map(|s| s.1).sum::<f64>() / n;
    let sxx: f64 = samples.iter().map(|s| (s.0 - mx).powi(2)).sum();
    let sxy: f64 = samples.iter().map(|s| (s.0 - mx) * (s.1 - my)).sum();
    let syy: f64 = samples.iter().map(|s| (s.1 - my).powi(2)).sum();
    if sxx <= 0.0 || syy <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let slope = sxy / sxx;
    (slope, (sxy * sxy) / (sxx * syy))
}
