//! `supervisor sweep`: a grid over loop rate, eps, the observer's discretization and its
//! interval policy, for any scenario, in one of two modes:
//!
//! - `theory`: each cell's sampled closed loop (chain, observer, outer law) at the
//!   nominal period, by its spectral radius: below 1 is stable;
//! - `real`: each cell is also a short realtime multi-process run (`supervisor run`'s
//!   machinery), so it carries this machine's jitter: its outcome, tracking and
//!   estimation errors and deadline misses, next to the theory's verdict.
//!
//! Cells are independent: one cell's run never changes another's, and each real run's
//! files stay in `cells/<index>/`. The grid is written as `sweep.csv` and
//! `sweep.json` (docs/outputs.md).

use std::path::{Path, PathBuf};

use estimator::{analysis, Discretization, HighGainObserver, IntervalPolicy};
use serde::Serialize;

use crate::config::ScenarioConfig;
use crate::files::WriteError;
use crate::multiprocess::{self, RunOptions, MAX_REALTIME_RATE_HZ};
use crate::record::RunEnd;
use crate::summary::Summary;
use crate::validate;

/// What a sweep computes for each cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SweepMode {
    /// The sampled closed loop's spectral radius only: no run.
    Theory,
    /// The spectral radius and a short realtime multi-process run per cell.
    Real,
}

/// The grid's axes and how each cell runs.
#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
    /// A built-in preset the grid varies (see `supervisor config list`).
    #[arg(long, conflicts_with = "config", default_value = "paper")]
    pub preset: String,
    /// A scenario file the grid varies, instead of a preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "theory")]
    pub mode: SweepMode,
    /// Loop rates, Hz.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "250,500,1000,2000,5000,10000"
    )]
    pub rates: Vec<f64>,
    /// Observer eps values.
    #[arg(long, value_delimiter = ',', default_value = "0.005")]
    pub eps: Vec<f64>,
    /// Observer discretizations: discrete, euler, held-exp.
    #[arg(long, value_delimiter = ',', default_value = "discrete,euler,held-exp")]
    pub discretizations: Vec<DiscretizationArg>,
    /// Observer interval policies: measured, nominal.
    #[arg(long, value_delimiter = ',', default_value = "measured")]
    pub intervals: Vec<IntervalArg>,
    /// Length of each real run, s.
    #[arg(long, default_value_t = 2.0)]
    pub duration: f64,
    /// Output directory (default: a new folder under runs/).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A discretization as the command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DiscretizationArg {
    Discrete,
    Euler,
    HeldExp,
}

impl From<DiscretizationArg> for Discretization {
    fn from(d: DiscretizationArg) -> Self {
        match d {
            DiscretizationArg::Discrete => Discretization::Discrete,
            DiscretizationArg::Euler => Discretization::Euler,
            DiscretizationArg::HeldExp => Discretization::HeldExp,
        }
    }
}

/// An interval policy as the command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IntervalArg {
    Measured,
    Nominal,
}

