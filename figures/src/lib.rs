//! The run's figures (the `figures` crate; the supervisor writes them for each run):
//! the paper's Figures 2-5 (position, attitude, velocity and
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
//!   tick the data needs. The y axis is logarithmic, in us (a 10 ms tail would squash
//!   a linear one below p99), with the deadline dashed when there is one. Each curve follows the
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
//! # Error figure
//!
//! [`write_error_figures`] draws `errors`: the tracking error and the position and
//! velocity estimation errors, |error| per axis on log axes of whole decades. Exact
//! zeros (and values more than 20 decades below the largest) are drawn on the axis
//! floor, and the subplot's caption counts them.
//!
//! # Time axes
//!
//! Every time axis ends on a labelled tick at or after the run's end
//! ([`RunEnding`]), and an early end (failsafe, divergence) is a labelled vertical line.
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
//!
//! # Layout of this module
//!
//! `series` prepares the numbers (decimation, axis ranges, pixel-space
//! simplification), `draw` is the drawing base both families share (font, chart
//! frame and mesh look, strokes, legends, notes, writing PNG and SVG), and
//! `flight` and `latency` hold the two families of figures. [`synthetic`] makes
//! the deterministic inputs the tests and the `render_figures` example draw.

use std::path::PathBuf;

mod draw;
mod errors;
mod flight;
mod kick;
mod latency;
mod series;
mod sweep_map;
pub mod synthetic;
pub mod test_support;

pub use errors::write_error_figures;
pub use flight::write_flight_figures;
pub use kick::{write_kick_figure, KickCurves};
pub use latency::{write_latency_figures, write_percentile_figure, LatencySeries, NamedHistogram};
pub use series::MAX_POINTS_PER_SERIES;
pub use sweep_map::{write_sweep_maps, MapCell};

use quadloop_core::outcome::RunStatus;

/// How a run ended, as the time axes of its figures show it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunEnding {
    /// When the run ended, s: its time axes reach at least this far (a record's last
    /// sample is one period before the end). `None`: where the record ends.
    pub end_s: Option<f64>,
    /// How the run stopped before its planned end (failsafe, diverged): the end is
    /// then marked on every time axis with a labelled vertical line.
    pub early: Option<RunStatus>,
}

impl RunEnding {
    /// The mark of an early end, if the run ended early at a finite time.
    fn end_mark(&self) -> Option<draw::EndMark> {
        draw::EndMark::new(self.early?.as_str(), self.end_s?)
    }
}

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
