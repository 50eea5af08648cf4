//! `summary.json`: what a run did, in numbers (documented in docs/outputs.md).

use serde::Serialize;

use crate::multiprocess::LoopReport;
use crate::record::{RunEnd, RunOutcome};
use crate::validate::Scenario;

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// "completed", "diverged", "failsafe", "interrupted" or "failed".
    pub status: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Sample time at which the run diverged, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    pub preset: String,
    /// "in-process" for `supervisor sim`, "lockstep" or "realtime" for `supervisor run`.
    pub mode: &'static str,
    pub rate_hz: f64,
    pub duration_s: f64,
    /// Cycles completed.
    pub cycles: u64,
    /// Cycles planned.
    pub cycles_planned: u64,
    pub seed: u64,
    pub noise_std_m: f64,
    pub observer: ObserverSummary,
    /// True when `--allow-unstable` overrode failed stability checks.
    pub forced: bool,
    pub forced_checks: Vec<String>,
    pub tracking: Tracking,
    pub estimation: Estimation,
    pub inputs: Inputs,
    pub saturation: Saturation,
    pub performance: Performance,
    /// The multi-process loop: processes, frames, scheduling (`supervisor run` only).
    #[serde(rename = "loop", skip_serializing_if = "Option::is_none")]
    pub loop_report: Option<serde_json::Value>,
    /// The real run's timing the cycles were replayed on (`supervisor sim
    /// --replay-timing` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replayed_timing: Option<crate::sim::ReplayedTiming>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ObserverSummary {
    pub eps: f64,
    pub gains_g: [f64; 4],
    pub discretization: estimator::Discretization,
    pub interval: estimator::IntervalPolicy,
    /// The adaptive eps's settings and what it did (absent: eps is fixed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive_eps: Option<estimator::adaptive::AdaptiveEps>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive_eps_result: Option<estimator::adaptive::AdaptiveEpsTrace>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    /// RMS of true minus reference position per axis, m.
    pub rms_m: [f64; 3],
    /// Largest absolute position error per axis, m.
    pub max_m: [f64; 3],
}

#[derive(Debug, Clone, Serialize)]
pub struct Estimation {
    pub settle_s: f64,
    /// Cycles from `settle_s` on, over which `max_abs_after_s` is taken (0: the run
    /// ended before, and nothing was measured).
    pub cycles_after_settle: u64,
    /// Per axis, the largest absolute error of the four chain components
    /// `[position m, velocity m/s, acceleration m/s^2, jerk m/s^3]` from `settle_s` on.
    pub max_abs_after_s: AxisChains,
}

#[derive(Debug, Clone, Serialize)]
pub struct AxisChains {
    pub x: [f64; 4],
    pub y: [f64; 4],
    pub z: [f64; 4],
}

#[derive(Debug, Clone, Serialize)]
pub struct Inputs {
    /// Largest `|tau1|, |tau2|, |tau3|, |tau4|` applied.
    pub max_abs: [f64; 4],
}

#[derive(Debug, Clone, Serialize)]
pub struct Saturation {
    /// Cycles in which the peaking guard clamped anything.
    pub cycles: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Performance {
    /// Wall time of the loop alone (no file writing), s.
    pub wall_time_s: f64,
    pub cycles_per_second: f64,
}

impl Summary {
    /// The summary of a finished run; `loop_report` of a multi-process run, whose mode
    /// it gives (an in-process run has none).
    pub fn of(scenario: &Scenario, outcome: &RunOutcome, loop_report: Option<&LoopReport>) -> Self {
        let c = &scenario.config;
        let s = &outcome.statistics;
        let (status, reason, t_s) = match &outcome.end {
            RunEnd::Completed => ("completed", None, None),
            RunEnd::Diverged { reason, t_s } => ("diverged", Some(reason.clone()), Some(*t_s)),
            RunEnd::Failed { reason } => ("failed", Some(reason.clone()), None),
            RunEnd::Failsafe { reason, t_s } => ("failsafe", Some(reason.clone()), Some(*t_s)),
            RunEnd::Interrupted { signal } => (
                "interrupted",
                Some(format!("stopped by signal {signal}")),
                None,
            ),
        };
        let [x, y, z] = s.max_estimation();
        Self {
            status,
            reason,
            t_s,
            preset: c.name.clone(),
            mode: loop_report.map_or("in-process", |r| r.mode.as_str()),
            rate_hz: scenario.rate_hz,
            duration_s: scenario.duration_s,
            cycles: s.cycles(),
            cycles_planned: scenario.cycles,
            seed: c.plant.noise.seed,
            noise_std_m: c.plant.noise.std_m,
            observer: ObserverSummary {
                eps: c.observer.eps,
                gains_g: c.observer.gains_g.0,
                discretization: c.observer.discretization,
                interval: c.observer.interval,
                adaptive_eps: c.observer.adaptive_eps,
                adaptive_eps_result: outcome.adaptive_eps,
            },
            forced: !scenario.forced.is_empty(),
            forced_checks: scenario.forced.clone(),
            tracking: Tracking {
                rms_m: s.rms_tracking(),
                max_m: s.max_tracking(),
            },
            estimation: Estimation {
                settle_s: s.settle_s(),
                cycles_after_settle: s.cycles_after_settle(),
                max_abs_after_s: AxisChains { x, y, z },
            },
            inputs: Inputs {
                max_abs: s.max_inputs(),
            },
            saturation: Saturation {
                cycles: s.saturated_cycles(),
            },
            performance: Performance {
                wall_time_s: outcome.wall_time_s,
                cycles_per_second: s.cycles() as f64 / outcome.wall_time_s.max(1e-12),
            },
            loop_report: loop_report.and_then(|r| serde_json::to_value(r).ok()),
            replayed_timing: None,
        }
    }

    /// The summary of a run replayed on a real run's timing.
    pub fn of_replay(scenario: &Scenario, replay: &crate::sim::Replay) -> Self {
        Self {
            mode: "replay",
            replayed_timing: Some(replay.timing.clone()),
            ..Self::of(scenario, &replay.outcome, None)
        }
    }
}
