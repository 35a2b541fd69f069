//! Closed loop of the epipolar-line search (paper 003): fixed wide camera, eye-in-hand camera
//! on a 6-DOF arm, an object among clutter, simulated descriptor matching (points mode) or
//! descriptor matching in rendered images (pixel mode, [`super::search_pixels`]).
//!
//! The law sees the tracked pick in the fixed image (projection + noise), the mobile camera's
//! pose from odometry, and the matched pixels of each mobile view. The object's true position
//! scores the depth estimate only.
//!
//! The search starts with the object outside the mobile camera's field of view, the case the
//! paper exists for: the camera is placed near the object, off the fixed camera's ray, and
//! looks away from it (see `mobile_start`). Both sensing modes draw the same world and the same start
//! from a seed.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Vector2, Vector3, Vector6};

use super::clutter::{match_view, ClutterConfig, ClutterScene, MatcherConfig};
use super::free_camera::{fixed_wide_camera, FreeCamera};
use super::manip_pictures::SearchPictures;
use super::search_pixels::{SearchPixelConfig, SearchPixelFigures};
use crate::control::bayes_depth::{DepthLikelihood, DepthStop};
use crate::control::epipolar_search::{
    EpipolarSearch, SearchGains, SearchObservation, SearchOutput, SearchPhase, SearchSetup,
};
use crate::control::posed_camera::PosedCamera;
use crate::geometry::rng::CounterRng;
use crate::geometry::PinholeCamera;
use crate::{Error, Result};

/// One search run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SearchScenario {
    /// Seed of the world (the object's place and motion, the clutter) and of every other
    /// random draw of the run.
    pub seed: u64,
    /// Control period (s).
    pub dt_s: f64,
    /// Longest run (s); the search gives up after it.
    pub max_duration_s: f64,
    /// Distance from the fixed camera to the segment's near end, along the ray (m).
    pub segment_near_m: f64,
    /// Length of the search segment (m).
    pub segment_length_m: f64,
    /// Object depth along the segment; None draws one in [0.15, L − 0.15] from the seed.
    pub object_depth_m: Option<f64>,
    /// Speed of the object while the line is being centred (0: static). It moves in a seeded
    /// horizontal direction and stops when the scan starts (paper's moving-target run).
    pub object_speed_m_s: f64,
    /// σ of the tracker that follows the pick in the fixed image.
    pub pick_noise_px: f64,
    /// Radius of the pattern patch around the pick (points mode; pixel mode scales it with the
    /// fixed image's width from this 640-pixel value).
    pub patch_radius_px: f64,
    /// The object and the background features.
    pub clutter: ClutterConfig,
    /// How the simulated matcher behaves (points mode).
    pub matcher: MatcherConfig,
    /// The law's gains.
    pub gains: SearchGains,
    /// How a matched depth updates the posterior.
    pub likelihood: DepthLikelihood,
    /// When the search stops.
    pub stop: DepthStop,
    /// Overrides the pick (bad-input runs).
    pub picked_px: Option<[f64; 2]>,
    /// Starts the mobile camera at the fixed camera's optical centre (zero baseline).
    pub start_at_fixed_camera: bool,
    /// Pixel mode: the object is searched for in rendered images of the mobile camera.
    pub pixels: Option<super::pixel_scenarios::PixelOptions>,
    /// Scene, cameras and matching of pixel mode.
    pub pixel_config: SearchPixelConfig,
}

impl Default for SearchScenario {
    fn default() -> Self {
        Self {
            seed: 1,
            dt_s: 0.04,
            max_duration_s: 120.0,
            segment_near_m: 0.5,
            segment_length_m: 1.5,
            object_depth_m: None,
            object_speed_m_s: 0.0,
            pick_noise_px: 0.1,
            patch_radius_px: 12.0,
            clutter: ClutterConfig::default(),
            matcher: MatcherConfig::default(),
            gains: SearchGains::default(),
            likelihood: DepthLikelihood {
                object_matches_per_view: 10.0,
                false_matches_per_view: 1.0,
                ..DepthLikelihood::default()
            },
            stop: DepthStop::default(),
            picked_px: None,
            start_at_fixed_camera: false,
            pixels: None,
            pixel_config: SearchPixelConfig::default(),
        }
    }
}

