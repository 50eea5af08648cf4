//! The drawing base both families of figures share: the embedded font, writing a
//! figure as PNG and SVG, the chart frame and mesh look, dashed strokes, legends
//! and notes.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::chart::{MeshStyle, SecondaryMeshStyle};
use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::series::TimeAxis;
use crate::PlotError;

/// Size of every figure, px.
const FIGURE_SIZE: (u32, u32) = (1200, 900);

/// The font family the embedded font is registered under. Registering it as the
/// generic `sans-serif` family also makes the SVGs name a family every viewer has.
const FONT_FAMILY: &str = "sans-serif";

/// DejaVu Sans 2.37, embedded so that no system font lookup is needed; see
/// `figures/assets/DejaVuSans-LICENSE.txt`.
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// A pixel position in a drawing area.
type BackendCoord = (i32, i32);

/// What drawing into backend `DB` returns.
pub(super) type DrawResult<DB> =
    Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Width of the legend column to the right of a subplot, px.
pub(super) const LEGEND_WIDTH: u32 = 165;

/// Vertical distance between legend entries, px.
const LEGEND_ROW_PX: i32 = 28;

/// Width of every chart's y-axis label area, px.
const Y_LABEL_AREA_PX: u32 = 100;

const GRID_BOLD_COLOR: RGBColor = RGBColor(205, 205, 205);
const GRID_LIGHT_COLOR: RGBColor = RGBColor(238, 238, 238);
const AXIS_COLOR: RGBColor = RGBColor(60, 60, 60);
const NOTE_COLOR: RGBColor = RGBColor(110, 110, 110);

/// Font size of a figure's title, px.
pub(super) const TITLE_FONT: u32 = 30;
/// Font size of subplot captions and axis descriptions, px.
pub(super) const CAPTION_FONT: u32 = 20;
/// Font size of tick labels, px.
const TICK_FONT: u32 = 17;

/// Which output a figure is drawn for.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Output {
    Png,
    Svg,
}

/// A drawing area in pixels, as figures and subplots are drawn into.
pub(super) type Area<DB> = DrawingArea<DB, Shift>;

/// A figure that can be drawn into any plotters backend.
pub(super) trait Figure {
    /// Draws the figure's content into `body`, the area below its title.
    fn draw_body<DB: DrawingBackend>(&self, body: &Area<DB>, output: Output) -> DrawResult<DB>;
}

/// Draws `panels` stacked in `body`, one row each, top first; `draw` gets each panel's
/// area, the panel, and whether it is the bottom one (which names the time axis).
pub(super) fn draw_stacked<DB: DrawingBackend, P>(
    body: &Area<DB>,
    panels: &[P],
    mut draw: impl FnMut(&Area<DB>, &P, bool) -> DrawResult<DB>,
) -> DrawResult<DB> {
    let areas = body.split_evenly((panels.len(), 1));
    let last = areas.len().saturating_sub(1);
    for (i, (area, panel)) in areas.iter().zip(panels).enumerate() {
        draw(area, panel, i == last)?;
    }
    Ok(())
}

/// Writes figures, each as PNG and SVG, into one folder and keeps the paths written.
pub(super) struct FigureWriter<'a> {
    dir: &'a Path,
    /// The caller's part of every figure's title.
    title: &'a str,
    /// The files written so far, in order.
    pub(super) written: Vec<PathBuf>,
}

impl<'a> FigureWriter<'a> {
    /// Creates `dir` (with its parents) for figures whose titles end in `title`.
    pub(super) fn create(dir: &'a Path, title: &'a str) -> Result<Self, PlotError> {
        std::fs::create_dir_all(dir).map_err(|source| PlotError::CreateDir {
            dir: dir.to_path_buf(),
            source,
        })?;
        Ok(Self {
            dir,
            title,
            written: Vec::new(),
        })
    }

