//! Charts for `wavetank compare` and `wavetank bench`, drawn with `plotters` and written
//! as both PNG and SVG.
//!
//! Text is laid out with `ab_glyph` and the DejaVu Sans font embedded from the `dejavu`
//! crate, so no system fonts or fontconfig are needed (a fresh machine draws the same
//! labels). The SVG files name the font family `sans-serif` and let the viewer pick.
//!
//! Four kinds of chart:
//! - [`LineChart`]: time series (volume change %, energy), solid or dashed lines;
//! - [`TradeoffChart`]: speed against accuracy, log-log, one marker shape per method, one
//!   colour per solver, one line per method and solver through the grid sizes, the Pareto
//!   front highlighted;
//! - [`StackedBars`]: ms per stage, stacked, one bar per configuration;
//! - [`ScalingChart`]: ms per frame against liquid cells, log-log, with the least-squares
//!   slope of each group in the legend.
//!
//! Values that cannot be drawn (non-finite, or not positive on a log axis) are left out
//! and the number left out is said in the chart's caption; a chart with nothing to draw
//! still writes both files, saying "no data".

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// Why a chart could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ChartError {
    /// Drawing failed inside plotters.
    #[error("cannot draw chart {name}: {msg}")]
    Draw {
        /// Chart file stem.
        name: String,
        /// The error.
        msg: String,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {msg}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        msg: String,
    },
}

/// Width and height of every chart (pixels; the SVG uses the same user units).
pub const CHART_SIZE: (u32, u32) = (1200, 620);

/// Colours of series, in order (colour-blind friendly, Okabe–Ito plus extras).
pub const COLOURS: [RGBColor; 12] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
    RGBColor(160, 40, 40),
    RGBColor(40, 40, 160),
    RGBColor(90, 60, 20),
    RGBColor(150, 200, 60),
    RGBColor(240, 200, 200),
];

/// The `i`-th series colour (wraps around).
pub fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

static FONT: Once = Once::new();

/// Registers the embedded DejaVu Sans as plotters' `sans-serif` (once per process).
fn register_fonts() {
    FONT.call_once(|| {
        // the bytes are a valid TrueType font shipped by the `dejavu` crate; a failure here
        // would only mean text is not drawn, which the chart tests would catch
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Something that can draw itself on any plotters backend.
pub trait Chart {
    /// Draws the chart on `root` (already filled white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

fn draw_err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Writes `chart` as `<stem>.png` and `<stem>.svg`; returns both paths. Both images are
/// drawn before either is written, and a file that cannot be written does not keep the
/// other from being written: the error names the first file that failed.
pub fn write_chart(chart: &impl Chart, stem: &Path) -> Result<Vec<PathBuf>, ChartError> {
    register_fonts();
    let name = stem.display().to_string();
    let (w, h) = CHART_SIZE;
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let derr = |msg: String| ChartError::Draw {
        name: name.clone(),
        msg,
    };
    // PNG: draw into an RGB buffer, encode with the same PNG writer as the frames
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| derr(e.to_string()))?;
        chart.draw(&root).map_err(derr)?;
        root.present().map_err(|e| derr(e.to_string()))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| derr("bad buffer".into()))?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| derr(e.to_string()))?;
        chart.draw(&root).map_err(derr)?;
        root.present().map_err(|e| derr(e.to_string()))?;
    }
    let png_written = crate::render::save_png(&img, &png).map_err(|e| ChartError::Io {
        path: png.clone(),
        msg: e.cause(),
    });
    let svg_written = std::fs::write(&svg, text).map_err(|e| ChartError::Io {
        path: svg.clone(),
        msg: e.to_string(),
    });
    png_written?;
    svg_written?;
    Ok(vec![png, svg])
}

/// `[lo, hi]` of the finite values, padded by 5 % (a flat range gets ±1 or ±10 %).
fn linear_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    if hi - lo < 1e-12 * (lo.abs() + hi.abs()).max(1e-300) {
        let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        return Some((lo - pad, hi + pad));
    }
    let pad = 0.05 * (hi - lo);
    Some((lo - pad, hi + pad))
}

