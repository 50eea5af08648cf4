//! What every loop process does around its loop: the flags it takes, the mode it runs
//! in, the report it leaves, and how an error ends it.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use frames::{FrameCounters, Tappable, TruthFrame};
use serde::{Deserialize, Serialize};

use crate::fault::{FaultPlan, FaultSpecError};
use crate::Scheduling;
use crate::{Bus, BusError, Output, Role, Topic};

/// In lockstep, the longest the plant waits for the command answering its measurement
/// before it holds the last one and samples again, so that a dropped frame stops the
/// loop this long and no longer. The supervisor's lockstep silence limit is longer.
pub const LOCKSTEP_COMMAND_WAIT_NS: u64 = 1_000_000_000;

/// How a process paces its loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The plant ticks on an absolute clock; the others run when their input arrives.
    Realtime,
    /// The plant steps only once the command answering its measurement arrives.
    Lockstep,
}

impl Mode {
    /// A loop stage's output in this mode: in lockstep every frame is also copied into
    /// the topic's tap, which the supervisor reads instead of the topic itself
    /// (docs/architecture.md: reading every frame from the other core cost the lockstep
    /// loop about a tenth of its cycles); in real time the supervisor subscribes to the
    /// topic and the frame goes out alone.
    pub fn stage_output<F: Tappable>(self, bus: &Bus, topic: Topic) -> Result<Output<F>, BusError> {
        match self {
            Mode::Lockstep => bus.tapped_output(topic),
            Mode::Realtime => bus.output(topic),
        }
    }

    /// The simulated plant's truth output in this mode: for the supervisor alone and
    /// never notified; in lockstep through the tap only, in real time on its topic
    /// (which the supervisor polls).
    pub fn truth_output(self, bus: &Bus) -> Result<Output<TruthFrame>, BusError> {
        match self {
            Mode::Lockstep => bus.tap_output(Topic::Truth),
            Mode::Realtime => bus.polled_output(Topic::Truth),
        }
    }

    /// The name on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// The flags every loop process takes (the supervisor passes exactly these; a
/// process started by hand takes the same). Each process flattens them into its own
/// command line.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// The run's id: its iceoryx2 namespace, prefix and root (`quadloop/<run-id>/...`).
    #[arg(long)]
    pub run_id: String,
    /// The run's scenario TOML, as the supervisor writes it into the run dir
    /// (`<out>/scenario.toml`): the validated scenario and its `[resolved]` section,
    /// which gives the period, cycles and initial conditions.
    #[arg(long)]
    pub scenario: PathBuf,
    #[arg(long, value_enum, default_value = "realtime")]
    pub mode: Mode,
    /// Pin this process to one core.
    #[arg(long)]
    pub core: Option<usize>,
    /// Ask for SCHED_FIFO at this priority (and mlockall); falls back with a warning.
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Where to write this process's JSON report at exit.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Inject a fault (repeatable); see `bus::fault` for the forms, e.g.
    /// `delay:estimator:3:every=100`. Faults for other roles are ignored.
    #[arg(long)]
    pub fault: Vec<String>,
}

impl ProcessArgs {
    /// The faults among `--fault` that `role`'s process applies in this run, whose
    /// period is `period_ns`.
    pub fn fault_plan(&self, role: Role, period_ns: u64) -> Result<FaultPlan, FaultSpecError> {
        FaultPlan::for_role(&self.fault, role, self.mode, period_ns)
    }

    /// Writes `report` where `--report` says, if it says; an error names the file.
    pub fn write_report(&self, report: &impl Serialize) -> Result<(), String> {
        let Some(path) = &self.report else {
            return Ok(());
        };
        write_report(path, report).map_err(|e| format!("cannot write {}: {e}", path.display()))
    }
}

/// One input's counts, as reports show them.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct InputReport {
    pub received: u64,
    pub accepted: u64,
    pub rejected: u64,
    pub rejected_by_reason: std::collections::BTreeMap<String, u64>,
    pub missing: u64,
    pub gaps: u64,
}

impl From<&FrameCounters> for InputReport {
    fn from(c: &FrameCounters) -> Self {
        Self {
            received: c.received,
            accepted: c.accepted,
            rejected: c.rejected_total(),
            rejected_by_reason: c
                .rejected_by_reason()
                .map(|(name, n)| (name.to_owned(), n))
                .collect(),
            missing: c.missing,
            gaps: c.gaps,
        }
    }
}

/// What a loop process reports at its exit (`--report FILE`, JSON): what every role
/// reports, and its role's own part `S` (`plant::process::PlantReport`, ...), whose
/// fields stand beside these in the file. The supervisor reads it back with the same
/// type.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ProcessReport<S> {
    pub role: Role,
    pub mode: Mode,
    /// How its loop ended: "completed", "stopped", "failsafe", "<producer>-gone", ...
    pub end: String,
    /// Samples handed to iceoryx2: its frames and their tap batches.
    pub samples_sent: u64,
    /// Heap allocations from the go to the end (null when the allocator does not count).
    pub loop_allocations: Option<u64>,
    /// Each fault it applied (its debug text) and how many times it acted.
    pub faults_applied: Vec<(String, u64)>,
    pub control_input: InputReport,
    pub scheduling: Scheduling,
    #[serde(flatten)]
    pub stage: S,
}

/// Writes a process's report as JSON (the supervisor merges them into summary.json).
pub fn write_report(path: &Path, report: &impl Serialize) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(report).map_err(std::io::Error::other)?;
    std::fs::write(path, text + "\n")
}

/// A loop process's entry point around its `run`: an error is printed as
/// `<role>: error: ...` (with its causes) and exits with code 1.
pub fn process_main<E: std::fmt::Display>(
    role: Role,
    run: impl FnOnce() -> Result<ExitCode, E>,
) -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{role}: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
