//! The kick figure: how the estimation error died out after a kick, on a log axis
//! against the time since the kick, next to what the observer's error maps predict
//! over the same intervals and the straight line of the rate predicted for the run.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::draw::{
    chart_builder, decade_label, draw_legend, format_tick, horizontal_line_runs, path_elements,
    stroke_runs, style_mesh, Area, ChartFrame, DrawResult, Figure, FigureWriter, LegendEntry,
    Output, Stroke, TickedAxis, CAPTION_FONT, LEGEND_WIDTH,
};
use crate::series::{pixels_per_unit, LogAxis};
use crate::PlotError;

/// What the kick figure draws.
#[derive(Debug, Clone, PartialEq)]
pub struct KickCurves<'a> {
    /// Per cycle from the kick on: time since the kick s, measured error, predicted
    /// error (the observer's maps over the same intervals).
    pub series: &'a [(f64, f64, f64)],
    /// The rate predicted for the run (its observer's own over its intervals), per
    /// second: drawn as a line from the kick's error.
    pub run_rate_per_s: Option<f64>,
    /// The rate fitted and the cycles it was fitted over.
    pub fitted: Option<(f64, usize)>,
    /// The level the fit stopped above (its floor times its margin).
    pub fit_stop: Option<f64>,
}

/// Writes `kick_response.png` and `.svg` into `dir`. Returns the two paths, PNG first.
///
/// # Errors
///
/// [`PlotError::EmptyRecord`] if there is nothing after the kick, and the errors of
/// drawing and writing, naming the file.
pub fn write_kick_figure(
    dir: &Path,
    curves: &KickCurves<'_>,
    title: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    if curves.series.is_empty() {
        return Err(PlotError::EmptyRecord {
            dir: dir.to_path_buf(),
        });
    }
    let mut figures = FigureWriter::create(dir, title)?;
    figures.write(
        "kick_response",
        "Estimation error after a kick",
        &KickFigure::new(curves),
    )?;
    Ok(figures.written)
}

const MEASURED: RGBColor = RGBColor(31, 119, 180);
const PREDICTED: RGBColor = RGBColor(214, 39, 40);
const RUN_RATE: RGBColor = RGBColor(40, 40, 40);
const STOP: RGBColor = RGBColor(150, 150, 150);

struct KickFigure {
    /// Time since the kick, ms.
    x_range: (f64, f64),
    axis: LogAxis,
    /// `(ms, log10 error)`.
    measured: Vec<(f64, f64)>,
    predicted: Vec<(f64, f64)>,
    /// The run's rate's line from the kick's error.
    run_rate: Option<Vec<(f64, f64)>>,
    fitted: Option<(f64, usize)>,
    stop: Option<f64>,
}

impl KickFigure {
    fn new(c: &KickCurves<'_>) -> Self {
        let t0 = c.series[0].0;
        let t_end = c.series.iter().map(|s| s.0 - t0).fold(0.0, f64::max);
        // Show the decay: three times the cycles fitted (50 samples without a fit),
        // at least 5.
        let samples = c.fitted.map_or(50, |(_, cycles)| 3 * cycles).max(5);
        let shown_s = c.series.get(samples).map_or(t_end, |s| s.0 - t0).max(1e-9);
        let shown: Vec<&(f64, f64, f64)> =
            c.series.iter().filter(|s| s.0 - t0 <= shown_s).collect();
        let start = c.series[0].1;
        let line = |rate: f64| -> Vec<(f64, f64)> {
            (0..=50)
                .map(|i| {
                    let t = shown_s * f64::from(i) / 50.0;
                    (t, start * (rate * t).exp())
                })
                .collect()
        };
        let run_line = c.run_rate_per_s.map(line);
        // Down to three decades below the smallest error measured: the prediction
        // falls on below it, to no use.
        let smallest = shown
            .iter()
            .map(|s| s.1)
            .filter(|v| *v > 0.0)
            .fold(f64::INFINITY, f64::min);
        let axis = LogAxis::of(
            shown
                .iter()
                .flat_map(|s| [s.1, s.2])
                .filter(|v| *v > 0.0 && *v >= smallest * 1e-3)
                .chain(c.fit_stop),
        );
        let on_axis = |points: &mut dyn Iterator<Item = (f64, f64)>| -> Vec<(f64, f64)> {
            points
                .filter(|p| p.1.is_finite() && p.1 > 0.0 && !axis.is_clipped(p.1))
                .map(|(t, e)| (t * 1e3, axis.position(e)))
                .collect()
        };
        Self {
            x_range: (0.0, shown_s * 1e3),
            measured: on_axis(&mut shown.iter().map(|s| (s.0 - t0, s.1))),
            predicted: on_axis(&mut shown.iter().map(|s| (s.0 - t0, s.2))),
            run_rate: run_line.map(|l| on_axis(&mut l.into_iter())),
            fitted: c.fitted,
            stop: c.fit_stop.filter(|v| *v > 0.0).map(|v| axis.position(v)),
            axis,
        }
    }
}

