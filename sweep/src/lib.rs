//! `supervisor sweep`: a grid over loop rate, eps, the observer's discretization and
//! its interval policy, measurement noise and the plant's mass mismatch, for any
//! scenario, in one of three modes:
//!
//! - `theory`: each cell's sampled closed loop (chain, observer, outer law) at the
//!   nominal period, by its spectral radius: below 1 is stable;
//! - `replay`: each cell is also the in-process loop driven by a real run's recorded
//!   timing (`--timing RUN_DIR`, [`scenario::replay`]), with the closed loop's growth rate
//!   under the replayed intervals; cells run in parallel on every core;
//! - `real`: each cell is also a short realtime multi-process run (`supervisor run`'s
//!   machinery), so it carries this machine's jitter; cells run one at a time.
//!
//! Cells are independent and addressable: `sweep plan` writes the grid (`plan.json`,
//! with the base scenario and the timing it replays), `sweep cell --index N` runs one
//! cell of a plan and `sweep merge` gathers them, so that a grid too big for one
//! machine runs as a job array (docs/stability.md shows one for Slurm). `sweep` alone
//! does all three. The grid is written as `sweep.csv`, `sweep.json` and the heat maps
//! (docs/outputs.md).
//!
//! The parts: `evaluate` (one cell in each mode), `plan` (the plan, the cells' files and
//! the merge) and `table` (the CSV and the maps).

#[macro_use]
extern crate quadloop_console;

use std::path::{Path, PathBuf};

use estimator::adaptive::AdaptiveEps;
use estimator::{Discretization, IntervalPolicy, ObserverConfig};
use serde::{Deserialize, Serialize};

use launcher::MAX_REALTIME_RATE_HZ;
use quadloop_console::files::WriteError;
use scenario::config::ScenarioConfig;
use scenario::replay::{RecordedTiming, TimingFileError};

mod evaluate;
mod plan;
mod table;

pub use evaluate::{cell_config, evaluate, spectral_radius, CellResult, Theory};
pub use plan::{merge, run_one_cell, write_plan, Plan};
pub use table::csv;

/// What a sweep computes for each cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SweepMode {
    /// The sampled closed loop's spectral radius only: no run.
    Theory,
    /// The spectral radius and the in-process loop on a real run's recorded timing.
    Replay,
    /// The spectral radius and a short realtime multi-process run per cell.
    Real,
}

/// `supervisor sweep`: the whole grid, or one step of it.
#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepCommand {
    #[command(subcommand)]
    pub step: Option<SweepStep>,
    #[command(flatten)]
    pub grid: SweepArgs,
}

/// The steps of a sweep run apart (a job array: one `cell` per task).
#[derive(Debug, Clone, clap::Subcommand)]
pub enum SweepStep {
    /// Write the grid's plan (plan.json, and the timing it replays) into --out; run
    /// nothing.
    Plan(Box<SweepArgs>),
    /// Run one cell of a plan; writes cells/<index>/cell.json beside the plan.
    Cell {
        /// The plan.json that `sweep plan` wrote.
        #[arg(long)]
        plan: PathBuf,
        /// The cell's index (0-based; a job array's task id).
        #[arg(long)]
        index: usize,
    },
    /// Gather the cells of a plan into sweep.csv, sweep.json and the maps.
    Merge {
        /// The folder holding plan.json and cells/.
        dir: PathBuf,
    },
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
    /// Observer eps values; `noise-rule`: eps chosen from each cell's noise by the
    /// documented rule (`ObserverConfig::eps_for_noise`, docs/paper.md); `adaptive`: eps
    /// chosen online from the measured noise (the scenario's `[observer.adaptive_eps]`,
    /// or the recommended one), from 0.005 up.
    #[arg(long, value_delimiter = ',', default_value = "0.005")]
    pub eps: Vec<EpsArg>,
    /// Observer discretizations: discrete, euler, held-exp.
    #[arg(long, value_delimiter = ',', default_value = "discrete,euler,held-exp")]
    pub discretizations: Vec<DiscretizationArg>,
    /// Observer interval policies: measured, nominal.
    #[arg(long, value_delimiter = ',', default_value = "measured")]
    pub intervals: Vec<IntervalArg>,
    /// Position-noise standard deviations, m (default: the scenario's).
    #[arg(long, value_delimiter = ',')]
    pub noise: Option<Vec<f64>>,
    /// The plant's true mass over the controller's nominal one (default: the
    /// scenario's `plant.mass_scale`).
    #[arg(long, value_delimiter = ',')]
    pub mass_scale: Option<Vec<f64>>,
    /// A real run whose recorded timing the replay cells run on: its folder or its
    /// sample_times.csv (replay mode only).
    #[arg(long, value_name = "RUN_DIR")]
    pub timing: Option<PathBuf>,
    /// Length of each run, s.
    #[arg(long, default_value_t = 2.0)]
    pub duration: f64,
    /// Cells run at once in replay and theory mode (default: every core; real mode
    /// runs one at a time, since two realtime loops would measure each other).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output directory (default: a new folder under runs/).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// An eps as the command line gives it: a number, the rule that picks it from the
/// cell's noise, or the adaptive eps that measures the noise itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EpsArg {
    Value(f64),
    NoiseRule,
    Adaptive,
}