/// `[lo, hi]` of log10 of the finite positive values, padded (log axes are drawn as
/// linear axes in log10 space, labelled with the values themselves, so every range gets
/// tick labels).
fn log_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = linear_range(
        values
            .filter(|v| v.is_finite() && *v > 0.0)
            .map(|v| v.log10()),
    )?;
    if hi - lo < 0.2 {
        let mid = 0.5 * (lo + hi);
        return Some((mid - 0.1, mid + 0.1));
    }
    Some((lo, hi))
}

/// `(log10 x, log10 y)`.
fn lg(p: (f64, f64)) -> (f64, f64) {
    (p.0.log10(), p.1.log10())
}

/// Tick label of a log-space coordinate: the value `10^v`, 3 significant digits.
fn pow_label(v: &f64) -> String {
    let x = 10f64.powf(*v);
    if (0.01..10000.0).contains(&x) {
        let digits = (2 - x.log10().floor() as i32).max(0) as usize;
        format!("{x:.digits$}")
    } else {
        format!("{x:.2e}")
    }
}

fn drawable(p: &(f64, f64), log_x: bool, log_y: bool) -> bool {
    p.0.is_finite() && p.1.is_finite() && (!log_x || p.0 > 0.0) && (!log_y || p.1 > 0.0)
}

fn no_data<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str) -> Result<(), String> {
    let (w, h) = root.dim_in_pixel();
    root.draw(&Text::new(
        title.to_string(),
        (20, 20),
        ("sans-serif", 22).into_font(),
    ))
    .map_err(draw_err)?;
    root.draw(&Text::new(
        "no data".to_string(),
        (w as i32 / 2 - 40, h as i32 / 2),
        ("sans-serif", 28).into_font(),
    ))
    .map_err(draw_err)
}

fn caption(title: &str, skipped: usize) -> String {
    if skipped == 0 {
        title.to_string()
    } else {
        format!("{title}  ({skipped} values not drawable, left out)")
    }
}

/// One line of a [`LineChart`].
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    /// Legend text.
    pub label: String,
    /// `(x, y)` points in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Index into [`COLOURS`].
    pub colour: usize,
    /// Dashed instead of solid.
    pub dashed: bool,
}

/// Lines over a linear x and y axis (time series).
#[derive(Clone, Debug, PartialEq)]
pub struct LineChart {
    /// Caption.
    pub title: String,
    /// x axis label (with units).
    pub x_label: String,
    /// y axis label (with units).
    pub y_label: String,
    /// The lines.
    pub lines: Vec<Line>,
}

impl Chart for LineChart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let all = || self.lines.iter().flat_map(|l| l.points.iter());
        let skipped = all().filter(|p| !drawable(p, false, false)).count();
        let (Some(xr), Some(yr)) = (
            linear_range(all().filter(|p| drawable(p, false, false)).map(|p| p.0)),
            linear_range(all().filter(|p| drawable(p, false, false)).map(|p| p.1)),
        ) else {
            return no_data(root, &self.title);
        };
        let (plot, side) = split_legend(root);
        let mut chart = xy_chart(
            &plot,
            &caption(&self.title, skipped),
            (xr, yr),
            (&self.x_label, &self.y_label),
            false,
        )?;
        let plot_px = chart.plotting_area().dim_in_pixel().0.max(1) as f64;
        let mut widths = Vec::with_capacity(self.lines.len());
        for l in &self.lines {
            let pts: Vec<(f64, f64)> = l
                .points
                .iter()
                .copied()
                .filter(|p| drawable(p, false, false))
                .collect();
            let c = colour(l.colour);
            let width = line_width(&pts, plot_px / (xr.1 - xr.0));
            widths.push(width);
            let style = c.stroke_width(width);
            if l.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 6, 4, style))
                    .map_err(draw_err)?;
            } else {
                chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(draw_err)?;
            }
        }
        let entries: Vec<(String, Swatch)> = self
            .lines
            .iter()
            .zip(widths)
            .map(|(l, width)| {
                (
                    l.label.clone(),
                    Swatch::Line {
                        colour: colour(l.colour),
                        dashed: l.dashed,
                        width,
                    },
                )
            })
            .collect();
        draw_legend(&side, &entries)?;
        Ok(())
    }
}

