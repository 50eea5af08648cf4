//! One cell of a sweep: its theory, and in replay or real mode its run.

use std::path::Path;

use estimator::{analysis, HighGainObserver};
use quadloop_core::clock::{ns_to_s, period_ns};
use quadloop_core::outcome::{CellOutcome, RunStatus};
use serde::{Deserialize, Serialize};

use super::{Cell, Plan, SweepMode};
use launcher::{self, RunOptions};
use run_files::summary::Summary;
use scenario::config::ScenarioConfig;
use scenario::record::RunOutcome;
use scenario::replay::RecordedTiming;
use scenario::validate::{self, Scenario};
use timing::histogram::LatencyHistogram;

/// The sampled theory's verdict on a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Theory {
    /// Spectral radius below 1.
    Stable,
    Unstable,
}

/// What a cell gave.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CellResult {
    pub index: usize,
    #[serde(flatten)]
    pub cell: Cell,
    /// The sampled closed loop's spectral radius at the nominal period (`None`: the
    /// observer cannot be built for this cell, which `reason` says).
    pub spectral_radius: Option<f64>,
    pub theory: Option<Theory>,
    /// The run's status, `refused` (validation), `failed` (also: the run could not
    /// start) or `not-run` (theory mode).
    pub outcome: CellOutcome,
    pub reason: Option<String>,
    /// When the run ended early, s.
    pub end_t_s: Option<f64>,
    /// RMS of the position error over the run, its norm over the axes, m.
    pub rms_tracking_m: Option<f64>,
    /// Largest error of each chain component (position, velocity, acceleration, jerk)
    /// over the three axes, after `evaluation.settle_s` (`None`: the run ended before).
    pub max_estimation_error: Option<[f64; 4]>,
    /// Misses by class (real mode): stage late, host stall, tick late, lost.
    pub misses: Option<[u64; 4]>,
    /// p99 of the plant's tick lateness, us: measured (real) or replayed (replay).
    pub tick_jitter_p99_us: Option<f64>,
    pub end_to_end_p99_us: Option<f64>,
    /// The sampled closed loop's growth rate under the run's own sample intervals
    /// (the largest Lyapunov exponent), per second: negative is stable.
    pub growth_rate_per_s: Option<f64>,
    /// The adaptive eps at the end of the run (cells with an adaptive eps).
    pub eps_final: Option<f64>,
    /// The observer's own estimation error's growth rate, per second: at the nominal
    /// period in theory mode, under the cell's intervals in replay and real mode.
    pub observer_growth_rate_per_s: Option<f64>,
}

impl CellResult {
    /// The cell and its verdicts on one line, for the console.
    pub fn line(&self) -> String {
        let c = &self.cell;
        let eps = match (c.adaptive_eps, self.eps_final) {
            (None, _) => c.eps.to_string(),
            (Some(_), None) => format!("adaptive from {}", c.eps),
            (Some(_), Some(last)) => format!("adaptive from {} (ended at {last:.4})", c.eps),
        };
        format!(
            "cell {}: {} Hz, eps {eps}, {}, {}, noise {} m, mass x{}: radius {}, {}",
            self.index,
            c.rate_hz,
            serde_name(&c.discretization),
            serde_name(&c.interval),
            c.noise_std_m,
            c.mass_scale,
            self.spectral_radius
                .map_or("-".to_owned(), |r| format!("{r:.6}")),
            self.outcome
        )
    }
}

/// A unit enum's name as its serde form gives it ("held-exp").
pub(super) fn serde_name(value: &impl Serialize) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// The base scenario with the cell's values.
pub fn cell_config(base: &ScenarioConfig, cell: &Cell, duration_s: f64) -> ScenarioConfig {
    let mut c = base.clone();
    c.run.rate_hz = cell.rate_hz;
    c.run.duration_s = Some(duration_s);
    c.observer.eps = cell.eps;
    c.observer.adaptive_eps = cell.adaptive_eps;
    c.observer.discretization = cell.discretization;
    c.observer.interval = cell.interval;
    c.plant.noise.std_m = cell.noise_std_m;
    c.plant.mass_scale = cell.mass_scale;
    c
}

/// The sampled closed loop's spectral radius for `config` at its nominal period.
pub fn spectral_radius(config: &ScenarioConfig) -> Result<f64, String> {
    let period_s = ns_to_s(period_ns(config.run.rate_hz));
    let observer = HighGainObserver::new(&config.observer, period_s).map_err(|e| e.to_string())?;
    Ok(analysis::closed_loop_spectral_radius(
        &observer,
        config.controller.gains_k,
        period_s,
    ))
}

