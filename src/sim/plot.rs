//! PNG plots in the style of the papers' figures: a trajectory in the plane with the phases
//! coloured, and stacked panels of series against time (optionally on a log scale). Generic: the
//! callers pass points and names, so every law (mobile or manipulator) can use them.
//!
//! Text needs a font: DejaVu Sans is embedded (`assets/DejaVuSans.ttf`, licence in
//! `assets/README.md`) and registered once as "sans-serif", so no system fonts are needed.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::{Error, Result};

static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static FONT_ONCE: Once = Once::new();

const FONT: &str = "sans-serif";

fn ensure_font() {
    FONT_ONCE.call_once(|| {
        // The bytes are a known-good TTF shipped with the crate; a failure only loses text.
        let _ = register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// Colours for phases and series, chosen to stay distinguishable on white.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Write {
        path: path.to_path_buf(),
        message: format!("plotting failed: {e}"),
    }
}

/// A labelled pose drawn on the trajectory (start, goal...), with an optional heading arrow.
#[derive(Debug, Clone)]
pub struct PoseMarker {
    /// Text drawn beside the pose.
    pub label: String,
    /// Position in plot coordinates.
    pub at: (f64, f64),
    /// Direction of the arrow in plot coordinates (radians from +x toward +y), if any.
    pub arrow_angle_rad: Option<f64>,
}

/// A path in a plane, coloured by phase.
#[derive(Debug, Clone, Default)]
pub struct TrajectoryPlot {
    /// Title above the plot.
    pub title: String,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// Path points in plot coordinates.
    pub points: Vec<(f64, f64)>,
    /// Phase of each point (same length as `points`).
    pub phases: Vec<String>,
    /// Labelled poses (start, goal...).
    pub markers: Vec<PoseMarker>,
    /// Scene points (drawn as small grey crosses).
    pub scene: Vec<(f64, f64)>,
    /// Reference circles (centre, radius), e.g. an annulus, drawn dashed.
    pub circles: Vec<((f64, f64), f64)>,
}

/// One named curve of a time plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend name of the curve.
    pub name: String,
    /// (time s, value) points, in time order.
    pub points: Vec<(f64, f64)>,
}

/// One panel of a time plot: curves sharing a y axis.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Label of the panel's y axis.
    pub y_label: String,
    /// The curves of the panel.
    pub series: Vec<Series>,
    /// Plot log10(|value|) (values of zero are clamped to 1e-12).
    pub log_y: bool,
}

