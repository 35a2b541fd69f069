//! Bitangent measures on synthetic scenes: zero cost for pure translation (all bitangents meet
//! at the epipole), growing with rotation; zero parallelism for translation parallel to the
//! image plane; independent of pixel scale and of the number of points.

use episervo::geometry::bitangent::Bitangents;
use episervo::geometry::epipole::direction_angle;
use episervo::geometry::synthetic::{Motion, SceneSpec};
use nalgebra::Vector3;

fn clean(motion: Motion, n: usize, seed: u64) -> (Vec<[f64; 2]>, Vec<[f64; 2]>, SceneSpec) {
    let mut spec = SceneSpec::new(motion, n, 0.0, seed);
    spec.noise_px = 0.0;
    let s = spec.generate();
    (s.current, s.desired, spec)
}

#[test]
fn pure_translation_bitangents_meet_at_the_epipole() {
    let motion = Motion::general(Vector3::x(), 0.0, Vector3::new(0.3, -0.1, 0.5));
    let (c, d, spec) = clean(motion, 50, 1);
    let b = Bitangents::new(&c, &d).unwrap();
    println!("pure translation: cost {:e}", b.determinant_cost());
    assert!(b.determinant_cost() < 1e-20);
    let e = motion.epipole_current(&spec.camera);
    let p = b.concurrency_point_px();
    assert!(direction_angle(&spec.camera.k_inv(), &p, &e) < 1e-9);
    let q = b.intersection_px(0, 1);
    assert!(direction_angle(&spec.camera.k_inv(), &q, &e) < 1e-6);
    assert!(b.determinant(0, 1, 2).abs() < 1e-12);
}

#[test]
fn cost_grows_with_small_rotations_and_vanishes_without() {
    // Beyond a few degrees the rotation flow dominates and D² saturates (unit lines): the
    // cost is a servo signal near the goal orientation, monotone there.
    let mut last = -1.0;
    for deg in [0.0f64, 0.25, 0.5, 1.0, 2.0] {
        let motion = Motion::planar(deg.to_radians(), 0.2, -0.4);
        let (c, d, _) = clean(motion, 80, 2);
        let cost = Bitangents::new(&c, &d).unwrap().determinant_cost();
        println!("rotation {deg:4.1}°: cost {cost:e}");
        assert!(cost > last, "{deg}: {cost} ≤ {last}");
        if deg > 0.0 {
            assert!(cost > 1e-8);
        } else {
            assert!(cost < 1e-14);
        }
        last = cost;
    }
}

#[test]
fn parallelism_zero_for_sideways_translation_only() {
    let sideways = Motion::planar(0.0, 0.4, 0.0);
    let (c, d, _) = clean(sideways, 60, 3);
    let p_side = Bitangents::new(&c, &d).unwrap().parallelism();
    let forward = Motion::planar(0.0, 0.0, -0.4);
    let (c, d, _) = clean(forward, 60, 3);
    let b = Bitangents::new(&c, &d).unwrap();
    let p_fwd = b.parallelism();
    println!("parallelism: sideways {p_side:e}, forward {p_fwd:.4}");
    assert!(p_side < 1e-12);
    assert!(p_fwd > 0.2);
    assert!(b.determinant_cost() < 1e-14); // forward is a pure translation too
}

#[test]
fn measures_do_not_depend_on_pixel_scale_or_point_count() {
    let motion = Motion::planar(0.1, 0.3, -0.3);
    let (c, d, _) = clean(motion, 400, 4);
    let b = Bitangents::new(&c, &d).unwrap();
    // Pixel scale: the same scene seen at 3× the resolution, shifted.
    let scale = |p: &[f64; 2]| [3.0 * p[0] + 17.0, 3.0 * p[1] - 5.0];
    let c3: Vec<[f64; 2]> = c.iter().map(scale).collect();
    let d3: Vec<[f64; 2]> = d.iter().map(scale).collect();
    let b3 = Bitangents::new(&c3, &d3).unwrap();
    assert!((b3.determinant_cost() / b.determinant_cost() - 1.0).abs() < 1e-9);
    assert!((b3.parallelism() / b.parallelism() - 1.0).abs() < 1e-9);
    // Point count: 100 versus 400 points of the same scene.
    let b100 = Bitangents::new(&c[..100], &d[..100]).unwrap();
    let r_cost = b100.determinant_cost() / b.determinant_cost();
    let r_par = b100.parallelism() / b.parallelism();
    println!("100 vs 400 points: cost ratio {r_cost:.3}, parallelism ratio {r_par:.3}");
    assert!((0.6..1.6).contains(&r_cost), "{r_cost}");
    assert!((0.8..1.25).contains(&r_par), "{r_par}");
}

#[test]
fn too_few_moving_points() {
    let c = [[1.0, 2.0], [3.0, 4.0], [5.0, 7.0]];
    assert!(Bitangents::new(&c, &c).is_err());
    assert!(Bitangents::new(&c, &c[..2]).is_err());
}
