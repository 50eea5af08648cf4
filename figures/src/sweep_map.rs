//! The sweep's heat maps: one figure per (discretization, interval policy, noise,
//! mass) group of a sweep, with two panels over the same (loop rate, eps) grid, the
//! outcome of every cell and its largest position-estimation error after settling.
//! Both panels carry the sampled theory's stability boundary, so that a reader sees
//! at once whether the runs fail where the theory says they should.
//!
//! The grid is categorical: one column per loop rate and one row per eps, in
//! increasing order (eps upward), taken over the whole sweep so that every map of a
//! sweep has the same axes and the same error colour scale. A categorical grid has
//! no use for a mesh of nice numbers, so the panels are laid out in pixels here
//! rather than with a plotters chart; the fonts and colours are those of
//! [`super::draw`].

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontTransform;
use quadloop_core::observer_sampling::{Discretization, IntervalPolicy};
use quadloop_core::outcome::{CellOutcome, RunStatus};

use crate::draw::{font, Area, DrawResult, Figure, FigureWriter, Output, CAPTION_FONT};
use crate::PlotError;

/// One cell of a sweep as the maps draw it.
#[derive(Clone, Debug, PartialEq)]
pub struct MapCell {
    /// The loop rate, Hz (the map's column).
    pub rate_hz: f64,
    /// The observer's eps (the map's row).
    pub eps: f64,
    /// How the observer was discretized.
    pub discretization: Discretization,
    /// Which sample interval the observer's matrices were computed for.
    pub interval: IntervalPolicy,
    /// The measurement noise's standard deviation, m.
    pub noise_std_m: f64,
    /// The plant's mass over the controller's.
    pub mass_scale: f64,
    pub outcome: CellOutcome,
    /// Some(true) when the sampled closed loop's spectral radius is < 1, Some(false)
    /// when >= 1, None when the observer can't be built.
    pub theory_stable: Option<bool>,
    /// Largest position-estimation error after settling, m (None: not measured).
    pub max_position_error_m: Option<f64>,
    /// The observer's own growth rate, per second (negative: its error dies out; None:
    /// not computed).
    pub observer_growth_rate_per_s: Option<f64>,
}

/// Writes one heat map per (discretization, interval, noise, mass) group of
/// `cells` into `dir`, as `map_<discretization>_<interval>.{png,svg}`; the stem
/// gets `_noise<n>_mass<m>` when the cells have more than one noise or mass value
/// (numbers written with `p` for the decimal point and `m` for a minus, e.g.
/// `noise0p01`). Returns the paths written, PNG then SVG per figure, figures in
/// the order discrete, euler, held-exp, then measured, nominal, then increasing
/// noise and mass.
///
/// With no cells nothing is written (and `dir` is not created). Cells whose rate
/// or eps is not finite take no place in the grid; of two cells at the same grid
/// point of a group, the later is drawn.
///
/// # Errors
///
/// [`PlotError::CreateDir`] if `dir` cannot be created, and [`PlotError::Font`] or
/// [`PlotError::Draw`] naming the file that could not be drawn or written.
pub fn write_sweep_maps(cells: &[MapCell], dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    if cells.is_empty() {
        return Ok(Vec::new());
    }
    let rates = distinct_sorted(cells.iter().map(|c| c.rate_hz).filter(|v| v.is_finite()));
    let eps = distinct_sorted(cells.iter().map(|c| c.eps).filter(|v| v.is_finite()));
    let suffixed = distinct_sorted(cells.iter().map(|c| c.noise_std_m)).len() > 1
        || distinct_sorted(cells.iter().map(|c| c.mass_scale)).len() > 1;
    // The observer's rate gets maps of its own where the sweep computed it.
    let values: Vec<MapValue> = [MapValue::PositionError, MapValue::ObserverRate]
        .into_iter()
        .filter(|v| *v == MapValue::PositionError || cells.iter().any(|c| v.of(c).is_some()))
        .collect();
    // The title goes into each figure's heading, so the writer adds none.
    let mut writer = FigureWriter::create(dir, "")?;
    for value in values {
        let scale = LogScale::over(cells, value);
        for group in groups(cells) {
            let figure = MapFigure::new(&rates, &eps, &group.cells, scale, value);
            let key = &group.key;
            writer.write(
                &format!("{}{}", value.stem_prefix(), key.stem(suffixed)),
                &key.title(suffixed),
                &figure,
            )?;
        }
    }
    Ok(writer.written)
}

/// What the cells of one figure share.
#[derive(Clone, Copy, Debug)]
struct GroupKey {
    discretization: Discretization,
    interval: IntervalPolicy,
    noise_std_m: f64,
    mass_scale: f64,
}

impl GroupKey {
    fn of(cell: &MapCell) -> Self {
        Self {
            discretization: cell.discretization,
            interval: cell.interval,
            noise_std_m: cell.noise_std_m,
            mass_scale: cell.mass_scale,
        }
    }

    fn matches(&self, other: &Self) -> bool {
        self.discretization == other.discretization
            && self.interval == other.interval
            && same(self.noise_std_m, other.noise_std_m)
            && same(self.mass_scale, other.mass_scale)
    }

    /// The figure's order: [`write_sweep_maps`] promises it.
    fn order(&self, other: &Self) -> std::cmp::Ordering {
        let rank = |k: &Self| {
            (
                discretization_rank(k.discretization),
                interval_rank(k.interval),
            )
        };
        rank(self)
            .cmp(&rank(other))
            .then(self.noise_std_m.total_cmp(&other.noise_std_m))
            .then(self.mass_scale.total_cmp(&other.mass_scale))
    }

    /// The file name without extension.
    fn stem(&self, suffixed: bool) -> String {
        let mut stem = format!(
            "map_{}_{}",
            discretization_name(self.discretization),
            interval_name(self.interval)
        );
        if suffixed {
            stem.push_str(&format!(
                "_noise{}_mass{}",
                file_number(self.noise_std_m),
                file_number(self.mass_scale)
            ));
        }
        stem
    }

