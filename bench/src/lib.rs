//! `supervisor bench`: what the transport costs, measured side by side in one run.
//!
//! 1. A bare ring of three processes on the project's own bus and frame types but no
//!    mathematics: A publishes a measurement, B answers it with an estimate, C answers
//!    that with a command, and A, woken by the command, starts the next round trip at
//!    once. The nodes are the `ring-node` executable (beside the supervisor), on the
//!    core layout and priority `supervisor run` uses ([`RunOptions::defaults`]).
//! 2. The real loop (`paper` preset, 1 kHz) in lockstep: cycles per second.
//! 3. The real loop in realtime at 1 kHz: loop latency, tick jitter, late commands.
//! 4. At rate (`--rates`, default 1, 2, 5 and 10 kHz; `--skip-rates`): at each rate the
//!    same bare ring on a clock, A starting each round trip on an absolute-clock tick as
//!    the realtime plant does ([`periodic`]), and the realtime loop, `--rate-seconds`
//!    each; every cycle of both judged by the loop's deadline rule
//!    ([`timing::deadline::DeadlineMonitor`]), and the loop over the ring at each rate:
//!    the share of cycles missed by class (late answer, tick late, host stall), latency
//!    and tick jitter at p50, p99 and max.
//! 5. cyclictest (rt-tests) on the loop's core at the lowest of the rates
//!    (`--skip-cyclictest`): the machine's own timer latency beside the ring's tick
//!    jitter; where it is not installed the bench says so and how to install it.
//!
//! Ring and lockstep run in rounds, back to back. Each counts its cycles one by one
//! ([`timing::histogram::StallCount`]): the goal compares the rates over the cycles of 1 ms or
//! less, since the host's steal and the kernel's real-time throttling (50 ms a second
//! on a core kept busy by SCHED_FIFO) fall into one phase's window and not the other's.
//! The stages after the rounds do not touch the goal.
//!
//! [`probe_periodic_ring`] runs the ring on a clock alone, for a refusal that gives the
//! reason measured on the machine at hand.
//!
//! The bench prints a table and writes the same numbers as JSON. Every stage removes
//! its iceoryx2 resources and its scratch files however it ends (a bench killed by a
//! signal leaves them to the stale-run cleanup of the next run); a stage that fails is
//! recorded with its error and the others still run (exit code 1 at the end). At a
//! rate, a loop the failsafe stopped is a result (its `end` says so), and cyclictest
//! missing is said: neither fails the bench.
//!
//! The parts: `ring_node` (a node of the bare ring), [`periodic`] (its A on a clock),
//! `trips` (what A reports, both ways) and `ring` (the ring's parent), `loop_run` (one
//! run of the real loop), `phase` (one phase with its load and steal), `rounds` (the
//! rounds, the realtime run and the stages after them), `rates` (the stage
//! at rate and its ratios), `cyclictest`, `probe`, `stats` (the goal's ratios, the
//! median and its interval, which [`pool`] shares), `table` and `rates_table` (what
//! is printed) and `report` (the JSON).

#[macro_use]
extern crate quadloop_console;

use std::path::{Path, PathBuf};

use bus::{BusError, Mode};
use serde::Serialize;

use launcher::{self, RunOptions, MAX_REALTIME_RATE_HZ};
use quadloop_console::files::WriteError;
use scenario::config;
use scenario::exit;
use scenario::validate::{self, Scenario, MAX_CYCLES};

mod cyclictest;
mod loop_run;
pub mod periodic;
mod phase;
pub mod pool;
mod probe;
mod rates;
mod rates_table;
mod report;
mod ring;
mod ring_node;
mod rounds;
mod stats;
mod table;
mod trips;

pub use cyclictest::INSTALL_HINT as CYCLICTEST_INSTALL_HINT;
pub use probe::{
    probe_periodic_ring, probe_periodic_ring_of, rate_refusal, PeriodicRingProbe, MAX_PROBE_RATE_HZ,
};
pub use ring_node::{ring_node, RingNodeArgs};

