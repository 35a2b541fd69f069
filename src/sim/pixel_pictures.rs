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

/// The current frame (left) beside the goal frame (right) with matches and epipolar lines.
/// Frames narrower than 480 px are drawn at twice their size.
pub fn step_picture(kept: &KeptFrame, goal: &GrayImage) -> RgbImage {
    let scale = if kept.frame.width() < 480 { 2 } else { 1 };
    let enlarge = |image: &GrayImage| {
        image::imageops::resize(
            image,
            image.width() * scale,
            image.height() * scale,
            image::imageops::FilterType::Nearest,
        )
    };
    // Pixel centres: x' = s·x + (s − 1)/2 (pixel (0, 0) is the centre of the top-left pixel).
    let at = |p: [f64; 2]| {
        let s = scale as f64;
        [s * p[0] + 0.5 * (s - 1.0), s * p[1] + 0.5 * (s - 1.0)]
    };
    let mut picture = SideBySide::new(&enlarge(&kept.frame), &enlarge(goal));
    let inliers: Vec<usize> = (0..kept.matches.len())
        .filter(|&i| kept.inliers[i])
        .collect();
    let stride = inliers.len().div_ceil(MATCH_LINES).max(1);
    let drawn: Vec<usize> = inliers.iter().copied().step_by(stride).collect();
    for (i, m) in kept.matches.iter().enumerate() {
        let colour = if kept.inliers[i] { INLIER } else { OUTLIER };
        picture.draw_point(at(m.current), false, colour);
        picture.draw_point(at(m.desired), true, colour);
        if !kept.inliers[i] {
            picture.draw_match(at(m.current), at(m.desired), OUTLIER);
        }
    }
    for &i in &drawn {
        let m = &kept.matches[i];
        picture.draw_match(at(m.current), at(m.desired), INLIER);
    }
    if let Some(f) = kept.fundamental {
        let lines = (inliers.len() / EPIPOLAR_LINES).max(1);
        for &i in inliers.iter().step_by(lines).take(EPIPOLAR_LINES) {
            let m = &kept.matches[i];
            let (in_desired, in_current) = epipolar_lines(&f, m.current, m.desired);
            let (w, h) = (goal.width() * scale, goal.height() * scale);
            picture.draw_image_line(scaled_line(in_desired, scale), true, w, h, EPIPOLAR);
            picture.draw_image_line(scaled_line(in_current, scale), false, w, h, EPIPOLAR);
        }
    }
    picture.canvas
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
    let c = Vector3::new(current[0], current[1], 1.0);
    let d = Vector3::new(desired[0], desired[1], 1.0);
    let l_d = f * c;
    let l_c = f.transpose() * d;
    ([l_d[0], l_d[1], l_d[2]], [l_c[0], l_c[1], l_c[2]])
}

/// Pictures written per run at most, and animation frames at most.
pub const MAX_PICTURES: usize = 40;
pub const MAX_ANIMATION_FRAMES: usize = 120;

/// At most `max` of the kept frames, evenly spread, the first and the last among them.
pub fn spread(kept: &[KeptFrame], max: usize) -> Vec<&KeptFrame> {
    if kept.len() <= max || max < 2 {
        return kept.iter().take(max.max(kept.len().min(1))).collect();
    }
    (0..max)
        .map(|i| &kept[i * (kept.len() - 1) / (max - 1)])
        .collect()
}

/// Writes `step_NNNN.png` for up to `MAX_PICTURES` kept frames into `dir`; returns the paths.
pub fn write_step_pictures(
    kept: &[KeptFrame],
    goal: &GrayImage,
    dir: &Path,
) -> Result<Vec<std::path::PathBuf>> {
    let mut written = Vec::new();
    for k in spread(kept, MAX_PICTURES) {
        let path = dir.join(format!("step_{:04}.png", k.step));
        super::outputs::save_png_atomic(&step_picture(k, goal), &path)?;
        written.push(path);
    }
    Ok(written)
}

/// An animated GIF of the run: one picture per kept frame, `delay_ms` apart, looping.
pub fn write_animation(
    kept: &[KeptFrame],
    goal: &GrayImage,
    path: &Path,
    delay_ms: u32,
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
            let rgba = image::DynamicImage::ImageRgb8(step_picture(k, goal)).to_rgba8();
            let frame = Frame::from_parts(rgba, 0, 0, Delay::from_numer_denom_ms(delay_ms, 1));
            encoder
                .encode_frame(frame)
                .map_err(|e| cannot(e.to_string()))?;
        }
    }
    super::outputs::write_atomic(path, &bytes)
}