/// Draws a trajectory plot with equal metric scale on both axes.
pub fn trajectory_png(path: &Path, plot: &TrajectoryPlot) -> Result<()> {
    ensure_font();
    let (width, height) = (900u32, 800u32);
    let (png_width, png_height): (u32, u32) = (width, height);
    let mut pixels = vec![0u8; png_width as usize * png_height as usize * 3];
    {
        let root =
            BitMapBackend::with_buffer(&mut pixels, (png_width, png_height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;

        let mut all: Vec<(f64, f64)> = plot.points.clone();
        all.extend(plot.markers.iter().map(|m| m.at));
        all.extend(plot.scene.iter().copied());
        for ((cx, cy), r) in &plot.circles {
            all.push((cx - r, cy - r));
            all.push((cx + r, cy + r));
        }
        let (mut x0, mut x1, mut y0, mut y1) = bounds(&all);
        // Equal aspect: widen the narrower range about its centre.
        let plot_w = (width - 100) as f64;
        let plot_h = (height - 110) as f64;
        let sx = (x1 - x0) / plot_w;
        let sy = (y1 - y0) / plot_h;
        if sx > sy {
            let mid = 0.5 * (y0 + y1);
            let half = 0.5 * sx * plot_h;
            (y0, y1) = (mid - half, mid + half);
        } else {
            let mid = 0.5 * (x0 + x1);
            let half = 0.5 * sy * plot_w;
            (x0, x1) = (mid - half, mid + half);
        }

        let mut chart = ChartBuilder::on(&root)
            .caption(&plot.title, (FONT, 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(plot.x_label.as_str())
            .y_desc(plot.y_label.as_str())
            .label_style((FONT, 14))
            .draw()
            .map_err(|e| plot_err(path, e))?;

        for ((cx, cy), r) in &plot.circles {
            let circle: Vec<(f64, f64)> = (0..=180)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 180.0;
                    (cx + r * a.cos(), cy + r * a.sin())
                })
                .collect();
            chart
                .draw_series(std::iter::once(plotters::element::DashedPathElement::new(
                    circle,
                    5,
                    4,
                    RGBColor(150, 150, 150).stroke_width(1),
                )))
                .map_err(|e| plot_err(path, e))?;
        }
        if !plot.scene.is_empty() {
            chart
                .draw_series(
                    plot.scene
                        .iter()
                        .map(|&p| Cross::new(p, 4, RGBColor(110, 110, 110).stroke_width(1))),
                )
                .map_err(|e| plot_err(path, e))?
                .label("scene points")
                .legend(|(x, y)| Cross::new((x + 10, y), 4, RGBColor(110, 110, 110)));
        }

        // One polyline per contiguous phase run, coloured by the phase's first-appearance index.
        let mut phase_names: Vec<&str> = Vec::new();
        for p in &plot.phases {
            if !phase_names.contains(&p.as_str()) {
                phase_names.push(p);
            }
        }
        let mut start = 0;
        let n = plot.points.len().min(plot.phases.len());
        while start < n {
            let mut end = start;
            while end + 1 < n && plot.phases[end + 1] == plot.phases[start] {
                end += 1;
            }
            let idx = phase_names
                .iter()
                .position(|p| *p == plot.phases[start])
                .unwrap_or(0);
            // Include the next point so consecutive runs join up.
            let stop = (end + 2).min(n);
            chart
                .draw_series(LineSeries::new(
                    plot.points[start..stop].iter().copied(),
                    colour(idx).stroke_width(3),
                ))
                .map_err(|e| plot_err(path, e))?;
            start = end + 1;
        }
        for (i, name) in phase_names.iter().enumerate() {
            let c = colour(i);
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                .map_err(|e| plot_err(path, e))?
                .label(name.to_string())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                });
        }

        let arrow_len = 0.06 * (x1 - x0).max(y1 - y0);
        for m in &plot.markers {
            chart
                .draw_series(std::iter::once(Circle::new(m.at, 6, BLACK.filled())))
                .map_err(|e| plot_err(path, e))?;
            if let Some(a) = m.arrow_angle_rad {
                let tip = (m.at.0 + arrow_len * a.cos(), m.at.1 + arrow_len * a.sin());
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![m.at, tip],
                        BLACK.stroke_width(2),
                    )))
                    .map_err(|e| plot_err(path, e))?;
            }
            chart
                .draw_series(std::iter::once(Text::new(
                    m.label.clone(),
                    (m.at.0 + 0.015 * (x1 - x0), m.at.1 + 0.015 * (y1 - y0)),
                    (FONT, 16),
                )))
                .map_err(|e| plot_err(path, e))?;
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    super::outputs::save_rgb_png_atomic(path, png_width, png_height, pixels)
}

