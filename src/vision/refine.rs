//! Sub-pixel refinement of matched positions by Lucas–Kanade alignment on level-0 pixels.
//!
//! Keypoints found on coarse pyramid levels are only as precise as those levels' pixels (a
//! level-7 pixel spans 3.6 level-0 pixels), and epipolar geometry is only as good as the
//! positions it is fitted to. This step aligns a patch of the desired image to the patch
//! around the current keypoint (translation only, zero-mean SSD, inverse compositional) and
//! moves the desired position to the optimum. It runs on the CPU in f64 after the matches are
//! read back, identically for both backends, and only where it is well posed: same pyramid
//! level and nearly the same orientation on both sides (so a translation explains the patch),
//! enough texture in both directions, convergence within a bounded shift.

use image::GrayImage;

/// Tuning of the refinement.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct RefineConfig {
    /// Patch half-size in level-0 pixels (the patch is (2r+1)²).
    pub half_size: u32,
    /// Most Gauss–Newton iterations.
    pub max_iterations: u32,
    /// Largest shift from the matched position, in pixels of the keypoint's level.
    pub max_shift_level_px: f64,
    /// Smallest eigenvalue of the patch's gradient matrix, per pixel (grey levels²).
    pub min_texture: f64,
    /// Most orientation bins between the two keypoints for the patch to be comparable.
    pub max_angle_bins: u32,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            half_size: 6,
            max_iterations: 12,
            max_shift_level_px: 1.5,
            min_texture: 4.0,
            max_angle_bins: 1,
        }
    }
}

/// The zero-mean bilinear samples of the (2r+1)² grid centred on `centre`, row-major, into
/// `out`; `false` if any sample falls outside the image (with a one-pixel margin). The grid is
/// a whole-pixel translate of one sub-pixel position, so all samples share the same four
/// weights: they are computed once and the pixels read straight from the buffer.
fn patch(image: &GrayImage, centre: [f64; 2], r: i32, out: &mut Vec<f64>) -> bool {
    let (w, h) = (image.width() as f64, image.height() as f64);
    let (left, top) = (centre[0] - r as f64, centre[1] - r as f64);
    let (right, bottom) = (centre[0] + r as f64, centre[1] + r as f64);
    if !(left >= 0.0 && top >= 0.0 && right < w - 1.0 && bottom < h - 1.0) {
        return false;
    }
    let (x0, y0) = (left.floor(), top.floor());
    let (fx, fy) = (left - x0, top - y0);
    let (w00, w10) = ((1.0 - fy) * (1.0 - fx), (1.0 - fy) * fx);
    let (w01, w11) = (fy * (1.0 - fx), fy * fx);
    let stride = image.width() as usize;
    let raw = image.as_raw();
    let side = (2 * r + 1) as usize;
    let (x0, y0) = (x0 as usize, y0 as usize);
    out.clear();
    let mut sum = 0.0;
    for j in 0..side {
        let row = (y0 + j) * stride + x0;
        let (above, below) = (
            &raw[row..row + side + 1],
            &raw[row + stride..row + stride + side + 1],
        );
        for i in 0..side {
            let v = w00 * above[i] as f64
                + w10 * above[i + 1] as f64
                + w01 * below[i] as f64
                + w11 * below[i + 1] as f64;
            sum += v;
            out.push(v);
        }
    }
    let mean = sum / out.len() as f64;
    out.iter_mut().for_each(|v| *v -= mean);
    true
}

/// The refined desired position for a match, or `None` when the refinement is not well posed
/// or does not converge (then the matched position stands).
pub fn refine_position(
    current: &GrayImage,
    desired: &GrayImage,
    current_position: [f64; 2],
    desired_position: [f64; 2],
    level_scale: f64,
    config: &RefineConfig,
) -> Option<[f64; 2]> {
    let r = config.half_size as i32;
    // Template: the current patch, one pixel larger for central-difference gradients.
    let side = (2 * r + 1) as usize;
    let mut big = Vec::with_capacity((side + 2) * (side + 2));
    if !patch(current, current_position, r + 1, &mut big) {
        return None;
    }
    let big_side = side + 2;
    let at = |x: usize, y: usize| big[y * big_side + x];
    let mut template = Vec::with_capacity(side * side);
    let mut gradients = Vec::with_capacity(side * side);
    let (mut hxx, mut hxy, mut hyy) = (0.0, 0.0, 0.0);
    for y in 1..=side {
        for x in 1..=side {
            let gx = 0.5 * (at(x + 1, y) - at(x - 1, y));
            let gy = 0.5 * (at(x, y + 1) - at(x, y - 1));
            template.push(at(x, y));
            gradients.push([gx, gy]);
            hxx += gx * gx;
            hxy += gx * gy;
            hyy += gy * gy;
        }
    }
    let n = (side * side) as f64;
    let trace = hxx + hyy;
    let det = hxx * hyy - hxy * hxy;
    let min_eigen = 0.5 * (trace - (trace * trace - 4.0 * det).max(0.0).sqrt());
    if min_eigen / n < config.min_texture {
        return None;
    }
    let template_mean = template.iter().sum::<f64>() / n;
    let mut position = desired_position;
    let max_shift = config.max_shift_level_px * level_scale.max(1.0);
    let mut warped = Vec::with_capacity(side * side);
    for _ in 0..config.max_iterations {
        if !patch(desired, position, r, &mut warped) {
            return None;
        }
        let (mut bx, mut by) = (0.0, 0.0);
        for ((w, t), g) in warped.iter().zip(&template).zip(&gradients) {
            let e = w - (t - template_mean);
            bx += g[0] * e;
            by += g[1] * e;
        }
        // Inverse compositional update for a translation: p ← p − H⁻¹ b.
        let step_x = (hyy * bx - hxy * by) / det;
        let step_y = (hxx * by - hxy * bx) / det;
        position = [position[0] - step_x, position[1] - step_y];
        let shift = (position[0] - desired_position[0]).hypot(position[1] - desired_position[1]);
        if !shift.is_finite() || shift > max_shift {
            return None;
        }
        if step_x.hypot(step_y) < 1e-3 {
            return Some(position);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth blob texture, shifted by a known sub-pixel amount.
    fn textured(shift: [f64; 2]) -> GrayImage {
        GrayImage::from_fn(64, 64, |x, y| {
            let (u, v) = (x as f64 - shift[0], y as f64 - shift[1]);
            let value =
                128.0 + 60.0 * (u * 0.35).sin() * (v * 0.27).cos() + 30.0 * ((u + v) * 0.19).sin();
            image::Luma([value.round().clamp(0.0, 255.0) as u8])
        })
    }

    #[test]
    fn recovers_a_known_subpixel_shift() {
        let current = textured([0.0, 0.0]);
        let desired = textured([1.3, -0.6]);
        let refined = refine_position(
            &current,
            &desired,
            [32.0, 32.0],
            [33.0, 31.0],
            1.0,
            &RefineConfig::default(),
        )
        .expect("converges");
        assert!((refined[0] - 33.3).abs() < 0.1, "{refined:?}");
        assert!((refined[1] - 31.4).abs() < 0.1, "{refined:?}");
    }

    #[test]
    fn refuses_flat_patches_and_borders() {
        let flat = GrayImage::from_pixel(64, 64, image::Luma([90]));
        let config = RefineConfig::default();
        assert!(refine_position(&flat, &flat, [32.0, 32.0], [32.0, 32.0], 1.0, &config).is_none());
        let current = textured([0.0, 0.0]);
        assert!(
            refine_position(&current, &current, [2.0, 2.0], [2.0, 2.0], 1.0, &config).is_none()
        );
    }
}
