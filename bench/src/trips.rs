//! What the ring's originator A measures and reports (the bench reads it back), free
//! running or on a clock, and what both ways of originating share.

use std::time::Duration;

use bus::{BusError, Input};
use frames::{ControlFrame, RunCommand};
use serde::{Deserialize, Serialize};

use timing::deadline::MissCounts;
use timing::histogram::{LatencyHistogram, Percentiles, StallReport};

/// How long A waits for the command answering its measurement.
pub(super) const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

/// Whether the supervisor's run control says stop (or failsafe).
pub(super) fn stop_requested(control: &mut Input<ControlFrame>) -> Result<bool, BusError> {
    Ok(matches!(
        control.latest_command()?,
        Some(RunCommand::Stop | RunCommand::Failsafe)
    ))
}

/// A's measurement in its report (zeros and empty for B and C), which the bench
/// reads back.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct RoundTrips {
    /// Round trips before measuring.
    pub(super) warmup_round_trips: u64,
    /// Measured round trips.
    pub(super) round_trips: u64,
    /// From the first measured publish to the last receive, s.
    pub(super) measured_s: f64,
    /// `round_trips / measured_s`.
    pub(super) round_trips_per_s: f64,
    /// Measurement published -> command received, measured round trips.
    pub(super) rtt: Percentiles,
    /// The measured cycles, and which took over 1 ms (not on a clock).
    pub(super) cycle_stalls: Option<StallReport>,
    /// On a clock (`--rate`): the ticks, their jitter and every cycle's verdict.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) periodic: Option<PeriodicTrips>,
}

impl RoundTrips {
    /// B's and C's: they time nothing.
    pub(super) fn none() -> Self {
        Self {
            warmup_round_trips: 0,
            round_trips: 0,
            measured_s: 0.0,
            round_trips_per_s: 0.0,
            rtt: LatencyHistogram::new().percentiles_us(),
            cycle_stalls: None,
            periodic: None,
        }
    }
}

/// What a periodic ring's A adds to its report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeriodicTrips {
    pub rate_hz: f64,
    pub period_ns: u64,
    /// Ticks A ran (one measurement each).
    pub ticks: u64,
    /// The first ticks, whose cycles are not judged (`deadlines.warmup_ms`).
    pub warmup_cycles: u64,
    /// Every judged cycle's verdict by the loop's rule: `cycles_checked` = `on_time` +
    /// `stage_late` + `host_stall` + `tick_late` + `lost`.
    pub misses: MissCounts,
    /// Actual minus intended wake-up of every tick after the first, as the plant's.
    pub tick_jitter_us: Percentiles,
}