/// The observer's own growth rate for `config` at its nominal period, per second.
pub fn observer_growth_rate(config: &ScenarioConfig) -> Option<f64> {
    let period_s = ns_to_s(period_ns(config.run.rate_hz));
    let observer = HighGainObserver::new(&config.observer, period_s).ok()?;
    analysis::observer_growth_rate(&observer, &[period_s], config.observer.interval, period_s)
}

/// One cell of `plan`: its theory, and in replay mode its run on `timing`, in real
/// mode its realtime run in `out/cells/<index>/`.
pub fn evaluate(
    index: usize,
    cell: Cell,
    plan: &Plan,
    timing: Option<&RecordedTiming>,
    out: &Path,
) -> CellResult {
    let config = cell_config(&plan.base, &cell, plan.duration_s);
    let radius = spectral_radius(&config);
    let mut result = CellResult {
        index,
        cell,
        spectral_radius: radius.as_ref().ok().copied(),
        theory: radius.as_ref().ok().map(|r| {
            if *r < 1.0 {
                Theory::Stable
            } else {
                Theory::Unstable
            }
        }),
        outcome: CellOutcome::NotRun,
        reason: radius.err(),
        end_t_s: None,
        rms_tracking_m: None,
        max_estimation_error: None,
        misses: None,
        tick_jitter_p99_us: None,
        end_to_end_p99_us: None,
        growth_rate_per_s: None,
        eps_final: None,
        observer_growth_rate_per_s: observer_growth_rate(&config),
    };
    if plan.mode == SweepMode::Theory {
        return result;
    }
    // Stability checks overridden: the grid is there to show where they fail.
    let scenario = match validate::validate(config, true) {
        Ok(s) => s,
        Err(e) => {
            result.outcome = CellOutcome::Refused;
            result.reason = Some(e.to_string());
            return result;
        }
    };
    match (plan.mode, timing) {
        (SweepMode::Replay, Some(timing)) => replay_cell(&mut result, &scenario, timing),
        (SweepMode::Real, _) => run_cell(
            &mut result,
            &scenario,
            &out.join("cells").join(index.to_string()),
        ),
        _ => {
            result.outcome = CellOutcome::Run(RunStatus::Failed);
            result.reason = Some("a replay cell without a recorded timing".to_owned());
        }
    }
    result
}

/// The in-process loop on the recorded timing.
fn replay_cell(result: &mut CellResult, scenario: &Scenario, timing: &RecordedTiming) {
    let replay = match scenario::sim::replay(scenario, timing, None) {
        Ok(r) => r,
        Err(e) => {
            result.outcome = CellOutcome::Refused;
            result.reason = Some(e.to_string());
            return;
        }
    };
    fill_from_run(
        result,
        &Summary::of_replay(scenario, &replay),
        &replay.outcome,
    );
    // The replayed lateness, as a real run's tick jitter is measured.
    let mut lateness = LatencyHistogram::new();
    for (k, row) in replay.outcome.rows.iter().enumerate() {
        let t_ns = (row.t * 1e9).round() as u64;
        lateness.record_ns(t_ns.saturating_sub(k as u64 * scenario.period_ns));
    }
    result.tick_jitter_p99_us = Some(lateness.percentiles_us().p99_us);
    let growth = replay.timing.growth_rate.as_ref();
    result.growth_rate_per_s = growth.map(|g| g.configured_per_s);
    result.observer_growth_rate_per_s = growth.map(|g| g.observer_per_s);
}

/// A realtime multi-process run of the cell in `dir`.
fn run_cell(result: &mut CellResult, scenario: &Scenario, dir: &Path) {
    let mut options = RunOptions::defaults(bus::Mode::Realtime);
    options.plots = false;
    let run = match launcher::run(scenario, &options, dir) {
        Ok(run) => run,
        Err(e) => {
            result.outcome = CellOutcome::Run(RunStatus::Failed);
            result.reason = Some(e.to_string());
            return;
        }
    };
    let summary = Summary::of(scenario, &run.outcome, Some(&run.report));
    // The cell's folder as `supervisor run` leaves it; a file that cannot be written
    // loses the folder's record, not the cell's row.
    let written = run_files::output::write_run(
        dir,
        &summary,
        &run.outcome,
        Some(&run.timing_files),
        options.plots,
    );
    if let Err(e) = written {
        stderr_line!("warning: sweep cell {}: {e}", dir.display());
    }
    fill_from_run(result, &summary, &run.outcome);
    if let Some(d) = &run.report.deadlines {
        let c = &d.counts;
        result.misses = Some([c.stage_late.iter().sum(), c.host_stall, c.tick_late, c.lost]);
    }
    let timing = &run.report.timing;
    result.tick_jitter_p99_us = timing.tick_jitter.as_ref().map(|p| p.p99_us);
    result.end_to_end_p99_us = Some(timing.end_to_end.p99_us);
    let growth = run.report.growth_rate.as_ref();
    result.growth_rate_per_s = growth.map(|g| g.configured_per_s);
    result.observer_growth_rate_per_s = growth.map(|g| g.observer_per_s);
}

