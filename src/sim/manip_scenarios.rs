//! The manipulator scenarios of `episervo simulate`: `binocular-eye-to-hand` (paper 002) and
//! `epipolar-line-search` (paper 003). Each run is turned into the shared [`Recording`]
//! (steps.csv) and plotted with the shared helpers, plus the depth posterior image.

use std::path::Path;

use super::binocular_run::{run_binocular, BinocularRun, BinocularScenario};
use super::plot::{self, Panel, PoseMarker, Series, TrajectoryPlot};
use super::posterior_plot::posterior_png;
use super::recorder::{Recording, StepRecord};
use super::search_run::{run_search, SearchRun, SearchScenario};
use super::stereo_rig::{ModelError, Table};
use crate::control::binocular::BinocularStatus;
use crate::{Error, Result};

/// Names handled here.
pub const MANIP_SCENARIOS: [&str; 2] = ["binocular-eye-to-hand", "epipolar-line-search"];

/// What the caller may vary (the CLI's options).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ManipOptions {
    /// Seed of the run.
    pub seed: u64,
    /// Detection noise (px); None for the scenario's default.
    pub noise_px: Option<f64>,
    /// Binocular start "x,y,z" (m, world frame).
    pub start: Option<String>,
    /// Binocular: use the approximate camera model (f ±10 %, 3°, baseline +5 %).
    pub approximate_model: bool,
    /// Binocular: extra factor on both model focal lengths (1 = as the model says).
    pub focal_scale: f64,
    /// Search: object speed while the line is centred (m/s).
    pub object_speed_m_s: f64,
    /// Search: false-match rate of the simulated matcher; None for the default.
    pub false_match_rate: Option<f64>,
    /// Pixel mode (rendered images only); None for points mode.
    pub pixels: Option<super::pixel_scenarios::PixelOptions>,
}

/// A finished manipulator run.
#[derive(Debug, Clone)]
pub enum ManipRun {
    /// A binocular eye-to-hand run and its recorded steps.
    Binocular(BinocularRun, Recording),
    /// An epipolar search run and its recorded steps.
    Search(SearchRun, Recording),
}

fn parse_xyz(text: &str) -> Result<[f64; 3]> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::InvalidInput(format!("--start {text:?}: {e}")))?;
    match values.as_slice() {
        [x, y, z] if values.iter().all(|v| v.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(Error::InvalidInput(format!(
            "--start {text:?}: expected three finite numbers x,y,z (m)"
        ))),
    }
}

/// Refuses an option the scenario `name` does not use, and values out of range: a given
/// option is either used or an error, never silently ignored.
fn validate(name: &str, o: &ManipOptions) -> Result<()> {
    let refuse = |option: &str, why: &str| {
        Err(Error::InvalidInput(format!(
            "{option} does not apply to {name}: {why}"
        )))
    };
    if let Some(n) = o.noise_px {
        if !(n.is_finite() && n >= 0.0) {
            return Err(Error::InvalidInput(format!(
                "noise must be a finite number of pixels ≥ 0, got {n}"
            )));
        }
    }
    if let Some(r) = o.false_match_rate {
        if !(0.0..1.0).contains(&r) {
            return Err(Error::InvalidInput(format!(
                "false-match rate must be in [0, 1), got {r}"
            )));
        }
    }
    // 0 is `Default`'s "not given"; 1 is the calibrated model, the CLI's default.
    let focal_given = o.focal_scale != 0.0 && o.focal_scale != 1.0;
    if name == "binocular-eye-to-hand" {
        if o.false_match_rate.is_some() {
            return refuse(
                "--outliers",
                "its detections are marker centroids, paired by construction (use --noise)",
            );
        }
        if o.object_speed_m_s != 0.0 {
            return refuse("--object-speed", "its target does not move");
        }
    } else {
        if focal_given {
            return refuse(
                "--focal-scale",
                "this scenario models no focal-length error (binocular-eye-to-hand, \
                 nonholonomic-epipole and landmark-fov do)",
            );
        }
        if o.approximate_model {
            return refuse(
                "--approximate-model",
                "it has no stereo rig model (binocular-eye-to-hand has)",
            );
        }
        if !(o.object_speed_m_s.is_finite() && o.object_speed_m_s >= 0.0) {
            return Err(Error::InvalidInput(format!(
                "object speed must be a finite number of m/s ≥ 0, got {}",
                o.object_speed_m_s
            )));
        }
    }
    Ok(())
}