    fn title(&self, suffixed: bool) -> String {
        let mut title = format!(
            "{} discretization, {} interval",
            discretization_name(self.discretization),
            interval_name(self.interval)
        );
        if suffixed {
            title.push_str(&format!(
                " — noise {} m, mass ×{}",
                short_number(self.noise_std_m),
                short_number(self.mass_scale)
            ));
        }
        title
    }
}

/// The cells of one figure.
struct Group<'a> {
    key: GroupKey,
    cells: Vec<&'a MapCell>,
}

/// `cells` grouped by [`GroupKey`], in [`GroupKey::order`].
fn groups(cells: &[MapCell]) -> Vec<Group<'_>> {
    let mut groups: Vec<Group<'_>> = Vec::new();
    for cell in cells {
        let key = GroupKey::of(cell);
        match groups.iter_mut().find(|g| g.key.matches(&key)) {
            Some(group) => group.cells.push(cell),
            None => groups.push(Group {
                key,
                cells: vec![cell],
            }),
        }
    }
    groups.sort_by(|a, b| a.key.order(&b.key));
    groups
}

/// The serde (kebab-case) name, as the configuration spells it.
fn discretization_name(d: Discretization) -> &'static str {
    match d {
        Discretization::Discrete => "discrete",
        Discretization::Euler => "euler",
        Discretization::HeldExp => "held-exp",
    }
}

fn discretization_rank(d: Discretization) -> u8 {
    match d {
        Discretization::Discrete => 0,
        Discretization::Euler => 1,
        Discretization::HeldExp => 2,
    }
}

/// The serde (kebab-case) name, as the configuration spells it.
fn interval_name(i: IntervalPolicy) -> &'static str {
    match i {
        IntervalPolicy::Measured => "measured",
        IntervalPolicy::Nominal => "nominal",
    }
}

fn interval_rank(i: IntervalPolicy) -> u8 {
    match i {
        IntervalPolicy::Measured => 0,
        IntervalPolicy::Nominal => 1,
    }
}

/// Whether two grid values are the same point. The grid's values come from the same
/// configuration, but may have been through arithmetic (a rate from a period), so a
/// relative 1e-9 counts as equal; identical non-finite values are equal too.
fn same(a: f64, b: f64) -> bool {
    a.total_cmp(&b).is_eq() || (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// The distinct `values`, in increasing order.
fn distinct_sorted(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut values: Vec<f64> = values.collect();
    values.sort_by(f64::total_cmp);
    values.dedup_by(|a, b| same(*a, *b));
    values
}

/// `v` to four significant digits, in its shortest form ("0.005", "250", "1e-5").
fn short_number(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        // `+ 0.0` turns -0 into 0.
        return format!("{}", v + 0.0);
    }
    let rounded: f64 = format!("{v:.3e}").parse().unwrap_or(v);
    if (1e-4..1e6).contains(&rounded.abs()) {
        format!("{rounded}")
    } else {
        format!("{rounded:e}")
    }
}

/// [`short_number`] with the characters a file name should not carry replaced:
/// `p` for the decimal point, `m` for a minus.
fn file_number(v: f64) -> String {
    short_number(v)
        .chars()
        .filter_map(|c| match c {
            '.' => Some('p'),
            '-' => Some('m'),
            '+' => None,
            c => Some(c),
        })
        .collect()
}

/// `v` to two significant digits, in its shortest form ("0.00023", "1.2e-5").
fn compact(v: f64) -> String {
    short_number(format!("{v:.1e}").parse().unwrap_or(v))
}

/// A loop rate as a column label: "250", "1k", "2.5k", "10k", "1M".
fn rate_label(hz: f64) -> String {
    if hz.abs() >= 1e6 {
        format!("{}M", short_number(hz / 1e6))
    } else if hz.abs() >= 1e3 {
        format!("{}k", short_number(hz / 1e3))
    } else {
        short_number(hz)
    }
}

/// The error colour scale: log10 of the error, m, from `lo` to `hi`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct LogScale {
    lo: f64,
    hi: f64,
}

impl LogScale {
    /// The scale over every finite, positive `value` of the sweep's cells, so that all
    /// its maps share it; a single value gets a decade around it. None without such
    /// values.
    fn over(cells: &[MapCell], value: MapValue) -> Option<Self> {
        let logs = cells
            .iter()
            .filter_map(|c| value.magnitude(c))
            .filter(|v| v.is_finite() && *v > 0.0)
            .map(f64::log10);
        let (lo, hi) = logs.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        if !(lo <= hi) {
            return None;
        }
        if hi - lo < 1e-9 {
            return Some(Self {
                lo: lo - 0.5,
                hi: hi + 0.5,
            });
        }
        Some(Self { lo, hi })
    }

    /// Where `value` lies on the scale, 0 to 1; None when it has no colour (not
    /// finite). An error of zero or below gets the bottom of the scale.
    fn position(&self, value: f64) -> Option<f64> {
        if !value.is_finite() {
            return None;
        }
        if value <= 0.0 {
            return Some(0.0);
        }
        Some(((value.log10() - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0))
    }
}

/// Viridis (matplotlib's perceptual colour map) at nine evenly spaced points; the
/// `colormaps` feature of plotters is not enabled, so it is interpolated here.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (72, 40, 120),
    (62, 73, 137),
    (49, 104, 142),
    (38, 130, 142),
    (31, 158, 137),
    (53, 183, 121),
    (110, 206, 88),
    (253, 231, 37),
];

/// Viridis at `t` in 0..=1 (clamped), linearly interpolated between its points.
fn viridis(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - k as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * f).round() as u8;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// How a cell of the outcome panel is drawn, and its legend entry.
#[derive(Clone, Debug, PartialEq)]
struct OutcomeStyle {
    label: String,
    fill: RGBColor,
    /// Hatched (with this colour): the cell was not run, its colour is the theory's.
    hatch: Option<RGBColor>,
    /// Legend order; outcomes nobody expected come last.
    rank: u8,
}

