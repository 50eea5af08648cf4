//! The run's record: what every cycle produced, how the run ended, and its running
//! statistics. `sim` (the in-process loop), `multiprocess` (the watch of a
//! multi-process run) and `summary` all depend on this module, and it on none of them.

mod observed;
mod statistics;

pub use observed::{Divergence, ObservedCycle, RecordContext};
pub use quadloop_core::record::TrajectoryRow;
pub use statistics::RunStatistics;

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
    /// class ("stage-late", "host-stall", "tick-late", "lost"); none in process, where
    /// nothing has a deadline.
    pub deadline_misses: Vec<(f64, &'static str)>,
}