    /// Writes `figure`, titled `heading` and the caller's title, as `<stem>.png`
    /// and `<stem>.svg`.
    pub(super) fn write(
        &mut self,
        stem: &str,
        heading: &str,
        figure: &impl Figure,
    ) -> Result<(), PlotError> {
        let title = full_title(heading, self.title);
        let png = self.dir.join(format!("{stem}.png"));
        let svg = self.dir.join(format!("{stem}.svg"));
        for (path, output) in [(png, Output::Png), (svg, Output::Svg)] {
            ensure_font().map_err(|message| PlotError::Font {
                path: path.clone(),
                message,
            })?;
            let result = match output {
                Output::Png => render(
                    figure,
                    &title,
                    BitMapBackend::new(&path, FIGURE_SIZE).into_drawing_area(),
                    output,
                ),
                Output::Svg => render(
                    figure,
                    &title,
                    SVGBackend::new(&path, FIGURE_SIZE).into_drawing_area(),
                    output,
                ),
            };
            result.map_err(|message| PlotError::Draw {
                path: path.clone(),
                message,
            })?;
            self.written.push(path);
        }
        Ok(())
    }
}

/// Draws `figure` into `root` on white, under `title`, and writes it out;
/// errors are the plotting library's message.
fn render<DB: DrawingBackend>(
    figure: &impl Figure,
    title: &str,
    root: Area<DB>,
    output: Output,
) -> Result<(), String> {
    let draw = || -> DrawResult<DB> {
        root.fill(&WHITE)?;
        let body = root
            .margin(10, 10, 10, 10)
            .titled(title, font(TITLE_FONT))?;
        figure.draw_body(&body, output)?;
        root.present()
    };
    draw().map_err(|e| e.to_string())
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

/// The embedded font at `size` px, in black.
pub(super) fn font(size: u32) -> TextStyle<'static> {
    TextStyle::from((FONT_FAMILY, size).into_font()).color(&BLACK)
}

/// A figure's title: `heading`, and the caller's `title` after a dash if there is one.
fn full_title(heading: &str, title: &str) -> String {
    if title.trim().is_empty() {
        heading.to_string()
    } else {
        format!("{heading} — {}", title.trim())
    }
}

/// The room around a chart's plotting area that differs between charts, px; the
/// bottom and left margins and the y-axis label area are the same for all.
#[derive(Clone, Copy)]
pub(super) struct ChartFrame {
    pub(super) margin_top: u32,
    pub(super) margin_right: u32,
    /// Height of the x-axis label area (tick labels, and the description if any).
    pub(super) x_label_area: u32,
}

/// A chart builder on `area` with `frame`'s margins and label areas.
pub(super) fn chart_builder<'a, 'b, DB: DrawingBackend>(
    area: &'a Area<DB>,
    frame: ChartFrame,
) -> ChartBuilder<'a, 'b, DB> {
    let mut builder = ChartBuilder::on(area);
    builder
        .margin_top(frame.margin_top)
        .margin_bottom(4)
        .margin_left(6)
        .margin_right(frame.margin_right)
        .x_label_area_size(frame.x_label_area)
        .y_label_area_size(Y_LABEL_AREA_PX);
    builder
}

/// Gives `mesh` the look every chart shares: label fonts, grid and axis colours.
pub(super) fn style_mesh<'m, 'a, 'b, X: Ranged, Y: Ranged, DB: DrawingBackend>(
    mesh: &'m mut MeshStyle<'a, 'b, X, Y, DB>,
) -> &'m mut MeshStyle<'a, 'b, X, Y, DB> {
    mesh.label_style(font(TICK_FONT))
        .axis_desc_style(font(CAPTION_FONT))
        .bold_line_style(GRID_BOLD_COLOR)
        .light_line_style(GRID_LIGHT_COLOR)
        .axis_style(AXIS_COLOR)
}

/// Gives the secondary axis of a chart the same look as [`style_mesh`].
pub(super) fn style_secondary_axis<'m, 'a, 'b, X, Y, DB>(
    axis: &'m mut SecondaryMeshStyle<'a, 'b, X, Y, DB>,
) -> &'m mut SecondaryMeshStyle<'a, 'b, X, Y, DB>
where
    X: Ranged + ValueFormatter<X::ValueType>,
    Y: Ranged + ValueFormatter<Y::ValueType>,
    DB: DrawingBackend,
{
    axis.label_style(font(TICK_FONT))
        .axis_desc_style(font(CAPTION_FONT))
        .axis_style(AXIS_COLOR)
}