/// The outcomes the sweep reports, in legend order, with their labels and fills.
const OUTCOMES: [(CellOutcome, &str, RGBColor); 5] = [
    (
        CellOutcome::Run(RunStatus::Completed),
        "completed",
        RGBColor(44, 160, 44),
    ),
    (
        CellOutcome::Run(RunStatus::Diverged),
        "diverged",
        RGBColor(214, 39, 40),
    ),
    (
        CellOutcome::Run(RunStatus::Failsafe),
        "failsafe",
        RGBColor(255, 127, 14),
    ),
    (
        CellOutcome::Refused,
        "refused (validation)",
        RGBColor(170, 170, 170),
    ),
    (
        CellOutcome::Run(RunStatus::Failed),
        "failed to start",
        RGBColor(85, 85, 85),
    ),
];

/// An outcome not in [`OUTCOMES`] (an interrupted cell): drawn last, under its word.
const OTHER_OUTCOME: RGBColor = RGBColor(148, 103, 189);

fn outcome_style(cell: &MapCell) -> OutcomeStyle {
    if cell.outcome == CellOutcome::NotRun {
        // Pale and hatched: only the theory speaks for these cells.
        let (label, fill, hatch, rank) = match cell.theory_stable {
            Some(true) => (
                "not run, theory stable",
                (199, 233, 192),
                (120, 190, 120),
                5,
            ),
            Some(false) => (
                "not run, theory unstable",
                (250, 200, 196),
                (220, 120, 115),
                6,
            ),
            None => ("not run, no theory", (232, 232, 232), (175, 175, 175), 7),
        };
        return OutcomeStyle {
            label: label.to_string(),
            fill: RGBColor(fill.0, fill.1, fill.2),
            hatch: Some(RGBColor(hatch.0, hatch.1, hatch.2)),
            rank,
        };
    }
    let known = OUTCOMES.iter().position(|o| o.0 == cell.outcome);
    let (label, fill, rank) = match known {
        Some(k) => (OUTCOMES[k].1.to_string(), OUTCOMES[k].2, k as u8),
        None => (cell.outcome.to_string(), OTHER_OUTCOME, u8::MAX),
    };
    OutcomeStyle {
        label,
        fill,
        hatch: None,
        rank,
    }
}

/// The styles of `cells`' outcomes, each once, in legend order.
fn legend_styles<'a>(cells: impl Iterator<Item = &'a MapCell>) -> Vec<OutcomeStyle> {
    let mut styles: Vec<OutcomeStyle> = Vec::new();
    for style in cells.map(outcome_style) {
        if !styles.contains(&style) {
            styles.push(style);
        }
    }
    styles.sort_by(|a, b| a.rank.cmp(&b.rank).then_with(|| a.label.cmp(&b.label)));
    styles
}

/// A cell edge where the theory flips, in grid corners: column edge `x` (0 is
/// the left edge) and row edge `y` (0 is the bottom edge) of its two ends.
type Edge = ((usize, usize), (usize, usize));

/// The edges between a theory-stable cell and a theory-unstable neighbour (left,
/// right, above, below). `theory` is row-major from the bottom row.
fn boundary_edges(theory: &[Option<bool>], cols: usize) -> Vec<Edge> {
    let flips = |a: usize, b: usize| match (theory.get(a), theory.get(b)) {
        (Some(Some(x)), Some(Some(y))) => x != y,
        _ => false,
    };
    let rows = theory.len().checked_div(cols).unwrap_or(0);
    let mut edges = Vec::new();
    for j in 0..rows {
        for i in 0..cols {
            let k = j * cols + i;
            if i + 1 < cols && flips(k, k + 1) {
                edges.push(((i + 1, j), (i + 1, j + 1)));
            }
            if j + 1 < rows && flips(k, k + cols) {
                edges.push(((i, j + 1), (i + 1, j + 1)));
            }
        }
    }
    edges
}

/// Height of the strip below the panels holding the outcome legend and the colour bar, px.
const KEY_STRIP_PX: u32 = 130;
/// Height of the strip at the bottom holding the note on the boundary, px.
const NOTE_STRIP_PX: u32 = 36;
/// Room in a panel above the grid (the caption), px.
const PANEL_TOP_PX: i32 = 44;
/// Room in a panel left of the grid (eps labels and description), px.
const PANEL_LEFT_PX: i32 = 100;
/// Room in a panel below the grid (rate labels and description), px.
const PANEL_BOTTOM_PX: i32 = 72;
/// Room in a panel right of the grid, px.
const PANEL_RIGHT_PX: i32 = 24;
/// Half the width of the boundary's black bars, px.
const BOUNDARY_HALF_WIDTH_PX: i32 = 2;
/// Distance between the hatch lines of a not-run cell, px.
const HATCH_SPACING_PX: i32 = 10;
/// Tick label size, as in [`super::draw`].
const TICK_FONT: u32 = 17;
/// Size of the error values written into the cells, px.
const VALUE_FONT: u32 = 14;
const AXIS_COLOR: RGBColor = RGBColor(60, 60, 60);
const MISSING_VALUE_COLOR: RGBColor = RGBColor(150, 150, 150);

/// The grid of a panel in pixels of the panel: `cols` x `rows` cells inside
/// `x0..x1`, `y0..y1`; row 0 is at the bottom.
#[derive(Clone, Copy, Debug)]
struct PlotRect {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
    cols: usize,
    rows: usize,
}

impl PlotRect {
    /// The grid in a panel of `dims` px; None without cells or room.
    fn in_panel(dims: (u32, u32), cols: usize, rows: usize) -> Option<Self> {
        let (w, h) = (i32::try_from(dims.0).ok()?, i32::try_from(dims.1).ok()?);
        let rect = Self {
            x0: PANEL_LEFT_PX,
            y0: PANEL_TOP_PX,
            x1: w - PANEL_RIGHT_PX,
            y1: h - PANEL_BOTTOM_PX,
            cols,
            rows,
        };
        (cols > 0 && rows > 0 && rect.x1 > rect.x0 && rect.y1 > rect.y0).then_some(rect)
    }

    /// The x of column edge `i` (0 is the left edge).
    fn col_x(&self, i: usize) -> i32 {
        let f = i as f64 / self.cols as f64;
        self.x0 + (f64::from(self.x1 - self.x0) * f).round() as i32
    }

