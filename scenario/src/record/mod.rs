//! The run's record: what every cycle produced, how the run ended, and its running
//! statistics. `sim` (the in-process loop), the launcher (the watch of a
//! multi-process run) and the run's files all depend on this module, and it on none
//! of them.

pub mod kick;
mod observed;
mod statistics;

pub use observed::{Divergence, ObservedCycle, RecordContext};
pub use quadloop_core::record::TrajectoryRow;
pub use statistics::RunStatistics;

use quadloop_core::outcome::{MissClass, RunStatus};
use quadloop_core::FlatState;

/// What one cycle produced, for the record and the statistics.
#[derive(Debug, Clone, Copy)]
pub struct CycleRecord {
    pub row: TrajectoryRow,
    /// The true flat chains at the sample time.
    pub truth_chain: FlatState,
    /// The observer's estimate at the sample time.
    pub estimate: FlatState,
    pub saturated: bool,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEnd {
    Completed,
    Diverged {
        reason: String,
        t_s: f64,
    },
    /// The loop broke in a way the failsafe does not cover: multi-process runs only.
    Failed {
        reason: String,
    },
    /// The supervisor declared failsafe (misses, silence, a dead process).
    Failsafe {
        reason: String,
        t_s: f64,
    },
    /// A signal asked the supervisor to stop.
    Interrupted {
        signal: i32,
    },
}

impl RunEnd {
    /// Its status, the word `summary.json` carries.
    pub fn status(&self) -> RunStatus {
        match self {
            RunEnd::Completed => RunStatus::Completed,
            RunEnd::Diverged { .. } => RunStatus::Diverged,
            RunEnd::Failed { .. } => RunStatus::Failed,
            RunEnd::Failsafe { .. } => RunStatus::Failsafe,
            RunEnd::Interrupted { .. } => RunStatus::Interrupted,
        }
    }

    /// Why it ended before its planned end, if it did.
    pub fn reason(&self) -> Option<String> {
        match self {
            RunEnd::Completed => None,
            RunEnd::Diverged { reason, .. }
            | RunEnd::Failed { reason }
            | RunEnd::Failsafe { reason, .. } => Some(reason.clone()),
            RunEnd::Interrupted { signal } => Some(format!("stopped by signal {signal}")),
        }
    }

    /// When it ended early, where that time is known (the run's time, s).
    pub fn t_s(&self) -> Option<f64> {
        match self {
            RunEnd::Diverged { t_s, .. } | RunEnd::Failsafe { t_s, .. } => Some(*t_s),
            _ => None,
        }
    }
}

/// In a word or a sentence: "completed", or how and why not.
impl std::fmt::Display for RunEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunEnd::Completed => write!(f, "completed"),
            RunEnd::Diverged { reason, t_s } => write!(f, "diverged at t = {t_s:.4} s: {reason}"),
            RunEnd::Failed { reason } => write!(f, "failed: {reason}"),
            RunEnd::Failsafe { reason, t_s } => write!(f, "failsafe at t = {t_s:.4} s: {reason}"),
            RunEnd::Interrupted { signal } => write!(f, "interrupted by signal {signal}"),
        }
    }
}

/// A finished run, in-process or multi-process: how it ended, its record and its
/// statistics.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub end: RunEnd,
    pub rows: Vec<TrajectoryRow>,
    pub statistics: RunStatistics,
    /// Wall time of the loop alone (no file writing), s.
    pub wall_time_s: f64,
    /// What the observer's adaptive eps did (`None`: eps is fixed, or the estimator's
    /// report did not come).
    pub adaptive_eps: Option<estimator::adaptive::AdaptiveEpsTrace>,
    /// The deadline misses the supervisor kept (the first 1,000): sample time s and
    /// class; none in process, where
    /// nothing has a deadline.
    pub deadline_misses: Vec<(f64, MissClass)>,
    /// How the estimate came back after a kick (`kick:estimator:...`; multi-process
    /// runs only).
    pub kick: Option<kick::KickResponse>,
}
