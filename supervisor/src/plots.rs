//! The run's figures: the paper's Figures 2-5 (position, attitude, velocity and
//! angular velocity), drawn from a run record.
//!
//! Each figure has three stacked subplots, one per axis, showing the truth (solid
//! blue), the observer's estimate (dashed red) and the reference (dotted black).
//! Yaw `psi` has truth only: the estimate and the reference come out of the
//! flatness map, which assumes zero yaw. Angles are drawn in degrees and angular
//! rates in deg/s; the axis labels say so.
//!
//! Every figure is written twice, as `<name>.png` (1200x900 px) and `<name>.svg`.
//!
//! # Latency figures
//!
//! [`write_latency_figures`] draws two more figures:
//!
//! - `latency_percentiles`: the latency histograms as HdrHistogram's plotter shows
//!   percentile distributions. The x axis is the "nines" axis,
//!   `log10(1 / (1 - percentile))`, ticked "0%", "90%", "99%", "99.9%", ... up to the
//!   tick the data needs. The y axis is linear, in us. Each curve follows the
//!   histogram's quantile steps (5 per half distance to 100 %, as HdrHistogram
//!   prints them) and ends with its maximum, the 100 % point, placed at
//!   `log10(count)` (or just right of the last step). The legend gives p50, p99,
//!   p99.9, the maximum and the count of each histogram. Empty histograms are left out.
//! - `latency_timeline`: at the top, the end-to-end latency of every judged cycle
//!   against time, decimated like the flight figures, with the deadline dashed (the
//!   y axis turns logarithmic when the data and the deadline span more than two
//!   decades); below it, one row of ticks per miss class (one tick per pixel column
//!   with misses) and, on the right-hand axis, the cumulative count of misses.
//!
//! With nothing to draw, they still come out, with a "no samples" note.
//!
//! # Decimation
//!
//! Long runs (100k rows and more) are decimated to at most
//! [`MAX_POINTS_PER_SERIES`] points per series so that the SVGs stay small. The
//! samples are cut into `MAX_POINTS_PER_SERIES / 2` consecutive buckets and each
//! bucket keeps its minimum and its maximum, in time order. Unlike a plain stride
//! this keeps every extremum, in particular the short peaking transient of a
//! high-gain observer, and the y-ranges computed from the decimated series equal
//! those of the full series. Records short enough are drawn in full.
//!
//! When drawing, each series is further simplified in pixel space
//! (Ramer-Douglas-Peucker, 0.4 px tolerance), which is visually lossless: it
//! removes the sub-pixel steps that make plotters' thick lines spiky in the PNGs
//! and shrinks the SVGs (about 60-80 kB each for a smooth 10,000-row run).
//! A series whose drawn path is longer than about eight plot widths, i.e. a noisy
//! one, is drawn solid in its colour even if dashed (dashes along noise are
//! illegible and each dash is a separate SVG element), and beneath the others.
//!
//! # Non-finite values
//!
//! Samples whose time or value is NaN or infinite are dropped: they take no part in
//! the axis ranges and the line is broken there instead of bridging the gap.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::record::TrajectoryRow;

/// At most this many points (plus two per gap of non-finite samples) are drawn per series.
pub const MAX_POINTS_PER_SERIES: usize = 4000;

/// Size of every figure, px.
const FIGURE_SIZE: (u32, u32) = (1200, 900);

/// The font family the embedded font is registered under. Registering it as the
/// generic `sans-serif` family also makes the SVGs name a family every viewer has.
const FONT_FAMILY: &str = "sans-serif";

/// DejaVu Sans 2.37, embedded so that no system font lookup is needed; see
/// `supervisor/assets/DejaVuSans-LICENSE.txt`.
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

const DEG_PER_RAD: f64 = 180.0 / std::f64::consts::PI;

/// Why the figures could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The record has no rows, so there is nothing to draw.
    #[error("cannot draw the figures into {dir}: the run record has no rows")]
    EmptyRecord {
        /// The folder the figures were to go to.
        dir: PathBuf,
    },
    /// The output folder could not be created.
    #[error("cannot create the figure folder {dir}: {source}")]
    CreateDir {
        /// The folder that could not be created.
        dir: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The embedded font could not be registered with the plotting library.
    #[error("cannot draw {path}: the embedded font could not be loaded ({message})")]
    Font {
        /// The figure that needed the font.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The plotting library failed to draw or to write a figure.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The figure file that failed.
        path: PathBuf,
        /// The plotting library's error.
        message: String,
    },
}

/// Writes position, attitude, velocity and angular_velocity figures, each as PNG and SVG, into `dir`.
/// Returns the paths written. `title` goes into each figure's title (e.g. "preset paper, 1000 Hz").
///
/// `dir` is created if it does not exist. The files are `position.png`,
/// `position.svg`, `attitude.png`, `attitude.svg`, `velocity.png`, `velocity.svg`,
/// `angular_velocity.png` and `angular_velocity.svg`, returned in that order.
///
/// # Errors
///
/// [`PlotError::EmptyRecord`] if `rows` is empty, [`PlotError::CreateDir`] if `dir`
/// cannot be created, and [`PlotError::Font`] or [`PlotError::Draw`] naming the
/// file that could not be drawn or written.
pub fn write_flight_figures(
    dir: &Path,
    rows: &[TrajectoryRow],
    title: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    if rows.is_empty() {
        return Err(PlotError::EmptyRecord {
            dir: dir.to_path_buf(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|source| PlotError::CreateDir {
        dir: dir.to_path_buf(),
        source,
    })?;

    let mut written = Vec::with_capacity(8);
    for spec in figure_specs() {
        let figure = FigureData::new(&spec, rows, title);
        write_figure(dir, spec.name, &figure, &mut written)?;
    }
    Ok(written)
}

/// A figure that can be drawn into any plotters backend.
trait Figure {
    /// Draws the figure into `root` and writes it out; errors are the library's message.
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
        output: Output,
    ) -> Result<(), String>;
}

impl Figure for FigureData {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
        output: Output,
    ) -> Result<(), String> {
        draw_figure(root, self, output)
    }
}

/// Writes `figure` as `<stem>.png` and `<stem>.svg` into `dir` (which exists) and
/// appends the two paths to `written`.
fn write_figure(
    dir: &Path,
    stem: &str,
    figure: &impl Figure,
    written: &mut Vec<PathBuf>,
) -> Result<(), PlotError> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    for (path, output) in [(png, Output::Png), (svg, Output::Svg)] {
        ensure_font().map_err(|message| PlotError::Font {
            path: path.clone(),
            message,
        })?;
        let result = match output {
            Output::Png => figure.draw(
                BitMapBackend::new(&path, FIGURE_SIZE).into_drawing_area(),
                output,
            ),
            Output::Svg => figure.draw(
                SVGBackend::new(&path, FIGURE_SIZE).into_drawing_area(),
                output,
            ),
        };
        result.map_err(|message| PlotError::Draw {
            path: path.clone(),
            message,
        })?;
        written.push(path);
    }
    Ok(())
}

/// Registers the embedded font once per process; later calls (from any thread)
/// return the first call's outcome.
fn ensure_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES)
                .map_err(|_| "DejaVuSans.ttf is not a valid OpenType font".to_string())
        })
        .clone()
}

fn font(size: u32) -> TextStyle<'static> {
    TextStyle::from((FONT_FAMILY, size).into_font()).color(&BLACK)
}

/// Reads one value out of a row.
type Getter = fn(&TrajectoryRow) -> f64;

/// What one subplot shows.
struct AxisSpec {
    /// Y-axis label, with units.
    label: &'static str,
    /// Factor from the record's unit to the drawn unit.
    scale: f64,
    /// Half the smallest y-span, in the drawn unit (for constant series).
    min_half_span: f64,
    truth: Getter,
    estimate: Option<Getter>,
    reference: Option<Getter>,
}

/// What one figure shows.
struct FigureSpec {
    /// File stem.
    name: &'static str,
    /// Start of the figure's title.
    heading: &'static str,
    axes: [AxisSpec; 3],
}