    /// The y of row edge `j` (0 is the bottom edge).
    fn row_y(&self, j: usize) -> i32 {
        let f = j as f64 / self.rows as f64;
        self.y1 - (f64::from(self.y1 - self.y0) * f).round() as i32
    }

    /// The top-left and bottom-right corners of cell (`i`, `j`).
    fn cell(&self, i: usize, j: usize) -> [(i32, i32); 2] {
        [
            (self.col_x(i), self.row_y(j + 1)),
            (self.col_x(i + 1), self.row_y(j)),
        ]
    }

    fn center_x(&self, i: usize) -> i32 {
        (self.col_x(i) + self.col_x(i + 1)) / 2
    }

    fn center_y(&self, j: usize) -> i32 {
        (self.row_y(j) + self.row_y(j + 1)) / 2
    }
}

/// The two panels: the outcome, and a value of the cells.
#[derive(Clone, Copy, PartialEq)]
enum Panel {
    Outcome,
    Value,
}

/// What a map's right panel shows.
#[derive(Clone, Copy, Debug, PartialEq)]
enum MapValue {
    /// The largest position-estimation error after settling (`map_*`).
    PositionError,
    /// The observer's own growth rate (`observer_rate_map_*`): coloured by how fast its
    /// error dies out, red where it grows.
    ObserverRate,
}

impl MapValue {
    /// The cell's value.
    fn of(self, cell: &MapCell) -> Option<f64> {
        match self {
            MapValue::PositionError => cell.max_position_error_m,
            MapValue::ObserverRate => cell.observer_growth_rate_per_s,
        }
    }

    /// What the colour scale is of: the error, or the rate at which the error dies
    /// out (None for a rate at which it grows, which has no place on it).
    fn magnitude(self, cell: &MapCell) -> Option<f64> {
        let v = self.of(cell)?;
        match self {
            MapValue::PositionError => Some(v),
            MapValue::ObserverRate => (v < 0.0).then_some(-v),
        }
    }

    fn caption(self) -> &'static str {
        match self {
            MapValue::PositionError => "max position estimation error after settling",
            MapValue::ObserverRate => "observer's own growth rate [1/s]",
        }
    }

    fn stem_prefix(self) -> &'static str {
        match self {
            MapValue::PositionError => "",
            MapValue::ObserverRate => "observer_rate_",
        }
    }

    /// The colour bar's description.
    fn scale_label(self) -> &'static str {
        match self {
            MapValue::PositionError => "error [m], log scale",
            MapValue::ObserverRate => "decay rate [1/s], log scale (red: grows)",
        }
    }

    fn text(self, v: f64) -> String {
        match self {
            MapValue::PositionError => format!("{v:.1e}"),
            MapValue::ObserverRate => format!("{v:.0}"),
        }
    }
}

/// One group's map, ready to draw into any backend.
struct MapFigure<'a> {
    rates: &'a [f64],
    eps: &'a [f64],
    /// The group's cell at each grid point, row-major from the bottom row.
    grid: Vec<Option<&'a MapCell>>,
    scale: Option<LogScale>,
    value: MapValue,
}

impl<'a> MapFigure<'a> {
    fn new(
        rates: &'a [f64],
        eps: &'a [f64],
        cells: &[&'a MapCell],
        scale: Option<LogScale>,
        value: MapValue,
    ) -> Self {
        let index_of = |axis: &[f64], v: f64| axis.iter().position(|&a| same(a, v));
        let mut grid = vec![None; rates.len() * eps.len()];
        for &cell in cells {
            let (Some(i), Some(j)) = (index_of(rates, cell.rate_hz), index_of(eps, cell.eps))
            else {
                continue;
            };
            if let Some(slot) = grid.get_mut(j * rates.len() + i) {
                *slot = Some(cell);
            }
        }
        Self {
            rates,
            eps,
            grid,
            scale,
            value,
        }
    }

    fn cells(&self) -> impl Iterator<Item = &'a MapCell> + '_ {
        self.grid.iter().flatten().copied()
    }

    fn theory(&self) -> Vec<Option<bool>> {
        self.grid
            .iter()
            .map(|c| c.and_then(|c| c.theory_stable))
            .collect()
    }
}

impl Figure for MapFigure<'_> {
    fn draw_body<DB: DrawingBackend>(&self, body: &Area<DB>, _output: Output) -> DrawResult<DB> {
        let (w, h) = body.dim_in_pixel();
        let (panels, rest) = body.split_vertically(h.saturating_sub(KEY_STRIP_PX + NOTE_STRIP_PX));
        let (keys, note) = rest.split_vertically(KEY_STRIP_PX);
        let (left, right) = panels.split_horizontally(w / 2);
        let (legend, bar) = keys.split_horizontally(w / 2);
        let (cols, rows) = (self.rates.len(), self.eps.len());
        let (Some(left_rect), Some(right_rect)) = (
            PlotRect::in_panel(left.dim_in_pixel(), cols, rows),
            PlotRect::in_panel(right.dim_in_pixel(), cols, rows),
        ) else {
            return super::draw::draw_note(&panels, "no finite grid points");
        };
        self.draw_panel(&left, left_rect, Panel::Outcome)?;
        self.draw_panel(&right, right_rect, Panel::Value)?;
        draw_outcome_legend(&legend, &legend_styles(self.cells()))?;
        draw_colour_bar(&bar, right_rect, self.scale, self.value)?;
        let hatched = self.cells().any(|c| outcome_style(c).hatch.is_some());
        draw_boundary_note(&note, hatched)
    }
}

