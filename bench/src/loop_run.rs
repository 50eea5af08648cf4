//! One run of the real loop (three processes, `supervisor run`'s machinery) and the
//! numbers the bench takes from it.

use std::collections::BTreeMap;
use std::path::Path;

use bus::{Mode, Scheduling};
use serde::Serialize;

use super::BenchError;
use launcher::{self, MultiProcessRun, RunOptions};
use scenario::record::RunEnd;
use scenario::validate::Scenario;
use timing::deadline::MissCounts;
use timing::histogram::{Percentiles, StallReport};

/// One run of the real loop, as the JSON shows it.
#[derive(Debug, Serialize)]
pub struct LoopNumbers {
    pub mode: Mode,
    pub rate_hz: f64,
    /// Simulated time, s.
    pub duration_s: f64,
    pub cycles_planned: u64,
    /// Rows the supervisor recorded.
    pub cycles_completed: usize,
    /// From the go to the last record, s.
    pub wall_time_s: f64,
    /// Lockstep: the plant's cycles per second from its first measurement published to
    /// its last (their stamps), as the ring's A counts its round trips from its first
    /// publish (the supervisor's wall time also holds its start-up and its last
    /// drain); realtime: `cycles_completed / wall_time_s`.
    pub cycles_per_s: f64,
    /// How it ended: "completed", or how and why not (the JSON gives the sentence).
    #[serde(serialize_with = "as_sentence")]
    pub end: RunEnd,
    /// Measurement published -> command received by the plant (the supervisor's
    /// accounting from the frames' stamps).
    pub loop_latency_us: Percentiles,
    /// Actual minus intended wake-up of the plant's ticks (realtime only).
    pub tick_jitter_us: Option<Percentiles>,
    /// Ticks at which the answer to the previous measurement had not arrived.
    pub commands_late: Option<u64>,
    /// Realtime: every judged cycle's verdict (`cycles_checked` = `on_time` +
    /// `stage_late` + `host_stall` + `tick_late` + `lost`); null in lockstep.
    pub misses: Option<MissCounts>,
    /// Lockstep: the plant's cycles, and which took over 1 ms (the host or the
    /// kernel's throttling took the core away).
    pub cycle_stalls: Option<StallReport>,
    pub connect_time_s: f64,
    /// Frames the supervisor missed or rejected.
    pub frames_lost_by_supervisor: u64,
    /// Each process's scheduling as it reported it.
    pub scheduling: BTreeMap<String, Scheduling>,
    /// iceoryx2 files of the run left after cleanup (0 on a clean run).
    pub resources_left: usize,
}

fn as_sentence<S: serde::Serializer>(end: &RunEnd, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(end)
}

/// Runs `scenario` as three processes in `mode`, in a scratch directory removed after.
pub fn run_loop(
    scenario: &Scenario,
    options: &RunOptions,
    scratch: &Path,
) -> Result<LoopNumbers, BenchError> {
    let out_dir = scratch.join(options.mode.as_str());
    let run = launcher::run(scenario, options, &out_dir);
    let _ = std::fs::remove_dir_all(&out_dir);
    let MultiProcessRun {
        outcome, report, ..
    } = run.map_err(|e| BenchError::Failed(e.to_string()))?;

    let timing = &report.timing;
    let cycles_completed = outcome.rows.len();
    let scheduling = report
        .processes
        .scheduling()
        .into_iter()
        .map(|(role, s)| (role.as_str().to_owned(), s.clone()))
        .collect();
    let cycle_stalls = timing.cycles;
    let cycles_per_s = match cycle_stalls {
        Some(s) if s.window_s > 0.0 => s.cycles as f64 / s.window_s,
        _ => cycles_completed as f64 / outcome.wall_time_s.max(1e-12),
    };
    Ok(LoopNumbers {
        mode: options.mode,
        rate_hz: scenario.rate_hz,
        duration_s: scenario.duration_s,
        cycles_planned: scenario.cycles,
        cycles_completed,
        wall_time_s: outcome.wall_time_s,
        cycles_per_s,
        end: outcome.end.clone(),
        loop_latency_us: timing.end_to_end,
        tick_jitter_us: timing.tick_jitter,
        commands_late: report
            .processes
            .plant
            .as_ref()
            .map(|p| p.stage.commands_late),
        misses: report.deadlines.as_ref().map(|d| d.counts),
        cycle_stalls,
        connect_time_s: report.connect_time_s,
        frames_lost_by_supervisor: report
            .observed
            .values()
            .map(|i| i.missing + i.rejected)
            .sum(),
        scheduling,
        resources_left: report.resources_left,
    })
}
