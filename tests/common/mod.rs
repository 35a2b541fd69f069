//! Helpers shared by the integration tests.
#![allow(dead_code)]

#[cfg(feature = "gpu")]
use episervo::gpu::GpuContext;

/// A GPU context for a test, or `None` to skip it when no adapter exists (the skip is printed
/// even when the test passes). With `EPISERVO_REQUIRE_GPU=1` (set by `scripts/test`, hence CI)
/// a missing adapter fails the test.
#[cfg(feature = "gpu")]
pub fn gpu() -> Option<GpuContext> {
    match GpuContext::from_env() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var("EPISERVO_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("EPISERVO_REQUIRE_GPU=1 but no adapter: {e}");
            }
            // Past libtest's capture (which hides a passing test's `eprintln!`), so that a
            // skipped GPU test says so in the output: "SKIPPED <module::test>: no GPU (...)".
            use std::io::Write;
            let thread = std::thread::current();
            let test = thread.name().unwrap_or("a GPU test");
            let _ = writeln!(std::io::stderr(), "SKIPPED {test}: no GPU ({e})");
            None
        }
    }
}

/// Path of a file under the repository's `data/` folder.
pub fn data(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

/// The JSON a successful `episervo` run printed; panics with its stderr if it failed.
pub fn json_stdout(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

/// Asserts that a pixel-mode summary has, at its top level, the keys every scenario's has
/// (issue 9): `sensing` = "pixels", `backend`, `image_size`, `steps_per_second`,
/// `mean_matches`, `mean_inliers`, `frames_rendered`, `stage_ms` with its four stages, and
/// `converged`.
pub fn assert_pixel_summary_keys(summary: &serde_json::Value) {
    for key in [
        "sensing",
        "backend",
        "image_size",
        "steps_per_second",
        "mean_matches",
        "mean_inliers",
        "frames_rendered",
        "stage_ms",
        "converged",
    ] {
        assert!(summary.get(key).is_some(), "no {key} in {summary}");
    }
    for stage in ["render", "frontend", "estimate", "control"] {
        let ms = summary["stage_ms"][stage].as_f64();
        assert!(
            ms.is_some_and(|v| v >= 0.0),
            "stage_ms.{stage} in {summary}"
        );
    }
    assert_eq!(summary["sensing"], "pixels");
}
