//! Closed loop of the epipolar-line search (paper 003): fixed wide camera, eye-in-hand camera
//! on a 6-DOF arm, an object among clutter, simulated descriptor matching.
//!
//! The law sees the tracked pick in the fixed image (projection + noise), the mobile camera's
//! pose from odometry, and the matched pixels of each mobile view. The object's true position
//! scores the depth estimate only.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};

use super::clutter::{match_view, ClutterConfig, ClutterScene, MatcherConfig};
use super::free_camera::{fixed_wide_camera, FreeCamera};
use crate::control::bayes_depth::{DepthLikelihood, DepthStop};
use crate::control::epipolar_search::{
    EpipolarSearch, SearchGains, SearchObservation, SearchPhase, SearchSetup,
};
use crate::control::posed_camera::PosedCamera;
use crate::geometry::rng::CounterRng;
use crate::geometry::PinholeCamera;
use crate::{Error, Result};

/// One search run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SearchScenario {
    pub seed: u64,
    pub dt_s: f64,
    pub max_duration_s: f64,
    pub segment_near_m: f64,
    pub segment_length_m: f64,
    /// Object depth along the segment; None draws one in [0.15, L − 0.15] from the seed.
    pub object_depth_m: Option<f64>,
    /// Speed of the object while the line is being centred (0: static). It moves in a seeded
    /// horizontal direction and stops when the scan starts (paper's moving-target run).
    pub object_speed_m_s: f64,
    /// σ of the tracker that follows the pick in the fixed image.
    pub pick_noise_px: f64,
    /// Radius of the pattern patch around the pick.
    pub patch_radius_px: f64,
    pub clutter: ClutterConfig,
    pub matcher: MatcherConfig,
    pub gains: SearchGains,
    pub likelihood: DepthLikelihood,
    pub stop: DepthStop,
    /// Overrides the pick (bad-input runs).
    pub picked_px: Option<[f64; 2]>,
    /// Starts the mobile camera at the fixed camera's optical centre (zero baseline).
    pub start_at_fixed_camera: bool,
    /// Pixel mode: the object is searched for in rendered images of the mobile camera.
    pub pixels: Option<super::pixel_scenarios::PixelOptions>,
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
        }
    }
}

/// One recorded step.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SearchStep {
    pub t_s: f64,
    pub phase: &'static str,
    pub rho: f64,
    pub theta_error_rad: f64,
    pub primary_error: f64,
    pub secondary_error_x: f64,
    pub secondary_error_y: f64,
    pub screw: [f64; 6],
    pub camera_position_m: [f64; 3],
    pub object_position_m: [f64; 3],
    pub matches_used: usize,
}

/// What a search achieved.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SearchSummary {
    pub scenario: &'static str,
    pub seed: u64,
    pub depth_estimate_m: f64,
    pub true_depth_m: f64,
    pub depth_error_m: f64,
    pub bin_width_m: f64,
    pub within_one_bin: bool,
    pub converged: bool,
    pub primary_error_max_during_secondary: f64,
    pub primary_threshold: f64,
    /// Rate of the exponential fitted to ‖e₁‖ while centring.
    pub primary_rate_per_s: f64,
    pub primary_fit_r2: f64,
    pub views_used: usize,
    pub matches_used: usize,
    pub posterior_mass_near_map: f64,
    pub posterior_entropy_bits: f64,
    pub steps: usize,
    pub duration_s: f64,
    pub object_speed_m_s: f64,
    /// The final search segment's end points (world frame).
    pub segment_near_point_m: [f64; 3],
    pub segment_far_point_m: [f64; 3],
}

