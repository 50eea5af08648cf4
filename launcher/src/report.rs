//! The loop's report of a multi-process run, for summary.json's "loop" section (its
//! timing files are [`crate::TimingFiles`]). Made after the run, from what the watch
//! kept and the processes' own reports; nothing here runs while the loop flies.

use std::collections::BTreeMap;
use std::path::Path;

use bus::{Mode, ProcessReport, Scheduling};
use controller::process::ControllerReport;
use estimator::process::EstimatorReport;
use plant::process::PlantReport;
use serde::de::DeserializeOwned;
use serde::Serialize;

use bus::Role;

use super::watch::{DeadlineReport, TimingReport};
use crate::children::ChildExit;
use scenario::replay::GrowthRate;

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
