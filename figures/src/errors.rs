//! The error figure: what the flight figures cannot show at their scale, the
//! tracking error (true minus reference position) and the estimation errors
//! (estimated minus true position and velocity), per axis against time, as
//! |error| on logarithmic axes: estimation errors span 1e-16 to 1e-3.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::draw::{
    chart_builder, decade_label, draw_end_mark, draw_legend, draw_stacked, format_tick,
    path_elements, style_mesh, Area, ChartFrame, DrawResult, EndMark, Figure, FigureWriter,
    LegendEntry, Output, Stroke, TickedAxis, CAPTION_FONT, LEGEND_WIDTH,
};
use crate::series::{
    decimate_min_max, pixels_per_unit, simplify_segments, time_axis, LogAxis, Segments, TimeAxis,
    MAX_POINTS_PER_SERIES,
};
use crate::{PlotError, RunEnding};
use quadloop_core::record::TrajectoryRow;

/// Writes `errors.png` and `errors.svg` into `dir` (created if needed): three
/// subplots, the tracking error, the position estimation error and the velocity
/// estimation error, each |error| per axis on a log axis. Values below an
/// axis's floor, exact zeros among them, are drawn on the floor, and the subplot's
/// caption says how many. The time axes reach `ending`'s end and mark an early end.
/// Returns the two paths, PNG first.
///
/// # Errors
///
/// [`PlotError::EmptyRecord`] if `rows` is empty, [`PlotError::CreateDir`] if `dir`
/// cannot be created, and [`PlotError::Font`] or [`PlotError::Draw`] naming the
/// file that could not be drawn or written.
pub fn write_error_figures(
    dir: &Path,
    rows: &[TrajectoryRow],
    title: &str,
    ending: RunEnding,
) -> Result<Vec<PathBuf>, PlotError> {
    if rows.is_empty() {
        return Err(PlotError::EmptyRecord {
            dir: dir.to_path_buf(),
        });
    }
    let mut figures = FigureWriter::create(dir, title)?;
    figures.write(
        "errors",
        "Tracking and estimation errors",
        &ErrorFigure::new(rows, ending),
    )?;
    Ok(figures.written)
}

/// Reads one per-axis quantity out of a row.
type Vector = fn(&TrajectoryRow) -> &[f64; 3];

/// What one subplot shows: |minuend - subtrahend| per axis.
struct PanelSpec {
    /// The subplot's caption: which error, and its sign convention.
    caption: &'static str,
    /// Y-axis label, with the unit.
    label: &'static str,
    minuend: Vector,
    subtrahend: Vector,
}

const PANELS: [PanelSpec; 3] = [
    PanelSpec {
        caption: "Tracking error |true - reference|",
        label: "position [m]",
        minuend: |r| &r.position,
        subtrahend: |r| &r.position_ref,
    },
    PanelSpec {
        caption: "Position estimation error |estimate - true|",
        label: "position [m]",
        minuend: |r| &r.position_hat,
        subtrahend: |r| &r.position,
    },
    PanelSpec {
        caption: "Velocity estimation error |estimate - true|",
        label: "velocity [m/s]",
        minuend: |r| &r.velocity_hat,
        subtrahend: |r| &r.velocity,
    },
];

/// The looks of the x, y and z components, in that order.
const AXIS_LOOKS: [(&str, RGBColor); 3] = [
    ("x", RGBColor(31, 119, 180)),
    ("y", RGBColor(255, 127, 14)),
    ("z", RGBColor(44, 160, 44)),
];

/// At most this many labelled decades per subplot (about 270 px high).
const MAX_DECADE_TICKS: usize = 8;

/// `(t, |minuend - subtrahend|)` of every row, per axis x, y and z.
fn abs_error_series(
    rows: &[TrajectoryRow],
    minuend: Vector,
    subtrahend: Vector,
) -> [Vec<(f64, f64)>; 3] {
    std::array::from_fn(|axis| {
        rows.iter()
            .map(|r| (r.t, (minuend(r)[axis] - subtrahend(r)[axis]).abs()))
            .collect()
    })
}

/// How many finite values a log axis draws on its floor instead of where they are.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Clipped {
    /// Exactly 0: no place on a log axis at all.
    zeros: usize,
    /// Positive but below the floor (the axis is at most
    /// [`super::series::MAX_LOG_DECADES`] wide).
    below_floor: usize,
    /// Finite values in all.
    finite: usize,
}

impl Clipped {
    fn count(values: impl Iterator<Item = f64>, axis: &LogAxis) -> Self {
        let mut clipped = Self::default();
        for v in values.filter(|v| v.is_finite()) {
            clipped.finite += 1;
            if v == 0.0 {
                clipped.zeros += 1;
            } else if axis.is_clipped(v) {
                clipped.below_floor += 1;
            }
        }
        clipped
    }