impl EpsArg {
    /// The eps of a cell whose position noise is `noise_std_m` over `base`, and its
    /// adaptive eps when it has one (eps is then the smallest the adaptation may choose).
    pub fn for_noise(self, noise_std_m: f64, base: &ObserverConfig) -> (f64, Option<AdaptiveEps>) {
        match self {
            Self::Value(eps) => (eps, None),
            Self::NoiseRule => (ObserverConfig::eps_for_noise(noise_std_m), None),
            Self::Adaptive => (
                ObserverConfig::EPS_NOISE_FREE,
                Some(base.adaptive_eps.unwrap_or_else(AdaptiveEps::recommended)),
            ),
        }
    }
}

impl std::str::FromStr for EpsArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "noise-rule" => Ok(Self::NoiseRule),
            "adaptive" => Ok(Self::Adaptive),
            _ => s
                .parse()
                .map(Self::Value)
                .map_err(|_| format!("`{s}`: expected a number > 0, `noise-rule` or `adaptive`")),
        }
    }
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
    Timing(#[from] TimingFileError),
    #[error("cannot read {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    /// Cells of a plan without a result: the merge wrote the others.
    #[error("{missing} of {total} cells have no result yet (first: {first}); run `supervisor sweep cell --plan {plan} --index N` for each, then merge again")]
    Incomplete {
        missing: usize,
        total: usize,
        first: usize,
        plan: String,
    },
    #[error(transparent)]
    Write(#[from] WriteError),
}

impl SweepError {
    /// The exit code: 2 for what the user gave, 1 otherwise (an incomplete merge, a
    /// file that could not be written).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::BadFlag(_) | Self::Timing(_) | Self::Read { .. } => {
                scenario::exit::BAD_CONFIGURATION
            }
            Self::Incomplete { .. } | Self::Write(_) => scenario::exit::INTERNAL_ERROR,
        }
    }
}

/// One point of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub rate_hz: f64,
    pub eps: f64,
    pub discretization: Discretization,
    pub interval: IntervalPolicy,
    pub noise_std_m: f64,
    pub mass_scale: f64,
    /// The adaptive eps, when the cell has one (`eps` is then its smallest eps).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_eps: Option<AdaptiveEps>,
}

/// Every cell of the grid over `base`, rates outermost.
pub fn cells(args: &SweepArgs, base: &ScenarioConfig) -> Vec<Cell> {
    let noise = args
        .noise
        .clone()
        .unwrap_or_else(|| vec![base.plant.noise.std_m]);
    let masses = args
        .mass_scale
        .clone()
        .unwrap_or_else(|| vec![base.plant.mass_scale]);
    let mut cells = Vec::new();
    for &rate_hz in &args.rates {
        for &eps in &args.eps {
            for &d in &args.discretizations {
                for &i in &args.intervals {
                    for &noise_std_m in &noise {
                        for &mass_scale in &masses {
                            let (eps, adaptive_eps) = eps.for_noise(noise_std_m, &base.observer);
                            cells.push(Cell {
                                rate_hz,
                                eps,
                                adaptive_eps,
                                discretization: d.into(),
                                interval: i.into(),
                                noise_std_m,
                                mass_scale,
                            });
                        }
                    }
                }
            }
        }
    }
    cells
}

