//! The command line's shape: the subcommands and their flags, with the parsers of
//! the flags clap cannot read alone. What the values mean for a run is
//! [`crate::resolve`]'s.

use std::path::PathBuf;

use bus::Mode;
use clap::{Args, Parser, Subcommand};
use scenario::exit;

#[derive(Parser)]
#[command(
    name = "supervisor",
    version,
    about = "Flatness-based quadrotor tracking with a high-gain observer: simulate, validate and report runs.",
    after_help = exit::HELP
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Subcommand)]
pub(crate) enum Command {
    /// Run plant, estimator and controller as three processes over iceoryx2 shared
    /// memory (the main job), and write the run's files.
    #[command(after_help = exit::HELP)]
    Run(RunArgs),
    /// Run plant, estimator and controller in this one process and write the run's
    /// summary.json, trajectory.csv and figures.
    #[command(after_help = exit::HELP)]
    Sim(SimArgs),
    /// Show, list or check scenario configurations.
    #[command(subcommand)]
    Config(ConfigCommand),
    /// Measure the transport: a bare 3-process iceoryx2 ring (no mathematics) against
    /// the real loop in lockstep and in realtime at 1 kHz; prints a table and writes
    /// the numbers as JSON.
    #[command(after_help = exit::HELP)]
    Bench(quadloop_bench::BenchArgs),
    /// A grid over loop rate, eps, discretization, interval policy, noise and mass
    /// mismatch: each cell's sampled closed-loop spectral radius (theory), the
    /// in-process loop on a real run's recorded timing (replay) or a short realtime
    /// multi-process run (real); writes sweep.csv, sweep.json and heat maps. `sweep
    /// plan`, `sweep cell` and `sweep merge` run a grid as separate tasks.
    #[command(after_help = exit::HELP)]
    Sweep(Box<sweep::SweepCommand>),
}

#[derive(Args)]
pub(crate) struct ScenarioArgs {
    /// A built-in preset (see `supervisor config list`).
    #[arg(long, conflicts_with = "config", default_value = "paper")]
    pub(crate) preset: String,
    /// A scenario file in the TOML schema `supervisor config show` prints.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Control rate, Hz (overrides loop.rate_hz).
    #[arg(long)]
    pub(crate) rate: Option<f64>,
    /// Run length, s (overrides loop.duration_s; default: the trajectory's duration).
    #[arg(long)]
    pub(crate) duration: Option<f64>,
    /// Seed of the measurement noise (overrides plant.noise.seed).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Run even if stability checks fail (Hurwitz, sampled loop, feasibility), to
    /// demonstrate the failure; the summary records what was overridden.
    #[arg(long)]
    pub(crate) allow_unstable: bool,
}