impl Figure for KickFigure {
    fn draw_body<DB: DrawingBackend>(&self, body: &Area<DB>, output: Output) -> DrawResult<DB> {
        let width = body.dim_in_pixel().0;
        let (plot_area, legend_area) = body.split_horizontally(width.saturating_sub(LEGEND_WIDTH));
        let (x0, x1) = self.x_range;
        let (y0, y1) = self.axis.range();
        let frame = ChartFrame {
            margin_top: 4,
            margin_right: 12,
            x_label_area: 60,
        };
        let y_ticks = self.axis.ticks(10);
        let y_light: Vec<f64> = (self.axis.floor_decade..=self.axis.top_decade)
            .map(f64::from)
            .filter(|d| !y_ticks.contains(d))
            .collect();
        let x_ticks = nice_ticks(x0, x1);
        let caption = match self.fitted {
            Some((rate, cycles)) => {
                format!("fitted {rate:.1} /s over {cycles} cycles; predicted: the observer's maps over the same intervals")
            }
            None => {
                "no rate fitted; predicted: the observer's maps over the same intervals".to_owned()
            }
        };
        let mut chart = chart_builder(&plot_area, frame)
            .caption(caption, super::draw::font(CAPTION_FONT))
            .build_cartesian_2d(
                TickedAxis::new((x0, x1), x_ticks, Vec::new()),
                TickedAxis::new((y0, y1), y_ticks, y_light),
            )?;
        let mut mesh = chart.configure_mesh();
        style_mesh(&mut mesh)
            .y_desc("|error|, observer's scales")
            .x_desc("time since the kick [ms]")
            .x_label_formatter(&format_tick)
            .y_label_formatter(&decade_label);
        mesh.draw()?;
        let scale = pixels_per_unit(chart.plotting_area().dim_in_pixel(), (x1 - x0, y1 - y0));
        let mut legend = Vec::new();
        let mut draw = |points: &[(f64, f64)],
                        color: RGBColor,
                        stroke: Stroke,
                        label: String,
                        chart: &mut ChartContext<'_, DB, _>|
         -> DrawResult<DB> {
            if points.len() < 2 {
                return Ok(());
            }
            let runs = stroke_runs(points, stroke, scale);
            chart.draw_series(path_elements(&runs, color.stroke_width(2), output))?;
            legend.push(LegendEntry::line(label, color.stroke_width(3), stroke));
            Ok(())
        };
        draw(
            &self.measured,
            MEASURED,
            Stroke::Solid,
            "measured".to_owned(),
            &mut chart,
        )?;
        draw(
            &self.predicted,
            PREDICTED,
            Stroke::Dashed(10.0, 6.0),
            "predicted".to_owned(),
            &mut chart,
        )?;
        if let Some(line) = &self.run_rate {
            draw(
                line,
                RUN_RATE,
                Stroke::Dashed(3.0, 4.0),
                "run's rate".to_owned(),
                &mut chart,
            )?;
        }
        if let Some(stop) = self.stop {
            let runs = horizontal_line_runs((x0, x1), stop, Stroke::Dashed(6.0, 6.0), scale);
            chart.draw_series(path_elements(&runs, STOP.stroke_width(1), output))?;
            legend.push(LegendEntry::line(
                "fit stops",
                STOP.stroke_width(2),
                Stroke::Dashed(6.0, 6.0),
            ));
        }
        draw_legend(&legend_area, &legend, output)
    }
}

/// About six round ticks over `[lo, hi]`.
fn nice_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 6.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * magnitude);
    let mut ticks = Vec::new();
    let mut t = (lo / step).ceil() * step;
    while t <= hi + 1e-9 * step {
        ticks.push(t);
        t += step;
    }
    ticks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{check_files, TempDir};

    #[test]
    fn writes_the_kick_figure_and_refuses_an_empty_one() {
        let series: Vec<(f64, f64, f64)> = (0..200)
            .map(|k| {
                let t = 1.5 + k as f64 * 1e-3;
                let decay = 1.6e-2 * (-600.0 * (t - 1.5)).exp();
                (t, decay + 5e-8, decay)
            })
            .collect();
        let curves = KickCurves {
            series: &series,
            run_rate_per_s: Some(-560.0),
            fitted: Some((-595.5, 16)),
            fit_stop: Some(5e-6),
        };
        let tmp = TempDir::new("kick");
        let written = write_kick_figure(&tmp.0, &curves, "paper - 1000 Hz").expect("drawn");
        check_files(
            &tmp.0,
            &written,
            &["kick_response.png", "kick_response.svg"],
            "paper - 1000 Hz",
        );
        let svg = std::fs::read_to_string(&written[1]).expect("svg");
        assert!(svg.contains("fitted -595.5 /s over 16 cycles"));
        let empty = KickCurves {
            series: &[],
            ..curves
        };
        assert!(matches!(
            write_kick_figure(&tmp.0, &empty, "x"),
            Err(PlotError::EmptyRecord { .. })
        ));
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            nice_ticks(0.0, 30.0),
            vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
        );
        assert_eq!(nice_ticks(0.0, 1.0).len(), 6);
    }
}