/// One recorded step.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SearchStep {
    /// Time since the start (s).
    pub t_s: f64,
    /// Phase after the step: `centring`, `scan-near`, `scan-far`, `done` or `gave-up`.
    pub phase: &'static str,
    /// ρ of the pick's epipolar line in the mobile image (normalised units).
    pub rho: f64,
    /// θ − π/2 of that line (rad): zero when it is horizontal.
    pub theta_error_rad: f64,
    /// ‖e₁‖, the primary task error.
    pub primary_error: f64,
    /// x of the secondary error `e₂` (normalised units); NaN when not scanning.
    pub secondary_error_x: f64,
    /// y of the secondary error `e₂`; NaN when not scanning.
    pub secondary_error_y: f64,
    /// Commanded screw `(v, ω)` in the mobile camera frame (m/s, rad/s).
    pub screw: [f64; 6],
    /// Mobile camera's optical centre (world frame, m).
    pub camera_position_m: [f64; 3],
    /// Object centre (world frame, m).
    pub object_position_m: [f64; 3],
    /// Matches the law used this step (0 when it chained no view).
    pub matches_used: usize,
}

/// What a search achieved.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SearchSummary {
    /// Scenario name (`epipolar-line-search`).
    pub scenario: &'static str,
    /// Seed of the run.
    pub seed: u64,
    /// "points" (simulated matcher) or "pixels" (rendered images).
    pub sensing: &'static str,
    /// The front end's backend in pixel mode ("cpu" or "gpu"); "none" in points mode.
    pub backend: String,
    /// The mobile camera's image size.
    pub image_size: [u32; 2],
    /// Points mode: mean matches handed to (and used by) the law per view it chained. Pixel
    /// mode: mean matches the matcher made along the line per mobile frame (candidates in the
    /// band matched to the pattern); those the law accepted are `mean_inliers`.
    pub mean_matches: f64,
    /// The posterior's depth estimate along the final segment (m), refined below the bin size.
    pub depth_estimate_m: f64,
    /// Depth along the final segment of what the search looks for: the object's centre in
    /// points mode, the centre of the box face the fixed camera sees in pixel mode.
    pub true_depth_m: f64,
    /// |estimate − truth| (m).
    pub depth_error_m: f64,
    /// Width of one depth bin (m).
    pub bin_width_m: f64,
    /// Whether the depth error is at most one bin.
    pub within_one_bin: bool,
    /// The stop rule was met (not given up).
    pub converged: bool,
    /// Whether any part of the object (its bounding sphere) was in the mobile camera's view
    /// at the start.
    pub object_in_view_at_start: bool,
    /// Angle between the mobile camera's optical axis and the direction to the object at the
    /// start (degrees).
    pub start_object_angle_deg: f64,
    /// Largest ‖e₁‖ while scanning: how well the line stayed centred.
    pub primary_error_max_during_secondary: f64,
    /// The gains' `primary_threshold`, for comparison.
    pub primary_threshold: f64,
    /// Rate of the exponential fitted to ‖e₁‖ while centring, over the steps whose screw is
    /// not saturated (the exponential regime).
    pub primary_rate_per_s: f64,
    /// R² of that fit (1 = a perfect exponential).
    pub primary_fit_r2: f64,
    /// Views chained into the posterior.
    pub views_used: usize,
    /// Matches used over all chained views.
    pub matches_used: usize,
    /// Posterior mass within ±1 bin of its maximum at the end.
    pub posterior_mass_near_map: f64,
    /// Entropy of the final posterior (bits).
    pub posterior_entropy_bits: f64,
    /// Control steps run.
    pub steps: usize,
    /// Simulated time of the last step (s).
    pub duration_s: f64,
    /// Speed of the object while the line was centred (m/s).
    pub object_speed_m_s: f64,
    /// The final search segment's end points (world frame).
    pub segment_near_point_m: [f64; 3],
    /// Far end (world frame, m).
    pub segment_far_point_m: [f64; 3],
    /// Pixel mode's figures at the top level: the rest of the keys every pixel-mode summary
    /// has (`steps_per_second`, `mean_inliers`, `frames_rendered`, `stage_ms`) and this
    /// scenario's own; absent in points mode.
    #[serde(flatten)]
    pub pixels: Option<SearchPixelFigures>,
}

