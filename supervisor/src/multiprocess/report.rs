//! What a multi-process run leaves behind beyond the record: the loop's report for
//! summary.json's "loop" section, the latency histograms as `.hgrm`/`.hlog` files, and
//! the latency figures. Written after the run, from what the watch kept; nothing here
//! runs while the loop flies.

use std::collections::BTreeMap;
use std::path::Path;

use bus::{Mode, ProcessReport, Scheduling};
use controller::process::ControllerReport;
use estimator::process::EstimatorReport;
use plant::process::PlantReport;
use serde::de::DeserializeOwned;
use serde::Serialize;

use bus::Role;

use super::watch::{DeadlineReport, TimingReport, Watch};
use crate::children::ChildExit;
use crate::files::WriteError;
use crate::replay::{GrowthRate, RecordedTiming};

/// What the run's loop looked like, for summary.json's "loop" section.
#[derive(Debug, Clone, Serialize)]
pub struct LoopReport {
    pub run_id: String,
    pub mode: Mode,
    /// Stale iceoryx2 resources of dead earlier runs removed before this one.
    pub stale_resources_removed: usize,
    /// Time from spawning to every port connected, s.
    pub connect_time_s: f64,
    /// Frames the supervisor observed, per topic (its own passive subscriptions).
    pub observed: BTreeMap<String, bus::InputReport>,
    /// Each loop process's own report, as it wrote it (`ROLE.json`).
    pub processes: ProcessReports,
    pub exits: Vec<ChildExit>,
    pub supervisor_scheduling: Scheduling,
    /// iceoryx2 files of this run left after cleanup (0 on a clean run).
    pub resources_left: usize,
    /// The loop's latencies, compute times, tick jitter and cycles, from the frames'
    /// stamps (both modes).
    pub timing: TimingReport,
    /// Deadline accounting (realtime runs).
    pub deadlines: Option<DeadlineReport>,
    /// Cycles with a dropped frame, which have no row in trajectory.csv.
    pub cycles_without_record: u64,
    /// Measurements whose `saturation` said a rotor was at its thrust limit (a
    /// bridge's mixer; the simulated plant has no rotor limits and always says 0).
    pub measurements_saturated: u64,
    /// Console lines the supervisor dropped during the run because nobody read its
    /// console (`progress`): it went on supervising rather than wait.
    pub console_lines_dropped: u64,
    /// Every fault asked for, as its spec.
    pub faults: Vec<String>,
    /// The kills and freezes applied, with when: in real time those the supervisor
    /// sent; in lockstep those a role raised on itself at its cycle, recorded once one
    /// of them ended the run (`bus::fault`).
    pub kills_and_freezes: Vec<InjectedFault>,
    /// Children that died during the run, and how fast the supervisor acted.
    pub deaths: Vec<DeathReport>,
    /// iceoryx2's own silence detection (realtime runs; `None` in lockstep, or when it
    /// could not start, which the log says).
    pub silence_watch: Option<SilenceWatchReport>,
    /// The sampled closed loop's growth rate under this run's own sample intervals.
    pub growth_rate: Option<GrowthRate>,
}

/// Writes the run's timing as `sample_times.csv` ([`crate::replay`]).
pub(super) fn write_sample_times(
    out_dir: &Path,
    timing: &RecordedTiming,
) -> Result<(), WriteError> {
    let path = out_dir.join(crate::replay::FILE_NAME);
    std::fs::write(&path, timing.to_csv()).map_err(WriteError::at(&path))
}

/// What iceoryx2's deadlines reported.
#[derive(Debug, Clone, Serialize)]
pub struct SilenceWatchReport {
    /// "iceoryx2 WaitSet::attach_deadline on the event services".
    pub mechanism: &'static str,
    pub deadline_ms: f64,
    /// Deadline misses iceoryx2 reported, per topic (a stage silent for the deadline,
    /// and again for every further deadline it stays silent).
    pub missed_deadlines: BTreeMap<&'static str, u64>,
    /// Why the watch stopped early, if it did.
    pub failure: Option<String>,
}

/// A kill or freeze applied (`at_s`: the run's time, in lockstep its cycle's).
#[derive(Debug, Clone, Serialize)]
pub struct InjectedFault {
    pub spec: String,
    pub at_s: f64,
    /// The role it was applied to.
    #[serde(skip)]
    pub role: Role,
    #[serde(skip)]
    pub at_ns: u64,
}

