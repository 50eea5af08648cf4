//! The flight figures, the paper's Figures 2-5: one figure per quantity, one
//! subplot per axis, each with the truth, the estimate and the reference.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::draw::{
    chart_builder, draw_end_mark, draw_legend, draw_stacked, format_tick, path_elements,
    stroke_runs, style_mesh, Area, ChartFrame, DrawResult, EndMark, Figure, FigureWriter,
    LegendEntry, Output, Stroke, TickedAxis, LEGEND_WIDTH,
};
use crate::series::{
    decimate_min_max, path_length_px, pixels_per_unit, simplify_segments, time_axis, value_range,
    Segments, TimeAxis, MAX_POINTS_PER_SERIES,
};
use crate::{PlotError, RunEnding};
use quadloop_core::record::TrajectoryRow;

const DEG_PER_RAD: f64 = 180.0 / std::f64::consts::PI;

/// Series whose drawn path is longer than this, px, count as noisy: drawn solid
/// (if dashed) and beneath the others.
const DASHED_MAX_PATH_PX: f64 = 8000.0;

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
///
/// The time axes reach the run's end as `ending` gives it (`RunEnding::default()`:
/// where the record ends), and an early end is marked on each of them.
pub fn write_flight_figures(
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
    for spec in &FIGURES {
        figures.write(
            spec.name,
            spec.heading,
            &FlightFigure::new(spec, rows, ending),
        )?;
    }
    Ok(figures.written)
}

/// Reads one quantity's components out of a row.
type Components = fn(&TrajectoryRow) -> &[f64];

/// What one figure shows: one quantity, its x, y and z (or pitch, roll and yaw)
/// components in three subplots.
struct FigureSpec {
    /// File stem.
    name: &'static str,
    /// Start of the figure's title.
    heading: &'static str,
    /// Y-axis label of each subplot, with units.
    labels: [&'static str; 3],
    /// Factor from the record's unit to the drawn unit.
    scale: f64,
    /// Half the smallest y-span, in the drawn unit (for constant series).
    min_half_span: f64,
    /// The truth, the estimate and the reference, in the order of [`LOOKS`]. The
    /// estimate and the reference of attitude and its rates have no yaw, so those
    /// have two components.
    sources: [Components; 3],
}

/// Half the smallest y-span of a subplot in metres (per second).
const METRE_HALF_SPAN: f64 = 0.01;
/// Half the smallest y-span of a subplot in degrees (per second).
const DEGREE_HALF_SPAN: f64 = 0.05;

const FIGURES: [FigureSpec; 4] = [
    FigureSpec {
        name: "position",
        heading: "Position",
        labels: ["x [m]", "y [m]", "z [m]"],
        scale: 1.0,
        min_half_span: METRE_HALF_SPAN,
        sources: [|r| &r.position, |r| &r.position_hat, |r| &r.position_ref],
    },
    FigureSpec {
        name: "attitude",
        heading: "Attitude",
        labels: ["θ (pitch) [deg]", "φ (roll) [deg]", "ψ (yaw) [deg]"],
        scale: DEG_PER_RAD,
        min_half_span: DEGREE_HALF_SPAN,
        sources: [|r| &r.attitude, |r| &r.attitude_hat, |r| &r.attitude_ref],
    },
    FigureSpec {
        name: "velocity",
        heading: "Velocity",
        labels: ["vx [m/s]", "vy [m/s]", "vz [m/s]"],
        scale: 1.0,
        min_half_span: METRE_HALF_SPAN,
        sources: [|r| &r.velocity, |r| &r.velocity_hat, |r| &r.velocity_ref],
    },
    FigureSpec {
        name: "angular_velocity",
        heading: "Angular velocity",
        labels: ["dθ/dt [deg/s]", "dφ/dt [deg/s]", "dψ/dt [deg/s]"],
        scale: DEG_PER_RAD,
        min_half_span: DEGREE_HALF_SPAN,
        sources: [
            |r| &r.attitude_rate,
            |r| &r.attitude_rate_hat,
            |r| &r.attitude_rate_ref,
        ],
    },
];

/// One series' look: legend label, colour, width and dash pattern.
struct Look {
    label: &'static str,
    style: ShapeStyle,
    stroke: Stroke,
}

/// The looks of the truth, the estimate and the reference, in that order.
const LOOKS: [Look; 3] = [
    Look {
        label: "true",
        style: ShapeStyle {
            color: RGBAColor(31, 119, 180, 1.0),
            filled: false,
            stroke_width: 3,
        },
        stroke: Stroke::Solid,
    },
    Look {
        label: "estimate",
        style: ShapeStyle {
            color: RGBAColor(214, 39, 40, 1.0),
            filled: false,
            stroke_width: 2,
        },
        stroke: Stroke::Dashed(12.0, 7.0),
    },
    Look {
        label: "reference",
        style: ShapeStyle {
            color: RGBAColor(20, 20, 20, 1.0),
            filled: false,
            stroke_width: 2,
        },
        stroke: Stroke::Dashed(3.0, 5.0),
    },
];

/// One subplot, ready to draw.
struct AxisData {
    label: &'static str,
    y_range: (f64, f64),
    /// The truth, the estimate and the reference, decimated; `None` where the
    /// record has no such component.
    series: [Option<Segments>; 3],
}

/// One flight figure, ready to draw into any backend.
struct FlightFigure {
    time: TimeAxis,
    end_mark: Option<EndMark>,
    axes: Vec<AxisData>,
}

impl FlightFigure {
    fn new(spec: &FigureSpec, rows: &[TrajectoryRow], ending: RunEnding) -> Self {
        let axes = spec
            .labels
            .iter()
            .enumerate()
            .map(|(axis, &label)| {
                let series = spec
                    .sources
                    .map(|source| component_series(rows, source, axis, spec.scale));
                let values = series.iter().flatten().flatten().flatten().map(|&(_, y)| y);
                AxisData {
                    label,
                    y_range: value_range(values, spec.min_half_span),
                    series,
                }
            })
            .collect();
        Self {
            time: time_axis(rows.iter().map(|r| r.t), ending.end_s),
            end_mark: ending.end_mark(),
            axes,
        }
    }
}

/// Component `axis` of `source` against time, times `scale`, decimated; `None` if
/// the record has no such component (every row's arrays have the same length, so
/// the first row tells) or no rows.
fn component_series(
    rows: &[TrajectoryRow],
    source: Components,
    axis: usize,
    scale: f64,
) -> Option<Segments> {
    if source(rows.first()?).len() <= axis {
        return None;
    }
    let raw: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.t, source(r)[axis] * scale))
        .collect();
    Some(decimate_min_max(&raw, MAX_POINTS_PER_SERIES))
}