/// Runs a manipulator scenario by name.
pub fn run(name: &str, o: &ManipOptions) -> Result<ManipRun> {
    if MANIP_SCENARIOS.contains(&name) {
        validate(name, o)?;
    }
    match name {
        "binocular-eye-to-hand" => {
            let mut model_error = if o.approximate_model {
                ModelError::approximate()
            } else {
                ModelError::exact()
            };
            if o.focal_scale != 0.0 {
                if !(o.focal_scale.is_finite() && o.focal_scale > 0.0) {
                    return Err(Error::InvalidInput(format!(
                        "focal scale must be > 0, got {}",
                        o.focal_scale
                    )));
                }
                for f in &mut model_error.focal_scale {
                    *f *= o.focal_scale;
                }
            }
            let defaults = BinocularScenario::default();
            let start = o.start.as_deref().map(parse_xyz).transpose()?;
            if let Some(s) = start {
                let p = nalgebra::Point3::from(s);
                if !super::binocular_run::WORKSPACE.contains(&p) {
                    return Err(Error::InvalidInput(format!(
                        "start {s:?} is outside the workspace {:?}",
                        super::binocular_run::WORKSPACE
                    )));
                }
            }
            let scenario = BinocularScenario {
                seed: o.seed,
                model_error,
                noise_px: o.noise_px.unwrap_or(defaults.noise_px),
                start,
                pixels: o.pixels,
                ..defaults
            };
            let run = run_binocular(&scenario)?;
            let rec = binocular_recording(&run)?;
            Ok(ManipRun::Binocular(run, rec))
        }
        "epipolar-line-search" => {
            if o.start.is_some() {
                return Err(Error::InvalidInput(
                    "--start is not used by epipolar-line-search (the arm's start is seeded)"
                        .into(),
                ));
            }
            let mut scenario = SearchScenario {
                seed: o.seed,
                object_speed_m_s: o.object_speed_m_s,
                pixels: o.pixels,
                ..SearchScenario::default()
            };
            if let Some(n) = o.noise_px {
                scenario.matcher.noise_px = n;
            }
            if let Some(r) = o.false_match_rate {
                if !(0.0..1.0).contains(&r) {
                    return Err(Error::InvalidInput(format!(
                        "false-match rate must be in [0, 1), got {r}"
                    )));
                }
                scenario.matcher.false_match_rate = r;
            }
            let run = run_search(&scenario)?;
            let rec = search_recording(&run)?;
            Ok(ManipRun::Search(run, rec))
        }
        _ => Err(Error::InvalidInput(format!(
            "unknown manipulator scenario {name:?}; known: {}",
            MANIP_SCENARIOS.join(", ")
        ))),
    }
}

fn binocular_phase(status: BinocularStatus, saturation: f64) -> &'static str {
    match status {
        BinocularStatus::Moving if saturation < 1.0 => "saturated",
        BinocularStatus::Moving => "exponential",
        BinocularStatus::EndEffectorLost => "end-effector-lost",
        BinocularStatus::InconsistentDetections => "refused-inconsistent",
    }
}

fn binocular_recording(run: &BinocularRun) -> Result<Recording> {
    let mut rec = Recording::new(&["x_m", "y_m", "z_m"], &["u_x_m_s", "u_y_m_s", "u_z_m_s"]);
    for s in &run.steps {
        rec.push(StepRecord {
            time_s: s.t_s,
            state: s.position_m.to_vec(),
            command: s.velocity_m_s.to_vec(),
            phase: binocular_phase(s.status, s.saturation).to_string(),
            series: vec![
                ("position_error_m".into(), s.position_error_m),
                ("image_error_px".into(), s.image_error_px),
                ("epipolar_distance_px".into(), s.epipolar_distance_px),
                ("speed_m_s".into(), s.speed_m_s),
                ("saturation".into(), s.saturation),
            ],
        })?;
    }
    Ok(rec)
}

