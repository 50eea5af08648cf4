//! The latency figures: the histograms' percentile distributions, and the
//! end-to-end latency and the deadline misses over the run.

use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use crate::draw::{
    chart_builder, decade_label, draw_boxed_legend, draw_end_mark, draw_legend, draw_note, font,
    format_tick, horizontal_line_runs, path_elements, style_mesh, style_secondary_axis, Area,
    ChartFrame, DrawResult, EndMark, Figure, FigureWriter, LegendEntry, Output, Stroke, TickedAxis,
    CAPTION_FONT, LEGEND_WIDTH,
};
use crate::series::{
    decimate_min_max, finite_extent, pixels_per_unit, simplify_in_pixels, simplify_segments,
    time_axis, usable_range, value_range, LogAxis, Segments, TimeAxis, MAX_POINTS_PER_SERIES,
    SIMPLIFY_TOLERANCE_PX,
};
use crate::{PlotError, RunEnding};
use quadloop_core::outcome::MissClass;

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
    /// (sample time s, class) per missed cycle.
    pub misses: &'a [(f64, MissClass)],
    /// The deadline, us (drawn as a horizontal line).
    pub deadline_us: f64,
    /// How the run ended: the time axis reaches its end, and an early end is marked.
    pub ending: RunEnding,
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
    let mut figures = FigureWriter::create(dir, title)?;
    figures.write(
        "latency_percentiles",
        "Latency percentiles",
        &PercentileFigure::new(histograms, series.deadline_us),
    )?;
    figures.write(
        "latency_timeline",
        "Latency timeline",
        &TimelineFigure::new(series),
    )?;
    Ok(figures.written)
}

