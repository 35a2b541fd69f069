//! Pictures for people: the two frames side by side with matches or epipolar lines drawn.

use image::{GrayImage, Rgb, RgbImage};

/// The current image on the left, the desired image on the right, on one canvas.
pub struct SideBySide {
    /// The picture: current image at x = 0, desired image at `desired_offset_x`; unused area black.
    pub canvas: RgbImage,
    /// Horizontal offset of the desired image on the canvas.
    pub desired_offset_x: u32,
}

impl SideBySide {
    /// Both images in grey on one canvas as wide as both together and as tall as the taller.
    pub fn new(current: &GrayImage, desired: &GrayImage) -> Self {
        let width = current.width() + desired.width();
        let height = current.height().max(desired.height()).max(1);
        let mut canvas = RgbImage::new(width.max(1), height);
        for (x, y, p) in current.enumerate_pixels() {
            canvas.put_pixel(x, y, Rgb([p[0]; 3]));
        }
        for (x, y, p) in desired.enumerate_pixels() {
            canvas.put_pixel(x + current.width(), y, Rgb([p[0]; 3]));
        }
        Self {
            canvas,
            desired_offset_x: current.width(),
        }
    }

    /// A line from a current-image pixel to a desired-image pixel.
    pub fn draw_match(&mut self, current: [f64; 2], desired: [f64; 2], colour: Rgb<u8>) {
        let desired_on_canvas = [desired[0] + self.desired_offset_x as f64, desired[1]];
        draw_line(&mut self.canvas, current, desired_on_canvas, colour);
        draw_cross(&mut self.canvas, current, 2, colour);
        draw_cross(&mut self.canvas, desired_on_canvas, 2, colour);
    }

    /// A small cross at a pixel of the current (`in_desired = false`) or desired image.
    pub fn draw_point(&mut self, at: [f64; 2], in_desired: bool, colour: Rgb<u8>) {
        self.draw_cross(at, in_desired, 2, colour);
    }

    /// A cross of `half` pixels each way at a pixel of the current or desired image.
    pub fn draw_cross(&mut self, at: [f64; 2], in_desired: bool, half: i32, colour: Rgb<u8>) {
        let offset = if in_desired {
            self.desired_offset_x as f64
        } else {
            0.0
        };
        draw_cross(&mut self.canvas, [at[0] + offset, at[1]], half, colour);
    }

    /// The line `a·x + b·y + c = 0` (pixel coordinates of one image) across that image.
    pub fn draw_image_line(
        &mut self,
        line: [f64; 3],
        in_desired: bool,
        width: u32,
        height: u32,
        colour: Rgb<u8>,
    ) {
        let offset = if in_desired {
            self.desired_offset_x as f64
        } else {
            0.0
        };
        let Some((p, q)) = clip_line(line, width as f64, height as f64) else {
            return;
        };
        draw_line(
            &mut self.canvas,
            [p[0] + offset, p[1]],
            [q[0] + offset, q[1]],
            colour,
        );
    }

    /// Writes the canvas to `path` in the format its extension names (PNG, JPEG or GIF),
    /// whole or not at all (a temporary file beside it, then a rename).
    pub fn save(&self, path: &std::path::Path) -> crate::Result<()> {
        crate::outputs::write_atomic(path, &self.encode(path)?)
    }

    /// The canvas encoded in the format `path`'s extension names.
    pub fn encode(&self, path: &std::path::Path) -> crate::Result<Vec<u8>> {
        let format = overlay_format(path)?;
        let mut bytes = std::io::Cursor::new(Vec::new());
        self.canvas
            .write_to(&mut bytes, format)
            .map_err(|e| crate::Error::Write {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        Ok(bytes.into_inner())
    }
}

/// The picture format an overlay path asks for by its extension; an error names the ones
/// episervo writes, so a bad path fails before any work.
pub fn overlay_format(path: &std::path::Path) -> crate::Result<image::ImageFormat> {
    match image::ImageFormat::from_path(path) {
        Ok(f @ (image::ImageFormat::Png | image::ImageFormat::Jpeg | image::ImageFormat::Gif)) => {
            Ok(f)
        }
        _ => Err(crate::Error::InvalidInput(format!(
            "overlay {}: the file name must end in .png, .jpg or .gif",
            path.display()
        ))),
    }
}

/// A distinct, deterministic colour for item `i`.
pub fn palette(i: usize) -> Rgb<u8> {
    const COLOURS: [[u8; 3]; 8] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
    ];
    Rgb(COLOURS[i % COLOURS.len()])
}

/// Draw a straight segment, clipped to the canvas (DDA; endpoints may lie outside).
pub fn draw_line(canvas: &mut RgbImage, from: [f64; 2], to: [f64; 2], colour: Rgb<u8>) {
    if !(from.iter().chain(to.iter()).all(|v| v.is_finite())) {
        return;
    }
    let steps = (to[0] - from[0])
        .abs()
        .max((to[1] - from[1]).abs())
        .ceil()
        .min(1.0e5) as usize;
    for s in 0..=steps {
        let t = if steps == 0 {
            0.0
        } else {
            s as f64 / steps as f64
        };
        put(
            canvas,
            from[0] + t * (to[0] - from[0]),
            from[1] + t * (to[1] - from[1]),
            colour,
        );
    }
}

fn draw_cross(canvas: &mut RgbImage, at: [f64; 2], half: i32, colour: Rgb<u8>) {
    for d in -half..=half {
        put(canvas, at[0] + d as f64, at[1], colour);
        put(canvas, at[0], at[1] + d as f64, colour);
    }
}

fn put(canvas: &mut RgbImage, x: f64, y: f64, colour: Rgb<u8>) {
    let (xi, yi) = (x.round(), y.round());
    if xi >= 0.0 && yi >= 0.0 && xi < canvas.width() as f64 && yi < canvas.height() as f64 {
        canvas.put_pixel(xi as u32, yi as u32, colour);
    }
}

/// The two points where `a·x + b·y + c = 0` crosses the rectangle [0, w−1] × [0, h−1].
fn clip_line(line: [f64; 3], width: f64, height: f64) -> Option<([f64; 2], [f64; 2])> {
    let [a, b, c] = line;
    if !(a.is_finite() && b.is_finite() && c.is_finite()) || (a == 0.0 && b == 0.0) {
        return None;
    }
    let (xmax, ymax) = (width - 1.0, height - 1.0);
    let mut hits: Vec<[f64; 2]> = Vec::with_capacity(4);
    if b != 0.0 {
        for x in [0.0, xmax] {
            let y = -(a * x + c) / b;
            if (0.0..=ymax).contains(&y) {
                hits.push([x, y]);
            }
        }
    }
    if a != 0.0 {
        for y in [0.0, ymax] {
            let x = -(b * y + c) / a;
            if (0.0..=xmax).contains(&x) {
                hits.push([x, y]);
            }
        }
    }
    let first = *hits.first()?;
    let last = *hits.iter().max_by(|p, q| {
        let dp = (p[0] - first[0]).hypot(p[1] - first[1]);
        let dq = (q[0] - first[0]).hypot(q[1] - first[1]);
        dp.total_cmp(&dq)
    })?;
    Some((first, last))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizontal_line_is_clipped_to_the_image() {
        let (p, q) = clip_line([0.0, 1.0, -10.0], 100.0, 50.0).unwrap();
        assert_eq!(p, [0.0, 10.0]);
        assert_eq!(q, [99.0, 10.0]);
        assert!(clip_line([0.0, 1.0, -60.0], 100.0, 50.0).is_none());
        assert!(clip_line([0.0, 0.0, 1.0], 100.0, 50.0).is_none());
    }
}