#[derive(Args)]
pub(crate) struct SimArgs {
    #[command(flatten)]
    pub(crate) scenario: ScenarioArgs,
    /// Output directory (default: a new folder under runs/); refused if it already
    /// holds a run.
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Skip the figures (faster for sweeps).
    #[arg(long)]
    pub(crate) no_plots: bool,
    /// Run even if its files would exceed 2 GB (docs/outputs.md).
    #[arg(long)]
    pub(crate) allow_large_output: bool,
    /// Time the cycles on a real run's recorded timing (its folder, or its
    /// sample_times.csv) instead of the nominal period: its jitter, stalls and command
    /// delays, at this scenario's rate and length (docs/stability.md).
    #[arg(long, value_name = "RUN_DIR")]
    pub(crate) replay_timing: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct RunArgs {
    #[command(flatten)]
    pub(crate) scenario: ScenarioArgs,
    /// realtime: the plant ticks on an absolute clock; lockstep: it waits for each
    /// command, nothing sleeps, the run is deterministic.
    #[arg(long, value_enum, default_value = "realtime")]
    pub(crate) mode: Mode,
    /// Cores for plant,estimator,controller,supervisor, e.g. 1,1,1,0 (the default on
    /// two or more cores: the loop on one core, the supervisor on the other).
    #[arg(long, value_delimiter = ',')]
    pub(crate) cores: Option<Vec<usize>>,
    /// Do not ask for SCHED_FIFO and mlockall.
    #[arg(long)]
    pub(crate) no_rt: bool,
    /// Where the plant, estimator and controller binaries are (default: next to this one).
    #[arg(long)]
    pub(crate) bin_dir: Option<PathBuf>,
    /// A role (plant, estimator or controller) started by someone else (a bridge to
    /// hardware or another simulator); repeatable. The supervisor prints the flags it
    /// must be started with.
    #[arg(long)]
    pub(crate) external: Vec<bus::Role>,
    /// Start ROLE as COMMAND instead of the built-in process, e.g.
    /// `--role-cmd plant='python3 my_plant.py'` (repeatable): a shell command line whose
    /// first word is the program (`env VAR=1 prog` for variables), run by `sh -c` as
    /// `exec COMMAND "$@"` with the run's flags appended (`--run-id`, `--scenario`, `--mode`, `--report`, `--core`,
    /// `--rt-priority`, faults), and placed, reaped and stopped like the built-in
    /// processes (docs/bridge.md).
    #[arg(long, value_name = "ROLE=COMMAND", value_parser = parse_role_command)]
    pub(crate) role_cmd: Vec<(bus::Role, String)>,
    /// How long every process has to connect before the run is given up (exit 6), s.
    /// Default: 10, or 300 when a role is --external (started by hand).
    #[arg(long, value_name = "SECONDS", value_parser = parse_handshake_timeout)]
    pub(crate) handshake_timeout: Option<std::time::Duration>,
    /// Output directory (default: a new folder under runs/); refused if it already
    /// holds a run.
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Skip the figures.
    #[arg(long)]
    pub(crate) no_plots: bool,
    /// Run even if its files would exceed 2 GB (docs/outputs.md).
    #[arg(long)]
    pub(crate) allow_large_output: bool,
    /// Inject a fault (repeatable): delay:<role>:<ms>:every=<n>, drop:<role>:every=<n>,
    /// corrupt:<role>:<nan|version|sequence>:at=<k>, kill:<role>:t=<s>,
    /// freeze:<role>:t=<s>, kick:estimator:t=<s>:m=<metres> (a known estimation error,
    /// whose decay the run measures); <role> is plant, estimator or controller. Added to the
    /// configuration's own `[faults] inject = [...]`.
    #[arg(long)]
    pub(crate) fault: Vec<String>,
    /// Serve the run as it is recorded over Foxglove's WebSocket protocol, at ADDR
    /// (default 127.0.0.1:8765): in Foxglove, Open connection -> Foxglove WebSocket ->
    /// ws://ADDR. Each channel at 50 Hz of sample time; the loop is not touched.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = viewer::live::DEFAULT_ADDRESS,
        value_parser = viewer::live::parse_address,
    )]
    pub(crate) live: Option<std::net::SocketAddr>,
}

#[derive(Subcommand)]
pub(crate) enum ConfigCommand {
    /// Print a preset as TOML that `--config FILE` accepts back unchanged.
    Show {
        /// Preset name.
        preset: String,
    },
    /// List the presets.
    List,
    /// Validate a scenario without running it.
    Check(ScenarioArgs),
}

/// `--role-cmd ROLE=COMMAND`.
pub(crate) fn parse_role_command(text: &str) -> Result<(bus::Role, String), String> {
    let (role, command) = text
        .split_once('=')
        .ok_or_else(|| format!("{text:?}: give ROLE=COMMAND, e.g. plant='python3 my_plant.py'"))?;
    let role = role
        .trim()
        .parse::<bus::Role>()
        .map_err(|e| format!("{text:?}: {e}"))?;
    if command.trim().is_empty() {
        return Err(format!("{text:?}: the command for {role} is empty"));
    }
    Ok((role, command.to_owned()))
}

/// `--handshake-timeout SECONDS`: a positive, finite number of seconds, at most a day.
pub(crate) fn parse_handshake_timeout(text: &str) -> Result<std::time::Duration, String> {
    let seconds: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?}: give a number of seconds, e.g. 60"))?;
    if !(seconds > 0.0 && seconds <= 86_400.0) {
        return Err(format!(
            "{text}: give more than 0 and at most 86400 seconds"
        ));
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_well_formed() {
        Cli::command().debug_assert();
    }

    #[test]
    fn a_role_command_is_role_equals_command() {
        let (role, command) = parse_role_command("plant=python3 my_plant.py").expect("valid");
        assert_eq!(role, bus::Role::Plant);
        assert_eq!(command, "python3 my_plant.py");
        for (text, says) in [
            ("plant", "give ROLE=COMMAND"),
            ("plant=  ", "the command for plant is empty"),
            ("pilot=x", "\"pilot=x\""),
        ] {
            let err = parse_role_command(text).expect_err(text);
            assert!(err.contains(says), "{text}: {err}");
        }
    }

    #[test]
    fn a_handshake_timeout_is_positive_finite_and_at_most_a_day() {
        assert_eq!(
            parse_handshake_timeout("2.5").expect("valid"),
            std::time::Duration::from_millis(2500)
        );
        for text in ["0", "-1", "NaN", "inf", "86401"] {
            let err = parse_handshake_timeout(text).expect_err(text);
            assert!(err.contains("at most 86400 seconds"), "{text}: {err}");
        }
        let err = parse_handshake_timeout("soon").expect_err("no number");
        assert!(err.contains("give a number of seconds"), "{err}");
    }
}
