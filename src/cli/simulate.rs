//! `episervo simulate SCENARIO`: run a closed-loop scenario, print its summary, write plots.

use std::path::PathBuf;

use episervo::sim::pixel_loop::ActuationNoise;
use episervo::sim::pixel_scenarios::{self, PixelOptions};
use episervo::sim::pose::PlanarPose;
use episervo::sim::scenario::{self, ScenarioOptions, SCENARIOS};
use episervo::vision::frontend::Backend;
use episervo::{Error, Result};

#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Scenario name (nonholonomic-epipole, auto-epipolar, landmark-fov,
    /// binocular-eye-to-hand, epipolar-line-search).
    scenario: String,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Write DIR/summary.json, DIR/steps.csv and PNG plots.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Seed of the scene, noise and false matches.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Gaussian pixel noise (standard deviation, px); default 0.5, or the manipulator
    /// scenario's own (0.05 px detections for binocular, 0.5 px matches for the search).
    #[arg(long)]
    noise: Option<f64>,
    /// Fraction of false correspondences per frame, in [0, 1).
    #[arg(long, default_value_t = 0.0)]
    outliers: f64,
    /// Start pose "x,z,heading": metres and degrees in the goal camera's frame
    /// (binocular-eye-to-hand: end-effector position "x,y,z", metres, world frame).
    #[arg(long, value_name = "X,Z,HEADING", allow_hyphen_values = true)]
    start: Option<String>,
    /// Scale of the focal length the law is told (1 = calibrated; 0.8 = 20 % short).
    #[arg(long, default_value_t = 1.0)]
    focal_scale: f64,
    /// binocular-eye-to-hand: give the law the approximate camera model (focal lengths off
    /// 10 %, each camera's orientation off 3°, baseline off 5 %).
    #[arg(long)]
    approximate_model: bool,
    /// epipolar-line-search: speed of the object (m/s) while the line is being centred.
    #[arg(long, default_value_t = 0.0)]
    object_speed: f64,
    /// What the law sees: `points` (projected scene points, paired by index) or `pixels`
    /// (rendered images only: front end matches, estimated geometry, bounded field of view).
    #[arg(long, value_enum, default_value_t = Sensing::Points)]
    sensing: Sensing,
    /// Pixel mode: where the front end (and the renderer) run.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    backend: Backend,
    /// Pixel mode: image size WxH.
    #[arg(long, value_name = "WxH", default_value = "320x240")]
    size: String,
    /// Pixel mode: Gaussian noise on every rendered frame, σ in grey levels (0 to 16).
    #[arg(long, default_value_t = 0.0)]
    image_noise: f64,
    /// Pixel mode: relative speed error per step (σ, e.g. 0.02 for 2 %) plus heading drift.
    #[arg(long, default_value_t = 0.0)]
    actuation_noise: f64,
    /// Pixel mode with --out: keep every Nth frame for the pictures and the animation (default 5).
    #[arg(long, value_name = "N")]
    picture_every: Option<usize>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Sensing {
    Points,
    Pixels,
}

/// The pixel-mode options the command line gives.
fn pixel_options(args: &SimulateArgs) -> Result<PixelOptions> {
    let (width, height) = parse_size(&args.size)?;
    let pixel = PixelOptions {
        backend: args.backend,
        width,
        height,
        image_noise_grey: args.image_noise,
        actuation: ActuationNoise {
            relative_sigma: args.actuation_noise,
        },
        keep_every: args.out.as_ref().map(|_| args.picture_every.unwrap_or(5)),
    };
    pixel.validate()?;
    Ok(pixel)
}

