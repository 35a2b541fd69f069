//! Pictures of the manipulator scenarios' pixel-mode runs, drawn with `pixel_pictures`'
//! two-view canvas: per kept step a picture (DIR/frames/step_NNNN.png), an animation of them
//! (DIR/animation.gif), and the first views as PNG.
//!
//! - `binocular-eye-to-hand`: camera 1's frame (left) beside camera 2's (right) with the
//!   end-effector detections the law was given, the table's markers, the image-space target
//!   the law used, and each end-effector detection's epipolar line in the other view under the
//!   pair's estimated F (`x₂ᵀ F x₁ = 0`: F·x₁ in camera 2, Fᵀ·x₂ in camera 1).
//! - `epipolar-line-search`: the fixed camera's frame (left) with the pick, the patch and its
//!   pattern keypoints beside the mobile camera's rendered view (right) with the pick's
//!   epipolar line (`x_mobileᵀ F x_fixed = 0`: F·pick), the candidate keypoints in the band and
//!   the matches handed to the law, each linked to its pattern keypoint.
//!
//! Keeping steps for pictures reads what the loop computed and changes none of it.

use std::path::Path;

use image::{GrayImage, Rgb, RgbImage};
use nalgebra::Matrix3;

use super::pixel_pictures::{
    line_in_current, line_in_desired, write_run_pictures, KeptStep, TwoViews,
};
use crate::Result;

const DETECTION: Rgb<u8> = Rgb([40, 220, 60]);
const TARGET: Rgb<u8> = Rgb([240, 60, 230]);
const TABLE_MARKER: Rgb<u8> = Rgb([60, 160, 250]);
const EPIPOLAR: Rgb<u8> = Rgb([250, 200, 30]);
const CANDIDATE: Rgb<u8> = Rgb([60, 160, 250]);
const PICK: Rgb<u8> = Rgb([240, 60, 230]);

/// A binocular step kept for pictures: both frames and what the law was given.
#[derive(Clone, Debug, PartialEq)]
pub struct BinocularKept {
    /// Index of the control step.
    pub step: usize,
    /// Both cameras' rendered frames at this step (camera 1, camera 2).
    pub frames: [GrayImage; 2],
    /// The end-effector detections handed to the law (after any scripted occlusion or wrong
    /// detection), per camera.
    pub end_effector: [Option<[f64; 2]>; 2],
    /// The table's markers found in each view, by slot.
    pub table_markers: [[Option<[f64; 2]>; 8]; 2],
    /// The image-space target the law used (camera 1 x, y, camera 2 x, y).
    pub target: [f64; 4],
}

impl KeptStep for BinocularKept {
    fn step(&self) -> usize {
        self.step
    }
}

/// What a binocular pixel-mode run keeps for its pictures.
#[derive(Clone, Debug, PartialEq)]
pub struct BinocularPictures {
    /// The pair's estimated F, `x₂ᵀ F x₁ = 0` (camera 1 = current, camera 2 = desired).
    pub fundamental: Matrix3<f64>,
    /// Every `keep_every`-th step and the last.
    pub kept: Vec<BinocularKept>,
}

/// Camera 1 (left) beside camera 2 (right) at a kept step.
pub fn binocular_picture(kept: &BinocularKept, f: &Matrix3<f64>) -> RgbImage {
    let mut picture = TwoViews::new(&kept.frames[0], &kept.frames[1]);
    for (n, markers) in kept.table_markers.iter().enumerate() {
        for m in markers.iter().flatten() {
            picture.point(*m, n == 1, TABLE_MARKER);
        }
    }
    for n in 0..2 {
        let t = [kept.target[2 * n], kept.target[2 * n + 1]];
        picture.cross(t, n == 1, 6, TARGET);
    }
    // Each detection's epipolar line in the other view (the law's epipolar guard).
    let [first, second] = kept.end_effector;
    if let Some(x1) = first {
        picture.line(line_in_desired(f, x1), true, EPIPOLAR);
    }
    if let Some(x2) = second {
        picture.line(line_in_current(f, x2), false, EPIPOLAR);
    }
    for (n, d) in kept.end_effector.iter().enumerate() {
        if let Some(p) = d {
            picture.cross(*p, n == 1, 6, DETECTION);
        }
    }
    picture.into_image()
}

impl BinocularPictures {
    /// DIR/camera_1.png and DIR/camera_2.png (the first frames), DIR/frames/step_NNNN.png and
    /// DIR/animation.gif.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let Some(first) = self.kept.first() else {
            return Ok(());
        };
        write_run_pictures(
            dir,
            &[
                ("camera_1.png", &first.frames[0]),
                ("camera_2.png", &first.frames[1]),
            ],
            &self.kept,
            |k| binocular_picture(k, &self.fundamental),
        )
    }
}

/// A search step kept for pictures: the mobile camera's view and what the search made of it.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchKept {
    /// Index of the control step.
    pub step: usize,
    /// The search phase after the step (as in steps.csv).
    pub phase: &'static str,
    /// The mobile camera's rendered view at this step (rendered for the picture alone when
    /// the law chained no view this step).
    pub mobile_frame: GrayImage,
    /// The pick in the fixed frame.
    pub pick: [f64; 2],
    /// The pick's epipolar line in the mobile frame (F·pick, `x_mobileᵀ F x_fixed = 0`).
    pub pick_line: [f64; 3],
    /// Keypoints of the mobile frame in the band (empty when no view was chained).
    pub candidates: Vec<[f64; 2]>,
    /// Matches handed to the law: (pattern keypoint in the fixed frame, mobile pixel).
    pub matches: Vec<([f64; 2], [f64; 2])>,
}

impl KeptStep for SearchKept {
    fn step(&self) -> usize {
        self.step
    }
}

/// What a search pixel-mode run keeps for its pictures.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchPictures {
    /// The fixed camera's rendered frame.
    pub fixed_frame: GrayImage,
    /// Radius of the pattern patch around the pick (fixed-frame px), drawn as a circle.
    pub patch_radius_px: f64,
    /// The pattern's keypoints (fixed frame).
    pub pattern: Vec<[f64; 2]>,
    /// Every `keep_every`-th step and the last.
    pub kept: Vec<SearchKept>,
}

/// The fixed frame (left) beside the mobile view (right) at a kept step.
pub fn search_picture(kept: &SearchKept, pictures: &SearchPictures) -> RgbImage {
    let mut picture = TwoViews::new(&pictures.fixed_frame, &kept.mobile_frame);
    for p in &pictures.pattern {
        picture.point(*p, false, CANDIDATE);
    }
    picture.circle(kept.pick, pictures.patch_radius_px, false, PICK);
    picture.cross(kept.pick, false, 6, PICK);
    picture.line(kept.pick_line, true, EPIPOLAR);
    for c in &kept.candidates {
        picture.point(*c, true, CANDIDATE);
    }
    for (pattern, mobile) in &kept.matches {
        picture.link(*pattern, *mobile, DETECTION);
    }
    picture.into_image()
}

impl SearchPictures {
    /// DIR/fixed.png (the fixed frame), DIR/mobile_first.png (the mobile camera's first view),
    /// DIR/frames/step_NNNN.png and DIR/animation.gif.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let mut stills = vec![("fixed.png", &self.fixed_frame)];
        if let Some(first) = self.kept.first() {
            stills.push(("mobile_first.png", &first.mobile_frame));
        }
        write_run_pictures(dir, &stills, &self.kept, |k| search_picture(k, self))
    }
}