/// A child that died during the run.
#[derive(Debug, Clone, Serialize)]
pub struct DeathReport {
    pub exit: ChildExit,
    /// The last cycle the supervisor saw a frame of it.
    pub last_cycle_seen: Option<u64>,
    /// From its death (the injected kill, else its last frame) to the supervisor's
    /// failsafe.
    pub detected_after_ms: f64,
    pub detected_after_cycles: f64,
    /// The nodes iceoryx2's own liveness check found dead (and cleaned up).
    pub iceoryx_dead_nodes: Vec<String>,
}

/// The loop processes' reports, each in its role's type; a process that wrote none
/// (one that died, or an external one) has none.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ProcessReports {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant: Option<ProcessReport<PlantReport>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimator: Option<ProcessReport<EstimatorReport>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<ProcessReport<ControllerReport>>,
}

impl ProcessReports {
    /// Reads the reports the processes wrote into `out_dir` (`ROLE.json`). One that is
    /// there but is not a report of its role is left out with a warning that says why.
    pub(super) fn read(out_dir: &Path) -> Self {
        Self {
            plant: read_process_report(out_dir, Role::Plant),
            estimator: read_process_report(out_dir, Role::Estimator),
            controller: read_process_report(out_dir, Role::Controller),
        }
    }

    /// Each process's scheduling as it reported it.
    pub fn scheduling(&self) -> Vec<(Role, &Scheduling)> {
        [
            self.plant.as_ref().map(|r| (r.role, &r.scheduling)),
            self.estimator.as_ref().map(|r| (r.role, &r.scheduling)),
            self.controller.as_ref().map(|r| (r.role, &r.scheduling)),
        ]
        .into_iter()
        .flatten()
        .collect()
    }
}

fn read_process_report<S: DeserializeOwned>(
    out_dir: &Path,
    role: Role,
) -> Option<ProcessReport<S>> {
    let path = out_dir.join(format!("{role}.json"));
    let text = std::fs::read_to_string(&path).ok()?;
    match serde_json::from_str(&text) {
        Ok(report) => Some(report),
        Err(e) => {
            stderr_line!(
                "warning: {} is not a {role} report ({e}); the run's report leaves it out",
                path.display()
            );
            None
        }
    }
}

/// Writes the supervisor's latency histograms as .hgrm files (values in us) and the
/// end-to-end latency's interval log (.hlog).
pub(super) fn write_histograms(
    out_dir: &Path,
    watch: &Watch<'_>,
    run_started: std::time::SystemTime,
) -> Result<(), WriteError> {
    if !watch.intervals.is_empty() {
        let path = out_dir.join("latency_end_to_end.hlog");
        let intervals: Vec<crate::histogram::LogInterval<'_>> = watch
            .intervals
            .iter()
            .map(|(start, h)| crate::histogram::LogInterval {
                start_s: *start,
                duration_s: watch.interval_s,
                histogram: h.inner(),
            })
            .collect();
        crate::histogram::write_hlog(&path, run_started, "end-to-end", &intervals)
            .map_err(WriteError::at(&path))?;
    }
    let h = &watch.histograms;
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
        std::fs::write(&path, crate::histogram::hgrm_text(hist.inner(), 1000.0))
            .map_err(WriteError::at(&path))?;
    }
    Ok(())
}

/// Draws the latency figures; a figure that fails is a warning, not a lost run (the
/// numbers are already written).
pub(super) fn draw_latency_figures(
    out_dir: &Path,
    watch: &Watch<'_>,
    title: &str,
    ending: figures::RunEnding<'_>,
) {
    let h = &watch.histograms;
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
    let misses = watch.miss_times();
    let series = figures::LatencySeries {
        end_to_end: &watch.end_to_end_series,
        misses: &misses,
        // Lockstep runs against no clock: no deadline line.
        deadline_us: if watch.timed() {
            watch.monitor.deadline_ns() as f64 / 1e3
        } else {
            f64::NAN
        },
        ending,
    };
    if let Err(e) = figures::write_latency_figures(out_dir, &histograms, &series, title) {
        stderr_line!("warning: latency figures: {e}");
    }
}
