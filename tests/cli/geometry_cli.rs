//! `episervo fit` end to end: JSON out on a synthetic file, typed errors for bad files.

use crate::common;

use std::process::Command;

use episervo::geometry::report::CorrespondenceFile;
use episervo::geometry::synthetic::{named_motions, SceneSpec};

fn write_case(name: &str) -> (std::path::PathBuf, Vec<bool>) {
    let s = SceneSpec::new(named_motions()[2].1, 300, 0.3, 5).generate();
    let dir = std::env::temp_dir().join(format!("episervo-fit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let doc = CorrespondenceFile {
        current: s.current.clone(),
        desired: s.desired.clone(),
    };
    std::fs::write(&path, serde_json::to_string(&doc).unwrap()).unwrap();
    (path, s.is_inlier)
}

#[test]
fn fit_json_has_the_documented_fields() {
    let (path, truth) = write_case("ok.json");
    let out = Command::new(env!("CARGO_BIN_EXE_episervo"))
        .args(["fit", path.to_str().unwrap(), "--json", "--seed", "3"])
        .output()
        .unwrap();
    let v = common::json_stdout(&out);
    assert_eq!(v["model"], "fundamental");
    assert_eq!(v["F"].as_array().unwrap().len(), 3);
    assert_eq!(v["degeneracy"], "none");
    assert_eq!(v["scorer"], "cpu");
    let e = v["epipole_current"].as_array().unwrap();
    let norm: f64 = e
        .iter()
        .map(|x| x.as_f64().unwrap().powi(2))
        .sum::<f64>()
        .sqrt();
    assert!((norm - 1.0).abs() < 1e-9);
    let inliers: Vec<bool> = v["inliers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_bool().unwrap())
        .collect();
    assert_eq!(inliers.len(), truth.len());
    let agree = inliers.iter().zip(&truth).filter(|(a, b)| a == b).count();
    assert!(agree as f64 >= 0.95 * truth.len() as f64);
    assert_eq!(
        v["num_inliers"].as_u64().unwrap() as usize,
        inliers.iter().filter(|&&b| b).count()
    );
    assert!(v["timings_ms"]["total_ms"].as_f64().unwrap() > 0.0);
    assert!(v["iterations"].as_u64().unwrap() >= 1);
    // Homography model prints H.
    let out = Command::new(env!("CARGO_BIN_EXE_episervo"))
        .args([
            "fit",
            path.to_str().unwrap(),
            "--json",
            "--model",
            "homography",
        ])
        .output()
        .unwrap();
    let v = common::json_stdout(&out);
    assert_eq!(v["model"], "homography");
    assert!(v["H"].is_array() && v["epipole_current"].is_null());
}

#[test]
fn malformed_and_missing_files_fail_with_the_file_named() {
    let dir = std::env::temp_dir().join(format!("episervo-fit-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"current": [[1, 2]], "desired": "#).unwrap();
    let wrong_shape = dir.join("shape.json");
    std::fs::write(
        &wrong_shape,
        r#"{"current": [[1, 2, 3]], "desired": [[1, 2]]}"#,
    )
    .unwrap();
    for path in [&bad, &wrong_shape, &dir.join("missing.json")] {
        let out = Command::new(env!("CARGO_BIN_EXE_episervo"))
            .args(["fit", path.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(path.file_name().unwrap().to_str().unwrap()),
            "{err}"
        );
    }
    // Too few points: a typed error, not a panic.
    let few = dir.join("few.json");
    std::fs::write(
        &few,
        r#"{"current": [[1, 2], [3, 4]], "desired": [[1, 2], [3, 5]]}"#,
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_episervo"))
        .args(["fit", few.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("too few correspondences"));
}

/// Issue 11: reading is capped, so a device that never ends fails with a message instead of
/// filling memory.
#[test]
fn an_endless_input_is_refused_with_the_limit() {
    let out = Command::new(env!("CARGO_BIN_EXE_episervo"))
        .args(["fit", "/dev/zero"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("/dev/zero") && stderr.contains("256 MiB"),
        "{stderr}"
    );
}
