//! Pictures of a pixel-mode run, the view the papers draw: the current frame beside the goal
//! frame with the matches (inliers green, rejected matches red) and a few epipolar lines of
//! the estimated F; and an animation (GIF) of the whole run made of those pictures.

use std::path::Path;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, GrayImage, Rgb, RgbImage};
use nalgebra::{Matrix3, Vector3};

use super::pixel_loop::KeptFrame;
use crate::overlay::SideBySide;
use crate::{Error, Result};

const INLIER: Rgb<u8> = Rgb([40, 220, 60]);
const OUTLIER: Rgb<u8> = Rgb([235, 50, 40]);
const EPIPOLAR: Rgb<u8> = Rgb([250, 200, 30]);
/// Epipolar lines drawn per picture (through evenly spaced inliers).
const EPIPOLAR_LINES: usize = 8;

/// Match lines drawn per picture at most (evenly spread over the inliers); every other match
/// is marked by its endpoints only, so the picture stays readable with hundreds of matches.
const MATCH_LINES: usize = 40;

/// Two views side by side, each frame narrower than 480 px drawn at twice its size, drawn on
/// in each view's own pixel coordinates ((0, 0) the centre of its top-left pixel). The left
/// view plays the current image of `x_rightᵀ F x_left = 0`, the right one the desired image.
pub struct TwoViews {
    picture: SideBySide,
    scales: [u32; 2],
    sizes: [[u32; 2]; 2],
}

impl TwoViews {
    /// The two frames side by side: `left` (current) on the left, `right` (desired) on the right.
    pub fn new(left: &GrayImage, right: &GrayImage) -> Self {
        let scale = |image: &GrayImage| if image.width() < 480 { 2 } else { 1 };
        let scales = [scale(left), scale(right)];
        let enlarge = |image: &GrayImage, s: u32| {
            image::imageops::resize(
                image,
                image.width() * s,
                image.height() * s,
                image::imageops::FilterType::Nearest,
            )
        };
        Self {
            picture: SideBySide::new(&enlarge(left, scales[0]), &enlarge(right, scales[1])),
            scales,
            sizes: [
                [left.width() * scales[0], left.height() * scales[0]],
                [right.width() * scales[1], right.height() * scales[1]],
            ],
        }
    }

    /// A view's pixel on its enlarged copy: x' = s·x + (s − 1)/2.
    fn at(&self, p: [f64; 2], right: bool) -> [f64; 2] {
        let s = self.scales[right as usize] as f64;
        [s * p[0] + 0.5 * (s - 1.0), s * p[1] + 0.5 * (s - 1.0)]
    }

    /// A small cross at a pixel of the left (`right = false`) or right view.
    pub fn point(&mut self, p: [f64; 2], right: bool, colour: Rgb<u8>) {
        self.picture.draw_point(self.at(p, right), right, colour);
    }

    /// A cross of `half` canvas pixels each way: a detection that must stand out.
    pub fn cross(&mut self, p: [f64; 2], right: bool, half: i32, colour: Rgb<u8>) {
        self.picture
            .draw_cross(self.at(p, right), right, half, colour);
    }

    /// A line from a pixel of the left view to a pixel of the right view.
    pub fn link(&mut self, left: [f64; 2], right: [f64; 2], colour: Rgb<u8>) {
        self.picture
            .draw_match(self.at(left, false), self.at(right, true), colour);
    }

    /// The line l (a·x + b·y + c = 0, the view's pixel coordinates) across that view.
    pub fn line(&mut self, l: [f64; 3], right: bool, colour: Rgb<u8>) {
        let [w, h] = self.sizes[right as usize];
        let scaled = scaled_line(l, self.scales[right as usize]);
        self.picture.draw_image_line(scaled, right, w, h, colour);
    }

    /// A circle of `radius` (view pixels) about a pixel of one view.
    pub fn circle(&mut self, centre: [f64; 2], radius: f64, right: bool, colour: Rgb<u8>) {
        let offset = if right {
            self.picture.desired_offset_x as f64
        } else {
            0.0
        };
        let r = radius * self.scales[right as usize] as f64;
        let c = self.at(centre, right);
        let on = |i: usize| {
            let a = std::f64::consts::TAU * i as f64 / 48.0;
            [c[0] + offset + r * a.cos(), c[1] + r * a.sin()]
        };
        for i in 0..48 {
            crate::overlay::draw_line(&mut self.picture.canvas, on(i), on(i + 1), colour);
        }
    }

    /// The finished picture.
    pub fn into_image(self) -> RgbImage {
        self.picture.canvas
    }
}

/// The current frame (left) beside the goal frame (right) with matches and epipolar lines.
pub fn step_picture(kept: &KeptFrame, goal: &GrayImage) -> RgbImage {
    let mut picture = TwoViews::new(&kept.frame, goal);
    let inliers: Vec<usize> = (0..kept.matches.len())
        .filter(|&i| kept.inliers[i])
        .collect();
    let stride = inliers.len().div_ceil(MATCH_LINES).max(1);
    let drawn: Vec<usize> = inliers.iter().copied().step_by(stride).collect();
    for (i, m) in kept.matches.iter().enumerate() {
        let colour = if kept.inliers[i] { INLIER } else { OUTLIER };
        picture.point(m.current, false, colour);
        picture.point(m.desired, true, colour);
        if !kept.inliers[i] {
            picture.link(m.current, m.desired, OUTLIER);
        }
    }
    for &i in &drawn {
        let m = &kept.matches[i];
        picture.link(m.current, m.desired, INLIER);
    }
    if let Some(f) = kept.fundamental {
        let lines = (inliers.len() / EPIPOLAR_LINES).max(1);
        for &i in inliers.iter().step_by(lines).take(EPIPOLAR_LINES) {
            let m = &kept.matches[i];
            let (in_desired, in_current) = epipolar_lines(&f, m.current, m.desired);
            picture.line(in_desired, true, EPIPOLAR);
            picture.line(in_current, false, EPIPOLAR);
        }
    }
    picture.into_image()
}