/// A finished search run.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchRun {
    /// Every step, in order.
    pub steps: Vec<SearchStep>,
    /// Posterior after each view (views × bins).
    pub posterior_history: Vec<Vec<f64>>,
    /// What the search achieved.
    pub summary: SearchSummary,
    /// Pixel mode with `keep_every`: the kept steps' views, for pictures.
    pub pictures: Option<SearchPictures>,
}

fn phase_name(p: SearchPhase) -> &'static str {
    match p {
        SearchPhase::Centring => "centring",
        SearchPhase::Scanning { endpoint: 0, .. } => "scan-near",
        SearchPhase::Scanning { .. } => "scan-far",
        SearchPhase::Done { converged: true } => "done",
        SearchPhase::Done { converged: false } => "gave-up",
    }
}

/// Angle at the object between the fixed camera and the mobile camera's start (degrees).
const START_ANGLE_DEG: [f64; 2] = [25.0, 35.0];

/// How much the start's look direction turns away from the object (degrees).
const LOOK_AWAY_DEG: [f64; 2] = [45.0, 60.0];

/// Whether the sphere of `radius` about `centre` may reach into the camera's field of view:
/// false when it lies wholly outside one of the view pyramid's side planes or behind the
/// camera (conservative near the pyramid's edges, so `false` means out of view).
pub(crate) fn object_in_view(camera: &PosedCamera, centre: &Point3<f64>, radius: f64) -> bool {
    let c = camera.camera_from_world * centre;
    let k = &camera.intrinsics;
    // Normalised image bounds (pixel centres at integers, so the sensor spans −0.5..w−0.5).
    let left = (-0.5 - k.cx) / k.fx;
    let right = (k.width as f64 - 0.5 - k.cx) / k.fx;
    let top = (-0.5 - k.cy) / k.fy;
    let bottom = (k.height as f64 - 0.5 - k.cy) / k.fy;
    // Signed distances to the planes through the centre, positive inside.
    let inside = [
        (c.x - left * c.z) / (1.0 + left * left).sqrt(),
        (right * c.z - c.x) / (1.0 + right * right).sqrt(),
        (c.y - top * c.z) / (1.0 + top * top).sqrt(),
        (bottom * c.z - c.y) / (1.0 + bottom * bottom).sqrt(),
        c.z,
    ];
    inside.iter().all(|d| *d > -radius)
}

