//! `summary.json`: what a run did, in numbers (documented in docs/outputs.md).

use serde::Serialize;

use crate::multiprocess::MultiProcessResult;
use crate::sim::{CycleRecord, RunEnd, SimResult};
use crate::validate::Scenario;

/// Running statistics of a run, updated once per cycle without allocating.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStatistics {
    settle_s: f64,
    cycles: u64,
    sum_sq_tracking: [f64; 3],
    max_tracking: [f64; 3],
    max_estimation: [[f64; 4]; 3],
    max_inputs: [f64; 4],
    saturated_cycles: u64,
}

impl RunStatistics {
    pub fn new(settle_s: f64) -> Self {
        Self {
            settle_s,
            cycles: 0,
            sum_sq_tracking: [0.0; 3],
            max_tracking: [0.0; 3],
            max_estimation: [[0.0; 4]; 3],
            max_inputs: [0.0; 4],
            saturated_cycles: 0,
        }
    }

    pub fn add(&mut self, record: &CycleRecord) {
        let row = &record.row;
        self.cycles += 1;
        for i in 0..3 {
            let e = row.position[i] - row.position_ref[i];
            self.sum_sq_tracking[i] += e * e;
            self.max_tracking[i] = self.max_tracking[i].max(e.abs());
        }
        if row.t >= self.settle_s {
            for i in 0..3 {
                for k in 0..4 {
                    let e = (record.estimate.axes[i][k] - record.truth_chain.axes[i][k]).abs();
                    self.max_estimation[i][k] = self.max_estimation[i][k].max(e);
                }
            }
        }
        for (m, u) in self.max_inputs.iter_mut().zip(row.inputs) {
            *m = m.max(u.abs());
        }
        self.saturated_cycles += u64::from(record.saturated);
    }

    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    pub fn rms_tracking(&self) -> [f64; 3] {
        let n = self.cycles.max(1) as f64;
        self.sum_sq_tracking.map(|s| (s / n).sqrt())
    }
}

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
}

#[derive(Debug, Clone, Serialize)]
pub struct ObserverSummary {
    pub eps: f64,
    pub gains_g: [f64; 4],
    pub discretization: estimator::Discretization,
    pub interval: estimator::IntervalPolicy,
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
    pub fn of_sim(scenario: &Scenario, result: &SimResult) -> Self {
        Self::new(
            scenario,
            &result.end,
            &result.statistics,
            result.wall_time_s,
            "in-process",
            None,
        )
    }

    pub fn of_run(scenario: &Scenario, result: &MultiProcessResult) -> Self {
        let mode = result.report.mode.as_str();
        let report = serde_json::to_value(&result.report).ok();
        Self::new(
            scenario,
            &result.end,
            &result.statistics,
            result.wall_time_s,
            mode,
            report,
        )
    }

    fn new(
        scenario: &Scenario,
        end: &RunEnd,
        s: &RunStatistics,
        wall_time_s: f64,
        mode: &'static str,
        loop_report: Option<serde_json::Value>,
    ) -> Self {
        let c = &scenario.config;
        let (status, reason, t_s) = match end {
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
        Self {
            status,
            reason,
            t_s,
            preset: c.name.clone(),
            mode,
            rate_hz: scenario.rate_hz,
            duration_s: scenario.duration_s,
            cycles: s.cycles,
            cycles_planned: scenario.cycles,
            seed: c.plant.noise.seed,
            noise_std_m: c.plant.noise.std_m,
            observer: ObserverSummary {
                eps: c.observer.eps,
                gains_g: c.observer.gains_g.0,
                discretization: c.observer.discretization,
                interval: c.observer.interval,
            },
            forced: !scenario.forced.is_empty(),
            forced_checks: scenario.forced.clone(),
            tracking: Tracking {
                rms_m: s.rms_tracking(),
                max_m: s.max_tracking,
            },
            estimation: Estimation {
                settle_s: s.settle_s,
                max_abs_after_s: AxisChains {
                    x: s.max_estimation[0],
                    y: s.max_estimation[1],
                    z: s.max_estimation[2],
                },
            },
            inputs: Inputs {
                max_abs: s.max_inputs,
            },
            saturation: Saturation {
                cycles: s.saturated_cycles,
            },
            performance: Performance {
                wall_time_s,
                cycles_per_second: s.cycles as f64 / wall_time_s.max(1e-12),
            },
            loop_report,
        }
    }
}