impl MapFigure<'_> {
    /// Draws one panel: caption, cells, frame, axis labels and the theory boundary.
    fn draw_panel<DB: DrawingBackend>(
        &self,
        area: &Area<DB>,
        rect: PlotRect,
        panel: Panel,
    ) -> DrawResult<DB> {
        let mid = (rect.x0 + rect.x1) / 2;
        let caption = match panel {
            Panel::Outcome => "outcome",
            Panel::Value => self.value.caption(),
        };
        area.draw(&Text::new(
            caption,
            (mid, 10),
            font(CAPTION_FONT).pos(Pos::new(HPos::Center, VPos::Top)),
        ))?;
        for (k, cell) in self.grid.iter().enumerate() {
            let Some(cell) = cell else { continue };
            let corners = rect.cell(k % rect.cols, k / rect.cols);
            match panel {
                Panel::Outcome => draw_swatch(area, corners, &outcome_style(cell))?,
                Panel::Value => draw_value_cell(area, corners, cell, self.scale, self.value)?,
            }
        }
        let frame = [(rect.x0, rect.y0), (rect.x1, rect.y1)];
        area.draw(&Rectangle::new(frame, AXIS_COLOR.stroke_width(1)))?;
        draw_axis_labels(area, rect, self.rates, self.eps)?;
        for edge in boundary_edges(&self.theory(), rect.cols) {
            area.draw(&boundary_bar(rect, edge))?;
        }
        Ok(())
    }
}

/// The black bar along `edge`, lengthened by its half width at both ends so that
/// bars meeting at a corner join without a notch, but kept inside the grid's frame.
fn boundary_bar(rect: PlotRect, ((a0, b0), (a1, b1)): Edge) -> Rectangle<(i32, i32)> {
    let (x0, y0) = (rect.col_x(a0), rect.row_y(b0));
    let (x1, y1) = (rect.col_x(a1), rect.row_y(b1));
    let h = BOUNDARY_HALF_WIDTH_PX;
    let clamp_x = |x: i32| x.clamp(rect.x0, rect.x1);
    let clamp_y = |y: i32| y.clamp(rect.y0, rect.y1);
    Rectangle::new(
        [
            (clamp_x(x0.min(x1) - h), clamp_y(y0.min(y1) - h)),
            (clamp_x(x0.max(x1) + h), clamp_y(y0.max(y1) + h)),
        ],
        BLACK.filled(),
    )
}

/// The corners of a cell shrunk by 1 px, so that neighbours are parted by a white line.
fn inset([(x0, y0), (x1, y1)]: [(i32, i32); 2]) -> [(i32, i32); 2] {
    [(x0 + 1, y0 + 1), (x1 - 1, y1 - 1)]
}

/// Fills the cell `corners` as `style` says, hatched when it asks for it.
fn draw_swatch<DB: DrawingBackend>(
    area: &Area<DB>,
    corners: [(i32, i32); 2],
    style: &OutcomeStyle,
) -> DrawResult<DB> {
    let corners = inset(corners);
    area.draw(&Rectangle::new(corners, style.fill.filled()))?;
    if let Some(hatch) = style.hatch {
        for (a, b) in hatch_lines(corners, HATCH_SPACING_PX) {
            area.draw(&PathElement::new(vec![a, b], hatch.stroke_width(2)))?;
        }
    }
    Ok(())
}

/// Diagonal ("/") lines `spacing` px apart across the rectangle `corners`, clipped to it.
fn hatch_lines(
    [(x0, y0), (x1, y1)]: [(i32, i32); 2],
    spacing: i32,
) -> Vec<((i32, i32), (i32, i32))> {
    // A "/" line in pixel coordinates (y down) is x + y = s.
    let mut lines = Vec::new();
    let mut s = x0 + y0 + spacing / 2;
    while spacing > 0 && s < x1 + y1 {
        let (xa, xb) = ((s - y1).max(x0), (s - y0).min(x1));
        if xa < xb {
            lines.push(((xa, s - xa), (xb, s - xb)));
        }
        s += spacing;
    }
    lines
}

/// A cell whose observer error grows.
const GROWS: RGBColor = RGBColor(214, 39, 40);

/// Fills a value's cell with the scale's colour (an observer rate at which the error
/// grows: red) and writes the value in if it fits; a cell without a value stays white
/// with a "-".
fn draw_value_cell<DB: DrawingBackend>(
    area: &Area<DB>,
    corners: [(i32, i32); 2],
    cell: &MapCell,
    scale: Option<LogScale>,
    shown: MapValue,
) -> DrawResult<DB> {
    let corners = inset(corners);
    let [(x0, y0), (x1, y1)] = corners;
    let center = ((x0 + x1) / 2, (y0 + y1) / 2);
    let centered = Pos::new(HPos::Center, VPos::Center);
    let value = shown.of(cell);
    let grows = shown == MapValue::ObserverRate && value.is_some_and(|v| v >= 0.0);
    let t = shown
        .magnitude(cell)
        .and_then(|v| scale.and_then(|s| s.position(v)))
        .or(grows.then_some(1.0));
    let (Some(value), Some(t)) = (value, t) else {
        area.draw(&Rectangle::new(
            corners,
            MISSING_VALUE_COLOR.stroke_width(1),
        ))?;
        let style = font(CAPTION_FONT).color(&MISSING_VALUE_COLOR).pos(centered);
        return area.draw(&Text::new("-", center, style));
    };
    let fill = if grows { GROWS } else { viridis(t) };
    area.draw(&Rectangle::new(corners, fill.filled()))?;
    // Dark text on the bright end of viridis, white on the dark end.
    let ink = if t > 0.6 && !grows { BLACK } else { WHITE };
    let text = shown.text(value);
    let style = font(VALUE_FONT).color(&ink).pos(centered);
    let (tw, th) = area.estimate_text_size(&text, &style)?;
    let fits = i64::from(tw) + 6 < i64::from(x1 - x0) && i64::from(th) + 4 < i64::from(y1 - y0);
    if fits {
        area.draw(&Text::new(text, center, style))?;
    }
    Ok(())
}

/// Every `stride`-th label keeps labels `need` px wide from overlapping in `have` px.
fn label_stride(need: i32, have: i32) -> usize {
    if have <= 0 {
        return 1;
    }
    usize::try_from((need + have - 1) / have)
        .unwrap_or(1)
        .max(1)
}