/// The loop's rate in both loop stages, Hz.
pub const RATE_HZ: f64 = 1000.0;
/// Round trips the ring runs before it starts measuring (page faults, first
/// connections, caches).
pub const RING_WARMUP_ROUND_TRIPS: u64 = 1000;

/// The file name of the ring's node executable, which ships beside the supervisor.
pub const RING_NODE_EXECUTABLE: &str = "ring-node";
/// The longest bare ring accepted, s.
pub const MAX_RING_SECONDS: f64 = 3600.0;
/// The longest loop run accepted, s: [`MAX_CYCLES`] at [`RATE_HZ`].
pub const MAX_LOOP_SECONDS: f64 = MAX_CYCLES as f64 / RATE_HZ;
/// The shortest loop run accepted, s: one cycle.
pub const MIN_LOOP_SECONDS: f64 = 1.0 / RATE_HZ;
/// The project's goal: the real loop in lockstep within 10% of the bare ring.
pub const GOAL_RATIO: f64 = 0.9;
/// The confidence asked of the interval around the median ratio.
pub const MEDIAN_CONFIDENCE: f64 = 0.95;
/// The most rounds accepted.
pub const MAX_ROUNDS: u32 = 100;
/// The stage at rate's rates by default, Hz.
pub const DEFAULT_RATES_HZ: [f64; 4] = [1000.0, 2000.0, 5000.0, 10_000.0];
/// The shortest phase at rate accepted, s (with the loop's 10 ms warm-up, 90 judged
/// cycles at 1 kHz).
pub const MIN_RATE_SECONDS: f64 = 0.1;

/// `supervisor bench`'s flags.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Measured length of the bare ring, s (after 1000 warm-up round trips). The
    /// default is about the wall time of the default lockstep run, so that each round
    /// compares two windows of the same length.
    #[arg(
        long,
        default_value_t = 2.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub ring_seconds: f64,
    /// Simulated time of the lockstep run at 1 kHz, s (100 s = 100,000 cycles).
    #[arg(
        long,
        default_value_t = 100.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub lockstep_duration: f64,
    /// Length of the realtime run at 1 kHz, s.
    #[arg(
        long,
        default_value_t = 10.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub realtime_duration: f64,
    /// Rounds of bare ring and lockstep back to back (the ring first in odd rounds,
    /// last in even ones): the goal is judged on the median round's ratio of the
    /// rates over unstalled cycles, so that bursts of host load cannot decide it (why
    /// 21 by default: docs/performance.md). With 6 rounds or more, the interval that
    /// holds the median with at least 95% is given too.
    #[arg(long, default_value_t = 21, value_name = "N")]
    pub rounds: u32,
    /// Skip the realtime run.
    #[arg(long)]
    pub skip_realtime: bool,
    /// The rates of the stage at rate, Hz, separated by commas: at each, the bare ring
    /// on a clock and the realtime loop, each `--rate-seconds` long; each rate above 0
    /// and at most 10000 (a realtime run's limit). cyclictest runs at the lowest.
    #[arg(
        long,
        value_delimiter = ',',
        default_values_t = DEFAULT_RATES_HZ,
        value_name = "HZ,...",
        allow_negative_numbers = true
    )]
    pub rates: Vec<f64>,
    /// Length of each phase at rate (the ring, the loop) and of cyclictest, s: 3 s at
    /// the four default rates adds about 30 s to the bench.
    #[arg(
        long,
        default_value_t = 3.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub rate_seconds: f64,
    /// Skip the stage at rate.
    #[arg(long)]
    pub skip_rates: bool,
    /// Skip cyclictest.
    #[arg(long)]
    pub skip_cyclictest: bool,
    /// Do not ask for SCHED_FIFO and mlockall (ring nodes and loop processes).
    #[arg(long)]
    pub no_rt: bool,
    /// Where to write the JSON (default: runs/bench-<time>.json; with `--pool`, only
    /// where given).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Measure nothing: judge the goal over earlier bench runs, their JSON files given
    /// here, each run's median ratio counted once (the rounds of one run share the
    /// host's moment, so one run's interval says less than it seems). Pool runs of one
    /// build only.
    #[arg(
        long,
        value_name = "FILE",
        num_args = 1..,
        conflicts_with_all = ["ring_seconds", "lockstep_duration", "realtime_duration", "rounds", "skip_realtime", "no_rt", "rates", "rate_seconds", "skip_rates", "skip_cyclictest"]
    )]
    pub pool: Vec<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A flag's value was refused (exit code 2).
    #[error("{0}")]
    BadFlag(String),
    /// The scenario the bench runs was refused (exit code 2).
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("{0}")]
    Failed(String),
    #[error(transparent)]
    Io(#[from] WriteError),
}