fn parse_size(text: &str) -> Result<(u32, u32)> {
    let bad = || {
        Error::InvalidInput(format!(
            "--size {text:?}: expected WxH with whole numbers, e.g. 320x240"
        ))
    };
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

/// Options that only pixel mode uses must not be given in points mode, and the reverse.
fn check_mode_options(args: &SimulateArgs) -> Result<()> {
    let pixel_only = [
        ("--backend", args.backend != Backend::Cpu),
        ("--size", args.size != "320x240"),
        ("--image-noise", args.image_noise != 0.0),
        ("--actuation-noise", args.actuation_noise != 0.0),
        ("--picture-every", args.picture_every.is_some()),
    ];
    match args.sensing {
        Sensing::Points => {
            if let Some((name, _)) = pixel_only.iter().find(|(_, given)| *given) {
                return Err(Error::InvalidInput(format!(
                    "{name} applies only with --sensing pixels"
                )));
            }
        }
        Sensing::Pixels => {
            if args.noise.is_some() {
                return Err(Error::InvalidInput(
                    "--noise (pixel noise on projected points) does not apply with --sensing \
                     pixels; use --image-noise (grey levels on the rendered frames)"
                        .into(),
                ));
            }
            if args.outliers != 0.0 {
                return Err(Error::InvalidInput(
                    "--outliers does not apply with --sensing pixels: false matches are \
                     whatever the matcher makes"
                        .into(),
                ));
            }
        }
    }
    Ok(())
}

/// The manipulator scenarios (issue 5) have their own runner and summary.
fn run_manip(args: &SimulateArgs) -> Result<()> {
    let pixels = match args.sensing {
        Sensing::Points => None,
        Sensing::Pixels => Some(pixel_options(args)?),
    };
    use episervo::sim::manip_scenarios::{self, ManipOptions};
    let options = ManipOptions {
        seed: args.seed,
        noise_px: args.noise,
        start: args.start.clone(),
        approximate_model: args.approximate_model,
        focal_scale: args.focal_scale,
        object_speed_m_s: args.object_speed,
        false_match_rate: (args.outliers > 0.0).then_some(args.outliers),
        pixels,
    };
    let result = manip_scenarios::run(&args.scenario, &options)?;
    if let Some(dir) = &args.out {
        result.write_outputs(dir)?;
    }
    if args.json {
        println!("{}", result.summary_json()?);
    } else {
        for line in result.summary_text() {
            println!("{line}");
        }
    }
    Ok(())
}

fn parse_start(text: &str) -> Result<PlanarPose> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::InvalidInput(format!("--start {text:?}: {e}")))?;
    match values.as_slice() {
        [x, z, h] if values.iter().all(|v| v.is_finite()) => {
            Ok(PlanarPose::new(*x, *z, h.to_radians()))
        }
        _ => Err(Error::InvalidInput(format!(
            "--start {text:?}: expected three finite numbers x,z,heading (m, m, degrees)"
        ))),
    }
}

pub fn run(args: SimulateArgs) -> Result<()> {
    check_mode_options(&args)?;
    let manip = episervo::sim::manip_scenarios::MANIP_SCENARIOS.contains(&args.scenario.as_str());
    if manip {
        return run_manip(&args);
    }
    if !SCENARIOS.contains(&args.scenario.as_str()) {
        return Err(Error::InvalidInput(format!(
            "unknown scenario {:?}; known scenarios: {}",
            args.scenario,
            SCENARIOS.join(", ")
        )));
    }
    let options = ScenarioOptions {
        seed: args.seed,
        noise_px: args.noise.unwrap_or(0.5),
        outlier_fraction: args.outliers,
        start: args.start.as_deref().map(parse_start).transpose()?,
        focal_scale: args.focal_scale,
    };
    let result = match args.sensing {
        Sensing::Points => scenario::run(&args.scenario, &options)?,
        Sensing::Pixels => {
            let pixel = pixel_options(&args)?;
            pixel_scenarios::run(&args.scenario, &options, &pixel)?
        }
    };
    if let Some(dir) = &args.out {
        scenario::write_outputs(&result, dir)?;
    }
    let s = &result.summary;
    if args.json {
        let json = serde_json::to_string_pretty(s).map_err(|e| Error::Json {
            path: PathBuf::from("<stdout>"),
            message: e.to_string(),
        })?;
        println!("{json}");
    } else {
        println!("scenario:        {}", s.scenario);
        println!("converged:       {}", s.converged);
        println!(
            "final error:     {:.4} m, {:.3}° (tolerance {:.4} m, {:.2}°)",
            s.final_position_error_m,
            s.final_heading_error_deg,
            s.position_tolerance_m,
            s.heading_tolerance_deg
        );
        println!(
            "steps:           {} ({:.1} s simulated)",
            s.steps, s.sim_time_s
        );
        println!("min margin:      {:.1} px", s.min_image_margin_px);
        if s.sensing == "pixels" {
            println!(
                "pixels:          {}×{} on {}, {:.0} matches and {:.0} inliers per step",
                s.image_size[0],
                s.image_size[1],
                s.backend,
                s.mean_matches,
                s.mean_inliers.unwrap_or(f64::NAN)
            );
            println!(
                "rate:            {:.1} steps per second",
                s.steps_per_second
            );
        }
        for (phase, d) in &s.phase_durations_s {
            println!("phase {phase}: {d:.1} s");
        }
        println!("stop:            {}", s.stop_reason);
    }
    Ok(())
}
