//! `episervo match`: features and matches of a frame pair, as JSON or text, with an overlay.

use std::path::PathBuf;

use episervo::benchdata::bundled;
use episervo::imageio::load_gray;
use episervo::overlay::{palette, SideBySide};
use episervo::vision::frontend::{Backend, Frontend};
use episervo::vision::FrontendConfig;
use episervo::{Error, Result};

#[derive(clap::Args)]
pub struct MatchArgs {
    /// Current image (default: the bundled motorcycle left view).
    current: Option<PathBuf>,
    /// Desired (goal) image (default: the bundled motorcycle right view).
    desired: Option<PathBuf>,
    /// Print JSON: backend, adapter, keypoint counts, matches, timings.
    #[arg(long)]
    json: bool,
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
    /// Most features kept per image.
    #[arg(long, default_value_t = FrontendConfig::default().max_features)]
    max_features: u32,
    /// Write both images side by side with the matches drawn.
    #[arg(long)]
    overlay: Option<PathBuf>,
}

/// The two frames a command works on: given paths, or the bundled default pair.
pub fn frame_paths(
    current: Option<PathBuf>,
    desired: Option<PathBuf>,
) -> Result<(PathBuf, PathBuf)> {
    match (current, desired) {
        (Some(c), Some(d)) => Ok((c, d)),
        (None, None) => Ok((
            bundled("motorcycle_left.png"),
            bundled("motorcycle_right.png"),
        )),
        _ => Err(Error::InvalidInput(
            "give both CURRENT and DESIRED images, or neither for the bundled pair".into(),
        )),
    }
}

pub fn run(args: MatchArgs) -> Result<()> {
    let (current_path, desired_path) = frame_paths(args.current, args.desired)?;
    let current = load_gray(&current_path)?;
    let desired = load_gray(&desired_path)?;
    let mut config = FrontendConfig::default();
    config.max_features = args.max_features;
    let mut frontend = Frontend::new(config, args.backend)?;
    let result = frontend.match_pair(&current, &desired)?;
    if let Some(path) = &args.overlay {
        let mut canvas = SideBySide::new(&current, &desired);
        for (i, m) in result.matches.iter().enumerate() {
            canvas.draw_match(m.current, m.desired, palette(i));
        }
        canvas.save(path)?;
    }
    if args.json {
        let timings: serde_json::Map<String, serde_json::Value> = result
            .timings_ms
            .iter()
            .map(|t| (t.stage.to_string(), serde_json::json!(t.ms)))
            .collect();
        let out = serde_json::json!({
            "current": current_path,
            "desired": desired_path,
            "backend": result.backend,
            "adapter": result.adapter,
            "keypoints": {"current": result.keypoints_current, "desired": result.keypoints_desired},
            "num_matches": result.matches.len(),
            "matches": result.matches,
            "timings_ms": timings,
        });
        println!("{out}");
    } else {
        println!("{} ↔ {}", current_path.display(), desired_path.display());
        println!(
            "backend {} ({}), keypoints {} / {}, matches {}",
            result.backend,
            result.adapter.as_deref().unwrap_or("no GPU kernels"),
            result.keypoints_current,
            result.keypoints_desired,
            result.matches.len()
        );
        let total: f64 = result.timings_ms.iter().map(|t| t.ms).sum();
        let stages: Vec<String> = result
            .timings_ms
            .iter()
            .map(|t| format!("{} {:.2}", t.stage, t.ms))
            .collect();
        println!("time {total:.2} ms ({})", stages.join(", "));
        if let Some(path) = &args.overlay {
            println!("overlay written to {}", path.display());
        }
    }
    Ok(())
}