impl BenchError {
    /// The exit code this error maps to ([`scenario::exit`]).
    pub fn exit_code(&self) -> u8 {
        match self {
            BenchError::BadFlag(_) | BenchError::Config(_) => exit::BAD_CONFIGURATION,
            _ => exit::INTERNAL_ERROR,
        }
    }
}

/// Writes `value` to `path` as pretty JSON and says so; `what` names it in the error
/// of a value that cannot be serialized.
fn write_json_report(path: &Path, value: &impl Serialize, what: &str) -> Result<(), BenchError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| BenchError::Failed(format!("cannot serialize {what}: {e}")))?;
    std::fs::write(path, text + "\n").map_err(WriteError::at(path))?;
    stdout_line!("  wrote {}", path.display());
    Ok(())
}

fn check_seconds(
    flag: &str,
    value: f64,
    min_exclusive: bool,
    min: f64,
    max: f64,
) -> Result<(), BenchError> {
    // Above the minimum, or at it where the minimum is accepted.
    let above = value > min || (!min_exclusive && value == min);
    if value.is_finite() && above && value <= max {
        return Ok(());
    }
    let accepted = if min_exclusive {
        format!("a number of seconds greater than {min} and at most {max}")
    } else {
        format!("a number of seconds from {min} to {max}")
    };
    Err(BenchError::BadFlag(format!(
        "`--{flag}` = {value}: give {accepted}"
    )))
}

/// Checks every flag before anything runs.
pub fn check_args(args: &BenchArgs) -> Result<(), BenchError> {
    if !(1..=MAX_ROUNDS).contains(&args.rounds) {
        return Err(BenchError::BadFlag(format!(
            "`--rounds` = {}: give a whole number from 1 to {MAX_ROUNDS}",
            args.rounds
        )));
    }
    // Each flag, its value, and whether its minimum is excluded, its minimum, its maximum.
    let loop_range = (false, MIN_LOOP_SECONDS, MAX_LOOP_SECONDS);
    for (flag, value, (min_exclusive, min, max)) in [
        (
            "ring-seconds",
            args.ring_seconds,
            (true, 0.0, MAX_RING_SECONDS),
        ),
        ("lockstep-duration", args.lockstep_duration, loop_range),
        ("realtime-duration", args.realtime_duration, loop_range),
        (
            "rate-seconds",
            args.rate_seconds,
            (false, MIN_RATE_SECONDS, MAX_RING_SECONDS),
        ),
    ] {
        check_seconds(flag, value, min_exclusive, min, max)?;
    }
    check_rates(&args.rates)
}

/// Each rate of `--rates` above 0 and at most [`MAX_REALTIME_RATE_HZ`], at least one.
fn check_rates(rates: &[f64]) -> Result<(), BenchError> {
    let accepted = format!(
        "give rates in Hz separated by commas, each greater than 0 and at most {MAX_REALTIME_RATE_HZ} (a realtime run's limit)"
    );
    if rates.is_empty() {
        return Err(BenchError::BadFlag(format!(
            "`--rates` is empty: {accepted}"
        )));
    }
    match rates
        .iter()
        .find(|r| !(r.is_finite() && **r > 0.0 && **r <= MAX_REALTIME_RATE_HZ))
    {
        Some(bad) => Err(BenchError::BadFlag(format!(
            "`--rates` = {bad}: {accepted}"
        ))),
        None => Ok(()),
    }
}