    /// What the caption says of them, starting with a separator; empty if none.
    fn note(&self, axis: &LogAxis) -> String {
        let floor = decade_label(&f64::from(axis.floor_decade));
        if self.finite > 0 && self.zeros == self.finite {
            return format!(": all exactly 0, drawn on the axis floor ({floor})");
        }
        let mut parts = Vec::new();
        if self.zeros > 0 {
            parts.push(format!("{} values exactly 0", self.zeros));
        }
        if self.below_floor > 0 {
            parts.push(format!("{} below {floor}", self.below_floor));
        }
        if parts.is_empty() {
            return String::new();
        }
        format!(
            ": {}, drawn on the axis floor ({floor})",
            parts.join(" and ")
        )
    }
}

/// One subplot, ready to draw.
struct ErrorPanel {
    caption: String,
    label: &'static str,
    axis: LogAxis,
    /// x, y and z as `(t, log10 |error|)` clipped to the axis, decimated.
    series: [Segments; 3],
}

impl ErrorPanel {
    fn new(spec: &PanelSpec, rows: &[TrajectoryRow]) -> Self {
        let errors = abs_error_series(rows, spec.minuend, spec.subtrahend);
        let values = || errors.iter().flatten().map(|&(_, e)| e);
        let axis = LogAxis::of(values());
        let clipped = Clipped::count(values(), &axis);
        // Decimated after the log: min-max buckets then keep the extremes of what is
        // drawn (the log and the clipping keep the order of values).
        let series = errors.map(|points| {
            let on_axis: Vec<(f64, f64)> =
                points.iter().map(|&(t, e)| (t, axis.position(e))).collect();
            decimate_min_max(&on_axis, MAX_POINTS_PER_SERIES)
        });
        Self {
            caption: format!("{}{}", spec.caption, clipped.note(&axis)),
            label: spec.label,
            axis,
            series,
        }
    }
}

/// The error figure, ready to draw into any backend.
struct ErrorFigure {
    time: TimeAxis,
    end_mark: Option<EndMark>,
    panels: Vec<ErrorPanel>,
}

impl ErrorFigure {
    fn new(rows: &[TrajectoryRow], ending: RunEnding) -> Self {
        Self {
            time: time_axis(rows.iter().map(|r| r.t), ending.end_s),
            end_mark: ending.end_mark(),
            panels: PANELS
                .iter()
                .map(|spec| ErrorPanel::new(spec, rows))
                .collect(),
        }
    }
}

impl Figure for ErrorFigure {
    fn draw_body<DB: DrawingBackend>(&self, body: &Area<DB>, output: Output) -> DrawResult<DB> {
        draw_stacked(body, &self.panels, |area, panel, is_last| {
            self.draw_panel(area, panel, is_last, output)
        })
    }
}