/// How a series is stroked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Stroke {
    Solid,
    /// Dash length and gap, px.
    Dashed(f64, f64),
}

/// The path elements that draw the runs of a polyline.
///
/// plotters turns a thick polyline into one polygon with mitred joins, which grows
/// long spikes where a dense or noisy line turns back on itself. For the bitmap each
/// segment is therefore its own two-point path (a plain rectangle); the SVG keeps
/// one `<polyline>` per run, since SVG viewers stroke those properly.
pub(super) fn path_elements<C: Copy>(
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
pub(super) fn stroke_runs(
    points: &[(f64, f64)],
    stroke: Stroke,
    scale: (f64, f64),
) -> Vec<Vec<(f64, f64)>> {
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

/// How a legend entry shows its series.
#[derive(Clone, Copy)]
enum Mark {
    /// A short stretch of line with the series' stroke.
    Line(Stroke),
    /// A short vertical tick, as event markers are drawn.
    Tick,
}

/// One legend entry: a sample of the series' look and its label.
pub(super) struct LegendEntry {
    label: String,
    style: ShapeStyle,
    mark: Mark,
}

impl LegendEntry {
    /// An entry for a line drawn with `style` and `stroke`.
    pub(super) fn line(label: impl Into<String>, style: ShapeStyle, stroke: Stroke) -> Self {
        Self {
            label: label.into(),
            style,
            mark: Mark::Line(stroke),
        }
    }

    /// An entry for event ticks drawn with `style`.
    pub(super) fn tick(label: impl Into<String>, style: ShapeStyle) -> Self {
        Self {
            label: label.into(),
            style,
            mark: Mark::Tick,
        }
    }
}

/// Draws legend entries into `area`, one row each from the top (e.g. a subplot's legend column).
pub(super) fn draw_legend<DB: DrawingBackend>(
    area: &Area<DB>,
    entries: &[LegendEntry],
    output: Output,
) -> DrawResult<DB> {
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

/// Draws `entries` in a white box in the top left corner of `area`.
pub(super) fn draw_boxed_legend<DB: DrawingBackend>(
    area: &Area<DB>,
    entries: &[LegendEntry],
    output: Output,
) -> DrawResult<DB> {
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

/// A linear axis whose labelled ticks are given: plotters picks its own, which need
/// not reach the axis's end (a 0-10 s axis ticked up to 9).
#[derive(Clone)]
pub(super) struct TickedAxis {
    linear: RangedCoordf64,
    /// Labelled, with bold grid lines.
    ticks: Vec<f64>,
    /// Light grid lines only.
    light_ticks: Vec<f64>,
}

impl TickedAxis {
    pub(super) fn new((lo, hi): (f64, f64), ticks: Vec<f64>, light_ticks: Vec<f64>) -> Self {
        Self {
            linear: (lo..hi).into(),
            ticks,
            light_ticks,
        }
    }

    /// The axis of a [`TimeAxis`], its ticks and light grid lines.
    pub(super) fn time(axis: &TimeAxis) -> Self {
        Self::new(axis.range, axis.ticks.clone(), axis.light_ticks.clone())
    }
}

impl Ranged for TickedAxis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.linear.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.light_ticks.clone()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.linear.range()
    }
}

impl ValueFormatter<f64> for TickedAxis {
    fn format(value: &f64) -> String {
        tick_label(*value)
    }
}

/// An axis tick label: whole numbers without a decimal point, others with up to six
/// decimals and no trailing zeros.
pub(super) fn tick_label(v: f64) -> String {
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

/// [`tick_label`] in the form a mesh's label formatter takes.
pub(super) fn format_tick(v: &f64) -> String {
    tick_label(*v)
}

/// The label of a log axis's tick at `log10` position `x` (a [`super::series::LogAxis`]):
/// the decade written out between 0.001 and 1000, as `1e-12` beyond; none off the decades.
pub(super) fn decade_label(x: &f64) -> String {
    let d = x.round();
    if (x - d).abs() > 1e-6 || !d.is_finite() {
        return String::new();
    }
    match d as i32 {
        d @ -3..=-1 => format!("{:.*}", (-d) as usize, 10f64.powi(d)),
        d @ 0..=3 => format!("{}", 10i32.pow(d as u32)),
        d => format!("1e{d}"),
    }
}

/// A time at which the run stopped before its planned end, marked on every time axis
/// of its figures.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct EndMark {
    pub(super) t_s: f64,
    /// What the line is labelled with, e.g. "failsafe at 4.213 s".
    pub(super) label: String,
}

impl EndMark {
    /// The mark of a run that ended (`status`, e.g. "failsafe") at `t_s`; `None` if
    /// `t_s` is not a finite time.
    pub(super) fn new(status: &str, t_s: f64) -> Option<Self> {
        t_s.is_finite().then(|| Self {
            t_s,
            label: format!("{status} at {t_s:.3} s"),
        })
    }
}

const END_MARK_STYLE: ShapeStyle = ShapeStyle {
    color: RGBAColor(200, 0, 0, 1.0),
    filled: false,
    stroke_width: 2,
};

/// Draws `mark` into `chart` as a vertical line over the y-range `y_range` with its
/// label at the top, on the side of the line that has room.
pub(super) fn draw_end_mark<DB, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    mark: &EndMark,
    y_range: (f64, f64),
    output: Output,
) -> DrawResult<DB>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let x_range = chart.x_range();
    let (t, (y0, y1)) = (mark.t_s, y_range);
    let line = vec![vec![(t, y0), (t, y1)]];
    chart.draw_series(path_elements(&line, END_MARK_STYLE, output))?;
    // Left of the line when it is in the right half, so that the label stays inside.
    let in_right_half = t > x_range.start / 2.0 + x_range.end / 2.0;
    let (hpos, dx) = if in_right_half {
        (HPos::Right, -6)
    } else {
        (HPos::Left, 6)
    };
    let label = EmptyElement::at((t, y1))
        + Text::new(
            mark.label.clone(),
            (dx, 4),
            font(17)
                .color(&END_MARK_STYLE.color)
                .pos(Pos::new(hpos, VPos::Top)),
        );
    chart.draw_series(std::iter::once(label))?;
    Ok(())
}