/// Refuses axes a grid cannot have, naming the flag and the value.
pub fn check_args(args: &SweepArgs) -> Result<(), SweepError> {
    let bad = |flag: &str, v: &dyn std::fmt::Display, accepted: &str| {
        Err(SweepError::BadFlag(format!(
            "`--{flag}` = {v}: must be {accepted}"
        )))
    };
    for &r in &args.rates {
        if !(r > 0.0 && r.is_finite()) {
            return bad("rates", &r, "a rate in Hz > 0");
        }
        if args.mode == SweepMode::Real && r > MAX_REALTIME_RATE_HZ {
            return bad(
                "rates",
                &r,
                &format!("at most {MAX_REALTIME_RATE_HZ} Hz in real mode (a realtime run's limit)"),
            );
        }
    }
    for &e in &args.eps {
        if let EpsArg::Value(e) = e {
            if !(e > 0.0 && e.is_finite()) {
                return bad("eps", &e, "a number > 0, `noise-rule` or `adaptive`");
            }
        }
    }
    for &n in args.noise.iter().flatten() {
        if !(n >= 0.0 && n.is_finite()) {
            return bad("noise", &n, "a standard deviation in m >= 0");
        }
    }
    for &m in args.mass_scale.iter().flatten() {
        if !(m > 0.0 && m.is_finite()) {
            return bad("mass-scale", &m, "a ratio > 0");
        }
    }
    if !(args.duration > 0.0 && args.duration.is_finite()) {
        return bad("duration", &args.duration, "a number of seconds > 0");
    }
    if args.jobs == Some(0) {
        return bad("jobs", &0, "at least 1");
    }
    match (args.mode, &args.timing) {
        (SweepMode::Replay, None) => Err(SweepError::BadFlag(
            "`--mode replay` needs `--timing RUN_DIR`: a `supervisor run`'s folder (or its sample_times.csv) whose timing the cells replay".to_owned(),
        )),
        (SweepMode::Theory | SweepMode::Real, Some(t)) => bad(
            "timing",
            &t.display(),
            "given with `--mode replay` only (the other modes replay nothing)",
        ),
        _ => Ok(()),
    }
}

/// Runs the whole sweep over `base` into `out`: the plan, every cell, the merge;
/// returns the cells' results in order.
pub fn run(
    base: &ScenarioConfig,
    args: &SweepArgs,
    out: &Path,
) -> Result<Vec<CellResult>, SweepError> {
    let plan = write_plan(base, args, out)?;
    let timing = plan.timing(out)?;
    let jobs = match plan.mode {
        SweepMode::Real => 1,
        _ => args.jobs.unwrap_or_else(available_cores),
    };
    let results = run_cells(&plan, timing.as_ref(), out, jobs);
    table::write(out, &results)?;
    Ok(results)
}

