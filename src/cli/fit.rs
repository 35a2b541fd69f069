//! `episervo fit CORRESPONDENCES.json`: two-view estimation alone, on given pixel pairs.

use std::path::{Path, PathBuf};

use episervo::geometry::report::{
    parse_correspondences, two_view_json, two_view_text, CorrespondenceFile,
};
use episervo::geometry::{estimate, CpuScorer, ModelKind, RansacConfig};
use episervo::imageio::{read_capped, MAX_INPUT_BYTES};
use episervo::{Error, Result};

use super::output::Output;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelArg {
    Fundamental,
    Homography,
}

#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// JSON file `{"current": [[x, y], ...], "desired": [[x, y], ...]}` (pixels).
    pub correspondences: PathBuf,
    /// Model to fit.
    #[arg(long, value_enum, default_value_t = ModelArg::Fundamental)]
    pub model: ModelArg,
    /// Inlier threshold in pixels (Sampson distance for F, transfer error for H).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    pub threshold: f64,
    /// RANSAC confidence in (0, 1).
    #[arg(long, default_value_t = 0.999, allow_hyphen_values = true)]
    pub confidence: f64,
    /// Seed of the sampling.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub seed: u64,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Run the fit this many times in-process and report the fastest timings (benchmarks:
    /// keeps process and thread-pool start-up out of the figures; the output is identical).
    #[arg(long, default_value_t = 1, hide = true)]
    pub repeat: usize,
}

impl From<ModelArg> for ModelKind {
    fn from(model: ModelArg) -> Self {
        match model {
            ModelArg::Fundamental => ModelKind::Fundamental,
            ModelArg::Homography => ModelKind::Homography,
        }
    }
}

/// The correspondence file, read with a cap on its size (a device path or a runaway file fails
/// with a message instead of filling memory).
fn read_correspondence_file(path: &Path) -> Result<CorrespondenceFile> {
    let bytes = read_capped(path, MAX_INPUT_BYTES)?;
    let text = std::str::from_utf8(&bytes).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        message: format!("not UTF-8 text: {e}"),
    })?;
    parse_correspondences(text).map_err(|message| Error::Json {
        path: path.to_path_buf(),
        message,
    })
}

pub fn run(args: FitArgs, out: &mut Output) -> Result<()> {
    let data = read_correspondence_file(&args.correspondences)?;
    let config = RansacConfig::with_threshold(args.threshold, args.confidence, args.seed);
    let kind = ModelKind::from(args.model);
    let mut fit = estimate(
        kind,
        &data.current,
        &data.desired,
        &config,
        &mut CpuScorer::new(),
    )?;
    for _ in 1..args.repeat {
        let again = estimate(
            kind,
            &data.current,
            &data.desired,
            &config,
            &mut CpuScorer::new(),
        )?;
        if again.timings.total_ms < fit.timings.total_ms {
            fit = again;
        }
    }
    if args.json {
        let text = serde_json::to_string_pretty(&two_view_json(&fit))
            .map_err(|e| Error::InvalidInput(e.to_string()))?;
        out.line(format_args!("{text}"));
    } else {
        out.text(&two_view_text(&fit));
    }
    Ok(())
}