/// Angle between the optical axis and the direction to `p` (degrees).
pub(crate) fn angle_to_deg(camera: &PosedCamera, p: &Point3<f64>) -> f64 {
    let c = camera.camera_from_world * p;
    (c.z / c.coords.norm()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Mobile camera start: 0.8–1.0 m from the object, seen from it 25–35° off the direction of
/// the fixed camera, toward a seeded side and a little above (so that the mobile camera can
/// match the object's face that the fixed camera sees, and triangulate it); the look
/// direction turned 45–60° away from the object about a seeded axis, redrawn until the
/// object's bounding sphere (`radius`) is out of view. The object is then found by the
/// search, not seen from the start. (Where the arm starts is the simulator's choice; the law
/// knows nothing of the object but the pick.)
fn mobile_start(
    object: Point3<f64>,
    dir: Vector3<f64>,
    radius: f64,
    intrinsics: PinholeCamera,
    rng: &mut CounterRng,
) -> Result<Isometry3<f64>> {
    let side = dir
        .cross(&Vector3::z())
        .try_normalize(1e-9)
        .ok_or_else(|| Error::Degenerate("search ray is vertical".into()))?;
    let sign = if rng.unit_f64() < 0.5 { -1.0 } else { 1.0 };
    let off = (START_ANGLE_DEG[0] + (START_ANGLE_DEG[1] - START_ANGLE_DEG[0]) * rng.unit_f64())
        .to_radians();
    let distance = 0.8 + 0.2 * rng.unit_f64();
    let eye = object
        + (-dir * off.cos() + side * sign * off.sin()) * distance
        + Vector3::z() * (0.1 * rng.unit_f64());
    let to_object = (object - eye)
        .try_normalize(1e-9)
        .ok_or_else(|| Error::Degenerate("mobile camera starts at the object".into()))?;
    // Two unit vectors perpendicular to the direction of the object.
    let u = to_object
        .cross(&Vector3::z())
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x);
    let v = to_object.cross(&u);
    for _ in 0..200 {
        let phi = std::f64::consts::TAU * rng.unit_f64();
        let away = (LOOK_AWAY_DEG[0] + (LOOK_AWAY_DEG[1] - LOOK_AWAY_DEG[0]) * rng.unit_f64())
            .to_radians();
        let axis = u * phi.cos() + v * phi.sin();
        let look = nalgebra::Rotation3::new(axis * away) * to_object;
        let Some(cam) = PosedCamera::looking_at(intrinsics, eye, eye + look, Vector3::z()) else {
            continue;
        };
        // Not looking steeply up or down (the arm holds the camera roughly level).
        if look.z.abs() > 0.85 || object_in_view(&cam, &object, radius) {
            continue;
        }
        return Ok(cam.camera_from_world.inverse());
    }
    Err(Error::Degenerate(
        "no mobile camera start with the object out of view".into(),
    ))
}

/// The world a seed draws, the same in both sensing modes.
#[derive(Clone, Debug)]
pub(crate) struct SearchWorld {
    /// Where the object starts.
    pub object0: Point3<f64>,
    /// Its velocity while the line is centred.
    pub object_velocity: Vector3<f64>,
    /// The mobile camera's start.
    pub world_from_mobile: Isometry3<f64>,
    /// The generator the pick tracker goes on drawing from.
    pub rng: CounterRng,
}

/// Radius of the sphere that bounds the object in both modes (the start keeps it out of view).
pub(crate) fn object_bound_m(s: &SearchScenario) -> f64 {
    s.clutter
        .object_radius_m
        .max(s.pixel_config.object_half_m * 3f64.sqrt())
}

/// Draws the object and the start (native camera sizes, so both modes draw the same).
pub(crate) fn draw_world(
    s: &SearchScenario,
    fixed: &PosedCamera,
    mobile: &PinholeCamera,
) -> Result<SearchWorld> {
    let mut rng = CounterRng::new(s.seed, 0x7365_6172_6368);
    // Where the object is: on a ray towards a seeded point of the table.
    let table_point = Point3::new(
        -0.3 + 0.6 * rng.unit_f64(),
        0.4 + 0.6 * rng.unit_f64(),
        0.05,
    );
    let fixed_centre = fixed.centre_world();
    let ray = (table_point - fixed_centre).normalize();
    let true_depth0 = s
        .object_depth_m
        .unwrap_or_else(|| 0.15 + (s.segment_length_m - 0.3) * rng.unit_f64());
    let object0 = fixed_centre + ray * (s.segment_near_m + true_depth0);
    let heading = rng.unit_f64() * std::f64::consts::TAU;
    let object_velocity = Vector3::new(heading.cos(), heading.sin(), 0.0) * s.object_speed_m_s;
    let world_from_mobile = if s.start_at_fixed_camera {
        fixed.camera_from_world.inverse()
    } else {
        mobile_start(object0, ray, object_bound_m(s), *mobile, &mut rng)?
    };
    Ok(SearchWorld {
        object0,
        object_velocity,
        world_from_mobile,
        rng,
    })
}

/// What a sensing mode gives the loop.
pub(crate) trait SearchSensing {
    /// The matched pixels of the mobile camera's view at step `k` (only asked for the views
    /// the law chains).
    fn view(&mut self, k: usize, mobile: &PosedCamera, pick: [f64; 2]) -> Result<Vec<[f64; 2]>>;
    fn object_centre(&self) -> Point3<f64>;
    fn move_object(&mut self, d: &Vector3<f64>);
    /// The point the search should find (scoring only).
    fn target(&self) -> Point3<f64> {
        self.object_centre()
    }
    /// The screw the arm executes when `screw` is commanded.
    fn execute(&mut self, screw: &Vector6<f64>) -> Vector6<f64> {
        *screw
    }
    /// Step `k` is over (`last`: the run's last step); `mobile` is the pose the step saw.
    fn step_done(
        &mut self,
        _k: usize,
        _mobile: &PosedCamera,
        _pick: [f64; 2],
        _phase: &'static str,
        _last: bool,
    ) -> Result<()> {
        Ok(())
    }
    /// The steps kept for pictures.
    fn take_pictures(&mut self) -> Option<SearchPictures> {
        None
    }
    /// Pixel mode: the matcher's matches per frame (the summary's `mean_matches`).
    fn matches_per_frame(&self) -> Option<f64> {
        None
    }
    /// Pixel mode's figures, given the law's total milliseconds and its accepted matches per
    /// view.
    fn figures(
        &self,
        _steps: usize,
        _control_ms: f64,
        _accepted_per_view: f64,
    ) -> Option<SearchPixelFigures> {
        None
    }
    fn sensing(&self) -> &'static str {
        "points"
    }
    fn backend(&self) -> String {
        "none".into()
    }
}