/// Stroke width (pixels) of a line of `points` drawn at `px_per_x` pixels per unit of x:
/// 2, or 1 where the points are on average closer than 2 pixels apart along x. A wide
/// stroke through a dense, noisy series (e.g. the volume of a run of thousands of frames)
/// turns back on itself at nearly every point, and plotters joins wide segments with
/// unlimited miters, which shoot spikes far past the data, out of the plot and the image
/// (plotters issue 549); a one-pixel stroke has no joins.
fn line_width(points: &[(f64, f64)], px_per_x: f64) -> u32 {
    let (Some(a), Some(b)) = (points.first(), points.last()) else {
        return 2;
    };
    let span_px = (b.0 - a.0).abs() * px_per_x;
    if points.len() > 1 && span_px / ((points.len() - 1) as f64) < 2.0 {
        1
    } else {
        2
    }
}

/// Indices of the Pareto-optimal points when both coordinates are to be minimised: no
/// other point is at least as good in both and better in one. Non-finite points are never
/// on the front. Sorted by increasing x.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let ok = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let mut front: Vec<usize> = (0..points.len())
        .filter(|&i| ok(&points[i]))
        .filter(|&i| {
            let a = points[i];
            !points.iter().enumerate().any(|(j, b)| {
                j != i && ok(b) && b.0 <= a.0 && b.1 <= a.1 && (b.0 < a.0 || b.1 < a.1)
            })
        })
        .collect();
    front.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0));
    front
}

/// Least-squares fit of `log10 y = slope · log10 x + c` over the positive, finite points;
/// `None` with fewer than two distinct x.
pub fn fit_loglog_slope(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| drawable(p, true, true))
        .map(|p| (p.0.log10(), p.1.log10()))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx < 1e-12 {
        return None;
    }
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    Some((slope, my - slope * mx))
}

/// One configuration on a [`TradeoffChart`].
#[derive(Clone, Debug, PartialEq)]
pub struct TradeoffPoint {
    /// Method name (marker shape).
    pub method: String,
    /// Pressure solver (and backend) name (colour).
    pub solver: String,
    /// Grid cells along x (points of one method and solver are joined in grid order).
    pub grid: usize,
    /// Speed: ms per frame.
    pub ms: f64,
    /// Error (units in the y label).
    pub error: f64,
}

/// Speed against accuracy, both axes logarithmic.
#[derive(Clone, Debug, PartialEq)]
pub struct TradeoffChart {
    /// Caption.
    pub title: String,
    /// y axis label (the error measure, with units).
    pub y_label: String,
    /// The configurations.
    pub points: Vec<TradeoffPoint>,
}

/// Draws marker `shape` (0 circle, 1 triangle, 2 square, 3 cross, then repeating) at `c`.
fn marker<DB: DrawingBackend, X: Ranged<ValueType = f64>, Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<DB, Cartesian2d<X, Y>>,
    c: (f64, f64),
    shape: usize,
    style: ShapeStyle,
) -> Result<(), String> {
    let r = 6;
    match shape % 4 {
        0 => chart
            .draw_series(std::iter::once(Circle::new(c, r, style.filled())))
            .map(|_| ()),
        1 => chart
            .draw_series(std::iter::once(TriangleMarker::new(
                c,
                r + 1,
                style.filled(),
            )))
            .map(|_| ()),
        2 => chart
            .draw_series(std::iter::once(
                EmptyElement::at(c) + Rectangle::new([(-r, -r), (r, r)], style.filled()),
            ))
            .map(|_| ()),
        _ => chart
            .draw_series(std::iter::once(Cross::new(c, r, style.stroke_width(3))))
            .map(|_| ()),
    }
    .map_err(draw_err)
}

