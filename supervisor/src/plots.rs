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
        let png = dir.join(format!("{}.png", spec.name));
        let svg = dir.join(format!("{}.svg", spec.name));
        for (path, output) in [(png, Output::Png), (svg, Output::Svg)] {
            ensure_font().map_err(|message| PlotError::Font {
                path: path.clone(),
                message,
            })?;
            let result = match output {
                Output::Png => draw_figure(
                    BitMapBackend::new(&path, FIGURE_SIZE).into_drawing_area(),
                    &figure,
                    output,
                ),
                Output::Svg => draw_figure(
                    SVGBackend::new(&path, FIGURE_SIZE).into_drawing_area(),
                    &figure,
                    output,
                ),
            };
            result.map_err(|message| PlotError::Draw {
                path: path.clone(),
                message,
            })?;
            written.push(path);
        }
    }
    Ok(written)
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
        let title = if title.trim().is_empty() {
            spec.heading.to_string()
        } else {
            format!("{} — {}", spec.heading, title.trim())
        };
        Self {
            title,
            x_range: time_range(rows.iter().map(|r| r.t)),
            axes,
        }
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
        draw_legend(&legend_area, &shown, output).map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Draws the legend entries of one subplot into its legend column.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    looks: &[Look],
    output: Output,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for (k, look) in looks.iter().enumerate() {
        let y = 24 + 28 * k as i32;
        let sample = [(6.0, f64::from(y)), (46.0, f64::from(y))];
        let runs: Vec<Vec<BackendCoord>> = stroke_runs(&sample, look.stroke, (1.0, 1.0))
            .into_iter()
            .map(|run| {
                run.into_iter()
                    .map(|(x, y)| (x.round() as i32, y.round() as i32))
                    .collect()
            })
            .collect();
        for element in path_elements(&runs, look.style, output) {
            area.draw(&element)?;
        }
        area.draw(&Text::new(
            look.label,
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
        let expected: Vec<PathBuf> = NAMES.iter().map(|n| dir.join(n)).collect();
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
}