fn search_recording(run: &SearchRun) -> Result<Recording> {
    let mut rec = Recording::new(
        &[
            "camera_x_m",
            "camera_y_m",
            "camera_z_m",
            "object_x_m",
            "object_y_m",
            "object_z_m",
        ],
        &[
            "v_x_m_s",
            "v_y_m_s",
            "v_z_m_s",
            "w_x_rad_s",
            "w_y_rad_s",
            "w_z_rad_s",
        ],
    );
    for s in &run.steps {
        let mut state = s.camera_position_m.to_vec();
        state.extend_from_slice(&s.object_position_m);
        rec.push(StepRecord {
            time_s: s.t_s,
            state,
            command: s.screw.to_vec(),
            phase: s.phase.to_string(),
            series: vec![
                ("rho".into(), s.rho),
                ("theta_error_rad".into(), s.theta_error_rad),
                ("primary_error".into(), s.primary_error),
                ("secondary_error_x".into(), s.secondary_error_x),
                ("secondary_error_y".into(), s.secondary_error_y),
                (
                    "secondary_error".into(),
                    s.secondary_error_x.hypot(s.secondary_error_y),
                ),
                ("matches_used".into(), s.matches_used as f64),
            ],
        })?;
    }
    Ok(rec)
}

impl ManipRun {
    /// The recorded steps (what steps.csv holds).
    pub fn recording(&self) -> &Recording {
        match self {
            ManipRun::Binocular(_, r) | ManipRun::Search(_, r) => r,
        }
    }

    /// The summary as JSON (what `--json` prints and summary.json holds).
    pub fn summary_json(&self) -> Result<String> {
        let json = match self {
            ManipRun::Binocular(run, _) => serde_json::to_string_pretty(&run.summary),
            ManipRun::Search(run, _) => serde_json::to_string_pretty(&run.summary),
        };
        json.map_err(|e| Error::Json {
            path: "<summary>".into(),
            message: e.to_string(),
        })
    }

    /// Human-readable lines.
    pub fn summary_text(&self) -> Vec<String> {
        match self {
            ManipRun::Binocular(run, _) => {
                let s = &run.summary;
                vec![
                    format!("scenario:          {}", s.scenario),
                    format!("converged:         {}", s.converged),
                    format!(
                        "final 3-D error:   {:.3e} m (tolerance {:.1e} m)",
                        s.final_position_error_m, s.tolerance_m
                    ),
                    format!(
                        "convergence rate:  {:.3} /s (R² {:.4})",
                        s.convergence_rate_per_s, s.convergence_fit_r2
                    ),
                    format!(
                        "max speed:         {:.4} m/s (limit {:.4})",
                        s.max_speed_m_s, s.speed_limit_m_s
                    ),
                    format!(
                        "steps:             {} (stopped {}, refused {})",
                        s.steps, s.stopped_steps, s.refused_steps
                    ),
                ]
            }
            ManipRun::Search(run, _) => {
                let s = &run.summary;
                vec![
                    format!("scenario:          {}", s.scenario),
                    format!(
                        "depth:             {:.3} m (true {:.3} m, error {:.3} m, bin {:.3} m)",
                        s.depth_estimate_m, s.true_depth_m, s.depth_error_m, s.bin_width_m
                    ),
                    format!("converged:         {}", s.converged),
                    format!(
                        "primary error:     max {:.2e} during the scan (threshold {:.2e}), \
                         centring rate {:.3} /s",
                        s.primary_error_max_during_secondary,
                        s.primary_threshold,
                        s.primary_rate_per_s
                    ),
                    format!(
                        "views used:        {} ({} matches), {} steps, {:.1} s",
                        s.views_used, s.matches_used, s.steps, s.duration_s
                    ),
                ]
            }
        }
    }