/// The runs that draw a horizontal line at `y` from `x0` to `x1` with `stroke`;
/// `scale` is pixels per unit on each axis.
pub(super) fn horizontal_line_runs(
    (x0, x1): (f64, f64),
    y: f64,
    stroke: Stroke,
    scale: (f64, f64),
) -> Vec<Vec<(f64, f64)>> {
    // Dashed along x only: the line's own y does not enter the dash lengths.
    stroke_runs(&[(x0, 0.0), (x1, 0.0)], stroke, scale)
        .into_iter()
        .map(|run| run.into_iter().map(|(x, _)| (x, y)).collect())
        .collect()
}

/// Writes `note` in grey in the middle of `area`.
pub(super) fn draw_note<DB: DrawingBackend>(area: &Area<DB>, note: &str) -> DrawResult<DB> {
    let (w, h) = area.dim_in_pixel();
    area.draw(&Text::new(
        note,
        ((w / 2) as i32, (h / 2) as i32),
        font(26)
            .color(&NOTE_COLOR)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn font_registration_is_idempotent_across_threads() {
        let handles: Vec<_> = (0..8).map(|_| std::thread::spawn(ensure_font)).collect();
        for h in handles {
            assert_eq!(h.join().ok(), Some(Ok(())));
        }
        assert_eq!(ensure_font(), Ok(()));
    }

    #[test]
    fn tick_and_decade_labels_read_as_numbers() {
        assert_eq!(tick_label(3500.0), "3500");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(decade_label(&-12.0), "1e-12");
        assert_eq!(decade_label(&-3.0), "0.001");
        assert_eq!(decade_label(&0.0), "1");
        assert_eq!(decade_label(&3.0), "1000");
        assert_eq!(decade_label(&4.0), "1e4");
        assert_eq!(decade_label(&2.5), "");
    }

    #[test]
    fn an_end_mark_needs_a_finite_time() {
        let mark = EndMark::new("failsafe", 4.2126).expect("finite");
        assert_eq!(mark.label, "failsafe at 4.213 s");
        assert_eq!(EndMark::new("diverged", f64::NAN), None);
    }
}