/// A legend swatch in pixel coordinates: marker `shape` as in [`marker`], 4 = filled square.
fn legend_shape<DB: DrawingBackend>(
    shape: usize,
    c: (i32, i32),
    style: ShapeStyle,
) -> DynElement<'static, DB, (i32, i32)> {
    let r = 5;
    match shape {
        0 => Circle::new(c, r, style.filled()).into_dyn(),
        1 => TriangleMarker::new(c, r + 1, style.filled()).into_dyn(),
        2 => Rectangle::new([(c.0 - r, c.1 - r), (c.0 + r, c.1 + r)], style.filled()).into_dyn(),
        3 => Cross::new(c, r, style.stroke_width(3)).into_dyn(),
        _ => Rectangle::new([(c.0 - 7, c.1 - 5), (c.0 + 7, c.1 + 5)], style.filled()).into_dyn(),
    }
}

/// A chart context with f64 axes.
type XyChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A captioned chart over `ranges` with its mesh drawn and the axes labelled `descs`. With
/// `log` the coordinates are log10 values: the ticks show the values themselves and the
/// labels get "(log)".
fn xy_chart<'a, DB: DrawingBackend>(
    plot: &'a DrawingArea<DB, Shift>,
    title: &str,
    ranges: ((f64, f64), (f64, f64)),
    descs: (&str, &str),
    log: bool,
) -> Result<XyChart<'a, DB>, String> {
    let ((x0, x1), (y0, y1)) = ranges;
    let mut chart = ChartBuilder::on(plot)
        .caption(title, ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_err)?;
    let suffix = if log { " (log)" } else { "" };
    let (xd, yd) = (
        format!("{}{suffix}", descs.0),
        format!("{}{suffix}", descs.1),
    );
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(xd).y_desc(yd).label_style(("sans-serif", 14));
    if log {
        mesh.x_labels(10)
            .y_labels(10)
            .x_label_formatter(&pow_label)
            .y_label_formatter(&pow_label);
    }
    mesh.draw().map_err(draw_err)?;
    Ok(chart)
}

/// Width of the legend column right of every plot (pixels).
pub const LEGEND_WIDTH: u32 = 290;

/// What a legend entry shows.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Swatch {
    /// A line, solid or dashed.
    Line {
        colour: RGBColor,
        dashed: bool,
        width: u32,
    },
    /// The wide grey band of a Pareto front.
    Front,
    /// A marker shape of [`legend_shape`].
    Shape(usize, RGBColor),
}

/// Splits off the legend column at the right.
fn split_legend<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
    let w = root.dim_in_pixel().0;
    root.split_horizontally(w.saturating_sub(LEGEND_WIDTH))
}

/// Draws the entries top-down in the legend column (smaller text when there are many).
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Swatch)],
) -> Result<(), String> {
    let h = area.dim_in_pixel().1 as i32;
    let step = ((h - 60) / entries.len().max(1) as i32).clamp(12, 22);
    let size = (step - 6).clamp(10, 15);
    for (k, (label, sw)) in entries.iter().enumerate() {
        let y = 56 + k as i32 * step;
        let x = 8;
        match *sw {
            Swatch::Line {
                colour,
                dashed,
                width,
            } => {
                let st = colour.stroke_width(width);
                if dashed {
                    for s in [0, 10, 20] {
                        area.draw(&PathElement::new(vec![(x + s, y), (x + s + 6, y)], st))
                            .map_err(draw_err)?;
                    }
                } else {
                    area.draw(&PathElement::new(vec![(x, y), (x + 26, y)], st))
                        .map_err(draw_err)?;
                }
            }
            Swatch::Front => {
                let st = RGBColor(30, 30, 30).mix(0.35).stroke_width(8);
                area.draw(&PathElement::new(vec![(x, y), (x + 26, y)], st))
                    .map_err(draw_err)?;
            }
            Swatch::Shape(shape, colour) => {
                area.draw(&legend_shape(shape, (x + 13, y), colour.into()))
                    .map_err(draw_err)?;
            }
        }
        area.draw(&Text::new(
            label.clone(),
            (x + 34, y - size / 2 - 1),
            ("sans-serif", size).into_font(),
        ))
        .map_err(draw_err)?;
    }
    Ok(())
}

/// Distinct values in first-seen order.
fn distinct<'a>(it: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for s in it {
        if !v.iter().any(|x| x == s) {
            v.push(s.to_string());
        }
    }
    v
}