/// The rate labels under the columns, the eps labels left of the rows, and the
/// two axis descriptions; labels are thinned out when the cells are too small.
fn draw_axis_labels<DB: DrawingBackend>(
    area: &Area<DB>,
    rect: PlotRect,
    rates: &[f64],
    eps: &[f64],
) -> DrawResult<DB> {
    let tick = font(TICK_FONT);
    let labels: Vec<String> = rates.iter().map(|&r| rate_label(r)).collect();
    let mut widest = 0;
    for label in &labels {
        widest = widest.max(area.estimate_text_size(label, &tick)?.0);
    }
    let col_px = (rect.x1 - rect.x0) / rect.cols.max(1) as i32;
    let stride = label_stride(i32::try_from(widest).unwrap_or(i32::MAX) + 10, col_px);
    let below = tick.pos(Pos::new(HPos::Center, VPos::Top));
    for (i, label) in labels.iter().enumerate().step_by(stride) {
        area.draw(&Text::new(
            label.as_str(),
            (rect.center_x(i), rect.y1 + 6),
            below.clone(),
        ))?;
    }
    let mid_x = (rect.x0 + rect.x1) / 2;
    let desc_below = font(CAPTION_FONT).pos(Pos::new(HPos::Center, VPos::Top));
    area.draw(&Text::new(
        "loop rate [Hz]",
        (mid_x, rect.y1 + 36),
        desc_below,
    ))?;

    let row_px = (rect.y1 - rect.y0) / rect.rows.max(1) as i32;
    let stride = label_stride(TICK_FONT as i32 + 6, row_px);
    let left = font(TICK_FONT).pos(Pos::new(HPos::Right, VPos::Center));
    for (j, &e) in eps.iter().enumerate().step_by(stride) {
        let at = (rect.x0 - 8, rect.center_y(j));
        area.draw(&Text::new(short_number(e), at, left.clone()))?;
    }
    let mid_y = (rect.y0 + rect.y1) / 2;
    let desc_left = font(CAPTION_FONT)
        .transform(FontTransform::Rotate270)
        .pos(Pos::new(HPos::Center, VPos::Top));
    area.draw(&Text::new("observer eps", (8, mid_y), desc_left))
}

/// The outcome legend: a swatch and a label per outcome present, in two columns.
fn draw_outcome_legend<DB: DrawingBackend>(
    area: &Area<DB>,
    styles: &[OutcomeStyle],
) -> DrawResult<DB> {
    let (w, _) = area.dim_in_pixel();
    let col_w = (i32::try_from(w).unwrap_or(i32::MAX) - PANEL_LEFT_PX) / 2;
    let rows = styles.len().div_ceil(2).max(1);
    let label_style = font(16).pos(Pos::new(HPos::Left, VPos::Center));
    for (k, style) in styles.iter().enumerate() {
        let x = PANEL_LEFT_PX + col_w * (k / rows) as i32;
        let y = 18 + 28 * (k % rows) as i32;
        draw_swatch(area, [(x, y - 10), (x + 32, y + 10)], style)?;
        area.draw(&Text::new(
            style.label.as_str(),
            (x + 40, y),
            label_style.clone(),
        ))?;
    }
    Ok(())
}

/// The decades of the scale to tick; its two ends when fewer than two decades fall
/// inside. At most about eight, so that the labels have room.
fn scale_ticks(scale: LogScale) -> Vec<f64> {
    let (first, last) = (scale.lo.ceil(), scale.hi.floor());
    let mut ticks: Vec<f64> = Vec::new();
    let mut v = first;
    while v <= last && ticks.len() < 64 {
        ticks.push(v);
        v += 1.0;
    }
    if ticks.len() < 2 {
        return vec![scale.lo, scale.hi];
    }
    let stride = ticks.len().div_ceil(8);
    ticks.into_iter().step_by(stride).collect()
}

/// The colour bar of the error panel, under its grid and as wide, ticked in metres.
fn draw_colour_bar<DB: DrawingBackend>(
    area: &Area<DB>,
    rect: PlotRect,
    scale: Option<LogScale>,
    value: MapValue,
) -> DrawResult<DB> {
    let (x0, x1, top, bottom) = (rect.x0, rect.x1, 14, 40);
    let mid = (x0 + x1) / 2;
    let centered_top = |size| font(size).pos(Pos::new(HPos::Center, VPos::Top));
    let Some(scale) = scale else {
        return area.draw(&Text::new(
            "no measured errors",
            (mid, top),
            centered_top(CAPTION_FONT),
        ));
    };
    let width = f64::from((x1 - x0).max(1));
    for x in (x0..x1).step_by(3) {
        let t = (f64::from(x - x0) + 1.5) / width;
        let right = (x + 3).min(x1);
        area.draw(&Rectangle::new(
            [(x, top), (right, bottom)],
            viridis(t).filled(),
        ))?;
    }
    area.draw(&Rectangle::new(
        [(x0, top), (x1, bottom)],
        AXIS_COLOR.stroke_width(1),
    ))?;
    for v in scale_ticks(scale) {
        let f = (v - scale.lo) / (scale.hi - scale.lo);
        let x = x0 + (width * f).round() as i32;
        area.draw(&PathElement::new(
            vec![(x, bottom), (x, bottom + 6)],
            AXIS_COLOR.stroke_width(1),
        ))?;
        // Labels at the bar's ends are kept from running past the panel.
        let h = if x - x0 < 30 {
            HPos::Left
        } else if x1 - x < 30 {
            HPos::Right
        } else {
            HPos::Center
        };
        let style = font(TICK_FONT).pos(Pos::new(h, VPos::Top));
        area.draw(&Text::new(compact(10f64.powf(v)), (x, bottom + 8), style))?;
    }
    let range = format!(
        "{}: {} to {}",
        value.scale_label(),
        compact(10f64.powf(scale.lo)),
        compact(10f64.powf(scale.hi))
    );
    area.draw(&Text::new(range, (mid, bottom + 34), centered_top(16)))?;
    let shared = "the same scale on every map of the sweep";
    area.draw(&Text::new(shared, (mid, bottom + 56), centered_top(16)))
}