/// The cores this process may run on.
fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Evaluates every cell of `plan`, `jobs` at a time, in index order; stops taking new
/// cells after a signal.
fn run_cells(
    plan: &Plan,
    timing: Option<&RecordedTiming>,
    out: &Path,
    jobs: usize,
) -> Vec<CellResult> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<CellResult> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..jobs.max(1))
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let index = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(&cell) = plan.cells.get(index) else {
                            break;
                        };
                        if quadloop_console::signals::received().is_some() {
                            break;
                        }
                        let result = evaluate(index, cell, plan, timing, out);
                        if plan.mode == SweepMode::Real {
                            stderr_line!("{}", result.line());
                        }
                        mine.push(result);
                    }
                    mine
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_default())
            .collect()
    });
    results.sort_by_key(|r| r.index);
    results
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

    pub(super) fn args(extra: &[&str]) -> SweepArgs {
        let mut argv = vec!["sweep"];
        argv.extend(extra);
        Cli::parse_from(argv).sweep
    }

    #[test]
    fn the_default_grid_is_every_rate_by_every_discretization() {
        let base = scenario::config::preset("paper").expect("preset");
        let cells = cells(&args(&[]), &base);
        assert_eq!(cells.len(), 6 * 3);
        assert_eq!(cells[0].rate_hz, 250.0);
        assert_eq!(cells[0].discretization, Discretization::Discrete);
        assert_eq!(cells[1].discretization, Discretization::Euler);
        assert_eq!(cells[3].rate_hz, 500.0);
        assert!(cells.iter().all(|c| c.mass_scale == base.plant.mass_scale));
    }

    #[test]
    fn noise_and_mass_multiply_the_grid_innermost() {
        let base = scenario::config::preset("paper").expect("preset");
        let a = args(&[
            "--rates",
            "1000",
            "--discretizations",
            "discrete",
            "--noise",
            "0,0.001",
            "--mass-scale",
            "1,1.3,1.6",
        ]);
        let cells = cells(&a, &base);
        assert_eq!(cells.len(), 6);
        assert_eq!((cells[0].noise_std_m, cells[0].mass_scale), (0.0, 1.0));
        assert_eq!((cells[2].noise_std_m, cells[2].mass_scale), (0.0, 1.6));
        assert_eq!((cells[3].noise_std_m, cells[3].mass_scale), (0.001, 1.0));
    }

    #[test]
    fn the_noise_rule_gives_each_noise_level_its_own_eps() {
        let base = scenario::config::preset("paper").expect("preset");
        let a = args(&[
            "--rates",
            "1000",
            "--discretizations",
            "discrete",
            "--eps",
            "0.005,noise-rule",
            "--noise",
            "0,0.001",
        ]);
        let eps: Vec<f64> = cells(&a, &base).iter().map(|c| c.eps).collect();
        assert_eq!(eps.len(), 4);
        assert_eq!(eps[..3], [0.005, 0.005, 0.005]);
        assert!((eps[3] - 0.1).abs() < 1e-12, "{eps:?}");
        let a = args(&[
            "--rates",
            "1000",
            "--discretizations",
            "discrete",
            "--eps",
            "adaptive",
        ]);
        let adaptive = cells(&a, &base);
        assert_eq!(adaptive.len(), 1);
        assert_eq!(adaptive[0].eps, estimator::ObserverConfig::EPS_NOISE_FREE);
        assert_eq!(adaptive[0].adaptive_eps, Some(AdaptiveEps::recommended()));
        assert!(cells(&args(&[]), &base)
            .iter()
            .all(|c| c.adaptive_eps.is_none()));
        let err = Cli::try_parse_from(["sweep", "--eps", "fast"])
            .err()
            .map(|e| e.to_string());
        assert!(
            err.is_some_and(|e| e.contains("expected a number > 0, `noise-rule` or `adaptive`"))
        );
    }

    #[test]
    fn bad_axes_are_refused_by_flag_and_value() {
        for (flags, flag) in [
            (vec!["--rates", "0"], "--rates"),
            (vec!["--eps=-1"], "--eps"),
            (vec!["--mode", "real", "--rates", "20000"], "--rates"),
            (vec!["--duration", "0"], "--duration"),
            (vec!["--noise=-0.1"], "--noise"),
            (vec!["--mass-scale", "0"], "--mass-scale"),
            (vec!["--jobs", "0"], "--jobs"),
            (vec!["--mode", "replay"], "--timing"),
            (vec!["--timing", "runs/x"], "--timing"),
        ] {
            let err = check_args(&args(&flags)).expect_err("refused").to_string();
            assert!(err.contains(flag), "{err}");
        }
        assert!(check_args(&args(&["--rates", "20000"])).is_ok());
        assert!(check_args(&args(&["--mode", "replay", "--timing", "x"])).is_ok());
    }
}