impl Chart for TradeoffChart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let xy: Vec<(f64, f64)> = self.points.iter().map(|p| (p.ms, p.error)).collect();
        let ok: Vec<bool> = xy.iter().map(|p| drawable(p, true, true)).collect();
        let skipped = ok.iter().filter(|&&o| !o).count();
        let (Some(xr), Some(yr)) = (
            log_range(xy.iter().zip(&ok).filter(|(_, &o)| o).map(|(p, _)| p.0)),
            log_range(xy.iter().zip(&ok).filter(|(_, &o)| o).map(|(p, _)| p.1)),
        ) else {
            return no_data(root, &self.title);
        };
        let methods = distinct(self.points.iter().map(|p| p.method.as_str()));
        let solvers = distinct(self.points.iter().map(|p| p.solver.as_str()));
        let (plot, side) = split_legend(root);
        let mut chart = xy_chart(
            &plot,
            &caption(&self.title, skipped),
            (xr, yr),
            ("ms per frame", &self.y_label),
            true,
        )?;
        // Pareto front underneath everything
        let drawn: Vec<(f64, f64)> = xy
            .iter()
            .zip(&ok)
            .map(|(p, &o)| if o { *p } else { (f64::NAN, f64::NAN) })
            .collect();
        let front = pareto_front(&drawn);
        let front_pts: Vec<(f64, f64)> = front.iter().map(|&i| lg(drawn[i])).collect();
        let front_style = RGBColor(30, 30, 30).mix(0.35).stroke_width(8);
        chart
            .draw_series(LineSeries::new(front_pts.clone(), front_style))
            .map_err(draw_err)?;
        chart
            .draw_series(
                front_pts
                    .iter()
                    .map(|&c| Circle::new(c, 11, RGBColor(30, 30, 30).stroke_width(2))),
            )
            .map_err(draw_err)?;
        // one line per method and solver through its grid sizes
        for m in &methods {
            for (si, s) in solvers.iter().enumerate() {
                let mut pts: Vec<(usize, (f64, f64))> = self
                    .points
                    .iter()
                    .zip(&ok)
                    .filter(|(p, &o)| o && &p.method == m && &p.solver == s)
                    .map(|(p, _)| (p.grid, lg((p.ms, p.error))))
                    .collect();
                pts.sort_by_key(|p| p.0);
                let style = colour(si).mix(0.6).stroke_width(1);
                chart
                    .draw_series(LineSeries::new(pts.iter().map(|p| p.1), style))
                    .map_err(draw_err)?;
            }
        }
        for (p, _) in self.points.iter().zip(&ok).filter(|(_, &o)| o) {
            let mi = methods.iter().position(|m| m == &p.method).unwrap_or(0);
            let si = solvers.iter().position(|s| s == &p.solver).unwrap_or(0);
            marker(&mut chart, lg((p.ms, p.error)), mi, colour(si).into())?;
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at(lg((p.ms, p.error)))
                        + Text::new(format!("{}²", p.grid), (8, -16), ("sans-serif", 12)),
                ))
                .map_err(draw_err)?;
        }
        // legend: the front, shapes (methods, in grey) and colours (solvers)
        let mut entries = vec![(
            "Pareto front (fastest for its error)".to_string(),
            Swatch::Front,
        )];
        for (mi, m) in methods.iter().enumerate() {
            entries.push((
                format!("method {m}"),
                Swatch::Shape(mi % 4, RGBColor(70, 70, 70)),
            ));
        }
        for (si, s) in solvers.iter().enumerate() {
            entries.push((format!("solver {s}"), Swatch::Shape(4, colour(si))));
        }
        draw_legend(&side, &entries)?;
        Ok(())
    }
}

/// Stacked bars: one bar per configuration, one segment per part (e.g. ms per stage).
#[derive(Clone, Debug, PartialEq)]
pub struct StackedBars {
    /// Caption.
    pub title: String,
    /// y axis label (with units).
    pub y_label: String,
    /// Segment names, bottom first (legend).
    pub segments: Vec<String>,
    /// `(bar name, one value per segment)`; non-finite or negative values count as 0.
    pub bars: Vec<(String, Vec<f64>)>,
}

