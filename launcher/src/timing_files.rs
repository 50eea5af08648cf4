//! The supervisor's own timing files of a multi-process run: the latency histograms
//! (.hgrm, values in us), the end-to-end latency's interval log (.hlog), the sample
//! times (`sample_times.csv`, [`scenario::replay`]) and the latency figures.
//!
//! They are taken out of the watch when the run ends and written by whoever writes
//! the run's files, after the summary: a full disk then loses them, not the verdict.

use std::path::Path;
use std::time::SystemTime;

use quadloop_console::files::{NotWritten, WriteError};
use quadloop_core::outcome::MissClass;
use scenario::replay::RecordedTiming;
use timing::histogram::LatencyHistogram;

use crate::watch::{LoopHistograms, Watch};

/// What the timing files are written from, owned, so that the run's end can hand it on.
pub struct TimingFiles {
    histograms: LoopHistograms,
    /// Closed intervals of the end-to-end latency log: `(start s, histogram)`.
    intervals: Vec<(f64, LatencyHistogram)>,
    interval_s: f64,
    end_to_end_series: Vec<(f64, f64)>,
    misses: Vec<(f64, MissClass)>,
    /// The deadline, us; NaN in lockstep, which runs against no clock.
    deadline_us: f64,
    /// The go, on the wall clock (the latency log's epoch).
    started_at: SystemTime,
    sample_times: RecordedTiming,
    /// The figures' title.
    title: String,
}

impl TimingFiles {
    /// Takes the timing out of `watch`, whose histograms and series it leaves empty.
    pub(crate) fn take(
        watch: &mut Watch<'_>,
        sample_times: RecordedTiming,
        started_at: SystemTime,
        title: String,
    ) -> Self {
        let misses = watch.miss_times();
        let deadline_us = if watch.timed() {
            watch.monitor.deadline_ns() as f64 / 1e3
        } else {
            f64::NAN
        };
        TimingFiles {
            histograms: std::mem::take(&mut watch.histograms),
            intervals: std::mem::take(&mut watch.intervals),
            interval_s: watch.interval_s,
            end_to_end_series: std::mem::take(&mut watch.end_to_end_series),
            misses,
            deadline_us,
            started_at,
            sample_times,
            title,
        }
    }

    /// Writes the files into `out_dir` and, with `plots`, draws the latency figures
    /// (a figure that fails is a warning: the numbers are already written). Returns
    /// the files that could not be written.
    pub fn write(
        &self,
        out_dir: &Path,
        plots: bool,
        ending: figures::RunEnding,
    ) -> Vec<NotWritten> {
        let not_written = [
            self.write_histograms(out_dir),
            self.write_sample_times(out_dir),
        ]
        .into_iter()
        .filter_map(|written| written.err())
        .map(|e| NotWritten::of_write_error(&e))
        .collect();
        if plots {
            self.draw_latency_figures(out_dir, ending);
        }
        not_written
    }

    fn write_sample_times(&self, out_dir: &Path) -> Result<(), WriteError> {
        let path = out_dir.join(scenario::replay::FILE_NAME);
        std::fs::write(&path, self.sample_times.to_csv()).map_err(WriteError::at(&path))
    }

    fn write_histograms(&self, out_dir: &Path) -> Result<(), WriteError> {
        if !self.intervals.is_empty() {
            let path = out_dir.join("latency_end_to_end.hlog");
            let intervals: Vec<timing::histogram::LogInterval<'_>> = self
                .intervals
                .iter()
                .map(|(start, h)| timing::histogram::LogInterval {
                    start_s: *start,
                    duration_s: self.interval_s,
                    histogram: h.inner(),
                })
                .collect();
            timing::histogram::write_hlog(&path, self.started_at, "end-to-end", &intervals)
                .map_err(WriteError::at(&path))?;
        }
        let h = &self.histograms;
        let files = [
            ("latency_plant_to_estimator.hgrm", &h.stages[0]),
            ("latency_estimator_to_controller.hgrm", &h.stages[1]),
            ("latency_controller_to_plant.hgrm", &h.stages[2]),
            ("latency_end_to_end.hgrm", &h.end_to_end),
            ("plant_compute.hgrm", &h.compute[0]),
            ("estimator_compute.hgrm", &h.compute[1]),
            ("controller_compute.hgrm", &h.compute[2]),
            ("plant_tick_jitter.hgrm", &h.tick_jitter),
        ];
        for (name, hist) in files {
            if hist.inner().is_empty() {
                continue;
            }
            let path = out_dir.join(name);
            std::fs::write(&path, timing::histogram::hgrm_text(hist.inner(), 1000.0))
                .map_err(WriteError::at(&path))?;
        }
        Ok(())
    }

    fn draw_latency_figures(&self, out_dir: &Path, ending: figures::RunEnding) {
        let h = &self.histograms;
        let named = [
            ("plant -> estimator", &h.stages[0]),
            ("estimator -> controller", &h.stages[1]),
            ("controller -> plant", &h.stages[2]),
            ("end to end", &h.end_to_end),
        ];
        let histograms: Vec<figures::NamedHistogram<'_>> = named
            .iter()
            .map(|(label, hist)| figures::NamedHistogram {
                label,
                histogram: hist.inner(),
            })
            .collect();
        let series = figures::LatencySeries {
            end_to_end: &self.end_to_end_series,
            misses: &self.misses,
            deadline_us: self.deadline_us,
            ending,
        };
        if let Err(e) = figures::write_latency_figures(out_dir, &histograms, &series, &self.title) {
            stderr_line!("warning: latency figures: {e}");
        }
    }
}