fn figure_specs() -> [FigureSpec; 4] {
    const M: f64 = 0.01;
    const DEG: f64 = 0.05;
    [
        FigureSpec {
            name: "position",
            heading: "Position",
            axes: [
                AxisSpec {
                    label: "x [m]",
                    scale: 1.0,
                    min_half_span: M,
                    truth: |r| r.position[0],
                    estimate: Some(|r| r.position_hat[0]),
                    reference: Some(|r| r.position_ref[0]),
                },
                AxisSpec {
                    label: "y [m]",
                    scale: 1.0,
                    min_half_span: M,
                    truth: |r| r.position[1],
                    estimate: Some(|r| r.position_hat[1]),
                    reference: Some(|r| r.position_ref[1]),
                },
                AxisSpec {
                    label: "z [m]",
                    scale: 1.0,
                    min_half_span: M,
                    truth: |r| r.position[2],
                    estimate: Some(|r| r.position_hat[2]),
                    reference: Some(|r| r.position_ref[2]),
                },
            ],
        },
        FigureSpec {
            name: "attitude",
            heading: "Attitude",
            axes: [
                AxisSpec {
                    label: "θ (pitch) [deg]",
                    scale: DEG_PER_RAD,
                    min_half_span: DEG,
                    truth: |r| r.attitude[0],
                    estimate: Some(|r| r.attitude_hat[0]),
                    reference: Some(|r| r.attitude_ref[0]),
                },
                AxisSpec {
                    label: "φ (roll) [deg]",
                    scale: DEG_PER_RAD,
                    min_half_span: DEG,
                    truth: |r| r.attitude[1],
                    estimate: Some(|r| r.attitude_hat[1]),
                    reference: Some(|r| r.attitude_ref[1]),
                },
                AxisSpec {
                    label: "ψ (yaw) [deg]",
                    scale: DEG_PER_RAD,
                    min_half_span: DEG,
                    truth: |r| r.attitude[2],
                    estimate: None,
                    reference: None,
                },
            ],
        },
        FigureSpec {
            name: "velocity",
            heading: "Velocity",
            axes: [
                AxisSpec {
                    label: "vx [m/s]",
                    scale: 1.0,
                    min_half_span: M,
                    truth: |r| r.velocity[0],
                    estimate: Some(|r| r.velocity_hat[0]),
                    reference: Some(|r| r.velocity_ref[0]),
                },
                AxisSpec {
                    label: "vy [m/s]",
                    scale: 1.0,
                    min_half_span: M,
                    truth: |r| r.velocity[1],
                    estimate: Some(|r| r.velocity_hat[1]),
                    reference: Some(|r| r.velocity_ref[1]),
                },
                AxisSpec {
                    label: "vz [m/s]",
                    scale: 1.0,
                    min_half_span: M,
                    truth: |r| r.velocity[2],
                    estimate: Some(|r| r.velocity_hat[2]),
                    reference: Some(|r| r.velocity_ref[2]),
                },
            ],
        },
        FigureSpec {
            name: "angular_velocity",
            heading: "Angular velocity",
            axes: [
                AxisSpec {
                    label: "dθ/dt [deg/s]",
                    scale: DEG_PER_RAD,
                    min_half_span: DEG,
                    truth: |r| r.attitude_rate[0],
                    estimate: Some(|r| r.attitude_rate_hat[0]),
                    reference: Some(|r| r.attitude_rate_ref[0]),
                },
                AxisSpec {
                    label: "dφ/dt [deg/s]",
                    scale: DEG_PER_RAD,
                    min_half_span: DEG,
                    truth: |r| r.attitude_rate[1],
                    estimate: Some(|r| r.attitude_rate_hat[1]),
                    reference: Some(|r| r.attitude_rate_ref[1]),
                },
                AxisSpec {
                    label: "dψ/dt [deg/s]",
                    scale: DEG_PER_RAD,
                    min_half_span: DEG,
                    truth: |r| r.attitude_rate[2],
                    estimate: None,
                    reference: None,
                },
            ],
        },
    ]
}

/// A decimated series: runs of finite points, broken where samples were non-finite.
type Segments = Vec<Vec<(f64, f64)>>;

/// One subplot, ready to draw.
struct AxisData {
    label: &'static str,
    y_range: (f64, f64),
    truth: Segments,
    estimate: Option<Segments>,
    reference: Option<Segments>,
}

/// One figure, ready to draw into any backend.
struct FigureData {
    title: String,
    x_range: (f64, f64),
    axes: Vec<AxisData>,
}

impl FigureData {
    fn new(spec: &FigureSpec, rows: &[TrajectoryRow], title: &str) -> Self {
        let series = |get: Getter, scale: f64| {
            let raw: Vec<(f64, f64)> = rows.iter().map(|r| (r.t, get(r) * scale)).collect();
            decimate_min_max(&raw, MAX_POINTS_PER_SERIES)
        };
        let axes = spec
            .axes
            .iter()
            .map(|axis| {
                let truth = series(axis.truth, axis.scale);
                let estimate = axis.estimate.map(|g| series(g, axis.scale));
                let reference = axis.reference.map(|g| series(g, axis.scale));
                let values = std::iter::once(&truth)
                    .chain(estimate.as_ref())
                    .chain(reference.as_ref())
                    .flatten()
                    .flatten()
                    .map(|&(_, y)| y);
                AxisData {
                    label: axis.label,
                    y_range: value_range(values, axis.min_half_span),
                    truth,
                    estimate,
                    reference,
                }
            })
            .collect();
        Self {
            title: full_title(spec.heading, title),
            x_range: time_range(rows.iter().map(|r| r.t)),
            axes,
        }
    }
}

/// A figure's title: `heading`, and the caller's `title` after a dash if there is one.
fn full_title(heading: &str, title: &str) -> String {
    if title.trim().is_empty() {
        heading.to_string()
    } else {
        format!("{heading} — {}", title.trim())
    }
}

/// Decimates `points` to at most `max_points` points (plus two per gap) by keeping
/// the minimum and the maximum of each of `max_points / 2` consecutive buckets, in
/// their original order. Points with a non-finite coordinate are dropped and break
/// the series into segments. Series of at most `max_points` samples are kept whole.
fn decimate_min_max(points: &[(f64, f64)], max_points: usize) -> Segments {
    let buckets = (max_points / 2).max(1);
    let bucket_len = if points.len() <= max_points {
        1
    } else {
        points.len().div_ceil(buckets)
    };

    // Pushes the bucket's extrema (indices into `chunk`) in time order.
    fn flush(chunk: &[(f64, f64)], extrema: Option<(usize, usize)>, out: &mut Vec<(f64, f64)>) {
        if let Some((lo, hi)) = extrema {
            let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
            out.push(chunk[first]);
            if second != first {
                out.push(chunk[second]);
            }
        }
    }

    let mut segments = Vec::new();
    let mut current = Vec::new();
    for chunk in points.chunks(bucket_len) {
        let mut extrema: Option<(usize, usize)> = None;
        for (i, &(t, y)) in chunk.iter().enumerate() {
            if t.is_finite() && y.is_finite() {
                extrema = Some(match extrema {
                    None => (i, i),
                    Some((lo, hi)) => (
                        if y < chunk[lo].1 { i } else { lo },
                        if y > chunk[hi].1 { i } else { hi },
                    ),
                });
            } else {
                flush(chunk, extrema.take(), &mut current);
                if !current.is_empty() {
                    segments.push(std::mem::take(&mut current));
                }
            }
        }
        flush(chunk, extrema, &mut current);
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments
}

/// The finite minimum and maximum of `values`, or `None` if there is no finite value.
fn finite_extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// The y-range of a subplot: the finite extent padded by 8 %, at least
/// `2 * min_half_span` wide, and `[-1, 1]` if there is no finite value at all.
fn value_range(values: impl Iterator<Item = f64>, min_half_span: f64) -> (f64, f64) {
    let Some((lo, hi)) = finite_extent(values) else {
        return (-1.0, 1.0);
    };
    // Halves first, so that neither the centre nor the span overflows.
    let mid = lo / 2.0 + hi / 2.0;
    let half = ((hi / 2.0 - lo / 2.0) * 1.08)
        .max(min_half_span)
        .max(mid.abs() * 1e-9);
    usable_range(mid - half, mid + half, lo, hi)
}

/// `(a, b)` if it is a finite, nonempty range; otherwise (only for values near
/// `f64::MAX`) a finite range built from the clamped data extent `lo..hi`.
fn usable_range(a: f64, b: f64, lo: f64, hi: f64) -> (f64, f64) {
    if a.is_finite() && b.is_finite() && a < b {
        return (a, b);
    }
    let clamp = |v: f64| v.clamp(-f64::MAX / 4.0, f64::MAX / 4.0);
    let (lo, hi) = (clamp(lo), clamp(hi));
    if lo < hi {
        (lo, hi)
    } else {
        (lo - lo.abs() / 2.0 - 1.0, hi + hi.abs() / 2.0 + 1.0)
    }
}

/// The time axis: the finite extent of `t`, widened to 1 s around a lone time.
fn time_range(times: impl Iterator<Item = f64>) -> (f64, f64) {
    let Some((lo, hi)) = finite_extent(times) else {
        return (0.0, 1.0);
    };
    let mid = lo / 2.0 + hi / 2.0;
    if hi / 2.0 - lo / 2.0 > 1e-9 * mid.abs().max(1.0) {
        usable_range(lo, hi, lo, hi)
    } else {
        let half = 0.5 * mid.abs().max(1.0);
        usable_range(mid - half, mid + half, lo, hi)
    }
}

/// A pixel position in a drawing area.
type BackendCoord = (i32, i32);

/// Width of the legend column to the right of each subplot, px.
const LEGEND_WIDTH: u32 = 165;

/// How a series is stroked.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Stroke {
    Solid,
    /// Dash length and gap, px.
    Dashed(f64, f64),
}

/// One series' look: legend label, colour, width and dash pattern.
#[derive(Clone, Copy)]
struct Look {
    label: &'static str,
    style: ShapeStyle,
    stroke: Stroke,
}

const TRUTH_LOOK: Look = Look {
    label: "true",
    style: ShapeStyle {
        color: RGBAColor(31, 119, 180, 1.0),
        filled: false,
        stroke_width: 3,
    },
    stroke: Stroke::Solid,
};
const ESTIMATE_LOOK: Look = Look {
    label: "estimate",
    style: ShapeStyle {
        color: RGBAColor(214, 39, 40, 1.0),
        filled: false,
        stroke_width: 2,
    },
    stroke: Stroke::Dashed(12.0, 7.0),
};
const REFERENCE_LOOK: Look = Look {
    label: "reference",
    style: ShapeStyle {
        color: RGBAColor(20, 20, 20, 1.0),
        filled: false,
        stroke_width: 2,
    },
    stroke: Stroke::Dashed(3.0, 5.0),
};

/// Which output a figure is drawn for.
#[derive(Clone, Copy, PartialEq)]
enum Output {
    Png,
    Svg,
}