/// The line l (a·x + b·y + c = 0) in the coordinates of an image enlarged `scale` times.
fn scaled_line(l: [f64; 3], scale: u32) -> [f64; 3] {
    let s = scale as f64;
    let o = 0.5 * (s - 1.0);
    // x = (x' − o)/s: a·x' + b·y' + (s·c − a·o − b·o) = 0.
    [l[0], l[1], s * l[2] - l[0] * o - l[1] * o]
}

/// F·x_current (a line in the desired image) and Fᵀ·x_desired (in the current image).
fn epipolar_lines(f: &Matrix3<f64>, current: [f64; 2], desired: [f64; 2]) -> ([f64; 3], [f64; 3]) {
    (line_in_desired(f, current), line_in_current(f, desired))
}

/// The epipolar line F·x_current of a current-image pixel, in the desired image
/// (`x_desiredᵀ F x_current = 0`).
pub fn line_in_desired(f: &Matrix3<f64>, current: [f64; 2]) -> [f64; 3] {
    let l = f * Vector3::new(current[0], current[1], 1.0);
    [l[0], l[1], l[2]]
}

/// The epipolar line Fᵀ·x_desired of a desired-image pixel, in the current image.
pub fn line_in_current(f: &Matrix3<f64>, desired: [f64; 2]) -> [f64; 3] {
    let l = f.transpose() * Vector3::new(desired[0], desired[1], 1.0);
    [l[0], l[1], l[2]]
}

/// Pictures written per run at most, and animation frames at most.
pub const MAX_PICTURES: usize = 40;
/// See [`MAX_PICTURES`].
pub const MAX_ANIMATION_FRAMES: usize = 120;

/// A step kept for pictures (the mobile scenarios' [`KeptFrame`], the manipulator scenarios'
/// kept steps): which control step it is.
pub trait KeptStep {
    /// Index of the control step.
    fn step(&self) -> usize;
}

impl KeptStep for KeptFrame {
    fn step(&self) -> usize {
        self.step
    }
}

/// At most `max` of the kept steps, evenly spread, the first and the last among them.
pub fn spread<T>(kept: &[T], max: usize) -> Vec<&T> {
    if kept.len() <= max || max < 2 {
        return kept.iter().take(max.max(kept.len().min(1))).collect();
    }
    (0..max)
        .map(|i| &kept[i * (kept.len() - 1) / (max - 1)])
        .collect()
}

/// Writes `step_NNNN.png` for up to `MAX_PICTURES` kept steps into `dir`, each drawn by
/// `picture`; returns the paths.
pub fn write_step_pictures<T: KeptStep>(
    kept: &[T],
    dir: &Path,
    picture: impl Fn(&T) -> RgbImage,
) -> Result<Vec<std::path::PathBuf>> {
    let mut written = Vec::new();
    for k in spread(kept, MAX_PICTURES) {
        let path = dir.join(format!("step_{:04}.png", k.step()));
        super::outputs::save_png_atomic(&picture(k), &path)?;
        written.push(path);
    }
    Ok(written)
}

/// An animated GIF of the run: one picture per kept step, `delay_ms` apart, looping.
pub fn write_animation<T>(
    kept: &[T],
    path: &Path,
    delay_ms: u32,
    picture: impl Fn(&T) -> RgbImage,
) -> Result<()> {
    let cannot = |e: String| Error::Write {
        path: path.to_path_buf(),
        message: e,
    };
    let mut bytes = Vec::new();
    {
        let mut encoder = GifEncoder::new_with_speed(&mut bytes, 20);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(|e| cannot(e.to_string()))?;
        for k in spread(kept, MAX_ANIMATION_FRAMES) {
            let rgba = image::DynamicImage::ImageRgb8(picture(k)).to_rgba8();
            let frame = Frame::from_parts(rgba, 0, 0, Delay::from_numer_denom_ms(delay_ms, 1));
            encoder
                .encode_frame(frame)
                .map_err(|e| cannot(e.to_string()))?;
        }
    }
    super::outputs::write_atomic(path, &bytes)
}

/// A pixel-mode run's pictures: each still as DIR/NAME (the goal or first views), and, when
/// steps were kept, DIR/frames/step_NNNN.png and DIR/animation.gif drawn by `picture`.
pub fn write_run_pictures<T: KeptStep>(
    dir: &Path,
    stills: &[(&str, &GrayImage)],
    kept: &[T],
    picture: impl Fn(&T) -> RgbImage,
) -> Result<()> {
    for (name, image) in stills {
        super::outputs::save_png_atomic(*image, &dir.join(name))?;
    }
    if kept.is_empty() {
        return Ok(());
    }
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).map_err(|source| Error::Io {
        path: frames.clone(),
        source,
    })?;
    write_step_pictures(kept, &frames, &picture)?;
    write_animation(kept, &dir.join("animation.gif"), 120, picture)
}