    /// Writes DIR/summary.json, DIR/steps.csv and the PNG plots; in pixel mode with kept
    /// steps also the pictures (`manip_pictures`): DIR/frames/step_NNNN.png,
    /// DIR/animation.gif and the first views.
    pub fn write_outputs(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let path = dir.join("summary.json");
        std::fs::write(&path, self.summary_json()? + "\n").map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        self.recording().write_csv(&dir.join("steps.csv"))?;
        match self {
            ManipRun::Binocular(run, rec) => {
                binocular_plots(run, rec, dir)?;
                run.pictures.as_ref().map_or(Ok(()), |p| p.write(dir))
            }
            ManipRun::Search(run, rec) => {
                search_plots(run, rec, dir)?;
                run.pictures.as_ref().map_or(Ok(()), |p| p.write(dir))
            }
        }
    }
}

fn series(name: &str, points: Vec<(f64, f64)>) -> Series {
    Series {
        name: name.into(),
        points,
    }
}

fn marker(label: &str, at: (f64, f64)) -> PoseMarker {
    PoseMarker {
        label: label.into(),
        at,
        arrow_angle_rad: None,
    }
}

fn binocular_plots(run: &BinocularRun, rec: &Recording, dir: &Path) -> Result<()> {
    let s = &run.summary;
    let table = Table::centred_at(nalgebra::Point3::from(s.target_m));
    let xs = rec.state_series("x_m");
    let ys = rec.state_series("y_m");
    let zs = rec.state_series("z_m");
    let phases: Vec<String> = rec.steps().iter().map(|st| st.phase.clone()).collect();
    let end = |v: &[(f64, f64)]| v.last().map_or(0.0, |p| p.1);
    for (file, (a, b), (la, lb), pick) in [
        (
            "trajectory.png",
            (&xs, &ys),
            ("x (m)", "y (m), away from the cameras"),
            [0, 1],
        ),
        (
            "trajectory_side.png",
            (&xs, &zs),
            ("x (m)", "z (m), up"),
            [0, 2],
        ),
    ] {
        plot::trajectory_png(
            &dir.join(file),
            &TrajectoryPlot {
                title: format!(
                    "{}: end effector (final error {:.2e} m, rate {:.2} /s)",
                    s.scenario, s.final_position_error_m, s.convergence_rate_per_s
                ),
                x_label: la.into(),
                y_label: lb.into(),
                points: a.iter().zip(b.iter()).map(|(p, q)| (p.1, q.1)).collect(),
                phases: phases.clone(),
                markers: vec![
                    marker("start", (s.start_m[pick[0]], s.start_m[pick[1]])),
                    marker(
                        "target (table centre)",
                        (s.target_m[pick[0]], s.target_m[pick[1]]),
                    ),
                    marker("end", (end(a), end(b))),
                ],
                scene: table
                    .corners
                    .iter()
                    .map(|c| (c[pick[0]], c[pick[1]]))
                    .collect(),
                circles: Vec::new(),
            },
        )?;
    }
    let spans = rec.phase_spans();
    plot::time_series_png(
        &dir.join("errors.png"),
        &format!(
            "{}: task errors (exponential decay is a straight line)",
            s.scenario
        ),
        &[
            Panel {
                y_label: "image error ‖ȳ‖ (px)".into(),
                series: vec![series("‖y − y*‖", rec.series("image_error_px"))],
                log_y: true,
            },
            Panel {
                y_label: "3-D error (m)".into(),
                series: vec![series("‖r − r*‖ (truth)", rec.series("position_error_m"))],
                log_y: true,
            },
        ],
        &spans,
    )?;
    let limit: Vec<(f64, f64)> = xs.iter().map(|p| (p.0, s.speed_limit_m_s)).collect();
    plot::time_series_png(
        &dir.join("velocities.png"),
        &format!("{}: commanded velocity u", s.scenario),
        &[
            Panel {
                y_label: "u (m/s)".into(),
                series: vec![
                    series("u_x", rec.command_series("u_x_m_s")),
                    series("u_y", rec.command_series("u_y_m_s")),
                    series("u_z", rec.command_series("u_z_m_s")),
                ],
                log_y: false,
            },
            Panel {
                y_label: "speed (m/s)".into(),
                series: vec![
                    series("‖u‖", rec.series("speed_m_s")),
                    series("v_max", limit),
                ],
                log_y: false,
            },
        ],
        &spans,
    )
}