/// The path elements that draw the runs of a polyline.
///
/// plotters turns a thick polyline into one polygon with mitred joins, which grows
/// long spikes where a dense or noisy line turns back on itself. For the bitmap each
/// segment is therefore its own two-point path (a plain rectangle); the SVG keeps
/// one `<polyline>` per run, since SVG viewers stroke those properly.
fn path_elements<C: Copy>(
    runs: &[Vec<C>],
    style: ShapeStyle,
    output: Output,
) -> Vec<PathElement<C>> {
    match output {
        Output::Svg => runs
            .iter()
            .filter(|run| run.len() > 1)
            .map(|run| PathElement::new(run.clone(), style))
            .collect(),
        Output::Png => runs
            .iter()
            .flat_map(|run| run.windows(2))
            .map(|w| PathElement::new(vec![w[0], w[1]], style))
            .collect(),
    }
}

/// Cuts a polyline into the runs `stroke` draws: the whole line if solid, else
/// dashes of the given on-screen lengths. `scale` is pixels per unit on each axis.
fn stroke_runs(points: &[(f64, f64)], stroke: Stroke, scale: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let Stroke::Dashed(dash, gap) = stroke else {
        return vec![points.to_vec()];
    };
    let usable = scale.0.is_finite() && scale.1.is_finite() && scale.0 > 0.0 && scale.1 > 0.0;
    if !usable || dash <= 0.0 || gap <= 0.0 {
        return vec![points.to_vec()];
    }
    let to_px = |p: (f64, f64)| (p.0 * scale.0, p.1 * scale.1);
    let from_px = |p: (f64, f64)| (p.0 / scale.0, p.1 / scale.1);
    let mut dashes = Vec::new();
    let mut current = Vec::new();
    let mut solid = true;
    // Length, px, still to go in the current dash or gap.
    let mut left = dash;
    let mut iter = points.iter().map(|&p| to_px(p));
    let Some(mut start) = iter.next() else {
        return dashes;
    };
    current.push(from_px(start));
    for end in iter {
        let mut seg = (end.0 - start.0).hypot(end.1 - start.1);
        if !seg.is_finite() {
            // Only for absurd values: keep the point, give up dashing this step.
            start = end;
            if solid {
                current.push(from_px(start));
            }
            continue;
        }
        while seg > 0.0 {
            let step = left.min(seg);
            let t = step / seg;
            start = (
                start.0 + (end.0 - start.0) * t,
                start.1 + (end.1 - start.1) * t,
            );
            seg -= step;
            left -= step;
            if left <= 0.0 {
                if solid {
                    current.push(from_px(start));
                    dashes.push(std::mem::take(&mut current));
                } else {
                    current.push(from_px(start));
                }
                solid = !solid;
                left = if solid { dash } else { gap };
            } else if solid {
                current.push(from_px(start));
            }
        }
    }
    if current.len() > 1 {
        dashes.push(current);
    }
    dashes
}

/// Draws `figure` into `root` and writes it out; errors are the library's message.
fn draw_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    figure: &FigureData,
    output: Output,
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let body = root
        .margin(10, 10, 10, 10)
        .titled(&figure.title, font(30))
        .map_err(err)?;
    let panels = body.split_evenly((figure.axes.len(), 1));
    let last = panels.len().saturating_sub(1);
    let (x0, x1) = figure.x_range;

    for (i, (panel, axis)) in panels.iter().zip(&figure.axes).enumerate() {
        let is_last = i == last;
        let (y0, y1) = axis.y_range;
        let width = panel.dim_in_pixel().0;
        let (plot_area, legend_area) = panel.split_horizontally(width.saturating_sub(LEGEND_WIDTH));
        let mut chart = ChartBuilder::on(&plot_area)
            .margin_top(8)
            .margin_bottom(4)
            .margin_left(6)
            .margin_right(12)
            .x_label_area_size(if is_last { 60 } else { 32 })
            .y_label_area_size(100)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;

        let mut mesh = chart.configure_mesh();
        mesh.y_desc(axis.label)
            .label_style(font(17))
            .axis_desc_style(font(20))
            .x_labels(12)
            .y_labels(6)
            .bold_line_style(RGBColor(205, 205, 205))
            .max_light_lines(1)
            .light_line_style(RGBColor(238, 238, 238))
            .axis_style(RGBColor(60, 60, 60));
        if is_last {
            mesh.x_desc("t [s]");
        }
        mesh.draw().map_err(err)?;

        // Pixels per data unit, for the simplification below.
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let scale = (f64::from(w) / (x1 - x0), f64::from(h) / (y1 - y0));

        let series = [
            (Some(&axis.truth), TRUTH_LOOK),
            (axis.estimate.as_ref(), ESTIMATE_LOOK),
            (axis.reference.as_ref(), REFERENCE_LOOK),
        ];
        let mut shown = Vec::with_capacity(3);
        let mut layers = Vec::with_capacity(3);
        for (segments, look) in series {
            let Some(segments) = segments.filter(|s| !s.is_empty()) else {
                continue;
            };
            shown.push(look);
            let simplified: Vec<Vec<(f64, f64)>> = segments
                .iter()
                .map(|segment| simplify_in_pixels(segment, scale, SIMPLIFY_TOLERANCE_PX))
                .collect();
            // A noisy series has a very long path on screen: dashes along it are not
            // legible and each one is an SVG element, so it is drawn solid, and
            // underneath the others so that it does not hide them.
            let noisy = path_length_px(&simplified, scale) > DASHED_MAX_PATH_PX;
            let stroke = if noisy { Stroke::Solid } else { look.stroke };
            let runs: Vec<Vec<(f64, f64)>> = simplified
                .iter()
                .flat_map(|points| stroke_runs(points, stroke, scale))
                .collect();
            layers.push((noisy, runs, look.style));
        }
        // Stable: noisy series first, otherwise truth, estimate, reference.
        layers.sort_by_key(|(noisy, ..)| !noisy);
        for (_, runs, style) in &layers {
            chart
                .draw_series(path_elements(runs, *style, output))
                .map_err(err)?;
        }
        let entries: Vec<LegendEntry> = shown.iter().map(LegendEntry::from).collect();
        draw_legend(&legend_area, &entries, output).map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// How a legend entry shows its series.
#[derive(Clone, Copy)]
enum Mark {
    /// A short stretch of line with the series' stroke.
    Line(Stroke),
    /// A short vertical tick, as event markers are drawn.
    Tick,
}

/// One legend entry: a sample of the series' look and its label.
struct LegendEntry {
    label: String,
    style: ShapeStyle,
    mark: Mark,
}

impl From<&Look> for LegendEntry {
    fn from(look: &Look) -> Self {
        Self {
            label: look.label.to_string(),
            style: look.style,
            mark: Mark::Line(look.stroke),
        }
    }
}

/// Vertical distance between legend entries, px.
const LEGEND_ROW_PX: i32 = 28;

/// Draws legend entries into `area`, one row each from the top (e.g. a subplot's legend column).
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    output: Output,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for (k, entry) in entries.iter().enumerate() {
        let y = 24 + LEGEND_ROW_PX * k as i32;
        let yf = f64::from(y);
        let sample = match entry.mark {
            Mark::Line(stroke) => stroke_runs(&[(6.0, yf), (46.0, yf)], stroke, (1.0, 1.0)),
            Mark::Tick => vec![vec![(26.0, yf - 10.0), (26.0, yf + 10.0)]],
        };
        let runs: Vec<Vec<BackendCoord>> = sample
            .into_iter()
            .map(|run| {
                run.into_iter()
                    .map(|(x, y)| (x.round() as i32, y.round() as i32))
                    .collect()
            })
            .collect();
        for element in path_elements(&runs, entry.style, output) {
            area.draw(&element)?;
        }
        area.draw(&Text::new(
            entry.label.as_str(),
            (54, y),
            font(18).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(())
}

/// Series whose drawn path is longer than this, px, count as noisy: drawn solid
/// (if dashed) and beneath the others.
const DASHED_MAX_PATH_PX: f64 = 8000.0;

/// The on-screen length of `segments`, px; `scale` is pixels per data unit.
fn path_length_px(segments: &[Vec<(f64, f64)>], scale: (f64, f64)) -> f64 {
    segments
        .iter()
        .flat_map(|s| s.windows(2))
        .map(|w| ((w[1].0 - w[0].0) * scale.0).hypot((w[1].1 - w[0].1) * scale.1))
        .filter(|d| d.is_finite())
        .sum()
}

/// Largest distance, px, a dropped point may lie from the simplified line.
const SIMPLIFY_TOLERANCE_PX: f64 = 0.4;

/// Ramer-Douglas-Peucker simplification in pixel space: drops the points that lie
/// within `tolerance` px of the line through the points kept around them. Sub-pixel
/// steps otherwise make plotters' thick-line polygons spiky, and the SVGs larger.
/// `scale` is pixels per data unit on each axis; extrema are kept since they stick out.
fn simplify_in_pixels(points: &[(f64, f64)], scale: (f64, f64), tolerance: f64) -> Vec<(f64, f64)> {
    let n = points.len();
    if n <= 2 || !(scale.0.is_finite() && scale.1.is_finite()) {
        return points.to_vec();
    }
    let px = |i: usize| (points[i].0 * scale.0, points[i].1 * scale.1);
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[n - 1] = true;
    let mut stack = vec![(0, n - 1)];
    while let Some((a, b)) = stack.pop() {
        if b <= a + 1 {
            continue;
        }
        let (pa, pb) = (px(a), px(b));
        let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
        let len = dx.hypot(dy);
        let mut far = (0.0, a);
        for i in a + 1..b {
            let p = px(i);
            let d = if len > 0.0 {
                ((p.0 - pa.0) * dy - (p.1 - pa.1) * dx).abs() / len
            } else {
                (p.0 - pa.0).hypot(p.1 - pa.1)
            };
            if d > far.0 {
                far = (d, i);
            }
        }
        if far.0 > tolerance {
            keep[far.1] = true;
            stack.push((a, far.1));
            stack.push((far.1, b));
        }
    }
    points
        .iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(*p))
        .collect()
}

// ------------------------------------------------------------------------------------------
// Latency figures
// ------------------------------------------------------------------------------------------

/// One latency histogram to draw (values recorded in nanoseconds).
#[derive(Clone, Copy, Debug)]
pub struct NamedHistogram<'a> {
    /// The legend label, e.g. the stage or path the latencies were measured over.
    pub label: &'a str,
    /// The recorded latencies, ns.
    pub histogram: &'a hdrhistogram::Histogram<u64>,
}

/// Per-cycle latency over a run, and the deadline misses.
#[derive(Clone, Copy, Debug)]
pub struct LatencySeries<'a> {
    /// (sample time s, end-to-end latency us) per judged cycle, in order; may be long (100k+).
    pub end_to_end: &'a [(f64, f64)],
    /// (sample time s, class) per missed cycle: class is "stage-late", "host-stall", "tick-late" or "lost".
    pub misses: &'a [(f64, &'a str)],
    /// The deadline, us (drawn as a horizontal line).
    pub deadline_us: f64,
}