impl ErrorFigure {
    /// Draws one subplot and its legend column into `area`; only the bottom one
    /// (`is_last`) names the time axis.
    fn draw_panel<DB: DrawingBackend>(
        &self,
        area: &Area<DB>,
        panel: &ErrorPanel,
        is_last: bool,
        output: Output,
    ) -> DrawResult<DB> {
        let (x0, x1) = self.time.range;
        let (y0, y1) = panel.axis.range();
        let width = area.dim_in_pixel().0;
        let (plot_area, legend_area) = area.split_horizontally(width.saturating_sub(LEGEND_WIDTH));
        let frame = ChartFrame {
            margin_top: 4,
            margin_right: 12,
            x_label_area: if is_last { 60 } else { 32 },
        };
        let y_ticks = panel.axis.ticks(MAX_DECADE_TICKS);
        // The decades left unlabelled get light grid lines.
        let y_light: Vec<f64> = (panel.axis.floor_decade..=panel.axis.top_decade)
            .map(f64::from)
            .filter(|d| !y_ticks.contains(d))
            .collect();
        let x_spec = TickedAxis::time(&self.time);
        let y_spec = TickedAxis::new((y0, y1), y_ticks, y_light);
        let mut chart = chart_builder(&plot_area, frame)
            .caption(&panel.caption, super::draw::font(CAPTION_FONT))
            .build_cartesian_2d(x_spec, y_spec)?;
        let mut mesh = chart.configure_mesh();
        style_mesh(&mut mesh)
            .y_desc(panel.label)
            .x_label_formatter(&format_tick)
            .y_label_formatter(&decade_label);
        if is_last {
            mesh.x_desc("t [s]");
        }
        mesh.draw()?;

        let scale = pixels_per_unit(chart.plotting_area().dim_in_pixel(), (x1 - x0, y1 - y0));
        let mut legend = Vec::with_capacity(AXIS_LOOKS.len());
        for (segments, &(name, color)) in panel.series.iter().zip(&AXIS_LOOKS) {
            if segments.is_empty() {
                continue;
            }
            let style = color.stroke_width(2);
            let runs = simplify_segments(segments, scale);
            chart.draw_series(path_elements(&runs, style, output))?;
            legend.push(LegendEntry::line(
                name,
                color.stroke_width(3),
                Stroke::Solid,
            ));
        }
        if let Some(mark) = &self.end_mark {
            draw_end_mark(&mut chart, mark, (y0, y1), output)?;
        }
        draw_legend(&legend_area, &legend, output)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;
    use crate::test_support::{check_files, TempDir};
    use quadloop_core::outcome::RunStatus;

    #[test]
    fn error_series_are_the_absolute_differences_per_axis() {
        let rows = synthetic::flight(200, 0.01);
        let [tracking, position, velocity] =
            PANELS.map(|spec| abs_error_series(&rows, spec.minuend, spec.subtrahend));
        for (k, row) in rows.iter().enumerate() {
            let t = row.t;
            // synthetic::flight: x and y on the reference, z climbing to it.
            assert_eq!(tracking[0][k], (t, 0.0));
            assert_eq!(tracking[1][k], (t, 0.0));
            assert!((tracking[2][k].1 - (-t).exp()).abs() < 1e-12, "{k}");
            let err = 0.3 * (-5.0 * t).exp();
            assert!((position[0][k].1 - err).abs() < 1e-12, "{k}");
            assert!((position[1][k].1 - err).abs() < 1e-12, "{k}");
            assert!((velocity[0][k].1 - 3.0 * err).abs() < 1e-12, "{k}");
            assert!(velocity[1][k].1 == 0.0, "{k}");
        }
        let mut swapped = rows[5];
        std::mem::swap(&mut swapped.position, &mut swapped.position_ref);
        let back = abs_error_series(&[swapped], PANELS[0].minuend, PANELS[0].subtrahend);
        assert_eq!(
            back[2][0], tracking[2][5],
            "the absolute value drops the sign"
        );
    }

    #[test]
    fn zeros_are_counted_and_said_to_be_on_the_floor() {
        let values = [0.0, 0.0, 2e-16, 3e-3, f64::NAN];
        let axis = LogAxis::of(values.into_iter());
        let clipped = Clipped::count(values.into_iter(), &axis);
        assert_eq!(
            clipped,
            Clipped {
                zeros: 2,
                below_floor: 0,
                finite: 4
            }
        );
        assert_eq!(
            clipped.note(&axis),
            ": 2 values exactly 0, drawn on the axis floor (1e-17)"
        );
        let zeros = [0.0; 4];
        let axis = LogAxis::of(zeros.into_iter());
        let note = Clipped::count(zeros.into_iter(), &axis).note(&axis);
        assert_eq!(note, ": all exactly 0, drawn on the axis floor (1e-16)");
        let plain = [1e-6, 1e-3];
        let axis = LogAxis::of(plain.into_iter());
        assert_eq!(Clipped::count(plain.into_iter(), &axis).note(&axis), "");
    }

    #[test]
    fn writes_errors_png_and_svg_also_for_degenerate_records() {
        let title = "preset test, 100 Hz";
        let mut wild = synthetic::flight(500, 0.01);
        wild[3].position_hat[0] = f64::NAN;
        wild[4].velocity[1] = f64::INFINITY;
        wild[5].position_ref[2] = f64::MAX;
        wild[6].t = f64::NAN;
        let cases = [
            ("smooth", synthetic::flight(3000, 0.005)),
            ("one", synthetic::flight(1, 0.001)),
            ("zero", vec![TrajectoryRow::default(); 100]),
            ("wild", wild),
        ];
        for (tag, rows) in cases {
            let tmp = TempDir::new(tag);
            let ending = RunEnding {
                end_s: Some(2.5),
                early: Some(RunStatus::Failsafe),
            };
            let written = write_error_figures(&tmp.0, &rows, title, ending)
                .unwrap_or_else(|e| panic!("{tag}: {e}"));
            check_files(&tmp.0, &written, &["errors.png", "errors.svg"], title);
            let svg = std::fs::read_to_string(&written[1]).expect("svg");
            assert!(
                svg.contains("failsafe at 2.500 s"),
                "{tag}: the end is marked"
            );
        }
        let tmp = TempDir::new("errors-empty");
        let result = write_error_figures(&tmp.0, &[], title, RunEnding::default());
        assert!(matches!(result, Err(PlotError::EmptyRecord { .. })));
    }
}