impl Chart for StackedBars {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let clean = |v: f64| if v.is_finite() && v > 0.0 { v } else { 0.0 };
        let skipped = self
            .bars
            .iter()
            .flat_map(|b| b.1.iter())
            .filter(|v| !v.is_finite())
            .count();
        let top = self
            .bars
            .iter()
            .map(|b| b.1.iter().map(|&v| clean(v)).sum::<f64>())
            .fold(0.0f64, f64::max);
        if self.bars.is_empty() || top <= 0.0 {
            return no_data(root, &self.title);
        }
        let n = self.bars.len();
        let names: Vec<String> = self.bars.iter().map(|b| b.0.clone()).collect();
        let (plot, side) = split_legend(root);
        let mut chart = ChartBuilder::on(&plot)
            .caption(caption(&self.title, skipped), ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(80)
            .build_cartesian_2d((0..n.max(2) - 1).into_segmented(), 0.0..top * 1.08)
            .map_err(draw_err)?;
        let fmt = |v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
                names.get(*i).cloned().unwrap_or_default()
            }
            SegmentValue::Last => String::new(),
        };
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&fmt)
            .y_desc(self.y_label.as_str())
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(draw_err)?;
        for k in 0..self.segments.len() {
            let style = colour(k).filled();
            chart
                .draw_series(self.bars.iter().enumerate().map(|(i, b)| {
                    let base: f64 = b.1.iter().take(k).map(|&v| clean(v)).sum();
                    let v = b.1.get(k).map(|&v| clean(v)).unwrap_or(0.0);
                    let mut r = Rectangle::new(
                        [
                            (SegmentValue::Exact(i), base),
                            (SegmentValue::Exact(i + 1), base + v),
                        ],
                        style,
                    );
                    r.set_margin(0, 0, 12, 12);
                    r
                }))
                .map_err(draw_err)?;
        }
        let entries: Vec<(String, Swatch)> = self
            .segments
            .iter()
            .enumerate()
            .map(|(k, seg)| (seg.clone(), Swatch::Shape(4, colour(k))))
            .collect();
        draw_legend(&side, &entries)?;
        Ok(())
    }
}

/// Cost against problem size, log-log, with a fitted power law per group.
#[derive(Clone, Debug, PartialEq)]
pub struct ScalingChart {
    /// Caption.
    pub title: String,
    /// x axis label (with units).
    pub x_label: String,
    /// y axis label (with units).
    pub y_label: String,
    /// `(group name, (x, y) points)`; each group gets a colour, markers and its fitted line.
    pub groups: Vec<(String, Vec<(f64, f64)>)>,
}

