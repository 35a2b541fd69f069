//! `binocular-eye-to-hand` in pixel mode (issue 9): the law of paper 002 fed only by rendered
//! images of the two fixed cameras (marker centroids, the pair's F from front-end matches).

use crate::common;

use episervo::sim::binocular_pixels::{
    detect_end_effector, detect_target, pixel_rig, render_camera, Workcell, WorkcellDesign,
};
use episervo::sim::binocular_run::POINTS_TOLERANCE_M;
use episervo::sim::binocular_run::{run_binocular, BinocularRun, BinocularScenario};
use episervo::sim::pixel_loop::ActuationNoise;
use episervo::sim::pixel_pictures::MAX_PICTURES;
use episervo::sim::pixel_scenarios::PixelOptions;
use episervo::sim::stereo_rig::Table;
use episervo::vision::frontend::Backend;
use nalgebra::Point3;

/// Pixel mode's acceptance: twice points mode's 0.1 mm (tests/manip_binocular.rs).
const PIXEL_TOLERANCE_M: f64 = 2.0 * POINTS_TOLERANCE_M;

fn pixel_options(backend: Backend, image_noise: f64, actuation: f64) -> PixelOptions {
    PixelOptions {
        backend,
        image_noise_grey: image_noise,
        actuation: ActuationNoise {
            relative_sigma: actuation,
        },
        ..PixelOptions::default()
    }
}

fn run(seed: u64, pixel: PixelOptions) -> BinocularRun {
    let scenario = BinocularScenario {
        seed,
        pixels: Some(pixel),
        ..BinocularScenario::default()
    };
    run_binocular(&scenario).unwrap()
}

fn check_converged(run: &BinocularRun, label: &str) {
    let s = &run.summary;
    let p = s.pixels.as_ref().expect("pixel figures");
    assert_eq!(s.sensing, "pixels");
    assert!(s.converged, "{label}: not converged");
    assert_eq!(s.tolerance_m, PIXEL_TOLERANCE_M);
    assert!(
        s.final_position_error_m <= PIXEL_TOLERANCE_M,
        "{label}: final error {:.3e} m",
        s.final_position_error_m
    );
    assert_eq!(s.stopped_steps, 0, "{label}: lost the end effector");
    assert_eq!(s.refused_steps, 0, "{label}: refused a good detection");
    for step in &run.steps {
        assert!(step.speed_m_s <= s.speed_limit_m_s * (1.0 + 1e-9));
    }
    assert_eq!(p.end_effector_detected, [1.0, 1.0], "{label}");
    assert!(p.mean_matches > 15.0, "{label}: {} markers", p.mean_matches);
}

fn row(label: &str, run: &BinocularRun) -> String {
    let s = &run.summary;
    let p = s.pixels.as_ref().unwrap();
    format!(
        "{label:>12} | {:>9.2e} | {:>6.3} | {:>4} | {:>4} | {:>5.2} | {:>3}/{:<3} | {:>5.2} | {:>5.2}",
        s.final_position_error_m,
        s.convergence_rate_per_s,
        s.stopped_steps,
        s.refused_steps,
        p.mean_matches,
        p.mean_inliers,
        p.pair_matches,
        p.fundamental_check_max_px,
        p.target_measured,
    )
}

const HEADER: &str =
    "       start | final err | rate/s | stop | refu | marks | F in/mt | F max | tgt";

/// The scenario's default start (seed 1), CPU backend, no noise: converges to twice the
/// points-mode tolerance from rendered images only.
#[test]
fn default_start_converges_from_pixels() {
    let started = std::time::Instant::now();
    let run = run(1, PixelOptions::default());
    let seconds = started.elapsed().as_secs_f64();
    let s = &run.summary;
    let p = s.pixels.as_ref().unwrap();
    println!("{HEADER}");
    println!("{}", row("default", &run));
    println!(
        "backend {}, {}×{}, {} frames, render {:.2} ms and detect {:.2} ms per step, \
         pair front end {:.0} ms, {:.1} s in all",
        p.backend,
        p.image_size[0],
        p.image_size[1],
        p.frames_rendered,
        p.stage_ms.render,
        p.stage_ms.frontend,
        p.pair_frontend_ms,
        seconds
    );
    check_converged(&run, "default start");
    assert_eq!(p.backend, "cpu");
    assert_eq!(p.image_size, [320, 240]);
    assert!(s.convergence_rate_per_s > 0.5 && s.convergence_fit_r2 > 0.98);
}

