//! The manipulator scenarios through the `simulate` plumbing: summary keys and --out files.

use episervo::sim::manip_scenarios::{run, ManipOptions};

fn out_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("episervo-manip-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn check(name: &str, options: &ManipOptions, keys: &[&str], pngs: &[&str]) {
    let result = run(name, options).unwrap();
    let json: serde_json::Value = serde_json::from_str(&result.summary_json().unwrap()).unwrap();
    for key in keys {
        assert!(
            json.get(*key).is_some_and(|v| !v.is_null()),
            "{name}: no {key} in {json}"
        );
    }
    let dir = out_dir(name);
    result.write_outputs(&dir).unwrap();
    for file in ["summary.json", "steps.csv"].iter().chain(pngs) {
        let meta = std::fs::metadata(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(meta.len() > 100, "{file} is nearly empty");
    }
    let csv = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    assert!(csv.lines().count() > 10);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn binocular_summary_and_files() {
    let options = ManipOptions {
        seed: 2,
        approximate_model: true,
        ..ManipOptions::default()
    };
    check(
        "binocular-eye-to-hand",
        &options,
        &[
            "final_position_error_m",
            "convergence_rate_per_s",
            "max_speed_m_s",
        ],
        &[
            "trajectory.png",
            "trajectory_side.png",
            "errors.png",
            "velocities.png",
        ],
    );
}

#[test]
fn search_summary_and_files() {
    let options = ManipOptions {
        seed: 2,
        object_speed_m_s: 0.01,
        ..ManipOptions::default()
    };
    check(
        "epipolar-line-search",
        &options,
        &[
            "depth_estimate_m",
            "depth_error_m",
            "primary_error_max_during_secondary",
            "views_used",
        ],
        &[
            "trajectory.png",
            "errors.png",
            "velocities.png",
            "depth_posterior.png",
        ],
    );
}

#[test]
fn bad_start_is_an_error() {
    let options = ManipOptions {
        start: Some("2.0,0,0".into()),
        ..ManipOptions::default()
    };
    assert!(run("binocular-eye-to-hand", &options).is_err());
    let options = ManipOptions {
        start: Some("0.1,x,0".into()),
        ..ManipOptions::default()
    };
    assert!(run("binocular-eye-to-hand", &options).is_err());
}
