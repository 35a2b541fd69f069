//! episervo's side of `scripts/peers/essential.py`: the essential matrix and relative pose by
//! `geometry::estimate_essential` on given correspondence files, one JSON line per file and
//! seed with the fastest in-process time of `repeats` and the pose.
//!
//! `cargo run --release --example essential_cases -- CAMERA.yaml SEEDS REPEATS FILE...`
//! Each FILE: `{"current": [[x, y], ...], "desired": [[x, y], ...]}` in raw pixels of the
//! camera (the synthetic cases of `export_synthetic`, or the matches of `episervo match`).
//! Run with RAYON_NUM_THREADS=1 for single-threaded figures.

use std::time::Instant;

use episervo::geometry::calibration::read_calibration;
use episervo::geometry::report::read_correspondences;
use episervo::geometry::{estimate_essential, CpuScorer, RansacConfig};
use serde_json::json;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: essential_cases CAMERA.yaml SEEDS REPEATS FILE...".into());
    }
    let camera = read_calibration(std::path::Path::new(&args[0]))?;
    let seeds: u64 = args[1].parse()?;
    let repeats: usize = args[2].parse::<usize>()?.max(1);
    for path in &args[3..] {
        let data = read_correspondences(std::path::Path::new(path))?;
        for seed in 0..seeds {
            let mut config = RansacConfig::default();
            config.seed = seed;
            let mut best_ms = f64::INFINITY;
            let mut result = None;
            for _ in 0..repeats {
                let t = Instant::now();
                let fit = estimate_essential(
                    &data.current,
                    &data.desired,
                    &camera,
                    &camera,
                    &config,
                    &mut CpuScorer::new(),
                );
                best_ms = best_ms.min(t.elapsed().as_secs_f64() * 1e3);
                result = Some(fit);
            }
            let line = match result {
                Some(Ok(fit)) => {
                    let pose = fit.pose.map(|p| {
                        json!({
                            "R": (0..3).map(|r| [p.rotation[(r, 0)], p.rotation[(r, 1)], p.rotation[(r, 2)]]).collect::<Vec<_>>(),
                            "t": [p.translation[0], p.translation[1], p.translation[2]],
                            "in_front": p.in_front,
                        })
                    });
                    json!({"file": path, "seed": seed, "time_ms": best_ms,
                           "num_inliers": fit.two_view.num_inliers,
                           "inliers": fit.two_view.inliers, "pose": pose})
                }
                Some(Err(e)) => json!({"file": path, "seed": seed, "error": e.to_string()}),
                None => json!({"file": path, "seed": seed, "error": "not run"}),
            };
            println!("{line}");
        }
    }
    Ok(())
}