/// The `paper` preset at `rate_hz` for `duration_s`, validated; `flag` gave the
/// duration.
fn paper_scenario(flag: &str, rate_hz: f64, duration_s: f64) -> Result<Scenario, BenchError> {
    let mut c = config::preset("paper")
        .ok_or_else(|| BenchError::Config("the `paper` preset is missing".to_owned()))?;
    c.run.rate_hz = rate_hz;
    c.run.duration_s = Some(duration_s);
    validate::validate(c, false).map_err(|e| {
        BenchError::Config(format!(
            "`--{flag}` = {duration_s}: the paper preset at {rate_hz} Hz for that long is refused: {e}"
        ))
    })
}

/// `runs/bench-<time>.json`, numbered on where that file exists.
fn default_out() -> PathBuf {
    quadloop_console::files::unused_stamped_path(|stamp, n| {
        Path::new("runs").join(format!("bench-{stamp}{n}.json"))
    })
}

/// What one bench measures and where it writes, settled before anything runs.
struct Plan<'a> {
    args: &'a BenchArgs,
    lockstep: Scenario,
    /// `None` with `--skip-realtime`.
    realtime: Option<Scenario>,
    /// The stage at rate's rates and scenarios (empty with `--skip-rates`).
    rates: Vec<(f64, Scenario)>,
    out: PathBuf,
    /// This machine's cores, counted before anything pins this process to one.
    cores: usize,
    /// The ring's options; each loop run takes them with its own mode.
    options: RunOptions,
}

impl<'a> Plan<'a> {
    /// Checks the flags and the scenarios and makes the report's folder.
    fn new(args: &'a BenchArgs) -> Result<Self, BenchError> {
        check_args(args)?;
        let lockstep = paper_scenario("lockstep-duration", RATE_HZ, args.lockstep_duration)?;
        let realtime = if args.skip_realtime {
            None
        } else {
            Some(paper_scenario(
                "realtime-duration",
                RATE_HZ,
                args.realtime_duration,
            )?)
        };
        let rates = if args.skip_rates {
            Vec::new()
        } else {
            args.rates
                .iter()
                .map(|&r| Ok((r, paper_scenario("rate-seconds", r, args.rate_seconds)?)))
                .collect::<Result<_, BenchError>>()?
        };
        let out = args.out.clone().unwrap_or_else(default_out);
        if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(WriteError::at(parent))?;
        }
        let cores = launcher::core_count();
        let mut options = RunOptions::defaults(Mode::Lockstep);
        // The runs' directories are scratch, removed after: figures would be drawn for no one.
        options.plots = false;
        if args.no_rt {
            options.rt_priority = None;
        }
        Ok(Self {
            args,
            lockstep,
            realtime,
            rates,
            out,
            cores,
            options,
        })
    }

    /// The options of a loop run in `mode`.
    fn options_for(&self, mode: Mode) -> RunOptions {
        RunOptions {
            mode,
            ..self.options.clone()
        }
    }
}

