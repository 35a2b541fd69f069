//! Image-like plot of the depth posterior against the views (bins × views), like the
//! posterior-over-time figure of paper 003.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::{Error, Result};

static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static FONT_ONCE: Once = Once::new();
const FONT: &str = "sans-serif";

fn err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Write {
        path: path.to_path_buf(),
        message: format!("plotting failed: {e}"),
    }
}

/// Dark blue → yellow ramp of `v ∈ [0, 1]`.
fn ramp(v: f64) -> RGBColor {
    let v = v.clamp(0.0, 1.0);
    let stops = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let x = v * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    RGBColor(
        (a.0 + f * (b.0 - a.0)) as u8,
        (a.1 + f * (b.1 - a.1)) as u8,
        (a.2 + f * (b.2 - a.2)) as u8,
    )
}

/// Draws `history[view][bin]` on a log colour scale relative to each view's maximum (from
/// 10⁻⁶ of it, dark, to the maximum, yellow), so both the flat early posteriors and the
/// alternatives that die off later stay visible; the true depth and the estimate are lines.
pub fn posterior_png(
    path: &Path,
    title: &str,
    history: &[Vec<f64>],
    length_m: f64,
    true_depth_m: f64,
    estimate_m: f64,
) -> Result<()> {
    FONT_ONCE.call_once(|| {
        let _ = register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
    if history.is_empty() {
        return Err(Error::InvalidInput("no views to plot".into()));
    }
    let views = history.len();
    let bins = history[0].len().max(1);
    let width_m = length_m / bins as f64;
    let (png_width, png_height): (u32, u32) = (1000, 600);
    let mut pixels = vec![0u8; png_width as usize * png_height as usize * 3];
    {
        let root =
            BitMapBackend::with_buffer(&mut pixels, (png_width, png_height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..views as f64, 0f64..length_m)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("view (chained posterior after each view; colour: log10(p / max), −6 … 0)")
            .y_desc("depth along the segment (m)")
            .label_style((FONT, 14))
            .draw()
            .map_err(|e| err(path, e))?;
        for (v, posterior) in history.iter().enumerate() {
            let max = posterior.iter().cloned().fold(0.0, f64::max).max(1e-300);
            chart
                .draw_series(posterior.iter().enumerate().map(|(b, p)| {
                    Rectangle::new(
                        [
                            (v as f64, b as f64 * width_m),
                            (v as f64 + 1.0, (b + 1) as f64 * width_m),
                        ],
                        ramp(((p / max).max(1e-300).log10() + 6.0) / 6.0).filled(),
                    )
                }))
                .map_err(|e| err(path, e))?;
        }
        chart
            .draw_series(LineSeries::new(
                [(0.0, true_depth_m), (views as f64, true_depth_m)],
                RED.stroke_width(2),
            ))
            .map_err(|e| err(path, e))?
            .label(format!("true depth {true_depth_m:.3} m"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                [(0.0, estimate_m), (views as f64, estimate_m)],
                WHITE.stroke_width(1),
            ))
            .map_err(|e| err(path, e))?
            .label(format!("estimate {estimate_m:.3} m"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(path, e))?;
        root.present().map_err(|e| err(path, e))?;
    }
    super::outputs::save_rgb_png_atomic(path, png_width, png_height, pixels)
}
