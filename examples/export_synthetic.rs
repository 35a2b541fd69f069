//! Writes the benchmark's synthetic cases as JSON for the OpenCV peer script
//! (`scripts/peers/fundamental.py`): correspondences in the `episervo fit` format plus
//! the ground truth (labels, true F, epipoles, K, R and t).
//!
//! `cargo run --release --example export_synthetic -- OUT_DIR [SEEDS]` (5 seeds per case by
//! default; scene seeds 7, 8, …).

use episervo::geometry::synthetic::{named_motions, SceneSpec};
use serde_json::json;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "target/peers".into());
    std::fs::create_dir_all(&out)?;
    let general = named_motions()
        .into_iter()
        .find(|(n, _)| *n == "general")
        .map(|(_, m)| m)
        .ok_or("no general motion")?;
    let seeds: u64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    for n in [100usize, 1000, 5000] {
        for outliers in [0.1, 0.3, 0.5] {
            for seed in 0..seeds {
                let s = SceneSpec::new(general, n, outliers, 7 + seed).generate();
                let k = s.spec.camera.k();
                let m3 = |m: &nalgebra::Matrix3<f64>| {
                    (0..3)
                        .map(|r| vec![m[(r, 0)], m[(r, 1)], m[(r, 2)]])
                        .collect::<Vec<_>>()
                };
                let doc = json!({
                    "current": s.current,
                    "desired": s.desired,
                    "is_inlier": s.is_inlier,
                    "F_true": m3(&s.f_true),
                    "K": m3(&k),
                    // X_desired = R X_current + t (for the essential-matrix peers).
                    "R_true": m3(s.spec.motion.rotation.matrix()),
                    "t_true": [s.spec.motion.translation[0], s.spec.motion.translation[1], s.spec.motion.translation[2]],
                    "epipole_current": [s.epipole_current[0], s.epipole_current[1], s.epipole_current[2]],
                    "epipole_desired": [s.epipole_desired[0], s.epipole_desired[1], s.epipole_desired[2]],
                });
                let path = format!(
                    "{out}/general_{n}_{:02}_s{seed}.json",
                    (outliers * 100.0) as u32
                );
                std::fs::write(&path, serde_json::to_string(&doc)?)?;
                println!("{path}");
            }
        }
    }
    Ok(())
}
