//! The plot helpers write real PNGs with the phases coloured (checked by reading pixels back).

use episervo::sim::plot::{
    time_series_png, trajectory_png, Panel, PoseMarker, Series, TrajectoryPlot, PALETTE,
};

fn out_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("episervo-sim-plot-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn count_colour(path: &std::path::Path, rgb: [u8; 3]) -> usize {
    let img = image::open(path).unwrap().to_rgb8();
    img.pixels().filter(|p| p.0 == rgb).count()
}

#[test]
fn trajectory_and_time_plots_show_each_phase() {
    let dir = out_dir("a");
    let points: Vec<(f64, f64)> = (0..100)
        .map(|i| (i as f64 * 0.02, -(i as f64 * 0.03).sin()))
        .collect();
    let phases: Vec<String> = (0..100)
        .map(|i| {
            if i < 50 {
                "rotate".into()
            } else {
                "translate".into()
            }
        })
        .collect();
    let plot = TrajectoryPlot {
        title: "test trajectory".into(),
        x_label: "x (m)".into(),
        y_label: "z (m)".into(),
        points,
        phases,
        markers: vec![
            PoseMarker {
                label: "start".into(),
                at: (0.0, 0.0),
                arrow_angle_rad: Some(1.0),
            },
            PoseMarker {
                label: "goal".into(),
                at: (2.0, 0.0),
                arrow_angle_rad: None,
            },
        ],
        scene: vec![(1.0, 1.0)],
        circles: vec![((1.0, 0.0), 0.5)],
    };
    let traj = dir.join("trajectory.png");
    trajectory_png(&traj, &plot).unwrap();
    for c in &PALETTE[..2] {
        assert!(
            count_colour(&traj, [c.0, c.1, c.2]) > 100,
            "phase colour {c:?} missing"
        );
    }

    let series = Series {
        name: "error".into(),
        points: (0..50)
            .map(|i| (i as f64, (-0.2 * i as f64).exp()))
            .collect(),
    };
    let panels = vec![
        Panel {
            y_label: "error".into(),
            series: vec![series.clone()],
            log_y: true,
        },
        Panel {
            y_label: "error".into(),
            series: vec![series],
            log_y: false,
        },
    ];
    let spans = vec![
        ("rotate".to_string(), 0.0, 20.0),
        ("translate".to_string(), 20.0, 49.0),
    ];
    let ts = dir.join("series.png");
    time_series_png(&ts, "test series", &panels, &spans).unwrap();
    let img = image::open(&ts).unwrap();
    assert_eq!(img.width(), 1000);
    assert!(count_colour(&ts, [PALETTE[0].0, PALETTE[0].1, PALETTE[0].2]) > 100);
    assert!(time_series_png(&ts, "empty", &[], &[]).is_err());
    if std::env::var("KEEP_PLOTS").is_err() {
        std::fs::remove_dir_all(&dir).ok();
    } else {
        eprintln!("plots in {}", dir.display());
    }
}