impl Figure for FlightFigure {
    fn draw_body<DB: DrawingBackend>(&self, body: &Area<DB>, output: Output) -> DrawResult<DB> {
        draw_stacked(body, &self.axes, |panel, axis, is_last| {
            self.draw_panel(panel, axis, is_last, output)
        })
    }
}

impl FlightFigure {
    /// Draws one subplot and its legend column into `panel`; only the bottom one
    /// (`is_last`) names the time axis.
    fn draw_panel<DB: DrawingBackend>(
        &self,
        panel: &Area<DB>,
        axis: &AxisData,
        is_last: bool,
        output: Output,
    ) -> DrawResult<DB> {
        let (x0, x1) = self.time.range;
        let (y0, y1) = axis.y_range;
        let width = panel.dim_in_pixel().0;
        let (plot_area, legend_area) = panel.split_horizontally(width.saturating_sub(LEGEND_WIDTH));
        let frame = ChartFrame {
            margin_top: 8,
            margin_right: 12,
            x_label_area: if is_last { 60 } else { 32 },
        };
        let x_spec = TickedAxis::time(&self.time);
        let mut chart = chart_builder(&plot_area, frame).build_cartesian_2d(x_spec, y0..y1)?;
        let mut mesh = chart.configure_mesh();
        style_mesh(&mut mesh)
            .y_desc(axis.label)
            .x_label_formatter(&format_tick)
            .y_labels(6)
            .max_light_lines(1);
        if is_last {
            mesh.x_desc("t [s]");
        }
        mesh.draw()?;

        let scale = pixels_per_unit(chart.plotting_area().dim_in_pixel(), (x1 - x0, y1 - y0));
        let mut shown = Vec::with_capacity(LOOKS.len());
        let mut layers = Vec::with_capacity(LOOKS.len());
        for (segments, look) in axis.series.iter().zip(&LOOKS) {
            let Some(segments) = segments.as_ref().filter(|s| !s.is_empty()) else {
                continue;
            };
            shown.push(LegendEntry::line(look.label, look.style, look.stroke));
            layers.push(stroke_layer(segments, look, scale));
        }
        // Stable: noisy series first, otherwise truth, estimate, reference.
        layers.sort_by_key(|layer| !layer.noisy);
        for layer in &layers {
            chart.draw_series(path_elements(&layer.runs, layer.style, output))?;
        }
        if let Some(mark) = &self.end_mark {
            draw_end_mark(&mut chart, mark, (y0, y1), output)?;
        }
        draw_legend(&legend_area, &shown, output)
    }
}

/// One series as it is drawn: the runs of its stroke, and whether it is noisy.
struct Layer {
    noisy: bool,
    runs: Segments,
    style: ShapeStyle,
}

/// Simplifies `segments` at `scale` (pixels per data unit) and cuts them into the
/// runs `look` strokes.
fn stroke_layer(segments: &[Vec<(f64, f64)>], look: &Look, scale: (f64, f64)) -> Layer {
    let simplified = simplify_segments(segments, scale);
    // A noisy series has a very long path on screen: dashes along it are not
    // legible and each one is an SVG element, so it is drawn solid, and
    // underneath the others so that it does not hide them.
    let noisy = path_length_px(&simplified, scale) > DASHED_MAX_PATH_PX;
    let stroke = if noisy { Stroke::Solid } else { look.stroke };
    let runs = simplified
        .iter()
        .flat_map(|points| stroke_runs(points, stroke, scale))
        .collect();
    Layer {
        noisy,
        runs,
        style: look.style,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;
    use crate::test_support::{check_files, TempDir};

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

    #[test]
    fn writes_all_eight_figures() {
        let tmp = TempDir::new("all");
        let rows = synthetic::flight(3000, 0.005);
        let title = "preset test, 200 Hz";
        let written =
            write_flight_figures(&tmp.0, &rows, title, RunEnding::default()).expect("figures");
        check_outputs(&tmp.0, &written, title);
    }

    #[test]
    fn empty_record_is_an_error() {
        let tmp = TempDir::new("empty");
        let result = write_flight_figures(&tmp.0, &[], "empty", RunEnding::default());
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
        let one = synthetic::flight(1, 0.001);
        let constant = vec![TrajectoryRow::default(); 500];
        let mut wild = synthetic::flight(2000, 0.001);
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
            let written = write_flight_figures(&tmp.0, &rows, title, RunEnding::default())
                .unwrap_or_else(|e| panic!("{tag}: {e}"));
            check_outputs(&tmp.0, &written, title);
        }
    }
}