/// What every run gives: its outcome, when it ended, its errors.
fn fill_from_run(result: &mut CellResult, summary: &Summary, outcome: &RunOutcome) {
    result.outcome = CellOutcome::Run(summary.status);
    result.reason = summary.reason.clone();
    result.end_t_s = outcome.end.t_s();
    let rms = summary.tracking.rms_m;
    result.rms_tracking_m = Some(rms.iter().map(|e| e * e).sum::<f64>().sqrt());
    result.eps_final = outcome.adaptive_eps.map(|a| a.eps_final);
    let e = &summary.estimation.max_abs_after_s;
    result.max_estimation_error = (summary.estimation.cycles_after_settle > 0)
        .then(|| std::array::from_fn(|k| e.x[k].max(e.y[k]).max(e.z[k])));
}

#[cfg(test)]
mod tests {
    use super::*;
    use estimator::{Discretization, IntervalPolicy};

    fn cell(rate_hz: f64, discretization: Discretization) -> Cell {
        Cell {
            rate_hz,
            eps: 0.005,
            discretization,
            interval: IntervalPolicy::Measured,
            noise_std_m: 0.0,
            mass_scale: 1.3,
            adaptive_eps: None,
        }
    }

    #[test]
    fn an_adaptive_cell_replays_and_reports_the_eps_it_ended_at() {
        let base = scenario::config::preset("paper").expect("preset");
        let a = crate::tests::args(&[
            "--rates",
            "1000",
            "--discretizations",
            "discrete",
            "--eps",
            "0.1,adaptive",
            "--noise",
            "0.0001",
        ]);
        let plan = Plan {
            mode: SweepMode::Replay,
            duration_s: 1.0,
            timing_source: None,
            cells: crate::cells(&a, &base),
            base,
        };
        // A 1 kHz recording with a 20 ms stall every 250 ms, commands 100 us late.
        let timing = RecordedTiming::synthetic(
            1_000_000,
            1000,
            1_000,
            |k| if k % 250 == 100 { 20_000_000 } else { 0 },
            |_| Some(100_000),
        );
        let results: Vec<CellResult> = plan
            .cells
            .iter()
            .enumerate()
            .map(|(i, &c)| evaluate(i, c, &plan, Some(&timing), Path::new("unused")))
            .collect();
        assert!(
            results
                .iter()
                .all(|r| r.outcome == CellOutcome::Run(RunStatus::Completed)),
            "{results:?}"
        );
        assert_eq!(results[0].eps_final, None);
        // 0.1 mm of noise: the rule's eps for what it measured, within 10%.
        let eps = results[1].eps_final.expect("adaptive");
        let wanted = estimator::adaptive::AdaptiveEps::recommended().eps_for(1e-4, 0.005);
        assert!((eps / wanted - 1.0).abs() < 0.1, "{eps} against {wanted}");
        assert!(results[1]
            .line()
            .contains("eps adaptive from 0.005 (ended at"));
        let csv = super::super::csv(&results);
        let rows: Vec<&str> = csv.lines().collect();
        assert!(
            rows[1].contains(",fixed,,") && rows[2].contains(",adaptive,"),
            "{csv}"
        );
    }

    #[test]
    fn at_the_papers_eps_euler_is_unstable_at_250_hz_and_stable_at_500_hz_the_discrete_observer_at_both(
    ) {
        let base = scenario::config::preset("paper").expect("preset");
        let radius =
            |rate, d| spectral_radius(&cell_config(&base, &cell(rate, d), 1.0)).expect("observer");
        assert!(radius(250.0, Discretization::Euler) > 1.0);
        assert!(radius(500.0, Discretization::Euler) < 1.0);
        for rate in [250.0, 500.0, 1000.0, 10_000.0] {
            assert!(radius(rate, Discretization::Discrete) < 1.0, "{rate} Hz");
        }
    }
}