/// Draws stacked panels sharing the time axis; `phase_spans` (phase, start, end) are shaded
/// in every panel so switching instants are visible.
pub fn time_series_png(
    path: &Path,
    title: &str,
    panels: &[Panel],
    phase_spans: &[(String, f64, f64)],
) -> Result<()> {
    ensure_font();
    if panels.is_empty() {
        return Err(Error::InvalidInput(
            "a time plot needs at least one panel".into(),
        ));
    }
    let height = 60 + 300 * panels.len() as u32;
    let (png_width, png_height): (u32, u32) = (1000, height);
    let mut pixels = vec![0u8; png_width as usize * png_height as usize * 3];
    {
        let root =
            BitMapBackend::with_buffer(&mut pixels, (png_width, png_height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let root = root
            .titled(title, (FONT, 22))
            .map_err(|e| plot_err(path, e))?;
        let areas = root.split_evenly((panels.len(), 1));

        let mut t_all: Vec<f64> = panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)))
            .collect();
        t_all.extend(phase_spans.iter().flat_map(|s| [s.1, s.2]));
        let (t0, t1) = finite_range(&t_all);

        let mut phase_names: Vec<&str> = Vec::new();
        for (p, _, _) in phase_spans {
            if !phase_names.contains(&p.as_str()) {
                phase_names.push(p);
            }
        }
        for (panel, area) in panels.iter().zip(areas.iter()) {
            draw_panel(path, area, panel, (t0, t1), phase_spans, &phase_names)?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    super::outputs::save_rgb_png_atomic(path, png_width, png_height, pixels)
}

fn draw_panel(
    path: &Path,
    area: &DrawingArea<BitMapBackend, Shift>,
    panel: &Panel,
    (t0, t1): (f64, f64),
    phase_spans: &[(String, f64, f64)],
    phase_names: &[&str],
) -> Result<()> {
    let transform = |v: f64| {
        if panel.log_y {
            v.abs().max(1e-12).log10()
        } else {
            v
        }
    };
    let values: Vec<f64> = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| transform(p.1)))
        .collect();
    let (y0, y1) = robust_range(&values);
    let pad = 0.05 * (y1 - y0);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, y0..y1)
        .map_err(|e| plot_err(path, e))?;
    let y_desc = if panel.log_y {
        format!("{} (log scale)", panel.y_label)
    } else {
        panel.y_label.clone()
    };
    let log_y = panel.log_y;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .label_style((FONT, 13))
        .y_label_formatter(&move |v: &f64| {
            if log_y {
                format!("1e{v:.1}")
            } else {
                format!("{v:.3}")
            }
        })
        .draw()
        .map_err(|e| plot_err(path, e))?;
    for (phase, start, end) in phase_spans {
        let idx = phase_names.iter().position(|p| p == phase).unwrap_or(0);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(*start, y0), (*end, y1)],
                colour(idx).mix(0.12).filled(),
            )))
            .map_err(|e| plot_err(path, e))?;
    }
    for (i, s) in panel.series.iter().enumerate() {
        let c = colour(i);
        chart
            .draw_series(LineSeries::new(
                s.points
                    .iter()
                    .filter(|p| p.1.is_finite())
                    .map(|&(t, v)| (t, transform(v))),
                c.stroke_width(2),
            ))
            .map_err(|e| plot_err(path, e))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| plot_err(path, e))
}

fn bounds(points: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    let xs: Vec<f64> = points.iter().map(|p| p.0).collect();
    let ys: Vec<f64> = points.iter().map(|p| p.1).collect();
    let (x0, x1) = finite_range(&xs);
    let (y0, y1) = finite_range(&ys);
    let px = 0.08 * (x1 - x0);
    let py = 0.08 * (y1 - y0);
    (x0 - px, x1 + px, y0 - py, y1 + py)
}

/// The 0.5th to 99.5th percentile of the finite values, so that a few wild samples (an epipole
/// shooting off as F degenerates) do not flatten every other curve. Exact min/max below 200
/// values.
fn robust_range(values: &[f64]) -> (f64, f64) {
    let mut v: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if v.len() < 200 {
        return finite_range(&v);
    }
    v.sort_by(f64::total_cmp);
    let lo = v[v.len() / 200];
    let hi = v[v.len() - 1 - v.len() / 200];
    finite_range(&[lo, hi])
}

/// Min and max of the finite values, widened to a non-empty interval.
fn finite_range(values: &[f64]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for &v in values.iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        let half = (lo.abs() * 0.1).max(0.5);
        return (lo - half, hi + half);
    }
    (lo, hi)
}