/// Points mode: the clutter scene and the simulated matcher.
struct PointSensing {
    scene: ClutterScene,
    pattern: Vec<u32>,
    matcher: MatcherConfig,
    seed: u64,
}

impl SearchSensing for PointSensing {
    fn view(&mut self, k: usize, mobile: &PosedCamera, _pick: [f64; 2]) -> Result<Vec<[f64; 2]>> {
        Ok(match_view(
            &self.scene,
            &self.pattern,
            mobile,
            &self.matcher,
            self.seed,
            k as u64,
        ))
    }

    fn object_centre(&self) -> Point3<f64> {
        self.scene.object_centre
    }

    fn move_object(&mut self, d: &Vector3<f64>) {
        self.scene.move_object(d);
    }
}

fn validate(s: &SearchScenario) -> Result<()> {
    if !(s.dt_s > 0.0 && s.max_duration_s > 0.0) {
        return Err(Error::InvalidConfig(format!(
            "dt and duration must be positive: {} s, {} s",
            s.dt_s, s.max_duration_s
        )));
    }
    Ok(())
}

/// Runs one search.
pub fn run_search(s: &SearchScenario) -> Result<SearchRun> {
    validate(s)?;
    let fixed = fixed_wide_camera()?;
    let mobile_intrinsics = PinholeCamera::from_hfov(60f64.to_radians(), 640, 480)?;
    if let Some(pixel) = &s.pixels {
        return super::search_pixels::run(s, pixel, &fixed, &mobile_intrinsics);
    }
    let setup = SearchSetup {
        fixed,
        mobile: mobile_intrinsics,
        segment_near_m: s.segment_near_m,
        segment_length_m: s.segment_length_m,
    };
    let object0 = draw_object(s, &fixed)?;
    let first_pick = first_pick(s, &setup, &object0)?;
    setup.segment(first_pick)?;
    let world = draw_world(s, &fixed, &mobile_intrinsics)?;
    let scene = ClutterScene::new(world.object0, &s.clutter, s.seed);
    let pattern = scene.reference_ids(&fixed, first_pick, s.patch_radius_px);
    let mut sensing = PointSensing {
        scene,
        pattern,
        matcher: s.matcher,
        seed: s.seed,
    };
    run_loop(s, setup, s.gains, s.likelihood, world, &mut sensing)
}

/// Where the object starts (the first draws of [`draw_world`]), to check the pick before the
/// start is drawn.
pub(crate) fn draw_object(s: &SearchScenario, fixed: &PosedCamera) -> Result<Point3<f64>> {
    let w = draw_world(
        &SearchScenario {
            start_at_fixed_camera: true,
            ..s.clone()
        },
        fixed,
        &PinholeCamera::from_hfov(60f64.to_radians(), 640, 480)?,
    )?;
    Ok(w.object0)
}