/// `supervisor bench`.
pub fn run(args: &BenchArgs) -> Result<u8, BenchError> {
    if !args.pool.is_empty() {
        return pool::run(&args.pool, args.out.as_deref());
    }
    let plan = Plan::new(args)?;
    let measured = rounds::measure(&plan);
    let ratios = stats::Ratios::of(&measured.rounds);
    table::print(&plan, &measured, &ratios);
    rates_table::print(&plan, &measured);
    let report = report::BenchReport::new(&plan, &measured, &ratios);
    write_json_report(&plan.out, &report, "the results")?;
    Ok(if measured.all_completed() {
        exit::COMPLETED
    } else {
        exit::INTERNAL_ERROR
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> BenchArgs {
        BenchArgs {
            ring_seconds: 5.0,
            lockstep_duration: 10.0,
            realtime_duration: 10.0,
            rounds: 3,
            skip_realtime: false,
            rates: DEFAULT_RATES_HZ.to_vec(),
            rate_seconds: 3.0,
            skip_rates: false,
            skip_cyclictest: false,
            no_rt: false,
            out: None,
            pool: Vec::new(),
        }
    }

    #[test]
    fn rounds_outside_1_to_100_are_refused_by_name() {
        for rounds in [0, MAX_ROUNDS + 1] {
            let a = BenchArgs { rounds, ..args() };
            let message = check_args(&a)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(
                message.contains(&format!("`--rounds` = {rounds}")),
                "{message}"
            );
        }
    }

    #[test]
    fn defaults_are_accepted() {
        assert!(check_args(&args()).is_ok());
        assert!(
            paper_scenario("lockstep-duration", RATE_HZ, 10.0).is_ok_and(|s| s.cycles == 10_000)
        );
        for rate in DEFAULT_RATES_HZ {
            let s = paper_scenario("rate-seconds", rate, 3.0);
            // The ring judges its cycles by the deadlines every preset has: the loop's.
            assert!(
                s.is_ok_and(|s| s.config.deadlines == timing::deadline::DeadlineConfig::default()),
                "{rate}"
            );
        }
    }

    #[test]
    fn bad_rates_name_the_flag_the_value_and_what_is_accepted() {
        for bad in [
            0.0,
            -1000.0,
            MAX_REALTIME_RATE_HZ + 1.0,
            f64::INFINITY,
            f64::NAN,
        ] {
            let a = BenchArgs {
                rates: vec![1000.0, bad],
                ..args()
            };
            let e = check_args(&a).err();
            let message = e.as_ref().map(ToString::to_string).unwrap_or_default();
            assert_eq!(
                e.map(|e| e.exit_code()),
                Some(exit::BAD_CONFIGURATION),
                "{bad}"
            );
            assert!(message.contains(&format!("`--rates` = {bad}")), "{message}");
            assert!(message.contains("at most 10000"), "{message}");
        }
        let none = BenchArgs {
            rates: Vec::new(),
            ..args()
        };
        assert!(check_args(&none).is_err_and(|e| e.to_string().contains("`--rates` is empty")));
        let at_limit = BenchArgs {
            rates: vec![MAX_REALTIME_RATE_HZ, 0.5],
            ..args()
        };
        assert!(check_args(&at_limit).is_ok());
    }

    #[test]
    fn bad_durations_name_the_flag_the_value_and_what_is_accepted() {
        type Set = fn(&mut BenchArgs, f64);
        let cases: [(Set, &str, f64); 8] = [
            (|a, v| a.ring_seconds = v, "--ring-seconds", 0.0),
            (|a, v| a.ring_seconds = v, "--ring-seconds", -1.0),
            (|a, v| a.ring_seconds = v, "--ring-seconds", f64::NAN),
            (|a, v| a.lockstep_duration = v, "--lockstep-duration", 0.0),
            (|a, v| a.lockstep_duration = v, "--lockstep-duration", -2.5),
            (|a, v| a.realtime_duration = v, "--realtime-duration", 0.0),
            (|a, v| a.rate_seconds = v, "--rate-seconds", 0.0),
            (|a, v| a.rate_seconds = v, "--rate-seconds", 0.05),
        ];
        for (set, flag, value) in cases {
            let mut a = args();
            set(&mut a, value);
            let e = check_args(&a).err();
            let message = e.as_ref().map(ToString::to_string).unwrap_or_default();
            assert_eq!(
                e.map(|e| e.exit_code()),
                Some(exit::BAD_CONFIGURATION),
                "{flag} {value}"
            );
            assert!(message.contains(flag), "{message}");
            assert!(message.contains(&format!("= {value}")), "{message}");
            assert!(message.contains("seconds"), "{message}");
        }
    }
}