#[derive(Clone, Debug, PartialEq)]
pub struct SearchRun {
    pub steps: Vec<SearchStep>,
    /// Posterior after each view (views × bins).
    pub posterior_history: Vec<Vec<f64>>,
    pub summary: SearchSummary,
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

/// Mobile camera start: beside the segment's middle, 0.8–1.0 m off to a seeded side, a little
/// above, looking at the middle with a seeded offset.
fn mobile_start(
    mid: Point3<f64>,
    dir: Vector3<f64>,
    intrinsics: PinholeCamera,
    rng: &mut CounterRng,
) -> Result<Isometry3<f64>> {
    let side = dir
        .cross(&Vector3::z())
        .try_normalize(1e-9)
        .ok_or_else(|| Error::Degenerate("search ray is vertical".into()))?;
    let sign = if rng.unit_f64() < 0.5 { -1.0 } else { 1.0 };
    let eye = mid
        + side * sign * (0.8 + 0.2 * rng.unit_f64())
        + Vector3::z() * (0.2 + 0.2 * rng.unit_f64())
        + dir * (0.2 * rng.unit_f64() - 0.1);
    let look = mid
        + Vector3::new(
            0.2 * rng.unit_f64() - 0.1,
            0.2 * rng.unit_f64() - 0.1,
            0.2 * rng.unit_f64() - 0.1,
        );
    let cam = PosedCamera::looking_at(intrinsics, eye, look, Vector3::z())
        .ok_or_else(|| Error::Degenerate("mobile camera looks straight down".into()))?;
    Ok(cam.camera_from_world.inverse())
}

/// Runs one search.
pub fn run_search(s: &SearchScenario) -> Result<SearchRun> {
    if s.pixels.is_some() {
        return Err(Error::InvalidInput(
            "epipolar-line-search has no pixel mode yet".into(),
        ));
    }
    if !(s.dt_s > 0.0 && s.max_duration_s > 0.0) {
        return Err(Error::InvalidConfig(format!(
            "dt and duration must be positive: {} s, {} s",
            s.dt_s, s.max_duration_s
        )));
    }
    let fixed = fixed_wide_camera()?;
    let mobile_intrinsics = PinholeCamera::from_hfov(60f64.to_radians(), 640, 480)?;
    let setup = SearchSetup {
        fixed,
        mobile: mobile_intrinsics,
        segment_near_m: s.segment_near_m,
        segment_length_m: s.segment_length_m,
    };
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
    let mut scene = ClutterScene::new(object0, &s.clutter, s.seed);
    let heading = rng.unit_f64() * std::f64::consts::TAU;
    let object_velocity = Vector3::new(heading.cos(), heading.sin(), 0.0) * s.object_speed_m_s;

    let first_pick = match s.picked_px {
        Some(p) => p,
        None => fixed
            .project(&object0)
            .ok_or_else(|| Error::Degenerate("object is behind the fixed camera".into()))?,
    };
    let mut law = EpipolarSearch::new(setup, s.gains, s.likelihood, s.stop, first_pick)?;
    let pattern = scene.reference_ids(&fixed, first_pick, s.patch_radius_px);
    let segment0 = setup.segment(first_pick)?;
    let mid = segment0.point_at(0.5 * s.segment_length_m);
    let world_from_mobile = if s.start_at_fixed_camera {
        fixed.camera_from_world.inverse()
    } else {
        mobile_start(mid, segment0.direction, mobile_intrinsics, &mut rng)?
    };
    let mut camera = FreeCamera {
        intrinsics: mobile_intrinsics,
        world_from_camera: world_from_mobile,
    };

    let n_steps = (s.max_duration_s / s.dt_s).round() as usize;
    let mut steps = Vec::new();
    let mut max_during_scan: f64 = 0.0;
    let mut views = 0usize;
    let mut matches_total = 0usize;
    let mut last_pick = first_pick;
    let mut final_phase = SearchPhase::Centring;
    for k in 0..n_steps {
        let t = k as f64 * s.dt_s;
        let pick = match s.picked_px {
            Some(p) => p,
            None => {
                let p = fixed.project(&scene.object_centre).ok_or_else(|| {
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
        // Every view is matched; the law uses them once it scans (which may start this step).
        let matches = match_view(&scene, &pattern, &posed, &s.matcher, s.seed, k as u64);
        let out = law.step(&SearchObservation {
            mobile_from_world: posed.camera_from_world,
            picked_px: pick,
            matches_px: &matches,
            dt_s: s.dt_s,
        })?;
        let e1 = Vector2::new(out.primary_error[0], out.primary_error[1]).norm();
        if out.view_used {
            views += 1;
            matches_total += out.matches_used;
        }
        if matches!(out.phase, SearchPhase::Scanning { .. }) {
            max_during_scan = max_during_scan.max(e1);
        }
        let c = camera.centre_world();
        let o = scene.object_centre;
        let e2 = out.secondary_error.unwrap_or([f64::NAN; 2]);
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
        if matches!(out.phase, SearchPhase::Done { .. }) {
            break;
        }
        camera.apply_screw(&out.screw, s.dt_s);
        if law.phase() == SearchPhase::Centring {
            scene.move_object(&(object_velocity * s.dt_s));
        }
    }
    // Score against the object's true place on the final segment.
    let segment = setup.segment(last_pick)?;
    let true_depth = (scene.object_centre - segment.near).dot(&segment.direction);
    let posterior = law.posterior();
    let estimate = posterior.refined_depth_m();
    let centring: Vec<(f64, f64)> = steps
        .iter()
        .filter(|st| st.phase == "centring" && st.primary_error > 0.0)
        .map(|st| (st.t_s, st.primary_error.ln()))
        .collect();
    let (slope, r2) = super::binocular_run::fit_line(&centring);
    let summary = SearchSummary {
        scenario: "epipolar-line-search",
        seed: s.seed,
        depth_estimate_m: estimate,
        true_depth_m: true_depth,
        depth_error_m: (estimate - true_depth).abs(),
        bin_width_m: posterior.bin_width_m(),
        within_one_bin: (estimate - true_depth).abs() <= posterior.bin_width_m(),
        converged: final_phase == SearchPhase::Done { converged: true },
        primary_error_max_during_secondary: max_during_scan,
        primary_threshold: s.gains.primary_threshold,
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
    };
    Ok(SearchRun {
        steps,
        posterior_history: law.history().to_vec(),
        summary,
    })
}