/// Writes `latency_percentiles.{png,svg}` (all histograms on one HdrHistogram-style
/// percentile-distribution plot) and `latency_timeline.{png,svg}` into `dir`; returns the paths.
///
/// `dir` is created if it does not exist. The paths are returned in the order
/// `latency_percentiles.png`, `latency_percentiles.svg`, `latency_timeline.png`,
/// `latency_timeline.svg`. Empty histograms are left out; if there is nothing at all
/// to draw the figures are still written, with a "no samples" note. Non-finite
/// times and latencies are skipped.
///
/// # Errors
///
/// [`PlotError::CreateDir`] if `dir` cannot be created, and [`PlotError::Font`] or
/// [`PlotError::Draw`] naming the file that could not be drawn or written.
pub fn write_latency_figures(
    dir: &Path,
    histograms: &[NamedHistogram<'_>],
    series: &LatencySeries<'_>,
    title: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::CreateDir {
        dir: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::with_capacity(4);
    let percentiles = PercentileFigure::new(histograms, title);
    write_figure(dir, "latency_percentiles", &percentiles, &mut written)?;
    let timeline = TimelineFigure::new(series, title);
    write_figure(dir, "latency_timeline", &timeline, &mut written)?;
    Ok(written)
}

const NS_PER_US: f64 = 1000.0;

/// Percentile steps per half distance to 100 %, as HdrHistogram's default output.
const TICKS_PER_HALF_DISTANCE: u32 = 5;

/// The nines axis ends at most here (99.999999999999 %); f64 quantiles end near 16.
const MAX_NINES: u32 = 14;

/// How far right of the last finite percentile tick the 100 % point goes, at least.
const HUNDRED_PERCENT_OFFSET: f64 = 0.05;

/// Line colours, in order (matplotlib's "tab10").
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

const NOTE_COLOR: RGBColor = RGBColor(110, 110, 110);

/// The nines-axis position of quantile `q` < 1: `log10(1 / (1 - q))`.
fn nines_x(q: f64) -> f64 {
    -(-q).ln_1p() / std::f64::consts::LN_10
}

/// The label of the nines-axis tick `n`: "0%", "90%", "99%", "99.9%", ...
fn nines_label(n: u32) -> String {
    match n {
        0 => "0%".to_string(),
        1 => "90%".to_string(),
        2 => "99%".to_string(),
        _ => format!("99.{}%", "9".repeat(n as usize - 2)),
    }
}

/// The tick label at nines-axis position `x`: the nines label at whole numbers, else none.
fn nines_tick_label(x: f64) -> String {
    let n = x.round();
    if (x - n).abs() < 1e-6 && (0.0..=f64::from(MAX_NINES)).contains(&n) {
        nines_label(n as u32)
    } else {
        String::new()
    }
}

/// A latency, us, to about three significant digits.
fn fmt_us(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() {
        "n/a".to_string()
    } else if a >= 1e7 {
        format!("{v:.3e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// An axis tick label: whole numbers without a decimal point, others with up to six
/// decimals and no trailing zeros.
fn tick_label(v: f64) -> String {
    let r = v.round();
    if (v - r).abs() <= 1e-9 * v.abs().max(1.0) && r.abs() < 1e15 {
        // `+ 0.0` turns -0 into 0.
        format!("{:.0}", r + 0.0)
    } else if v.abs() >= 1e15 || v.abs() < 1e-4 {
        format!("{v:e}")
    } else {
        let text = format!("{v:.6}");
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// The percentile-distribution curve of `h`: `(log10(1/(1-q)), value us)` per
/// quantile step as HdrHistogram prints them, then the 100 % point (the maximum)
/// at `log10(count)` or just right of the last step, whichever is further right.
/// Empty for an empty histogram.
fn percentile_points(h: &hdrhistogram::Histogram<u64>) -> Vec<(f64, f64)> {
    if h.is_empty() {
        return Vec::new();
    }
    let mut points = Vec::new();
    let mut max_value = None;
    for v in h.iter_quantiles(TICKS_PER_HALF_DISTANCE) {
        let q = v.quantile_iterated_to();
        let value = v.value_iterated_to() as f64 / NS_PER_US;
        if !value.is_finite() {
            continue;
        }
        if q < 1.0 {
            let x = nines_x(q);
            if x.is_finite() {
                points.push((x.min(f64::from(MAX_NINES)), value));
            }
        } else {
            max_value = Some(value);
        }
    }
    if let Some(value) = max_value {
        let last_x = points.last().map_or(0.0, |p| p.0);
        let x = (h.len() as f64)
            .log10()
            .max(last_x + HUNDRED_PERCENT_OFFSET);
        points.push((x.min(f64::from(MAX_NINES)), value));
    }
    points
}

/// One histogram's curve, ready to draw.
struct PercentileCurve {
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

/// The percentile-distribution figure, ready to draw into any backend.
struct PercentileFigure {
    title: String,
    curves: Vec<PercentileCurve>,
    /// The nines axis runs from 0 to this.
    nines: u32,
    y_max: f64,
}

impl PercentileFigure {
    fn new(histograms: &[NamedHistogram<'_>], title: &str) -> Self {
        let curves: Vec<PercentileCurve> = histograms
            .iter()
            .filter(|named| !named.histogram.is_empty())
            .enumerate()
            .map(|(k, named)| {
                let h = named.histogram;
                let us = |q: f64| h.value_at_quantile(q) as f64 / NS_PER_US;
                let label = format!(
                    "{}: p50 {}, p99 {}, p99.9 {}, max {} us (n = {})",
                    named.label,
                    fmt_us(us(0.5)),
                    fmt_us(us(0.99)),
                    fmt_us(us(0.999)),
                    fmt_us(h.max() as f64 / NS_PER_US),
                    h.len()
                );
                PercentileCurve {
                    label,
                    color: PALETTE[k % PALETTE.len()],
                    points: percentile_points(h),
                }
            })
            .collect();
        let points = || curves.iter().flat_map(|c| c.points.iter());
        let x_max = points().map(|p| p.0).fold(0.0, f64::max);
        // Without data, show the first few nines so that the axis reads as one.
        let min_nines = if curves.is_empty() { 3.0 } else { 1.0 };
        let nines = ((x_max - 1e-9).ceil().max(min_nines) as u32).min(MAX_NINES);
        let y_max = points().map(|p| p.1).fold(0.0, f64::max) * 1.1;
        let y_max = if y_max.is_finite() && y_max > 0.0 {
            y_max
        } else {
            1.0
        };
        Self {
            title: full_title("Latency percentiles", title),
            curves,
            nines,
            y_max,
        }
    }
}

impl Figure for PercentileFigure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
        output: Output,
    ) -> Result<(), String> {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(err)?;
        let body = root
            .margin(10, 10, 10, 10)
            .titled(&self.title, font(30))
            .map_err(err)?;
        let x_max = f64::from(self.nines);
        let mut chart = ChartBuilder::on(&body)
            .margin_top(8)
            .margin_bottom(4)
            .margin_left(6)
            .margin_right(40)
            .x_label_area_size(60)
            .y_label_area_size(100)
            .build_cartesian_2d(0.0..x_max, 0.0..self.y_max)
            .map_err(err)?;
        let x_labels = |x: &f64| nines_tick_label(*x);
        chart
            .configure_mesh()
            .x_desc("percentile")
            .y_desc("latency [us]")
            .label_style(font(17))
            .axis_desc_style(font(20))
            .x_labels(self.nines as usize + 1)
            .x_label_formatter(&x_labels)
            .y_label_formatter(&|v| tick_label(*v))
            .x_max_light_lines(0)
            .y_labels(10)
            .y_max_light_lines(1)
            .bold_line_style(RGBColor(205, 205, 205))
            .light_line_style(RGBColor(238, 238, 238))
            .axis_style(RGBColor(60, 60, 60))
            .draw()
            .map_err(err)?;

        let (w, h) = chart.plotting_area().dim_in_pixel();
        let scale = (f64::from(w) / x_max, f64::from(h) / self.y_max);
        for curve in &self.curves {
            let points = simplify_in_pixels(&curve.points, scale, SIMPLIFY_TOLERANCE_PX);
            let style = curve.color.stroke_width(3);
            chart
                .draw_series(path_elements(&[points], style, output))
                .map_err(err)?;
        }

        let area = chart.plotting_area().strip_coord_spec();
        if self.curves.is_empty() {
            draw_note(&area, "no samples").map_err(err)?;
            return root.present().map_err(err);
        }
        // The legend, boxed, in the top left corner, where the curves (rising to
        // the right) leave room.
        let entries: Vec<LegendEntry> = self
            .curves
            .iter()
            .map(|c| LegendEntry {
                label: c.label.clone(),
                style: c.color.stroke_width(3),
                mark: Mark::Line(Stroke::Solid),
            })
            .collect();
        draw_boxed_legend(&area, &entries, output).map_err(err)?;
        root.present().map_err(err)
    }
}

/// Draws `entries` in a white box in the top left corner of `area`.
fn draw_boxed_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    output: Output,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let text_width = entries
        .iter()
        .map(|e| area.estimate_text_size(&e.label, &font(18)).map(|(w, _)| w))
        .try_fold(0, |acc, w| w.map(|w| acc.max(w)))?;
    let (area_w, area_h) = area.dim_in_pixel();
    let box_w = (text_width + 54 + 14).min(area_w.saturating_sub(20));
    let box_h = (LEGEND_ROW_PX as u32 * entries.len() as u32 + 16).min(area_h.saturating_sub(20));
    let (x0, y0) = (12, 12);
    let corner = (x0 + box_w as i32, y0 + box_h as i32);
    area.draw(&Rectangle::new([(x0, y0), corner], WHITE.mix(0.9).filled()))?;
    area.draw(&Rectangle::new(
        [(x0, y0), corner],
        RGBColor(170, 170, 170).stroke_width(1),
    ))?;
    let inner = area.clone().shrink((x0 as u32, y0 as u32), (box_w, box_h));
    draw_legend(&inner, entries, output)
}

/// Writes `note` in grey in the middle of `area`.
fn draw_note<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    note: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, h) = area.dim_in_pixel();
    area.draw(&Text::new(
        note,
        ((w / 2) as i32, (h / 2) as i32),
        font(26)
            .color(&NOTE_COLOR)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))
}

/// The miss classes the loop reports, top row first, with their colours. Other
/// classes get rows below them.
const MISS_CLASSES: [(&str, RGBColor); 4] = [
    ("stage-late", RGBColor(255, 127, 14)),
    ("host-stall", RGBColor(148, 103, 189)),
    ("tick-late", RGBColor(44, 160, 44)),
    ("lost", RGBColor(214, 39, 40)),
];

/// Colours of any further miss classes, in order of first appearance.
const OTHER_MISS_COLORS: [RGBColor; 3] = [
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
    RGBColor(127, 127, 127),
];

const LATENCY_STYLE: ShapeStyle = ShapeStyle {
    color: RGBAColor(31, 119, 180, 1.0),
    filled: false,
    stroke_width: 1,
};

const DEADLINE_STYLE: ShapeStyle = ShapeStyle {
    color: RGBAColor(214, 39, 40, 1.0),
    filled: false,
    stroke_width: 2,
};

const DEADLINE_STROKE: Stroke = Stroke::Dashed(14.0, 8.0);

const CUMULATIVE_STYLE: ShapeStyle = ShapeStyle {
    color: RGBAColor(30, 30, 30, 1.0),
    filled: false,
    stroke_width: 2,
};

/// Width of the right-hand axis (cumulative misses), px; the latency subplot keeps
/// the same room so that the two time axes line up.
const RIGHT_AXIS_WIDTH: u32 = 80;

/// The y-axis takes a log scale when the data (and the deadline) span more than this ratio.
const LOG_SCALE_MIN_RATIO: f64 = 100.0;

/// One row of the miss subplot.
struct MissRow {
    class: String,
    color: RGBColor,
    /// Finite miss times, s, ascending.
    times: Vec<f64>,
}

/// The timeline figure, ready to draw into any backend.
struct TimelineFigure {
    title: String,
    x_range: (f64, f64),
    latency: Segments,
    latency_caption: String,
    log_y: bool,
    y_range: (f64, f64),
    deadline: Option<f64>,
    rows: Vec<MissRow>,
    /// The cumulative miss count against time, decimated.
    cumulative: Segments,
    total_misses: usize,
    misses_caption: String,
}

impl TimelineFigure {
    fn new(series: &LatencySeries<'_>, title: &str) -> Self {
        let deadline = Some(series.deadline_us).filter(|d| d.is_finite() && *d > 0.0);
        let mut values: Vec<f64> = series
            .end_to_end
            .iter()
            .filter(|(t, y)| t.is_finite() && y.is_finite())
            .map(|&(_, y)| y)
            .collect();
        let extent = finite_extent(values.iter().copied().chain(deadline));
        let (log_y, y_range) = latency_axis(extent);
        let latency = decimate_min_max(series.end_to_end, MAX_POINTS_PER_SERIES);

        let deadline_text = deadline.map(|d| format!("{} us deadline", fmt_us(d)));
        let latency_caption = if values.is_empty() {
            "End-to-end latency: no samples".to_string()
        } else {
            let n = values.len();
            let late = deadline.map(|d| values.iter().filter(|&&v| v > d).count());
            let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mid = n / 2;
            let (_, median, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
            let mut caption = format!(
                "End-to-end latency: {n} cycles, median {} us, max {} us",
                fmt_us(*median),
                fmt_us(max)
            );
            if let (Some(late), Some(text)) = (late, &deadline_text) {
                caption.push_str(&format!(", {late} over the {text}"));
            }
            caption
        };

        let mut rows: Vec<MissRow> = MISS_CLASSES
            .iter()
            .map(|&(class, color)| MissRow {
                class: class.to_string(),
                color,
                times: Vec::new(),
            })
            .collect();
        for &(t, class) in series.misses {
            if !t.is_finite() {
                continue;
            }
            let k = match rows.iter().position(|r| r.class == class) {
                Some(k) => k,
                None => {
                    let extra = rows.len() - MISS_CLASSES.len();
                    rows.push(MissRow {
                        class: class.to_string(),
                        color: OTHER_MISS_COLORS[extra % OTHER_MISS_COLORS.len()],
                        times: Vec::new(),
                    });
                    rows.len() - 1
                }
            };
            rows[k].times.push(t);
        }
        for row in &mut rows {
            row.times.sort_by(f64::total_cmp);
        }
        let mut all_times: Vec<f64> = rows.iter().flat_map(|r| r.times.iter().copied()).collect();
        all_times.sort_by(f64::total_cmp);
        let total_misses = all_times.len();

        let x_range = time_range(
            series
                .end_to_end
                .iter()
                .filter(|(_, y)| y.is_finite())
                .map(|&(t, _)| t)
                .chain(all_times.iter().copied()),
        );
        // A step function from 0 at the start to the total at the end.
        let mut steps = Vec::with_capacity(2 * total_misses + 2);
        steps.push((x_range.0, 0.0));
        for (i, &t) in all_times.iter().enumerate() {
            steps.push((t, i as f64));
            steps.push((t, (i + 1) as f64));
        }
        steps.push((x_range.1, total_misses as f64));
        let cumulative = decimate_min_max(&steps, MAX_POINTS_PER_SERIES);

        let misses_caption = if total_misses == 0 && deadline.is_none() {
            // A lockstep run: no clock, so no deadline to miss.
            "Deadline misses: not judged (no deadline)".to_string()
        } else if total_misses == 0 {
            "Deadline misses: none".to_string()
        } else {
            let parts: Vec<String> = rows
                .iter()
                .filter(|r| !r.times.is_empty())
                .map(|r| format!("{} {}", r.times.len(), r.class))
                .collect();
            format!("Deadline misses: {total_misses} ({})", parts.join(", "))
        };

        Self {
            title: full_title("Latency timeline", title),
            x_range,
            latency,
            latency_caption,
            log_y,
            y_range,
            deadline,
            rows,
            cumulative,
            total_misses,
            misses_caption,
        }
    }

    /// Draws the latency subplot into `area`, with the y-axis `y_spec`.
    fn draw_latency<DB, Y>(
        &self,
        area: &DrawingArea<DB, Shift>,
        y_spec: Y,
        output: Output,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
    where
        DB: DrawingBackend,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let (x0, x1) = self.x_range;
        let mut chart = ChartBuilder::on(area)
            .caption(&self.latency_caption, font(20))
            .margin_top(4)
            .margin_bottom(4)
            .margin_left(6)
            .margin_right(12 + RIGHT_AXIS_WIDTH)
            .x_label_area_size(36)
            .y_label_area_size(100)
            .build_cartesian_2d(x0..x1, y_spec)?;
        chart
            .configure_mesh()
            .y_desc("end-to-end latency [us]")
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .label_style(font(17))
            .axis_desc_style(font(20))
            .x_labels(12)
            .y_labels(8)
            .bold_line_style(RGBColor(205, 205, 205))
            .max_light_lines(1)
            .light_line_style(RGBColor(238, 238, 238))
            .axis_style(RGBColor(60, 60, 60))
            .draw()?;

        // Simplify in pixel space: on a log axis that is linear in log10(y).
        let log_y = self.log_y;
        let to_axis = |y: f64| if log_y { y.log10() } else { y };
        let from_axis = |v: f64| if log_y { 10f64.powf(v) } else { v };
        let (y0, y1) = self.y_range;
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let scale = (
            f64::from(w) / (x1 - x0),
            f64::from(h) / (to_axis(y1) - to_axis(y0)),
        );
        let segments: Vec<Vec<(f64, f64)>> = self
            .latency
            .iter()
            .map(|segment| {
                let on_axis: Vec<(f64, f64)> =
                    segment.iter().map(|&(t, y)| (t, to_axis(y))).collect();
                simplify_in_pixels(&on_axis, scale, SIMPLIFY_TOLERANCE_PX)
                    .into_iter()
                    .map(|(t, v)| (t, from_axis(v)))
                    .collect()
            })
            .collect();
        chart.draw_series(path_elements(&segments, LATENCY_STYLE, output))?;
        if let Some(d) = self.deadline {
            let runs: Vec<Vec<(f64, f64)>> =
                stroke_runs(&[(x0, 0.0), (x1, 0.0)], DEADLINE_STROKE, scale)
                    .into_iter()
                    .map(|run| run.into_iter().map(|(t, _)| (t, d)).collect())
                    .collect();
            chart.draw_series(path_elements(&runs, DEADLINE_STYLE, output))?;
        }
        if self.latency.is_empty() {
            draw_note(&chart.plotting_area().strip_coord_spec(), "no samples")?;
        }
        Ok(())
    }

    /// Draws the miss subplot into `area`: a row of ticks per class and, on the
    /// right-hand axis, the cumulative count.
    fn draw_misses<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        output: Output,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (x0, x1) = self.x_range;
        let n_rows = self.rows.len().max(1);
        let cum_max = (self.total_misses as f64 * 1.08).max(1.0);
        let mut chart = ChartBuilder::on(area)
            .caption(&self.misses_caption, font(20))
            .margin_top(4)
            .margin_bottom(4)
            .margin_left(6)
            .margin_right(12)
            .x_label_area_size(60)
            .y_label_area_size(100)
            .right_y_label_area_size(RIGHT_AXIS_WIDTH)
            .build_cartesian_2d(x0..x1, -0.5..n_rows as f64 - 0.5)?
            .set_secondary_coord(x0..x1, 0.0..cum_max);
        // Row r from the top sits at y = n_rows - 1 - r.
        let row_label = |y: &f64| {
            let r = y.round();
            if (y - r).abs() > 1e-6 || r < 0.0 {
                return String::new();
            }
            (n_rows - 1)
                .checked_sub(r as usize)
                .and_then(|k| self.rows.get(k))
                .map(|row| row.class.clone())
                .unwrap_or_default()
        };
        let count_label = |v: &f64| {
            if v.fract() == 0.0 {
                format!("{v:.0}")
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .x_label_formatter(&|v| tick_label(*v))
            .label_style(font(17))
            .axis_desc_style(font(20))
            .x_labels(12)
            .y_labels(n_rows)
            .y_label_formatter(&row_label)
            .y_max_light_lines(0)
            .x_max_light_lines(1)
            .bold_line_style(RGBColor(205, 205, 205))
            .light_line_style(RGBColor(238, 238, 238))
            .axis_style(RGBColor(60, 60, 60))
            .draw()?;
        chart
            .configure_secondary_axes()
            .y_desc("cumulative misses")
            .label_style(font(17))
            .axis_desc_style(font(20))
            .y_labels(6)
            .y_label_formatter(&count_label)
            .axis_style(RGBColor(60, 60, 60))
            .draw()?;

        // One tick per class and pixel column with a miss.
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let px_per_s = f64::from(w) / (x1 - x0);
        for (r, row) in self.rows.iter().enumerate() {
            let y = (n_rows - 1 - r) as f64;
            let mut last_column = None;
            let mut ticks = Vec::new();
            for &t in &row.times {
                let column = ((t - x0) * px_per_s).round();
                if last_column != Some(column) {
                    last_column = Some(column);
                    ticks.push(vec![(t, y - 0.32), (t, y + 0.32)]);
                }
            }
            chart.draw_series(path_elements(&ticks, row.color.stroke_width(2), output))?;
        }

        let scale = (px_per_s, f64::from(h) / cum_max);
        let cumulative: Vec<Vec<(f64, f64)>> = self
            .cumulative
            .iter()
            .map(|segment| simplify_in_pixels(segment, scale, SIMPLIFY_TOLERANCE_PX))
            .collect();
        chart.draw_secondary_series(path_elements(&cumulative, CUMULATIVE_STYLE, output))?;
        if self.total_misses == 0 {
            let note = if self.deadline.is_some() {
                "no deadline misses"
            } else {
                "no deadline: not judged"
            };
            draw_note(&chart.plotting_area().strip_coord_spec(), note)?;
        }
        Ok(())
    }
}

impl Figure for TimelineFigure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
        output: Output,
    ) -> Result<(), String> {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(err)?;
        let body = root
            .margin(10, 10, 10, 10)
            .titled(&self.title, font(30))
            .map_err(err)?;
        let (w, h) = body.dim_in_pixel();
        let (top, bottom) = body.split_vertically(h * 56 / 100);
        let plot_width = w.saturating_sub(LEGEND_WIDTH);

        let (plot, legend) = top.split_horizontally(plot_width);
        let (y0, y1) = self.y_range;
        if self.log_y {
            self.draw_latency(&plot, (y0..y1).log_scale(), output)
        } else {
            self.draw_latency(&plot, y0..y1, output)
        }
        .map_err(err)?;
        let mut entries = Vec::with_capacity(2);
        if !self.latency.is_empty() {
            entries.push(LegendEntry {
                label: "end-to-end".to_string(),
                style: LATENCY_STYLE.stroke_width(2),
                mark: Mark::Line(Stroke::Solid),
            });
        }
        if self.deadline.is_some() {
            entries.push(LegendEntry {
                label: "deadline".to_string(),
                style: DEADLINE_STYLE,
                mark: Mark::Line(DEADLINE_STROKE),
            });
        }
        draw_legend(&legend, &entries, output).map_err(err)?;

        let (plot, legend) = bottom.split_horizontally(plot_width);
        self.draw_misses(&plot, output).map_err(err)?;
        let mut entries: Vec<LegendEntry> = self
            .rows
            .iter()
            .map(|row| LegendEntry {
                label: row.class.clone(),
                style: row.color.stroke_width(3),
                mark: Mark::Tick,
            })
            .collect();
        entries.push(LegendEntry {
            label: "cumulative".to_string(),
            style: CUMULATIVE_STYLE,
            mark: Mark::Line(Stroke::Solid),
        });
        draw_legend(&legend, &entries, output).map_err(err)?;
        root.present().map_err(err)
    }
}

/// The latency axis for the finite extent of the latencies and the deadline:
/// logarithmic (with a margin of a factor 1.5) if all are positive and span more
/// than [`LOG_SCALE_MIN_RATIO`], otherwise linear from 0 (or below, for negative
/// values) to 8 % above the maximum. Returns whether it is logarithmic, and the range.
fn latency_axis(extent: Option<(f64, f64)>) -> (bool, (f64, f64)) {
    let Some((lo, hi)) = extent else {
        return (false, (0.0, 1.0));
    };
    if lo > 0.0 && hi / lo > LOG_SCALE_MIN_RATIO {
        let (a, b) = (lo / 1.5, hi * 1.5);
        if a > 0.0 && b.is_finite() {
            return (true, (a, b));
        }
    }
    if lo >= 0.0 {
        if hi > 0.0 {
            return (false, usable_range(0.0, hi * 1.08, 0.0, hi));
        }
        return (false, (0.0, 1.0));
    }
    (false, value_range([lo, hi].into_iter(), 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A temp folder with a unique name, removed when dropped.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            static COUNTER: AtomicUsize = AtomicUsize::new(0);
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0);
            let dir = std::env::temp_dir().join(format!(
                "quadloop-plots-{tag}-{}-{nanos}-{}",
                std::process::id(),
                COUNTER.fetch_add(1, Ordering::Relaxed)
            ));
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// A smooth synthetic flight: a circle in x-y, a climb in z, an estimate that
    /// peaks at the start and converges, and a reference slightly ahead.
    fn synthetic(n: usize, dt: f64) -> Vec<TrajectoryRow> {
        (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let w = 0.5;
                let (s, c) = (w * t).sin_cos();
                let err = 0.3 * (-5.0 * t).exp();
                TrajectoryRow {
                    t,
                    position: [c, s, 1.0 - (-t).exp()],
                    velocity: [-w * s, w * c, (-t).exp()],
                    attitude: [0.1 * s, -0.1 * c, 0.0],
                    attitude_rate: [0.1 * w * c, 0.1 * w * s, 0.0],
                    position_ref: [c, s, 1.0],
                    velocity_ref: [-w * s, w * c, 0.0],
                    attitude_ref: [0.1 * s, -0.1 * c],
                    attitude_rate_ref: [0.1 * w * c, 0.1 * w * s],
                    position_hat: [c + err, s - err, 1.0 - (-t).exp() + err],
                    velocity_hat: [-w * s + 3.0 * err, w * c, (-t).exp() - err],
                    attitude_hat: [0.1 * s + err, -0.1 * c - err],
                    attitude_rate_hat: [0.1 * w * c + 2.0 * err, 0.1 * w * s],
                    inputs: [0.0; 4],
                }
            })
            .collect()
    }

    const NAMES: [&str; 8] = [
        "position.png",
        "position.svg",
        "attitude.png",
        "attitude.svg",
        "velocity.png",
        "velocity.svg",
        "angular_velocity.png",
        "angular_velocity.svg",
    ];

    fn check_outputs(dir: &Path, written: &[PathBuf], title: &str) {
        check_files(dir, written, &NAMES, title);
    }

    /// `written` are the files `names` in `dir`: non-empty PNGs and SVGs containing `title`.
    fn check_files(dir: &Path, written: &[PathBuf], names: &[&str], title: &str) {
        let expected: Vec<PathBuf> = names.iter().map(|n| dir.join(n)).collect();
        assert_eq!(written, expected.as_slice());
        for path in written {
            let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!bytes.is_empty(), "{} is empty", path.display());
            if path.extension().is_some_and(|e| e == "png") {
                assert_eq!(
                    &bytes[..8.min(bytes.len())],
                    b"\x89PNG\r\n\x1a\n",
                    "{} is not a PNG",
                    path.display()
                );
            } else {
                let text = String::from_utf8_lossy(&bytes);
                assert!(text.contains("<svg"), "{} is not an SVG", path.display());
                assert!(text.contains(title), "{} lacks the title", path.display());
            }
        }
    }

    #[test]
    fn writes_all_eight_figures() {
        let tmp = TempDir::new("all");
        let rows = synthetic(3000, 0.005);
        let title = "preset test, 200 Hz";
        let written = write_flight_figures(&tmp.0, &rows, title).expect("figures");
        check_outputs(&tmp.0, &written, title);
    }

    #[test]
    fn empty_record_is_an_error() {
        let tmp = TempDir::new("empty");
        let result = write_flight_figures(&tmp.0, &[], "empty");
        assert!(
            matches!(result, Err(PlotError::EmptyRecord { .. })),
            "{result:?}"
        );
        assert!(
            !tmp.0.exists(),
            "nothing should be created for an empty record"
        );
    }

    #[test]
    fn degenerate_records_do_not_panic() {
        let title = "degenerate";
        // One row; constant rows; rows full of NaN, infinities and huge values.
        let one = synthetic(1, 0.001);
        let constant = vec![TrajectoryRow::default(); 500];
        let mut wild = synthetic(2000, 0.001);
        for (k, row) in wild.iter_mut().enumerate() {
            match k % 7 {
                0 => row.position[0] = f64::NAN,
                1 => row.velocity_hat[1] = f64::INFINITY,
                2 => row.attitude[2] = f64::NEG_INFINITY,
                3 => row.t = f64::NAN,
                _ => {}
            }
        }
        wild[10].position_ref[2] = 1e300;
        wild[11].position_ref[2] = -1e300;
        wild[12].velocity[0] = f64::MAX;
        wild[13].velocity[0] = -f64::MAX;
        wild[1999].t = f64::MAX;
        let huge = vec![
            TrajectoryRow {
                t: f64::MAX,
                position: [f64::MAX; 3],
                attitude: [f64::MAX / 100.0; 3],
                ..TrajectoryRow::default()
            };
            20
        ];
        let all_nan = vec![
            TrajectoryRow {
                t: f64::NAN,
                position: [f64::NAN; 3],
                ..TrajectoryRow::default()
            };
            50
        ];
        for (tag, rows) in [
            ("one", one),
            ("const", constant),
            ("wild", wild),
            ("nan", all_nan),
            ("huge", huge),
        ] {
            let tmp = TempDir::new(tag);
            let written =
                write_flight_figures(&tmp.0, &rows, title).unwrap_or_else(|e| panic!("{tag}: {e}"));
            check_outputs(&tmp.0, &written, title);
        }
    }

    #[test]
    fn font_registration_is_idempotent_across_threads() {
        let handles: Vec<_> = (0..8).map(|_| std::thread::spawn(ensure_font)).collect();
        for h in handles {
            assert_eq!(h.join().ok(), Some(Ok(())));
        }
        assert_eq!(ensure_font(), Ok(()));
    }

    #[test]
    fn long_records_are_decimated_keeping_extrema() {
        let n = 100_000;
        let mut points: Vec<(f64, f64)> = (0..n)
            .map(|k| (k as f64, (k as f64 * 1e-3).sin()))
            .collect();
        points[12_345].1 = 50.0;
        points[67_890].1 = -50.0;
        let segments = decimate_min_max(&points, MAX_POINTS_PER_SERIES);
        assert_eq!(segments.len(), 1);
        let kept = &segments[0];
        assert!(kept.len() <= MAX_POINTS_PER_SERIES, "{}", kept.len());
        assert!(kept.contains(&(12_345.0, 50.0)));
        assert!(kept.contains(&(67_890.0, -50.0)));
        assert!(kept.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
        assert_eq!(kept.first().map(|p| p.0), Some(0.0));

        let short: Vec<(f64, f64)> = (0..100).map(|k| (k as f64, 1.0)).collect();
        assert_eq!(
            decimate_min_max(&short, MAX_POINTS_PER_SERIES),
            vec![short.clone()]
        );
    }

    #[test]
    fn non_finite_samples_break_the_series() {
        let points = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (f64::INFINITY, 3.0),
            (4.0, 4.0),
        ];
        assert_eq!(
            decimate_min_max(&points, MAX_POINTS_PER_SERIES),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0)], vec![(4.0, 4.0)]]
        );
        assert_eq!(decimate_min_max(&[(0.0, f64::NAN)], 10), Segments::new());
    }

    #[test]
    fn simplification_keeps_shape_and_drops_collinear_points() {
        let line: Vec<(f64, f64)> = (0..1000).map(|k| (k as f64, 2.0 * k as f64)).collect();
        assert_eq!(
            simplify_in_pixels(&line, (1.0, 1.0), 0.4),
            vec![(0.0, 0.0), (999.0, 1998.0)]
        );
        let mut peak: Vec<(f64, f64)> = (0..1000).map(|k| (k as f64, 0.0)).collect();
        peak[500].1 = 3.0;
        let kept = simplify_in_pixels(&peak, (1.0, 1.0), 0.4);
        assert!(kept.contains(&(500.0, 3.0)), "{kept:?}");
        assert!(kept.len() <= 5, "{kept:?}");
        assert_eq!(simplify_in_pixels(&peak, (f64::INFINITY, 1.0), 0.4), peak);
    }

    #[test]
    fn ranges_are_finite_and_nonzero() {
        assert_eq!(value_range([].into_iter(), 0.1), (-1.0, 1.0));
        let (a, b) = value_range([2.0, 2.0, f64::NAN].into_iter(), 0.1);
        assert!(a < 2.0 && 2.0 < b && b - a >= 0.2 - 1e-12);
        let (a, b) = value_range([-f64::MAX, f64::MAX].into_iter(), 0.1);
        assert!(a.is_finite() && b.is_finite() && a < b);
        let (a, b) = time_range([3.0].into_iter());
        assert!(a < 3.0 && 3.0 < b);
        let (a, b) = time_range([f64::NAN].into_iter());
        assert!(a < b);
        for v in [f64::MAX, -f64::MAX, f64::MIN_POSITIVE, 0.0, 1e300] {
            let (a, b) = value_range([v].into_iter(), 0.1);
            assert!(a.is_finite() && b.is_finite() && a < b, "{v}: {a} {b}");
            let (a, b) = time_range([v].into_iter());
            assert!(a.is_finite() && b.is_finite() && a < b, "{v}: {a} {b}");
        }
        let (a, b) = time_range([-f64::MAX, f64::MAX].into_iter());
        assert!(a.is_finite() && b.is_finite() && a < b);
    }

    /// Renders the figures for a 10,000-row record into `$QUADLOOP_PLOT_DIR` for a
    /// visual check: `QUADLOOP_PLOT_DIR=/tmp/figs cargo test -p supervisor plots -- --ignored`.
    #[test]
    #[ignore = "writes figures for inspection"]
    fn render_for_inspection() {
        let Some(dir) = std::env::var_os("QUADLOOP_PLOT_DIR") else {
            return;
        };
        let rows = synthetic(10_000, 0.001);
        let written =
            write_flight_figures(Path::new(&dir), &rows, "preset paper, 1000 Hz").expect("figures");
        for path in written {
            let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            println!("{} {size}", path.display());
        }
    }

    const LATENCY_NAMES: [&str; 4] = [
        "latency_percentiles.png",
        "latency_percentiles.svg",
        "latency_timeline.png",
        "latency_timeline.svg",
    ];

    /// A 64-bit LCG (Knuth's MMIX constants) giving uniforms in (0, 1).
    struct Lcg(u64);

    impl Lcg {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }

        /// A standard normal (Box-Muller).
        fn normal(&mut self) -> f64 {
            let (u1, u2) = (self.uniform(), self.uniform());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    fn histogram() -> hdrhistogram::Histogram<u64> {
        hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("bounds")
    }

    /// `n` lognormal latencies around `median_us` (ns recorded), with a rare 10x tail.
    fn lognormal_histogram(
        seed: u64,
        n: usize,
        median_us: f64,
        sigma: f64,
    ) -> hdrhistogram::Histogram<u64> {
        let mut rng = Lcg(seed);
        let mut h = histogram();
        for _ in 0..n {
            let tail = if rng.uniform() < 0.002 { 10.0 } else { 1.0 };
            let ns = median_us * 1000.0 * tail * (sigma * rng.normal()).exp();
            h.record(ns.max(1.0) as u64).expect("in range");
        }
        h
    }

    /// A missed cycle: (time s, class).
    type Miss = (f64, &'static str);

    /// `n` cycles at 1 kHz: latency around `base_us` with noise and a few spikes, and
    /// misses of each class.
    fn latency_series(n: usize, base_us: f64) -> (Vec<(f64, f64)>, Vec<Miss>) {
        let mut rng = Lcg(7);
        let mut misses = Vec::new();
        let end_to_end = (0..n)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let mut us = base_us * (0.15 * rng.normal()).exp();
                if k % 4999 == 2500 {
                    us *= 6.0;
                    misses.push((t, "stage-late"));
                }
                if k % 7919 == 100 {
                    misses.push((t, "host-stall"));
                }
                if k % 6007 == 3000 {
                    misses.push((t, "lost"));
                }
                (t, us)
            })
            .collect();
        (end_to_end, misses)
    }

    #[test]
    fn writes_the_four_latency_figures() {
        let tmp = TempDir::new("latency");
        let a = lognormal_histogram(1, 10_000, 180.0, 0.25);
        let b = lognormal_histogram(2, 10_000, 40.0, 0.6);
        let empty = histogram();
        let histograms = [
            NamedHistogram {
                label: "end-to-end",
                histogram: &a,
            },
            NamedHistogram {
                label: "controller",
                histogram: &b,
            },
            NamedHistogram {
                label: "unused",
                histogram: &empty,
            },
        ];
        let (end_to_end, misses) = latency_series(20_000, 180.0);
        assert!(misses.len() >= 6, "{misses:?}");
        let series = LatencySeries {
            end_to_end: &end_to_end,
            misses: &misses,
            deadline_us: 1000.0,
        };
        let title = "preset test, 1000 Hz";
        let written = write_latency_figures(&tmp.0, &histograms, &series, title).expect("figures");
        check_files(&tmp.0, &written, &LATENCY_NAMES, title);
        let svg = std::fs::read_to_string(&written[1]).expect("svg");
        assert!(svg.contains("end-to-end: p50") && svg.contains("controller: p50"));
        assert!(!svg.contains("unused"), "empty histograms are left out");
        assert!(svg.contains("99.9%"));
    }

    #[test]
    fn a_timeline_without_a_deadline_says_its_misses_were_not_judged() {
        let (end_to_end, _) = latency_series(2_000, 13.0);
        // The panel's caption and its note.
        let not_judged = ["Deadline misses: not judged", "no deadline: not judged"];
        let none = ["Deadline misses: none", "no deadline misses"];
        for (deadline_us, says, not) in [(f64::NAN, not_judged, none), (1000.0, none, not_judged)] {
            let tmp = TempDir::new("no-deadline");
            let series = LatencySeries {
                end_to_end: &end_to_end,
                misses: &[],
                deadline_us,
            };
            let written = write_latency_figures(&tmp.0, &[], &series, "lockstep").expect("figures");
            let svg = written
                .iter()
                .find(|p| p.to_string_lossy().ends_with("latency_timeline.svg"))
                .map(|p| std::fs::read_to_string(p).expect("svg"))
                .expect("the timeline is written");
            for (text, other) in says.iter().zip(not) {
                assert!(svg.contains(text), "deadline {deadline_us}: {text}");
                assert!(!svg.contains(other), "deadline {deadline_us}: {other}");
            }
        }
    }

    #[test]
    fn empty_latency_inputs_do_not_panic() {
        let title = "empty latency";
        let empty = histogram();
        let mut zeros = histogram();
        zeros.record(0).expect("zero");
        let mut one = histogram();
        one.record(42_000).expect("one");
        let huge = {
            let mut h = histogram();
            h.record(59_000_000_000).expect("huge");
            h.record(1).expect("tiny");
            h
        };
        let wild_series = vec![
            (f64::NAN, 1.0),
            (0.0, f64::INFINITY),
            (1.0, -5.0),
            (2.0, 0.0),
            (f64::MAX, 3.0),
            (3.0, f64::NAN),
        ];
        let wild_misses = vec![
            (f64::NAN, "lost"),
            (2.5, "mystery"),
            (f64::INFINITY, "lost"),
            (1.5, "lost"),
        ];
        let nan_series = vec![(f64::NAN, f64::NAN); 100];
        let cases: Vec<(&str, Vec<NamedHistogram<'_>>, LatencySeries<'_>)> = vec![
            (
                "none",
                vec![],
                LatencySeries {
                    end_to_end: &[],
                    misses: &[],
                    deadline_us: 1000.0,
                },
            ),
            (
                "all-empty",
                vec![NamedHistogram {
                    label: "a",
                    histogram: &empty,
                }],
                LatencySeries {
                    end_to_end: &[],
                    misses: &[(1.0, "lost")],
                    deadline_us: f64::NAN,
                },
            ),
            (
                "degenerate",
                vec![
                    NamedHistogram {
                        label: "zeros",
                        histogram: &zeros,
                    },
                    NamedHistogram {
                        label: "one",
                        histogram: &one,
                    },
                    NamedHistogram {
                        label: "huge",
                        histogram: &huge,
                    },
                ],
                LatencySeries {
                    end_to_end: &wild_series,
                    misses: &wild_misses,
                    deadline_us: -1.0,
                },
            ),
            (
                "nan",
                vec![NamedHistogram {
                    label: "one",
                    histogram: &one,
                }],
                LatencySeries {
                    end_to_end: &nan_series,
                    misses: &[],
                    deadline_us: f64::INFINITY,
                },
            ),
            (
                "single",
                vec![],
                LatencySeries {
                    end_to_end: &[(5.0, 100.0)],
                    misses: &[(5.0, "stage-late")],
                    deadline_us: 1e300,
                },
            ),
        ];
        for (tag, histograms, series) in cases {
            let tmp = TempDir::new(tag);
            let written = write_latency_figures(&tmp.0, &histograms, &series, title)
                .unwrap_or_else(|e| panic!("{tag}: {e}"));
            check_files(&tmp.0, &written, &LATENCY_NAMES, title);
        }
    }

    #[test]
    fn percentile_curves_follow_the_nines_axis() {
        assert_eq!(nines_label(0), "0%");
        assert_eq!(nines_label(1), "90%");
        assert_eq!(nines_label(2), "99%");
        assert_eq!(nines_label(5), "99.999%");
        assert_eq!(nines_tick_label(3.0), "99.9%");
        assert_eq!(nines_tick_label(2.5), "");
        assert!((nines_x(0.999) - 3.0).abs() < 1e-9);
        assert_eq!(tick_label(3500.0), "3500");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(nines_x(0.0), 0.0);

        assert!(percentile_points(&histogram()).is_empty());
        let h = lognormal_histogram(3, 10_000, 100.0, 0.3);
        let points = percentile_points(&h);
        assert!(points.len() > 30, "{}", points.len());
        assert_eq!(points[0].0, 0.0);
        assert!(points
            .windows(2)
            .all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1));
        let &(x_last, y_last) = points.last().expect("points");
        assert!(
            x_last >= 4.0 - 1e-9,
            "100% point at log10(count) or beyond: {x_last}"
        );
        assert_eq!(y_last, h.max() as f64 / NS_PER_US);
        let figure = PercentileFigure::new(
            &[NamedHistogram {
                label: "h",
                histogram: &h,
            }],
            "",
        );
        assert!(figure.nines >= 4 && figure.nines <= 5, "{}", figure.nines);
        assert!((figure.y_max - 1.1 * y_last).abs() < 1e-9);
    }

    #[test]
    fn latency_axis_is_logarithmic_only_for_wide_ranges() {
        assert_eq!(latency_axis(None), (false, (0.0, 1.0)));
        let (log, (a, b)) = latency_axis(Some((150.0, 1000.0)));
        assert!(!log && a == 0.0 && b > 1000.0);
        let (log, (a, b)) = latency_axis(Some((5.0, 1000.0)));
        assert!(log && 0.0 < a && a < 5.0 && b > 1000.0);
        let (log, (a, b)) = latency_axis(Some((-5.0, 10.0)));
        assert!(!log && a < -5.0 && b > 10.0);
        let (_, (a, b)) = latency_axis(Some((f64::MIN_POSITIVE, f64::MAX)));
        assert!(a.is_finite() && b.is_finite() && a < b);
    }

    /// Renders the latency figures for a 200,000-cycle run into `$QUADLOOP_PLOT_DIR`
    /// for a visual check (see `render_for_inspection`).
    #[test]
    #[ignore = "writes figures for inspection"]
    fn render_latency_for_inspection() {
        let Some(dir) = std::env::var_os("QUADLOOP_PLOT_DIR") else {
            return;
        };
        let a = lognormal_histogram(1, 200_000, 180.0, 0.25);
        let b = lognormal_histogram(2, 200_000, 40.0, 0.6);
        let c = lognormal_histogram(3, 200_000, 12.0, 0.4);
        let histograms = [
            NamedHistogram {
                label: "end-to-end",
                histogram: &a,
            },
            NamedHistogram {
                label: "controller",
                histogram: &b,
            },
            NamedHistogram {
                label: "bus hop",
                histogram: &c,
            },
        ];
        let (end_to_end, misses) = latency_series(200_000, 180.0);
        let series = LatencySeries {
            end_to_end: &end_to_end,
            misses: &misses,
            deadline_us: 1000.0,
        };
        let mut written = write_latency_figures(
            Path::new(&dir),
            &histograms,
            &series,
            "preset paper, 1000 Hz",
        )
        .expect("figures");
        // A run whose latencies span decades (log axis), and one with nothing to draw.
        let (mut wide, misses) = latency_series(20_000, 20.0);
        for (k, p) in wide.iter_mut().enumerate() {
            if k % 997 == 0 {
                p.1 *= 300.0;
            }
        }
        let wide_series = LatencySeries {
            end_to_end: &wide,
            misses: &misses,
            deadline_us: 1000.0,
        };
        written.extend(
            write_latency_figures(
                &Path::new(&dir).join("wide"),
                &histograms[2..],
                &wide_series,
                "wide",
            )
            .expect("figures"),
        );
        let nothing = LatencySeries {
            end_to_end: &[],
            misses: &[],
            deadline_us: 1000.0,
        };
        written.extend(
            write_latency_figures(&Path::new(&dir).join("empty"), &[], &nothing, "empty")
                .expect("figures"),
        );
        for path in written {
            let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            println!("{} {size}", path.display());
        }
    }
}