/// Writes `<stem>.png` and `.svg` into `dir`: the percentile distributions of
/// `histograms` on one nines axis, as `latency_percentiles` draws a run's stages (the
/// peer runtimes' bench draws each runtime's loop latency so); `deadline_us` dashed
/// when positive. Returns the two paths, PNG first.
pub fn write_percentile_figure(
    dir: &Path,
    stem: &str,
    histograms: &[NamedHistogram<'_>],
    deadline_us: f64,
    title: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut figures = FigureWriter::create(dir, title)?;
    figures.write(
        stem,
        "Latency percentiles",
        &PercentileFigure::new(histograms, deadline_us),
    )?;
    Ok(figures.written)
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

impl PercentileCurve {
    /// The curve of a non-empty histogram, drawn in `color`; its label gives the
    /// main percentiles, the maximum and the count.
    fn new(named: &NamedHistogram<'_>, color: RGBColor) -> Self {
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
        Self {
            label,
            color,
            points: percentile_points(h),
        }
    }
}

/// The percentile-distribution figure, ready to draw into any backend.
struct PercentileFigure {
    curves: Vec<PercentileCurve>,
    /// The nines axis runs from 0 to this.
    nines: u32,
    /// The latency axis, us: logarithmic, since a 10 ms tail would otherwise squash
    /// everything below p99 into the bottom pixels.
    y_axis: LogAxis,
    /// The deadline, us (timed runs), drawn as a horizontal line.
    deadline: Option<f64>,
    /// Whether some latency is below the axis's floor (0 us), drawn on it.
    clipped: bool,
}

/// At most this many labelled decades on the latency axis.
const MAX_LATENCY_DECADES: usize = 10;

impl PercentileFigure {
    /// The figure of the non-empty `histograms`, with the deadline `deadline_us`
    /// (not finite or not positive: none).
    fn new(histograms: &[NamedHistogram<'_>], deadline_us: f64) -> Self {
        let curves: Vec<PercentileCurve> = histograms
            .iter()
            .filter(|named| !named.histogram.is_empty())
            .enumerate()
            .map(|(k, named)| PercentileCurve::new(named, PALETTE[k % PALETTE.len()]))
            .collect();
        let points = || curves.iter().flat_map(|c| c.points.iter());
        let x_max = points().map(|p| p.0).fold(0.0, f64::max);
        // Without data, show the first few nines so that the axis reads as one.
        let min_nines = if curves.is_empty() { 3.0 } else { 1.0 };
        let nines = ((x_max - 1e-9).ceil().max(min_nines) as u32).min(MAX_NINES);
        let deadline = Some(deadline_us).filter(|d| d.is_finite() && *d > 0.0);
        let y_axis = LogAxis::of(points().map(|p| p.1).chain(deadline));
        let clipped = points().any(|p| y_axis.is_clipped(p.1));
        Self {
            curves,
            nines,
            y_axis,
            deadline,
            clipped,
        }
    }
}

impl Figure for PercentileFigure {
    fn draw_body<DB: DrawingBackend>(&self, body: &Area<DB>, output: Output) -> DrawResult<DB> {
        let x_max = f64::from(self.nines);
        let (y0, y1) = self.y_axis.range();
        let frame = ChartFrame {
            margin_top: 8,
            margin_right: 40,
            x_label_area: 60,
        };
        let y_ticks = self.y_axis.ticks(MAX_LATENCY_DECADES);
        let y_spec = TickedAxis::new((y0, y1), y_ticks, Vec::new());
        let mut chart = chart_builder(body, frame).build_cartesian_2d(0.0..x_max, y_spec)?;
        let x_labels = |x: &f64| nines_tick_label(*x);
        let y_desc = if self.clipped {
            format!(
                "latency [us] (0 drawn at {})",
                decade_label(&f64::from(self.y_axis.floor_decade))
            )
        } else {
            "latency [us]".to_string()
        };
        style_mesh(&mut chart.configure_mesh())
            .x_desc("percentile")
            .y_desc(y_desc)
            .x_labels(self.nines as usize + 1)
            .x_label_formatter(&x_labels)
            .y_label_formatter(&decade_label)
            .x_max_light_lines(0)
            .draw()?;

        let scale = pixels_per_unit(chart.plotting_area().dim_in_pixel(), (x_max, y1 - y0));
        for curve in &self.curves {
            let on_axis: Vec<(f64, f64)> = curve
                .points
                .iter()
                .map(|&(x, us)| (x, self.y_axis.position(us)))
                .collect();
            let points = simplify_in_pixels(&on_axis, scale, SIMPLIFY_TOLERANCE_PX);
            let style = curve.color.stroke_width(3);
            chart.draw_series(path_elements(&[points], style, output))?;
        }
        if let Some(d) = self.deadline {
            let runs = horizontal_line_runs(
                (0.0, x_max),
                self.y_axis.position(d),
                DEADLINE_STROKE,
                scale,
            );
            chart.draw_series(path_elements(&runs, DEADLINE_STYLE, output))?;
        }

        let area = chart.plotting_area().strip_coord_spec();
        if self.curves.is_empty() {
            return draw_note(&area, "no samples");
        }
        // The legend, boxed, in the top left corner, where the curves (rising to
        // the right) leave room.
        let mut entries: Vec<LegendEntry> = self
            .curves
            .iter()
            .map(|c| LegendEntry::line(c.label.clone(), c.color.stroke_width(3), Stroke::Solid))
            .collect();
        if let Some(d) = self.deadline {
            entries.push(LegendEntry::line(
                format!("deadline {} us", fmt_us(d)),
                DEADLINE_STYLE,
                DEADLINE_STROKE,
            ));
        }
        draw_boxed_legend(&area, &entries, output)
    }
}

/// The miss classes, top row first, with their colours.
const MISS_CLASSES: [(MissClass, RGBColor); 4] = [
    (MissClass::StageLate, RGBColor(255, 127, 14)),
    (MissClass::HostStall, RGBColor(148, 103, 189)),
    (MissClass::TickLate, RGBColor(44, 160, 44)),
    (MissClass::Lost, RGBColor(214, 39, 40)),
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
    class: MissClass,
    color: RGBColor,
    /// Finite miss times, s, ascending.
    times: Vec<f64>,
}

/// The timeline figure, ready to draw into any backend.
struct TimelineFigure {
    time: TimeAxis,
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
    /// An early end (failsafe, divergence), marked on both subplots.
    end_mark: Option<EndMark>,
}

impl TimelineFigure {
    fn new(series: &LatencySeries<'_>) -> Self {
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
        let latency_caption = latency_caption(&mut values, deadline);

        let rows = miss_rows(series.misses);
        let mut all_times: Vec<f64> = rows.iter().flat_map(|r| r.times.iter().copied()).collect();
        all_times.sort_by(f64::total_cmp);
        let total_misses = all_times.len();
        let time = time_axis(
            series
                .end_to_end
                .iter()
                .filter(|(_, y)| y.is_finite())
                .map(|&(t, _)| t)
                .chain(all_times.iter().copied()),
            series.ending.end_s,
        );
        let cumulative = decimate_min_max(
            &cumulative_steps(&all_times, time.range),
            MAX_POINTS_PER_SERIES,
        );
        let misses_caption = misses_caption(&rows, total_misses, deadline.is_some());

        Self {
            time,
            latency,
            latency_caption,
            log_y,
            y_range,
            deadline,
            rows,
            cumulative,
            total_misses,
            misses_caption,
            end_mark: series.ending.end_mark(),
        }
    }
}

/// The latency subplot's caption: the count, median and maximum of the finite
/// `values` (reordered in finding the median), and how many exceed the deadline.
fn latency_caption(values: &mut [f64], deadline: Option<f64>) -> String {
    if values.is_empty() {
        return "End-to-end latency: no samples".to_string();
    }
    let n = values.len();
    let late = deadline.map(|d| values.iter().filter(|&&v| v > d).count());
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (_, median, _) = values.select_nth_unstable_by(n / 2, f64::total_cmp);
    let mut caption = format!(
        "End-to-end latency: {n} cycles, median {} us, max {} us",
        fmt_us(*median),
        fmt_us(max)
    );
    if let (Some(late), Some(d)) = (late, deadline) {
        caption.push_str(&format!(", {late} over the {} us deadline", fmt_us(d)));
    }
    caption
}

/// The rows of the miss subplot, one per class in [`MISS_CLASSES`] order, each with
/// its finite miss times in ascending order.
fn miss_rows(misses: &[(f64, MissClass)]) -> Vec<MissRow> {
    let mut rows: Vec<MissRow> = MISS_CLASSES
        .iter()
        .map(|&(class, color)| MissRow {
            class,
            color,
            times: misses
                .iter()
                .filter(|&&(t, c)| c == class && t.is_finite())
                .map(|&(t, _)| t)
                .collect(),
        })
        .collect();
    for row in &mut rows {
        row.times.sort_by(f64::total_cmp);
    }
    rows
}

/// The cumulative miss count as a step function over `x_range`: 0 at the start,
/// one step up at each of the ascending `times`, the total at the end.
fn cumulative_steps(times: &[f64], x_range: (f64, f64)) -> Vec<(f64, f64)> {
    let mut steps = Vec::with_capacity(2 * times.len() + 2);
    steps.push((x_range.0, 0.0));
    for (i, &t) in times.iter().enumerate() {
        steps.push((t, i as f64));
        steps.push((t, (i + 1) as f64));
    }
    steps.push((x_range.1, times.len() as f64));
    steps
}

/// The miss subplot's caption: the total and the count per class, or why there are none.
fn misses_caption(rows: &[MissRow], total_misses: usize, has_deadline: bool) -> String {
    if total_misses == 0 && !has_deadline {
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
    }
}

impl TimelineFigure {
    /// Draws the latency subplot into `area`, with the y-axis `y_spec`.
    fn draw_latency<DB, Y>(&self, area: &Area<DB>, y_spec: Y, output: Output) -> DrawResult<DB>
    where
        DB: DrawingBackend,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let (x0, x1) = self.time.range;
        let frame = ChartFrame {
            margin_top: 4,
            margin_right: 12 + RIGHT_AXIS_WIDTH,
            x_label_area: 36,
        };
        let mut chart = chart_builder(area, frame)
            .caption(&self.latency_caption, font(CAPTION_FONT))
            .build_cartesian_2d(self.x_spec(), y_spec)?;
        style_mesh(&mut chart.configure_mesh())
            .y_desc("end-to-end latency [us]")
            .x_label_formatter(&format_tick)
            .y_label_formatter(&format_tick)
            .y_labels(8)
            .max_light_lines(1)
            .draw()?;

        // Simplify in pixel space: on a log axis that is linear in log10(y).
        let log_y = self.log_y;
        let to_axis = |y: f64| if log_y { y.log10() } else { y };
        let from_axis = |v: f64| if log_y { 10f64.powf(v) } else { v };
        let (y0, y1) = self.y_range;
        let scale = pixels_per_unit(
            chart.plotting_area().dim_in_pixel(),
            (x1 - x0, to_axis(y1) - to_axis(y0)),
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
            let runs = horizontal_line_runs((x0, x1), d, DEADLINE_STROKE, scale);
            chart.draw_series(path_elements(&runs, DEADLINE_STYLE, output))?;
        }
        if let Some(mark) = &self.end_mark {
            draw_end_mark(&mut chart, mark, (y0, y1), output)?;
        }
        if self.latency.is_empty() {
            draw_note(&chart.plotting_area().strip_coord_spec(), "no samples")?;
        }
        Ok(())
    }

    /// Draws the miss subplot into `area`: a row of ticks per class and, on the
    /// right-hand axis, the cumulative count.
    fn draw_misses<DB: DrawingBackend>(&self, area: &Area<DB>, output: Output) -> DrawResult<DB> {
        let (x0, x1) = self.time.range;
        let n_rows = self.rows.len().max(1);
        let cum_max = (self.total_misses as f64 * 1.08).max(1.0);
        let frame = ChartFrame {
            margin_top: 4,
            margin_right: 12,
            x_label_area: 60,
        };
        let mut chart = chart_builder(area, frame)
            .caption(&self.misses_caption, font(CAPTION_FONT))
            .right_y_label_area_size(RIGHT_AXIS_WIDTH)
            .build_cartesian_2d(self.x_spec(), -0.5..n_rows as f64 - 0.5)?
            .set_secondary_coord(x0..x1, 0.0..cum_max);
        let row_label = |y: &f64| self.row_label(*y);
        let count_label = |v: &f64| {
            if v.fract() == 0.0 {
                format!("{v:.0}")
            } else {
                String::new()
            }
        };
        style_mesh(&mut chart.configure_mesh())
            .x_desc("t [s]")
            .x_label_formatter(&format_tick)
            .y_labels(n_rows)
            .y_label_formatter(&row_label)
            .y_max_light_lines(0)
            .x_max_light_lines(1)
            .draw()?;
        style_secondary_axis(&mut chart.configure_secondary_axes())
            .y_desc("cumulative misses")
            .y_labels(6)
            .y_label_formatter(&count_label)
            .draw()?;

        // One tick per class and pixel column with a miss.
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let px_per_s = f64::from(w) / (x1 - x0);
        for (r, row) in self.rows.iter().enumerate() {
            let y = (n_rows - 1 - r) as f64;
            let ticks = miss_ticks(&row.times, y, x0, px_per_s);
            chart.draw_series(path_elements(&ticks, row.color.stroke_width(2), output))?;
        }

        let cumulative = simplify_segments(&self.cumulative, (px_per_s, f64::from(h) / cum_max));
        chart.draw_secondary_series(path_elements(&cumulative, CUMULATIVE_STYLE, output))?;
        if let Some(mark) = &self.end_mark {
            draw_end_mark(&mut chart, mark, (-0.5, n_rows as f64 - 0.5), output)?;
        }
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

    /// The time axis both subplots share, with its ticks.
    fn x_spec(&self) -> TickedAxis {
        TickedAxis::time(&self.time)
    }

    /// The miss subplot's y-axis label at `y`: row r from the top sits at
    /// `y = rows - 1 - r` and is labelled with its class; other positions get none.
    fn row_label(&self, y: f64) -> String {
        let n_rows = self.rows.len().max(1);
        let r = y.round();
        if (y - r).abs() > 1e-6 || r < 0.0 {
            return String::new();
        }
        (n_rows - 1)
            .checked_sub(r as usize)
            .and_then(|k| self.rows.get(k))
            .map(|row| row.class.to_string())
            .unwrap_or_default()
    }

    /// The legend entries of the latency subplot: the series it draws.
    fn latency_legend(&self) -> Vec<LegendEntry> {
        let mut entries = Vec::with_capacity(2);
        if !self.latency.is_empty() {
            entries.push(LegendEntry::line(
                "end-to-end",
                LATENCY_STYLE.stroke_width(2),
                Stroke::Solid,
            ));
        }
        if self.deadline.is_some() {
            entries.push(LegendEntry::line(
                "deadline",
                DEADLINE_STYLE,
                DEADLINE_STROKE,
            ));
        }
        entries
    }

    /// The legend entries of the miss subplot: a tick per class, and the cumulative count.
    fn misses_legend(&self) -> Vec<LegendEntry> {
        self.rows
            .iter()
            .map(|row| LegendEntry::tick(row.class.to_string(), row.color.stroke_width(3)))
            .chain([LegendEntry::line(
                "cumulative",
                CUMULATIVE_STYLE,
                Stroke::Solid,
            )])
            .collect()
    }
}

/// The tick marks of one miss row at height `y`: one per pixel column (at
/// `px_per_s` from time `x0`) holding any of the ascending `times`.
fn miss_ticks(times: &[f64], y: f64, x0: f64, px_per_s: f64) -> Segments {
    let mut last_column = None;
    let mut ticks = Vec::new();
    for &t in times {
        let column = ((t - x0) * px_per_s).round();
        if last_column != Some(column) {
            last_column = Some(column);
            ticks.push(vec![(t, y - 0.32), (t, y + 0.32)]);
        }
    }
    ticks
}

impl Figure for TimelineFigure {
    fn draw_body<DB: DrawingBackend>(&self, body: &Area<DB>, output: Output) -> DrawResult<DB> {
        let (w, h) = body.dim_in_pixel();
        let (top, bottom) = body.split_vertically(h * 56 / 100);
        let plot_width = w.saturating_sub(LEGEND_WIDTH);

        let (plot, legend) = top.split_horizontally(plot_width);
        let (y0, y1) = self.y_range;
        if self.log_y {
            self.draw_latency(&plot, (y0..y1).log_scale(), output)?;
        } else {
            self.draw_latency(&plot, y0..y1, output)?;
        }
        draw_legend(&legend, &self.latency_legend(), output)?;

        let (plot, legend) = bottom.split_horizontally(plot_width);
        self.draw_misses(&plot, output)?;
        draw_legend(&legend, &self.misses_legend(), output)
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
    use crate::synthetic;
    use crate::test_support::{check_files, TempDir};
    use quadloop_core::outcome::RunStatus;

    const LATENCY_NAMES: [&str; 4] = [
        "latency_percentiles.png",
        "latency_percentiles.svg",
        "latency_timeline.png",
        "latency_timeline.svg",
    ];

    fn histogram() -> hdrhistogram::Histogram<u64> {
        synthetic::latency_histogram().expect("bounds")
    }

    fn lognormal_histogram(
        seed: u64,
        n: usize,
        median_us: f64,
        sigma: f64,
    ) -> hdrhistogram::Histogram<u64> {
        synthetic::lognormal_histogram(seed, n, median_us, sigma).expect("bounds")
    }

    fn named<'a>(
        label: &'a str,
        histogram: &'a hdrhistogram::Histogram<u64>,
    ) -> NamedHistogram<'a> {
        NamedHistogram { label, histogram }
    }

    #[test]
    fn writes_the_four_latency_figures() {
        let tmp = TempDir::new("latency");
        let a = lognormal_histogram(1, 10_000, 180.0, 0.25);
        let b = lognormal_histogram(2, 10_000, 40.0, 0.6);
        let empty = histogram();
        let histograms = [
            named("end-to-end", &a),
            named("controller", &b),
            named("unused", &empty),
        ];
        let (end_to_end, misses) = synthetic::latency_series(20_000, 180.0);
        assert!(misses.len() >= 6, "{misses:?}");
        // A run that ended in failsafe a little after its last judged cycle.
        let end_s = end_to_end.last().map_or(1.0, |&(t, _)| t) + 0.25;
        let series = LatencySeries {
            end_to_end: &end_to_end,
            misses: &misses,
            deadline_us: 1000.0,
            ending: RunEnding {
                end_s: Some(end_s),
                early: Some(RunStatus::Failsafe),
            },
        };
        let title = "preset test, 1000 Hz";
        let written = write_latency_figures(&tmp.0, &histograms, &series, title).expect("figures");
        check_files(&tmp.0, &written, &LATENCY_NAMES, title);
        let svg = std::fs::read_to_string(&written[1]).expect("svg");
        assert!(svg.contains("end-to-end: p50") && svg.contains("controller: p50"));
        assert!(!svg.contains("unused"), "empty histograms are left out");
        assert!(svg.contains("99.9%"));
        // The timeline reaches the end and marks it on both subplots.
        let timeline = std::fs::read_to_string(&written[3]).expect("svg");
        let mark = format!("failsafe at {end_s:.3} s");
        assert_eq!(timeline.matches(&mark).count(), 2, "{mark}");
        assert!(TimelineFigure::new(&series).time.range.1 >= end_s);
    }

    #[test]
    fn the_percentile_figure_alone_draws_each_histogram_under_its_stem() {
        let tmp = TempDir::new("percentiles-alone");
        let a = lognormal_histogram(3, 5_000, 90.0, 0.3);
        let b = lognormal_histogram(4, 5_000, 180.0, 0.8);
        let histograms = [named("quadloop", &a), named("zenoh", &b)];
        let written =
            write_percentile_figure(&tmp.0, "latency_1000hz", &histograms, 1000.0, "1000 Hz")
                .expect("figure");
        check_files(
            &tmp.0,
            &written,
            &["latency_1000hz.png", "latency_1000hz.svg"],
            "1000 Hz",
        );
        let svg = std::fs::read_to_string(&written[1]).expect("svg");
        assert!(svg.contains("quadloop: p50") && svg.contains("zenoh: p50"));
        assert!(svg.contains("deadline 1000 us"));
    }

    #[test]
    fn a_timeline_without_a_deadline_says_its_misses_were_not_judged() {
        let (end_to_end, _) = synthetic::latency_series(2_000, 13.0);
        // The panel's caption and its note.
        let not_judged = ["Deadline misses: not judged", "no deadline: not judged"];
        let none = ["Deadline misses: none", "no deadline misses"];
        for (deadline_us, says, not) in [(f64::NAN, not_judged, none), (1000.0, none, not_judged)] {
            let tmp = TempDir::new("no-deadline");
            let series = LatencySeries {
                end_to_end: &end_to_end,
                misses: &[],
                deadline_us,
                ending: crate::RunEnding::default(),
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
            (f64::NAN, MissClass::Lost),
            (2.5, MissClass::TickLate),
            (f64::INFINITY, MissClass::Lost),
            (1.5, MissClass::Lost),
        ];
        let nan_series = vec![(f64::NAN, f64::NAN); 100];
        fn series<'a>(
            end_to_end: &'a [(f64, f64)],
            misses: &'a [(f64, MissClass)],
            deadline_us: f64,
        ) -> LatencySeries<'a> {
            LatencySeries {
                end_to_end,
                misses,
                deadline_us,
                ending: crate::RunEnding::default(),
            }
        }
        let cases: Vec<(&str, Vec<NamedHistogram<'_>>, LatencySeries<'_>)> = vec![
            ("none", vec![], series(&[], &[], 1000.0)),
            (
                "all-empty",
                vec![named("a", &empty)],
                series(&[], &[(1.0, MissClass::Lost)], f64::NAN),
            ),
            (
                "degenerate",
                vec![
                    named("zeros", &zeros),
                    named("one", &one),
                    named("huge", &huge),
                ],
                series(&wild_series, &wild_misses, -1.0),
            ),
            (
                "nan",
                vec![named("one", &one)],
                series(&nan_series, &[], f64::INFINITY),
            ),
            (
                "single",
                vec![],
                series(&[(5.0, 100.0)], &[(5.0, MissClass::StageLate)], 1e300),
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
        let figure = PercentileFigure::new(&[named("h", &h)], f64::NAN);
        assert!(figure.nines >= 4 && figure.nines <= 5, "{}", figure.nines);
        // The log axis holds every point, the smallest above its floor.
        let (floor, top) = figure.y_axis.range();
        assert!(y_last.log10() < top, "{top} {y_last}");
        assert!(floor <= points[0].1.log10(), "{floor} {:?}", points[0]);
        assert!(!figure.clipped && figure.deadline.is_none());
    }

    #[test]
    fn the_percentile_axis_is_logarithmic_and_holds_the_deadline() {
        let h = lognormal_histogram(4, 10_000, 20.0, 0.3);
        let with_deadline = PercentileFigure::new(&[named("h", &h)], 50_000.0);
        assert_eq!(with_deadline.deadline, Some(50_000.0));
        let (_, top) = with_deadline.y_axis.range();
        assert!(
            top > 50_000f64.log10(),
            "the deadline is on the axis: {top}"
        );
        let (floor, _) = with_deadline.y_axis.range();
        assert!(
            floor <= 1.0,
            "a decade that small latencies read on: {floor}"
        );
        for no_deadline in [f64::NAN, 0.0, -1.0, f64::INFINITY] {
            assert_eq!(
                PercentileFigure::new(&[named("h", &h)], no_deadline).deadline,
                None
            );
        }
        let mut zeros = histogram();
        zeros.record(0).expect("zero");
        zeros.record(5_000).expect("5 us");
        let figure = PercentileFigure::new(&[named("zeros", &zeros)], f64::NAN);
        assert!(figure.clipped, "a 0 us latency is drawn on the floor");
        assert!(10f64.powf(figure.y_axis.range().0) > 0.0);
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
}
