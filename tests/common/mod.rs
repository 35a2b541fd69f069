//! Helpers shared by the integration tests.
#![allow(dead_code)]

use episervo::gpu::GpuContext;

/// A GPU context for a test, or `None` to skip it when no adapter exists. With
/// `EPISERVO_REQUIRE_GPU=1` (set by `scripts/test`, hence CI) a missing adapter fails the test.
pub fn gpu() -> Option<GpuContext> {
    match GpuContext::from_env() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var("EPISERVO_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("EPISERVO_REQUIRE_GPU=1 but no adapter: {e}");
            }
            eprintln!("skipping GPU test: {e}");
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