/// The note under the figure: what the black line is, and what hatching means.
fn draw_boundary_note<DB: DrawingBackend>(area: &Area<DB>, hatched: bool) -> DrawResult<DB> {
    let (_, h) = area.dim_in_pixel();
    let y = i32::try_from(h / 2).unwrap_or(0);
    let x = PANEL_LEFT_PX;
    let sample = PathElement::new(vec![(x, y), (x + 36, y)], BLACK.stroke_width(5));
    area.draw(&sample)?;
    let mut note =
        "black line: sampled theory's stability boundary (spectral radius = 1)".to_string();
    if hatched {
        note.push_str("; hatched: not run, coloured by the theory");
    }
    let style = font(16).pos(Pos::new(HPos::Left, VPos::Center));
    area.draw(&Text::new(note, (x + 46, y), style))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{check_files, TempDir};

    const RATES: [f64; 3] = [250.0, 1000.0, 10_000.0];
    const EPS: [f64; 2] = [0.005, 0.02];

    fn cell(rate_hz: f64, eps: f64, discretization: Discretization) -> MapCell {
        MapCell {
            rate_hz,
            eps,
            discretization,
            interval: IntervalPolicy::Measured,
            noise_std_m: 0.0,
            mass_scale: 1.0,
            outcome: CellOutcome::Run(RunStatus::Completed),
            theory_stable: Some(true),
            max_position_error_m: Some(eps * 1e-3 * 250.0 / rate_hz),
            observer_growth_rate_per_s: None,
        }
    }

    /// The full RATES x EPS grid for `discretization`, theory stable from 1 kHz up.
    fn grid(discretization: Discretization) -> Vec<MapCell> {
        let mut cells = Vec::new();
        for &eps in &EPS {
            for &rate in &RATES {
                let mut c = cell(rate, eps, discretization);
                if rate < 1000.0 {
                    c.theory_stable = Some(false);
                    c.outcome = CellOutcome::Run(RunStatus::Diverged);
                }
                cells.push(c);
            }
        }
        cells
    }

    fn names(written: &[PathBuf]) -> Vec<String> {
        let name = |p: &PathBuf| p.file_name().map(|n| n.to_string_lossy().into_owned());
        written.iter().filter_map(name).collect()
    }

    /// The black bars the boundary is drawn with in an SVG: filled black rectangles.
    fn boundary_bars(svg: &Path) -> usize {
        let text = std::fs::read_to_string(svg).expect("the SVG is readable");
        text.split('<')
            .filter(|e| e.starts_with("rect") && e.contains("fill=\"#000000\""))
            .count()
    }

    #[test]
    fn two_discretizations_write_one_map_each() {
        let dir = TempDir::new("sweep-map-two");
        let mut cells = grid(Discretization::Euler);
        cells.extend(grid(Discretization::Discrete));
        let written = write_sweep_maps(&cells, &dir.0).expect("maps are written");
        assert_eq!(written.len(), 4);
        let discrete = ["map_discrete_measured.png", "map_discrete_measured.svg"];
        check_files(&dir.0, &written[..2], &discrete, "discrete discretization");
        let euler = ["map_euler_measured.png", "map_euler_measured.svg"];
        check_files(&dir.0, &written[2..], &euler, "euler discretization");
        let svg = std::fs::read_to_string(&written[1]).expect("the SVG is readable");
        for text in [
            "outcome",
            "max position estimation error after settling",
            "1k",
        ] {
            assert!(svg.contains(text), "the map lacks {text:?}");
        }
        assert!(svg.contains("spectral radius = 1"));
    }

    #[test]
    fn boundary_is_drawn_where_theory_flips_and_only_there() {
        let dir = TempDir::new("sweep-map-boundary");
        let written = write_sweep_maps(&grid(Discretization::Discrete), &dir.0).expect("maps");
        // One flip per eps row, between 250 Hz and 1 kHz, on each of the two panels.
        assert_eq!(boundary_bars(&written[1]), 2 * EPS.len());

        let mut uniform = grid(Discretization::Discrete);
        for c in &mut uniform {
            c.theory_stable = Some(true);
        }
        let dir = TempDir::new("sweep-map-uniform");
        let written = write_sweep_maps(&uniform, &dir.0).expect("maps");
        assert_eq!(boundary_bars(&written[1]), 0);
    }

    #[test]
    fn boundary_edges_follow_the_flips_in_both_directions() {
        // 2 x 2, bottom row first: stable only in the top right cell.
        let theory = [Some(false), Some(false), Some(false), Some(true)];
        let edges = boundary_edges(&theory, 2);
        assert_eq!(edges, vec![((1, 1), (2, 1)), ((1, 1), (1, 2))]);
        // Unknown theory and a missing cell draw no boundary.
        let theory = [Some(true), None, Some(false), None];
        assert_eq!(boundary_edges(&theory, 2), vec![((0, 1), (1, 1))]);
        assert!(boundary_edges(&[None, Some(true)], 2).is_empty());
        assert!(boundary_edges(&[], 0).is_empty());
    }

    #[test]
    fn noise_and_mass_get_a_figure_each_and_a_suffix_only_when_they_vary() {
        let dir = TempDir::new("sweep-map-groups");
        let mut cells = Vec::new();
        for (noise, mass) in [(0.01, 1.0), (0.0, 1.0), (0.0, 1.2), (0.01, 1.2)] {
            cells.extend(grid(Discretization::HeldExp).into_iter().map(|mut c| {
                c.noise_std_m = noise;
                c.mass_scale = mass;
                c.interval = IntervalPolicy::Nominal;
                c
            }));
        }
        let written = write_sweep_maps(&cells, &dir.0).expect("maps");
        let stems = [
            "map_held-exp_nominal_noise0_mass1",
            "map_held-exp_nominal_noise0_mass1p2",
            "map_held-exp_nominal_noise0p01_mass1",
            "map_held-exp_nominal_noise0p01_mass1p2",
        ];
        let expected: Vec<String> = stems
            .iter()
            .flat_map(|s| [format!("{s}.png"), format!("{s}.svg")])
            .collect();
        assert_eq!(names(&written), expected);
        let svg = std::fs::read_to_string(&written[7]).expect("the SVG is readable");
        assert!(svg.contains("noise 0.01 m, mass ×1.2"));

        let dir = TempDir::new("sweep-map-one-group");
        let written = write_sweep_maps(&grid(Discretization::HeldExp), &dir.0).expect("maps");
        assert_eq!(
            names(&written),
            ["map_held-exp_measured.png", "map_held-exp_measured.svg"]
        );
    }

    #[test]
    fn empty_input_writes_nothing() {
        let dir = TempDir::new("sweep-map-empty");
        let written = write_sweep_maps(&[], &dir.0).expect("nothing to fail");
        assert!(written.is_empty());
        assert!(!dir.0.exists(), "the folder is not even created");
    }

    #[test]
    fn odd_cells_are_drawn_without_panicking() {
        let dir = TempDir::new("sweep-map-odd");
        let mut cells = grid(Discretization::Discrete);
        cells[0].max_position_error_m = None;
        cells[1].max_position_error_m = Some(f64::INFINITY);
        cells[2].max_position_error_m = Some(0.0);
        cells[3].outcome = CellOutcome::NotRun;
        cells[4].outcome = CellOutcome::Run(RunStatus::Interrupted);
        cells[5].theory_stable = None;
        cells.push(MapCell {
            rate_hz: f64::NAN,
            eps: f64::INFINITY,
            ..cell(1.0, 1.0, Discretization::Discrete)
        });
        let written = write_sweep_maps(&cells, &dir.0).expect("maps");
        assert_eq!(written.len(), 2);
        let svg = std::fs::read_to_string(&written[1]).expect("the SVG is readable");
        assert!(svg.contains("interrupted") && svg.contains("not run, theory unstable"));
        // Only the outcomes present are in the legend.
        assert!(!svg.contains("failsafe") && !svg.contains("refused"));

        // Not a single finite grid point: a note instead of a grid.
        let lone = [MapCell {
            rate_hz: f64::NAN,
            ..cell(1.0, 1.0, Discretization::Discrete)
        }];
        let written = write_sweep_maps(&lone, &dir.0).expect("maps");
        let svg = std::fs::read_to_string(&written[1]).expect("the SVG is readable");
        assert!(svg.contains("no finite grid points"));
    }

    /// With the observer's rate, each group gets a second map of it: cells coloured by
    /// how fast the error dies out, the one where it grows red with its value.
    #[test]
    fn the_observers_rate_gets_maps_of_its_own_with_growth_in_red() {
        let dir = TempDir::new("sweep-map-observer");
        let mut cells = grid(Discretization::Euler);
        for c in &mut cells {
            // Euler's own margin at eps = 0.005: ln|1 - 3h / eps| / h.
            let h = 1.0 / c.rate_hz;
            c.observer_growth_rate_per_s = Some((1.0 - 3.0 * h / c.eps).abs().ln() / h);
        }
        let written = write_sweep_maps(&cells, &dir.0).expect("maps");
        assert_eq!(
            names(&written),
            [
                "map_euler_measured.png",
                "map_euler_measured.svg",
                "observer_rate_map_euler_measured.png",
                "observer_rate_map_euler_measured.svg",
            ]
        );
        let svg = std::fs::read_to_string(&written[3]).expect("the SVG is readable");
        assert!(svg.contains("observer&apos;s own growth rate"));
        assert!(svg.contains("decay rate [1/s], log scale (red: grows)"));
        // 250 Hz at eps = 0.005: 1 - 2.4 = -1.4, |.| > 1: grows at +84 /s.
        assert!(svg.contains("\n84\n") && svg.contains("#D62728"));
        assert!(svg.contains("\n-916\n"), "1 kHz at eps = 0.005");
        // Without it, no such map.
        let plain = write_sweep_maps(&grid(Discretization::Euler), &dir.0).expect("maps");
        assert_eq!(plain.len(), 2);
    }

    #[test]
    fn numbers_are_labelled_short_and_file_safe() {
        let rates: Vec<String> = [250.0, 1000.0, 2500.0, 10_000.0, 2e6]
            .iter()
            .map(|&r| rate_label(r))
            .collect();
        assert_eq!(rates, ["250", "1k", "2.5k", "10k", "2M"]);
        assert_eq!(short_number(0.005), "0.005");
        assert_eq!(short_number(1e-5), "1e-5");
        assert_eq!(short_number(0.1 + 0.2), "0.3");
        assert_eq!(file_number(0.01), "0p01");
        assert_eq!(file_number(-1.5), "m1p5");
        assert_eq!(file_number(2e-6), "2em6");
        assert_eq!(file_number(f64::NAN), "NaN");
        assert_eq!(compact(0.000_231_4), "0.00023");
        assert_eq!(compact(1.24e-7), "1.2e-7");
    }

    #[test]
    fn the_error_scale_spans_the_sweep_in_decades() {
        let mut cells = grid(Discretization::Discrete);
        for c in &mut cells {
            c.max_position_error_m = None;
        }
        assert_eq!(LogScale::over(&cells, MapValue::PositionError), None);
        cells[0].max_position_error_m = Some(1e-4);
        cells[1].max_position_error_m = Some(1e-1);
        cells[2].max_position_error_m = Some(f64::NAN);
        let scale = LogScale::over(&cells, MapValue::PositionError).expect("a scale");
        assert!((scale.lo + 4.0).abs() < 1e-12 && (scale.hi + 1.0).abs() < 1e-12);
        assert_eq!(scale.position(1e-4), Some(0.0));
        assert_eq!(scale.position(1e-1), Some(1.0));
        assert_eq!(scale.position(0.0), Some(0.0));
        assert_eq!(scale.position(f64::NAN), None);
        assert_eq!(scale_ticks(scale), vec![-4.0, -3.0, -2.0, -1.0]);
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        assert_eq!(viridis(f64::NAN), RGBColor(68, 1, 84));
        // A single value gets a decade around it.
        cells[0].max_position_error_m = None;
        let scale = LogScale::over(&cells, MapValue::PositionError).expect("a scale");
        assert!((scale.lo + 1.5).abs() < 1e-12 && (scale.hi + 0.5).abs() < 1e-12);
    }
}