impl From<IntervalArg> for IntervalPolicy {
    fn from(i: IntervalArg) -> Self {
        match i {
            IntervalArg::Measured => IntervalPolicy::Measured,
            IntervalArg::Nominal => IntervalPolicy::Nominal,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A flag's value was refused (exit code 2).
    #[error("{0}")]
    BadFlag(String),
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// One point of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Cell {
    pub rate_hz: f64,
    pub eps: f64,
    pub discretization: Discretization,
    pub interval: IntervalPolicy,
}

/// What a cell gave.
#[derive(Debug, Clone, Serialize)]
pub struct CellResult {
    pub index: usize,
    #[serde(flatten)]
    pub cell: Cell,
    /// The sampled closed loop's spectral radius at the nominal period (`None`: the
    /// observer cannot be built for this cell, which `reason` says).
    pub spectral_radius: Option<f64>,
    /// "stable" or "unstable" by the spectral radius.
    pub theory: Option<&'static str>,
    /// The real run's status ("completed", "diverged", "failsafe", ...), "refused"
    /// (validation), or "not-run" (theory mode).
    pub outcome: String,
    pub reason: Option<String>,
    /// When the run ended early, s.
    pub end_t_s: Option<f64>,
    /// RMS of the position error over the run, its norm over the axes, m.
    pub rms_tracking_m: Option<f64>,
    /// Largest error of each chain component (position, velocity, acceleration, jerk)
    /// over the three axes, after `evaluation.settle_s` (`None`: the run ended before).
    pub max_estimation_error: Option<[f64; 4]>,
    /// Misses by class: stage late, host stall, tick late, lost.
    pub misses: Option<[u64; 4]>,
    pub tick_jitter_p99_us: Option<f64>,
    pub end_to_end_p99_us: Option<f64>,
    /// The sampled closed loop's growth rate under the run's own sample intervals
    /// (the largest Lyapunov exponent), per second: negative is stable.
    pub growth_rate_per_s: Option<f64>,
}

/// Every cell of the grid, rates outermost.
pub fn cells(args: &SweepArgs) -> Vec<Cell> {
    let mut cells = Vec::new();
    for &rate_hz in &args.rates {
        for &eps in &args.eps {
            for &d in &args.discretizations {
                for &i in &args.intervals {
                    cells.push(Cell {
                        rate_hz,
                        eps,
                        discretization: d.into(),
                        interval: i.into(),
                    });
                }
            }
        }
    }
    cells
}

/// Refuses axes a grid cannot have, naming the flag and the value.
pub fn check_args(args: &SweepArgs) -> Result<(), SweepError> {
    let bad = |flag: &str, v: f64, accepted: &str| {
        Err(SweepError::BadFlag(format!(
            "`--{flag}` = {v}: must be {accepted}"
        )))
    };
    for &r in &args.rates {
        if !(r > 0.0 && r.is_finite()) {
            return bad("rates", r, "a rate in Hz > 0");
        }
        if args.mode == SweepMode::Real && r > MAX_REALTIME_RATE_HZ {
            return bad(
                "rates",
                r,
                &format!("at most {MAX_REALTIME_RATE_HZ} Hz in real mode (a realtime run's limit)"),
            );
        }
    }
    for &e in &args.eps {
        if !(e > 0.0 && e.is_finite()) {
            return bad("eps", e, "a number > 0");
        }
    }
    if !(args.duration > 0.0 && args.duration.is_finite()) {
        return bad("duration", args.duration, "a number of seconds > 0");
    }
    Ok(())
}

/// The base scenario with the cell's values.
pub fn cell_config(base: &ScenarioConfig, cell: &Cell, duration_s: f64) -> ScenarioConfig {
    let mut c = base.clone();
    c.run.rate_hz = cell.rate_hz;
    c.run.duration_s = Some(duration_s);
    c.observer.eps = cell.eps;
    c.observer.discretization = cell.discretization;
    c.observer.interval = cell.interval;
    c
}

/// The sampled closed loop's spectral radius for `config` at its nominal period.
pub fn spectral_radius(config: &ScenarioConfig) -> Result<f64, String> {
    let period_s =
        quadloop_core::clock::ns_to_s(quadloop_core::clock::period_ns(config.run.rate_hz));
    let observer = HighGainObserver::new(&config.observer, period_s).map_err(|e| e.to_string())?;
    Ok(analysis::closed_loop_spectral_radius(
        &observer,
        config.controller.gains_k,
        period_s,
    ))
}

/// One cell: its theory, and in real mode its run in `dir`.
pub fn evaluate(
    index: usize,
    cell: Cell,
    base: &ScenarioConfig,
    args: &SweepArgs,
    dir: &Path,
) -> CellResult {
    let config = cell_config(base, &cell, args.duration);
    let radius = spectral_radius(&config);
    let mut result = CellResult {
        index,
        cell,
        spectral_radius: radius.as_ref().ok().copied(),
        theory: radius
            .as_ref()
            .ok()
            .map(|r| if *r < 1.0 { "stable" } else { "unstable" }),
        outcome: "not-run".to_owned(),
        reason: radius.err(),
        end_t_s: None,
        rms_tracking_m: None,
        max_estimation_error: None,
        misses: None,
        tick_jitter_p99_us: None,
        end_to_end_p99_us: None,
        growth_rate_per_s: None,
    };
    if args.mode == SweepMode::Real {
        run_cell(&mut result, config, dir);
    }
    result
}

/// Runs a cell in real time (stability checks overridden: the grid is there to show
/// where they fail) and fills in what it gave.
fn run_cell(result: &mut CellResult, config: ScenarioConfig, dir: &Path) {
    let scenario = match validate::validate(config, true) {
        Ok(s) => s,
        Err(e) => {
            result.outcome = "refused".to_owned();
            result.reason = Some(e.to_string());
            return;
        }
    };
    let mut options = RunOptions::defaults(bus::Mode::Realtime);
    options.plots = false;
    let run = match multiprocess::run(&scenario, &options, dir) {
        Ok(run) => run,
        Err(e) => {
            result.outcome = "failed".to_owned();
            result.reason = Some(e.to_string());
            return;
        }
    };
    let summary = Summary::of(&scenario, &run.outcome, Some(&run.report));
    result.outcome = summary.status.to_owned();
    result.reason = summary.reason.clone();
    result.end_t_s = match run.outcome.end {
        RunEnd::Diverged { t_s, .. } | RunEnd::Failsafe { t_s, .. } => Some(t_s),
        _ => None,
    };
    let rms = summary.tracking.rms_m;
    result.rms_tracking_m = Some(rms.iter().map(|e| e * e).sum::<f64>().sqrt());
    let e = &summary.estimation.max_abs_after_s;
    result.max_estimation_error = (summary.estimation.cycles_after_settle > 0)
        .then(|| std::array::from_fn(|k| e.x[k].max(e.y[k]).max(e.z[k])));
    if let Some(d) = &run.report.deadlines {
        let c = &d.counts;
        result.misses = Some([c.stage_late.iter().sum(), c.host_stall, c.tick_late, c.lost]);
    }
    let timing = &run.report.timing;
    result.tick_jitter_p99_us = timing.tick_jitter.as_ref().map(|p| p.p99_us);
    result.end_to_end_p99_us = Some(timing.end_to_end.p99_us);
    result.growth_rate_per_s = run.report.growth_rate.as_ref().map(|g| g.configured_per_s);
}

/// `sweep.csv`: one row per cell; an empty field is a value the cell does not have.
pub fn csv(results: &[CellResult]) -> String {
    let mut out = String::from(
        "index,rate_hz,eps,discretization,interval,spectral_radius,theory,outcome,end_t_s,\
         rms_tracking_m,max_err_position_m,max_err_velocity_mps,max_err_acceleration_mps2,\
         max_err_jerk_mps3,misses_stage_late,misses_host_stall,misses_tick_late,misses_lost,\
         tick_jitter_p99_us,end_to_end_p99_us,growth_rate_per_s\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
    for r in results {
        let e = r
            .max_estimation_error
            .map(|e| e.map(Some))
            .unwrap_or([None; 4]);
        let m = r
            .misses
            .map(|m| m.map(|n| n.to_string()))
            .unwrap_or_default();
        let fields = [
            r.index.to_string(),
            r.cell.rate_hz.to_string(),
            r.cell.eps.to_string(),
            serde_name(&r.cell.discretization),
            serde_name(&r.cell.interval),
            opt(r.spectral_radius),
            r.theory.unwrap_or_default().to_owned(),
            r.outcome.clone(),
            opt(r.end_t_s),
            opt(r.rms_tracking_m),
            opt(e[0]),
            opt(e[1]),
            opt(e[2]),
            opt(e[3]),
            m[0].clone(),
            m[1].clone(),
            m[2].clone(),
            m[3].clone(),
            opt(r.tick_jitter_p99_us),
            opt(r.end_to_end_p99_us),
            opt(r.growth_rate_per_s),
        ];
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    out
}

/// A unit enum's name as its serde form gives it ("held-exp").
fn serde_name(value: &impl Serialize) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// Runs the sweep over `base`, writing every file into `out`; returns the cells'
/// results in order.
pub fn run(
    base: &ScenarioConfig,
    args: &SweepArgs,
    out: &Path,
) -> Result<Vec<CellResult>, SweepError> {
    check_args(args)?;
    std::fs::create_dir_all(out).map_err(WriteError::at(out))?;
    let cells = cells(args);
    let mut results = Vec::with_capacity(cells.len());
    for (index, cell) in cells.into_iter().enumerate() {
        let dir = out.join("cells").join(index.to_string());
        let result = evaluate(index, cell, base, args, &dir);
        eprintln!(
            "cell {index}: {} Hz, eps {}, {}, {}: radius {}, {}",
            cell.rate_hz,
            cell.eps,
            serde_name(&cell.discretization),
            serde_name(&cell.interval),
            result
                .spectral_radius
                .map_or("-".to_owned(), |r| format!("{r:.6}")),
            result.outcome
        );
        results.push(result);
        if crate::signals::received().is_some() {
            break;
        }
    }
    let csv_path = out.join("sweep.csv");
    std::fs::write(&csv_path, csv(&results)).map_err(WriteError::at(&csv_path))?;
    let json_path = out.join("sweep.json");
    let json = serde_json::to_string_pretty(&results).unwrap_or_default();
    std::fs::write(&json_path, json + "\n").map_err(WriteError::at(&json_path))?;
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        sweep: SweepArgs,
    }

    fn args(extra: &[&str]) -> SweepArgs {
        let mut argv = vec!["sweep"];
        argv.extend(extra);
        Cli::parse_from(argv).sweep
    }

    #[test]
    fn the_default_grid_is_every_rate_by_every_discretization() {
        let a = args(&[]);
        let cells = cells(&a);
        assert_eq!(cells.len(), 6 * 3);
        assert_eq!(cells[0].rate_hz, 250.0);
        assert_eq!(cells[0].discretization, Discretization::Discrete);
        assert_eq!(cells[1].discretization, Discretization::Euler);
        assert_eq!(cells[3].rate_hz, 500.0);
    }

    #[test]
    fn at_the_papers_eps_euler_is_unstable_at_250_hz_and_stable_at_500_hz_the_discrete_observer_at_both(
    ) {
        let base = crate::config::preset("paper").expect("preset");
        let radius = |rate_hz, discretization| {
            let cell = Cell {
                rate_hz,
                eps: 0.005,
                discretization,
                interval: IntervalPolicy::Measured,
            };
            spectral_radius(&cell_config(&base, &cell, 1.0)).expect("observer")
        };
        assert!(radius(250.0, Discretization::Euler) > 1.0);
        assert!(radius(500.0, Discretization::Euler) < 1.0);
        for rate in [250.0, 500.0, 1000.0, 10_000.0] {
            assert!(radius(rate, Discretization::Discrete) < 1.0, "{rate} Hz");
        }
    }

    #[test]
    fn bad_axes_are_refused_by_flag_and_value() {
        for (flags, flag) in [
            (vec!["--rates", "0"], "--rates"),
            (vec!["--eps=-1"], "--eps"),
            (vec!["--mode", "real", "--rates", "20000"], "--rates"),
            (vec!["--duration", "0"], "--duration"),
        ] {
            let err = check_args(&args(&flags)).expect_err("refused").to_string();
            assert!(err.contains(flag), "{err}");
        }
        assert!(check_args(&args(&["--rates", "20000"])).is_ok());
    }

    #[test]
    fn the_csv_has_a_row_per_cell_and_a_field_per_column() {
        let base = crate::config::preset("paper").expect("preset");
        let a = args(&["--rates", "250,1000"]);
        let results: Vec<CellResult> = cells(&a)
            .into_iter()
            .enumerate()
            .map(|(i, c)| evaluate(i, c, &base, &a, Path::new("unused")))
            .collect();
        let text = csv(&results);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1 + 6);
        let columns = lines[0].split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == columns));
        assert!(lines[2].contains(",euler,measured,") && lines[2].contains(",unstable,not-run,"));
    }
}