impl Chart for ScalingChart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let all = || self.groups.iter().flat_map(|g| g.1.iter());
        let skipped = all().filter(|p| !drawable(p, true, true)).count();
        let (Some(xr), Some(yr)) = (
            log_range(all().filter(|p| drawable(p, true, true)).map(|p| p.0)),
            log_range(all().filter(|p| drawable(p, true, true)).map(|p| p.1)),
        ) else {
            return no_data(root, &self.title);
        };
        let (plot, side) = split_legend(root);
        let mut chart = xy_chart(
            &plot,
            &caption(&self.title, skipped),
            (xr, yr),
            (&self.x_label, &self.y_label),
            true,
        )?;
        let mut entries = Vec::new();
        for (gi, (name, pts)) in self.groups.iter().enumerate() {
            let c = colour(gi);
            let pts: Vec<(f64, f64)> = pts
                .iter()
                .copied()
                .filter(|p| drawable(p, true, true))
                .collect();
            let label = match fit_loglog_slope(&pts) {
                Some((slope, icpt)) => {
                    let (x0, x1) = pts
                        .iter()
                        .fold((f64::INFINITY, 0.0f64), |a, p| (a.0.min(p.0), a.1.max(p.0)));
                    let f = |x: f64| icpt + slope * x.log10();
                    chart
                        .draw_series(DashedLineSeries::new(
                            vec![(x0.log10(), f(x0)), (x1.log10(), f(x1))],
                            6,
                            4,
                            c.stroke_width(1),
                        ))
                        .map_err(draw_err)?;
                    format!("{name}: slope {slope:.2}")
                }
                None => format!("{name}: slope n/a (one size)"),
            };
            let style = c.filled();
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(lg(p), 5, style)))
                .map_err(draw_err)?;
            entries.push((label, Swatch::Shape(0, c)));
        }
        draw_legend(&side, &entries)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_front_keeps_only_non_dominated_points() {
        // (ms, error): b dominates d; a, b, c trade off; e is NaN
        let pts = [
            (1.0, 10.0),
            (2.0, 5.0),
            (8.0, 1.0),
            (3.0, 6.0),
            (f64::NAN, 0.1),
            (2.0, 5.0), // a tie with b: neither dominates the other
        ];
        assert_eq!(pareto_front(&pts), vec![0, 1, 5, 2]);
        assert!(pareto_front(&[]).is_empty());
    }

    #[test]
    fn loglog_slope_of_a_power_law() {
        let pts: Vec<(f64, f64)> = [1.0, 10.0, 100.0, 1000.0]
            .iter()
            .map(|&x: &f64| (x, 3.0 * x.powf(1.5)))
            .collect();
        let (s, c) = fit_loglog_slope(&pts).unwrap();
        assert!((s - 1.5).abs() < 1e-12, "{s}");
        assert!((c - 3f64.log10()).abs() < 1e-12);
        assert!(fit_loglog_slope(&[(2.0, 1.0), (2.0, 3.0)]).is_none());
        assert!(fit_loglog_slope(&[(1.0, 1.0)]).is_none());
    }

    struct DirPath(PathBuf);
    impl DirPath {
        fn path(&self) -> &Path {
            &self.0
        }
    }

    fn written(paths: &[PathBuf]) {
        assert_eq!(paths.len(), 2);
        for p in paths {
            let n = std::fs::metadata(p).unwrap().len();
            assert!(n > 300, "{} is only {n} bytes", p.display());
        }
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        assert!(svg.starts_with("<svg"), "not an SVG");
    }

    /// A chart titled `title` with one solid line of `points` in the first colour.
    fn one_line_chart(title: &str, points: Vec<(f64, f64)>) -> LineChart {
        LineChart {
            title: title.into(),
            x_label: "x".into(),
            y_label: "y".into(),
            lines: vec![Line {
                label: title.into(),
                points,
                colour: 0,
                dashed: false,
            }],
        }
    }

    /// A run of thousands of noisy frames is drawn inside its plot: no stroke of its
    /// colour above the highest value's row or below the lowest one's (a wide stroke
    /// through such a series shot spikes to the image's edges).
    #[test]
    fn a_dense_noisy_line_stays_inside_its_data_range() {
        assert_eq!(line_width(&[(0.0, 1.0), (10.0, 2.0)], 10.0), 2);
        assert_eq!(line_width(&[(0.0, 1.0), (1.0, 2.0), (2.0, 0.0)], 1.5), 1);
        let dir = tempfile::tempdir().unwrap();
        // a zigzag between −1 and +1 with a little noise, 9 000 points
        let zig = |k: usize| {
            let sign = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
            sign * (0.8 + 0.2 * ((k * 7919) % 13) as f64 / 12.0)
        };
        let chart = one_line_chart("dense", (0..9000).map(|k| (k as f64, zig(k))).collect());
        let p = write_chart(&chart, &dir.path().join("dense")).unwrap();
        let img = image::open(&p[0]).unwrap().to_rgb8();
        let c = colour(0).rgb();
        let rows: Vec<u32> = (0..img.height())
            .filter(|&y| {
                (0..img.width() - LEGEND_WIDTH).any(|x| {
                    let q = img.get_pixel(x, y).0;
                    (q[0], q[1], q[2]) == c
                })
            })
            .collect();
        let (top, bottom) = (rows[0], *rows.last().unwrap());
        // ±1 padded by 5 %: the line spans 1/1.1 of the plot, which lies between the
        // caption (40 px) and the x labels (44 px)
        let span = (bottom - top) as f64;
        let plot = (CHART_SIZE.1 - 84) as f64;
        assert!(
            span < 0.95 * plot && top > 40 && bottom < CHART_SIZE.1 - 44,
            "line rows {top}..{bottom} (plot about {plot} px high)"
        );
    }

    /// A PNG that cannot be written (a folder stands where it should go) is named in the
    /// error, and the SVG beside it is still written.
    #[test]
    fn a_blocked_png_still_gets_its_svg() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("blocked");
        std::fs::create_dir(stem.with_extension("png")).unwrap();
        let chart = one_line_chart("blocked", vec![(0.0, 1.0), (1.0, 2.0)]);
        let err = write_chart(&chart, &stem).unwrap_err().to_string();
        assert!(err.contains("blocked.png"), "{err}");
        let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
        assert!(svg.starts_with("<svg"), "not an SVG");
    }

    #[test]
    fn every_chart_kind_writes_png_and_svg_with_text() {
        let dir = tempfile::tempdir().unwrap();
        // WAVETANK_KEEP_CHARTS=DIR keeps the test charts for a look
        let keep = std::env::var_os("WAVETANK_KEEP_CHARTS").map(PathBuf::from);
        let dir_path = keep.unwrap_or_else(|| dir.path().to_path_buf());
        std::fs::create_dir_all(&dir_path).unwrap();
        let dir = DirPath(dir_path);
        let lines = LineChart {
            title: "volume".into(),
            x_label: "time (s)".into(),
            y_label: "volume change (%)".into(),
            lines: vec![
                Line {
                    label: "flip".into(),
                    points: (0..50)
                        .map(|k| (k as f64 * 0.1, (k as f64).sin()))
                        .collect(),
                    colour: 0,
                    dashed: false,
                },
                Line {
                    label: "seed".into(),
                    points: vec![(0.0, 0.0), (5.0, f64::NAN), (4.0, 1.0)],
                    colour: 1,
                    dashed: true,
                },
            ],
        };
        let p = write_chart(&lines, &dir.path().join("lines")).unwrap();
        written(&p);
        let svg = std::fs::read_to_string(&p[1]).unwrap();
        assert!(svg.contains("volume change (%)"), "axis label missing");
        assert!(svg.contains("1 values not drawable"), "skip count missing");
        // the PNG has dark text pixels in the caption band
        let img = image::open(&p[0]).unwrap().to_rgb8();
        let dark = (0..img.width())
            .flat_map(|x| (0..40).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count();
        assert!(dark > 20, "caption text not drawn ({dark} dark pixels)");

        let pts = (0..8)
            .map(|k| TradeoffPoint {
                method: ["pic", "flip"][k % 2].into(),
                solver: "miccg".into(),
                grid: 16 << (k / 2),
                ms: 1.0 + k as f64,
                error: 10.0 / (1.0 + k as f64),
            })
            .collect();
        written(
            &write_chart(
                &TradeoffChart {
                    title: "t".into(),
                    y_label: "error".into(),
                    points: pts,
                },
                &dir.path().join("trade"),
            )
            .unwrap(),
        );
        written(
            &write_chart(
                &StackedBars {
                    title: "stages".into(),
                    y_label: "ms".into(),
                    segments: vec!["a".into(), "b".into()],
                    bars: vec![
                        ("x".into(), vec![1.0, 2.0]),
                        ("y".into(), vec![f64::NAN, 1.0]),
                    ],
                },
                &dir.path().join("bars"),
            )
            .unwrap(),
        );
        written(
            &write_chart(
                &ScalingChart {
                    title: "scaling".into(),
                    x_label: "cells".into(),
                    y_label: "ms".into(),
                    groups: vec![("cpu".into(), vec![(100.0, 1.0), (400.0, 4.0)])],
                },
                &dir.path().join("scaling"),
            )
            .unwrap(),
        );
        // nothing drawable: still two files
        written(
            &write_chart(
                &ScalingChart {
                    title: "empty".into(),
                    x_label: "cells".into(),
                    y_label: "ms".into(),
                    groups: vec![],
                },
                &dir.path().join("empty"),
            )
            .unwrap(),
        );
    }
}