/// The first pick: the override, else the object's projection in the fixed image.
pub(crate) fn first_pick(
    s: &SearchScenario,
    setup: &SearchSetup,
    object: &Point3<f64>,
) -> Result<[f64; 2]> {
    match s.picked_px {
        Some(p) => Ok(p),
        None => setup
            .fixed
            .project(object)
            .ok_or_else(|| Error::Degenerate("object is behind the fixed camera".into())),
    }
}

fn observation<'a>(
    mobile: &PosedCamera,
    pick: [f64; 2],
    matches_px: &'a [[f64; 2]],
    dt_s: f64,
) -> SearchObservation<'a> {
    SearchObservation {
        mobile_from_world: mobile.camera_from_world,
        picked_px: pick,
        matches_px,
        dt_s,
    }
}

/// The loop, for either sensing mode: track the pick, step the law (asking the sensing mode
/// for the views the law chains), execute the screw, score.
pub(crate) fn run_loop(
    s: &SearchScenario,
    setup: SearchSetup,
    gains: SearchGains,
    likelihood: DepthLikelihood,
    world: SearchWorld,
    sensing: &mut dyn SearchSensing,
) -> Result<SearchRun> {
    let first = first_pick(s, &setup, &sensing.object_centre())?;
    let mut law = EpipolarSearch::new(setup, gains, likelihood, s.stop, first)?;
    let SearchWorld {
        object_velocity,
        world_from_mobile,
        mut rng,
        ..
    } = world;
    let mut camera = FreeCamera {
        intrinsics: setup.mobile,
        world_from_camera: world_from_mobile,
    };
    let bound = object_bound_m(s);
    let start_view = camera.posed();
    let in_view_at_start = object_in_view(&start_view, &sensing.object_centre(), bound);
    let start_angle = angle_to_deg(&start_view, &sensing.object_centre());

    let n_steps = (s.max_duration_s / s.dt_s).round() as usize;
    let mut steps = Vec::new();
    let mut saturated = Vec::new();
    let mut max_during_scan: f64 = 0.0;
    let mut views = 0usize;
    let mut matches_total = 0usize;
    let mut last_pick = first;
    let mut final_phase = SearchPhase::Centring;
    let mut control_ms = 0.0;
    for k in 0..n_steps {
        let t = k as f64 * s.dt_s;
        let pick = match s.picked_px {
            Some(p) => p,
            None => {
                let p = setup
                    .fixed
                    .project(&sensing.object_centre())
                    .ok_or_else(|| {
                        Error::Degenerate("object went behind the fixed camera".into())
                    })?;
                [
                    p[0] + s.pick_noise_px * rng.normal(),
                    p[1] + s.pick_noise_px * rng.normal(),
                ]
            }
        };
        last_pick = pick;
        let posed = camera.posed();
        let obs = |matches_px| observation(&posed, pick, matches_px, s.dt_s);
        // The law's time: the step's, less the sensing's (timed there).
        let step_started = Instant::now();
        let mut view_ms = 0.0;
        let mut timed_view = |sensing: &mut dyn SearchSensing| {
            let t = Instant::now();
            let matches = sensing.view(k, &posed, pick);
            view_ms += t.elapsed().as_secs_f64() * 1e3;
            matches
        };
        // The law chains a view once it scans (which may start this step): only those views
        // are matched. A centring step is tried on a copy of the law first.
        let out: SearchOutput = if law.phase() == SearchPhase::Centring {
            let mut trial = law.clone();
            let out = trial.step(&obs(&[]))?;
            if out.view_used {
                let matches = timed_view(sensing)?;
                law.step(&obs(&matches))?
            } else {
                law = trial;
                out
            }
        } else if matches!(law.phase(), SearchPhase::Scanning { .. }) {
            let matches = timed_view(sensing)?;
            law.step(&obs(&matches))?
        } else {
            law.step(&obs(&[]))?
        };
        control_ms += step_started.elapsed().as_secs_f64() * 1e3 - view_ms;
        let e1 = Vector2::new(out.primary_error[0], out.primary_error[1]).norm();
        if out.view_used {
            views += 1;
            matches_total += out.matches_used;
        }
        if matches!(out.phase, SearchPhase::Scanning { .. }) {
            max_during_scan = max_during_scan.max(e1);
        }
        let c = camera.centre_world();
        let o = sensing.object_centre();
        let e2 = out.secondary_error.unwrap_or([f64::NAN; 2]);
        let lin = Vector3::new(out.screw[0], out.screw[1], out.screw[2]).norm();
        let ang = Vector3::new(out.screw[3], out.screw[4], out.screw[5]).norm();
        saturated.push(
            lin >= gains.max_linear_m_s * (1.0 - 1e-9)
                || ang >= gains.max_angular_rad_s * (1.0 - 1e-9),
        );
        steps.push(SearchStep {
            t_s: t,
            phase: phase_name(out.phase),
            rho: out.line.rho,
            theta_error_rad: out.primary_error[1],
            primary_error: e1,
            secondary_error_x: e2[0],
            secondary_error_y: e2[1],
            screw: [
                out.screw[0],
                out.screw[1],
                out.screw[2],
                out.screw[3],
                out.screw[4],
                out.screw[5],
            ],
            camera_position_m: [c.x, c.y, c.z],
            object_position_m: [o.x, o.y, o.z],
            matches_used: out.matches_used,
        });
        final_phase = out.phase;
        let done = matches!(out.phase, SearchPhase::Done { .. });
        sensing.step_done(
            k,
            &posed,
            pick,
            phase_name(out.phase),
            done || k + 1 == n_steps,
        )?;
        if done {
            break;
        }
        let executed = sensing.execute(&out.screw);
        camera.apply_screw(&executed, s.dt_s);
        if law.phase() == SearchPhase::Centring {
            sensing.move_object(&(object_velocity * s.dt_s));
        }
    }
    // Score against the object's true place on the final segment.
    let segment = setup.segment(last_pick)?;
    let true_depth = (sensing.target() - segment.near).dot(&segment.direction);
    let posterior = law.posterior();
    let estimate = posterior.refined_depth_m();
    let centring: Vec<(f64, f64)> = steps
        .iter()
        .zip(&saturated)
        .filter(|(st, sat)| st.phase == "centring" && st.primary_error > 0.0 && !**sat)
        .map(|(st, _)| (st.t_s, st.primary_error.ln()))
        .collect();
    let (slope, r2) = super::binocular_run::fit_line(&centring);
    let accepted_per_view = matches_total as f64 / views.max(1) as f64;
    let summary = SearchSummary {
        scenario: "epipolar-line-search",
        seed: s.seed,
        sensing: sensing.sensing(),
        backend: sensing.backend(),
        image_size: [setup.mobile.width, setup.mobile.height],
        mean_matches: sensing.matches_per_frame().unwrap_or(accepted_per_view),
        depth_estimate_m: estimate,
        true_depth_m: true_depth,
        depth_error_m: (estimate - true_depth).abs(),
        bin_width_m: posterior.bin_width_m(),
        within_one_bin: (estimate - true_depth).abs() <= posterior.bin_width_m(),
        converged: final_phase == SearchPhase::Done { converged: true },
        object_in_view_at_start: in_view_at_start,
        start_object_angle_deg: start_angle,
        primary_error_max_during_secondary: max_during_scan,
        primary_threshold: gains.primary_threshold,
        primary_rate_per_s: -slope,
        primary_fit_r2: r2,
        views_used: views,
        matches_used: matches_total,
        posterior_mass_near_map: posterior.mass_near_map(1),
        posterior_entropy_bits: posterior.entropy_bits(),
        steps: steps.len(),
        duration_s: steps.last().map_or(0.0, |st| st.t_s),
        object_speed_m_s: s.object_speed_m_s,
        segment_near_point_m: [segment.near.x, segment.near.y, segment.near.z],
        segment_far_point_m: [segment.far.x, segment.far.y, segment.far.z],
        pixels: sensing.figures(steps.len(), control_ms, accepted_per_view),
    };
    Ok(SearchRun {
        steps,
        posterior_history: law.history().to_vec(),
        summary,
        pictures: sensing.take_pictures(),
    })
}