/// A short run keeping every 5th step: the same steps as without pictures, the summary's
/// pixel-mode keys at the top level without points mode's `fundamental_points`, and the
/// pictures (both views side by side, first and last step among them) and the animation.
#[test]
fn short_run_writes_pictures_and_pixel_keys() {
    let short = |keep_every| BinocularScenario {
        seed: 1,
        duration_s: 0.6,
        pixels: Some(PixelOptions {
            keep_every,
            ..PixelOptions::default()
        }),
        ..BinocularScenario::default()
    };
    let plain = run_binocular(&short(None)).unwrap();
    let run = run_binocular(&short(Some(5))).unwrap();
    assert!(plain.pictures.is_none());
    assert_eq!(format!("{:?}", plain.steps), format!("{:?}", run.steps));
    let json = serde_json::to_value(&run.summary).unwrap();
    common::assert_pixel_summary_keys(&json);
    assert_eq!(json["frames_rendered"], 60);
    for gone in [
        "fundamental_points",
        "pixels",
        "render_ms",
        "mean_detections",
    ] {
        assert!(json.get(gone).is_none(), "{gone} in {json}");
    }
    let pictures = run.pictures.as_ref().expect("pictures kept");
    let kept: Vec<usize> = pictures.kept.iter().map(|k| k.step).collect();
    assert_eq!(kept, [0, 5, 10, 15, 20, 25, 29]);
    let dir = std::env::temp_dir().join(format!(
        "episervo-binocular-pictures-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    pictures.write(&dir).unwrap();
    let step = image::open(dir.join("frames/step_0000.png")).unwrap();
    assert_eq!((step.width(), step.height()), (1280, 480));
    assert!(dir.join("frames/step_0029.png").is_file());
    let written = std::fs::read_dir(dir.join("frames")).unwrap().count();
    assert!(written == kept.len() && written <= MAX_PICTURES);
    for file in ["camera_1.png", "camera_2.png", "animation.gif"] {
        assert!(
            std::fs::metadata(dir.join(file)).unwrap().len() > 1000,
            "{file}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The rendered markers sit where the cameras project their centres (to a small fraction of
/// a pixel), and the table centre found from them is the projection of the target.
#[test]
fn detections_match_the_projections() {
    let rig = pixel_rig(320, 240).unwrap();
    let table = Table::centred_at(Point3::new(0.03, 0.02, 0.0));
    let workcell = Workcell::new(&table, WorkcellDesign::default(), 1).unwrap();
    let cameras = [
        render_camera(&rig.cameras[0]).unwrap(),
        render_camera(&rig.cameras[1]).unwrap(),
    ];
    let views = workcell.views(cameras).unwrap();
    for r in [Point3::new(-0.1, 0.05, 0.15), table.centre()] {
        let frames = workcell.render_pair(&views, &r, 0.0, 1, 0).unwrap();
        for (n, cam) in rig.cameras.iter().enumerate() {
            let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
            let ee = detect_end_effector(&frames[n]).expect("end effector");
            let e = dist(ee, cam.project(&r).unwrap());
            // The centroid of a slanted square is not the image of its centre: ~0.05 px.
            assert!(e < 0.15, "camera {n}: end effector {e:.3} px off");
            let target = detect_target(&frames[n]).expect("target");
            let t = dist(target, cam.project(&table.centre()).unwrap());
            assert!(t < 0.15, "camera {n}: target {t:.3} px off");
        }
    }
}

/// `draw_start` seeds 1..=8 (seed 1's is the scenario default), without and with image and
/// actuation noise. `cargo test --release --test sim pixel_binocular:: -- --ignored --nocapture`
#[test]
#[ignore]
fn seeded_starts_converge_with_and_without_noise() {
    for (name, noise, actuation) in [
        ("no noise", 0.0, 0.0),
        ("image σ 2, actuation 2 %", 2.0, 0.02),
    ] {
        println!("\n{name} (tolerance {PIXEL_TOLERANCE_M:.0e} m)\n{HEADER}");
        let mut worst: f64 = 0.0;
        for seed in 1..=8 {
            let run = run(seed, pixel_options(Backend::Cpu, noise, actuation));
            println!("{}", row(&format!("seed {seed}"), &run));
            check_converged(&run, &format!("{name}, seed {seed}"));
            worst = worst.max(run.summary.final_position_error_m);
        }
        println!("worst final error {worst:.2e} m");
    }
}

/// The front end on the GPU (lavapipe in CI) gives the very same steps: the frames are
/// rendered on the CPU for both backends and the front end's matches agree bit for bit.
#[test]
#[ignore]
fn gpu_backend_gives_the_same_steps() {
    if common::gpu().is_none() {
        return;
    }
    for (noise, actuation) in [(0.0, 0.0), (2.0, 0.02)] {
        let cpu = run(3, pixel_options(Backend::Cpu, noise, actuation));
        let gpu = run(3, pixel_options(Backend::Gpu, noise, actuation));
        assert_eq!(gpu.summary.pixels.as_ref().unwrap().backend, "gpu");
        // Debug text: NaN (a lost detection) compares equal to itself there.
        assert_eq!(
            format!("{:?}", cpu.steps),
            format!("{:?}", gpu.steps),
            "noise {noise}"
        );
    }
}