fn search_plots(run: &SearchRun, rec: &Recording, dir: &Path) -> Result<()> {
    let s = &run.summary;
    let cx = rec.state_series("camera_x_m");
    let cy = rec.state_series("camera_y_m");
    let ox = rec.state_series("object_x_m");
    let oy = rec.state_series("object_y_m");
    let phases: Vec<String> = rec.steps().iter().map(|st| st.phase.clone()).collect();
    let first = |v: &[(f64, f64)]| v.first().map_or(0.0, |p| p.1);
    let last = |v: &[(f64, f64)]| v.last().map_or(0.0, |p| p.1);
    let fixed = super::free_camera::fixed_wide_camera()?.centre_world();
    // The search segment (every 5 cm) and the object's track (moving-target runs) as dots.
    let (near, far) = (s.segment_near_point_m, s.segment_far_point_m);
    let mut dots: Vec<(f64, f64)> = (0..=30)
        .map(|i| {
            let f = i as f64 / 30.0;
            (
                near[0] + f * (far[0] - near[0]),
                near[1] + f * (far[1] - near[1]),
            )
        })
        .collect();
    dots.extend(ox.iter().zip(&oy).step_by(5).map(|(a, b)| (a.1, b.1)));
    plot::trajectory_png(
        &dir.join("trajectory.png"),
        &TrajectoryPlot {
            title: format!(
                "{}: mobile camera and search segment, top view (depth error {:.3} m)",
                s.scenario, s.depth_error_m
            ),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            points: cx.iter().zip(&cy).map(|(a, b)| (a.1, b.1)).collect(),
            phases,
            markers: vec![
                marker("start", (first(&cx), first(&cy))),
                marker("end", (last(&cx), last(&cy))),
                marker("fixed camera", (fixed.x, fixed.y)),
                marker("object", (last(&ox), last(&oy))),
            ],
            scene: dots,
            circles: Vec::new(),
        },
    )?;
    let spans = rec.phase_spans();
    let threshold: Vec<(f64, f64)> = cx.iter().map(|p| (p.0, s.primary_threshold)).collect();
    plot::time_series_png(
        &dir.join("errors.png"),
        &format!("{}: task errors", s.scenario),
        &[
            Panel {
                y_label: "primary ‖(ρ, θ − π/2)‖".into(),
                series: vec![
                    series("‖e₁‖", rec.series("primary_error")),
                    series("bound", threshold),
                ],
                log_y: true,
            },
            Panel {
                y_label: "secondary ‖e₂‖ (normalised)".into(),
                series: vec![series("end point to centre", rec.series("secondary_error"))],
                log_y: true,
            },
        ],
        &spans,
    )?;
    plot::time_series_png(
        &dir.join("velocities.png"),
        &format!("{}: camera velocity screw (camera frame)", s.scenario),
        &[
            Panel {
                y_label: "v (m/s)".into(),
                series: vec![
                    series("v_x", rec.command_series("v_x_m_s")),
                    series("v_y", rec.command_series("v_y_m_s")),
                    series("v_z", rec.command_series("v_z_m_s")),
                ],
                log_y: false,
            },
            Panel {
                y_label: "ω (rad/s)".into(),
                series: vec![
                    series("ω_x", rec.command_series("w_x_rad_s")),
                    series("ω_y", rec.command_series("w_y_rad_s")),
                    series("ω_z", rec.command_series("w_z_rad_s")),
                ],
                log_y: false,
            },
        ],
        &spans,
    )?;
    if !run.posterior_history.is_empty() {
        posterior_png(
            &dir.join("depth_posterior.png"),
            &format!(
                "{}: depth posterior over {} bins × {} views",
                s.scenario,
                run.posterior_history[0].len(),
                run.posterior_history.len()
            ),
            &run.posterior_history,
            s.bin_width_m * run.posterior_history[0].len() as f64,
            s.true_depth_m,
            s.depth_estimate_m,
        )?;
    }
    Ok(())
}
