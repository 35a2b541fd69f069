//! `episervo estimate`: match a frame pair, then fit F (or H) by RANSAC, with epipoles and the
//! degeneracy verdict; optionally draw epipolar lines of a sample of inliers in both images.

use std::path::PathBuf;
use std::sync::Arc;

use episervo::geometry::distances::{epipolar_line_current, epipolar_line_desired};
use episervo::geometry::report::{two_view_json, two_view_text};
use episervo::geometry::{estimate, CpuScorer, HypothesisScorer, ModelKind};
use episervo::gpu::GpuContext;
use episervo::overlay::{palette, SideBySide};
use episervo::vision::frontend::{Backend, Frontend};
use episervo::vision::scorer_gpu::GpuScorer;
use episervo::vision::FrontendConfig;
use episervo::{Error, Result};

use super::fit::{ransac_config, ModelArg};
use super::frames::load_pair;
use super::matching::reserve_overlay;
use super::output::Output;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScorerArg {
    Cpu,
    Gpu,
}

#[derive(clap::Args)]
pub struct EstimateArgs {
    /// Current image (default: the built-in motorcycle left view).
    current: Option<PathBuf>,
    /// Desired (goal) image (default: the built-in motorcycle right view).
    desired: Option<PathBuf>,
    #[arg(long)]
    json: bool,
    #[arg(long, value_enum, default_value_t = ModelArg::Fundamental)]
    model: ModelArg,
    /// Backend of the feature front end.
    #[arg(long, value_parser = super::backend::parser(), default_value = "auto")]
    backend: Backend,
    /// Which implementation scores RANSAC hypotheses.
    #[arg(long, value_enum, default_value_t = ScorerArg::Cpu)]
    scorer: ScorerArg,
    /// Inlier threshold in pixels.
    #[arg(long, default_value_t = 1.0)]
    threshold: f64,
    #[arg(long, default_value_t = 0.999)]
    confidence: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Most features kept per image (1 to 65536).
    #[arg(long, default_value_t = FrontendConfig::default().max_features,
          value_parser = clap::value_parser!(u32).range(1..=65536), allow_negative_numbers = true)]
    max_features: u32,
    /// Write both images side by side with epipolar lines of a sample of inliers.
    #[arg(long)]
    overlay: Option<PathBuf>,
}

pub fn run(args: EstimateArgs, out: &mut Output) -> Result<()> {
    let (current_frame, desired_frame) = load_pair(args.current, args.desired)?;
    let overlay = args
        .overlay
        .as_deref()
        .map(|path| reserve_overlay(path, &[&current_frame, &desired_frame]))
        .transpose()?;
    let (current, desired) = (&current_frame.image, &desired_frame.image);
    let mut config = FrontendConfig::default();
    config.max_features = args.max_features;
    let mut frontend = Frontend::new(config, args.backend)?;
    let matched = frontend.match_pair(current, desired)?;
    let points_current: Vec<[f64; 2]> = matched.matches.iter().map(|m| m.current).collect();
    let points_desired: Vec<[f64; 2]> = matched.matches.iter().map(|m| m.desired).collect();
    let ransac = ransac_config(args.threshold, args.confidence, args.seed);
    let kind = ModelKind::from(args.model);
    let mut scorer: Box<dyn HypothesisScorer> = match args.scorer {
        ScorerArg::Cpu => Box::new(CpuScorer::new()),
        ScorerArg::Gpu => {
            let ctx = match frontend.gpu_context() {
                Some(ctx) => ctx,
                None => Arc::new(GpuContext::from_env()?),
            };
            Box::new(GpuScorer::new(ctx)?)
        }
    };
    let fit = estimate(
        kind,
        &points_current,
        &points_desired,
        &ransac,
        scorer.as_mut(),
    )?;
    if let Some(pending) = overlay {
        let mut canvas = SideBySide::new(current, desired);
        let inliers: Vec<usize> = (0..fit.inliers.len()).filter(|&i| fit.inliers[i]).collect();
        let step = (inliers.len() / 24).max(1);
        for (k, &i) in inliers.iter().step_by(step).enumerate() {
            let colour = palette(k);
            let (c, d) = (points_current[i], points_desired[i]);
            if kind == ModelKind::Fundamental {
                let in_desired = epipolar_line_desired(&fit.matrix, c);
                let in_current = epipolar_line_current(&fit.matrix, d);
                canvas.draw_image_line(
                    in_desired.into(),
                    true,
                    desired.width(),
                    desired.height(),
                    colour,
                );
                canvas.draw_image_line(
                    in_current.into(),
                    false,
                    current.width(),
                    current.height(),
                    colour,
                );
            }
            canvas.draw_match(c, d, colour);
        }
        let bytes = canvas.encode(pending.path())?;
        pending.commit(&bytes)?;
    }
    if args.json {
        let mut json = two_view_json(&fit);
        json["backend"] = serde_json::json!(matched.backend);
        json["adapter"] = serde_json::json!(matched.adapter);
        json["num_matches"] = serde_json::json!(matched.matches.len());
        json["keypoints"] = serde_json::json!({
            "current": matched.keypoints_current,
            "desired": matched.keypoints_desired,
        });
        json["frontend_timings_ms"] = matched
            .timings_ms
            .iter()
            .map(|t| (t.stage.to_string(), serde_json::json!(t.ms)))
            .collect::<serde_json::Map<_, _>>()
            .into();
        let text =
            serde_json::to_string_pretty(&json).map_err(|e| Error::InvalidInput(e.to_string()))?;
        out.line(text);
    } else {
        out.line(format_args!(
            "{} matches ({} backend{}), then:",
            matched.matches.len(),
            matched.backend,
            matched
                .adapter
                .as_deref()
                .map(|a| format!(", {a}"))
                .unwrap_or_default()
        ));
        out.text(&two_view_text(&fit));
    }
    Ok(())
}
