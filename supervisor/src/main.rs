//! `supervisor`: the quadloop command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use supervisor::config::{self, ScenarioConfig};
use supervisor::exit;
use supervisor::output;
use supervisor::sim::{self, RunEnd};
use supervisor::summary::Summary;
use supervisor::validate::{self, Scenario};

#[derive(Parser)]
#[command(
    name = "supervisor",
    version,
    about = "Flatness-based quadrotor tracking with a high-gain observer: simulate, validate and report runs.",
    after_help = exit::HELP
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run plant, estimator and controller in this one process and write the run's
    /// summary.json, trajectory.csv and figures.
    #[command(after_help = exit::HELP)]
    Sim(SimArgs),
    /// Show, list or check scenario configurations.
    #[command(subcommand)]
    Config(ConfigCommand),
}

#[derive(Args)]
struct ScenarioArgs {
    /// A built-in preset (see `supervisor config list`).
    #[arg(long, conflicts_with = "config", default_value = "paper")]
    preset: String,
    /// A scenario file in the TOML schema `supervisor config show` prints.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Control rate, Hz (overrides loop.rate_hz).
    #[arg(long)]
    rate: Option<f64>,
    /// Run length, s (overrides loop.duration_s; default: the trajectory's duration).
    #[arg(long)]
    duration: Option<f64>,
    /// Seed of the measurement noise (overrides plant.noise.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Run even if stability checks fail (Hurwitz, sampled loop, feasibility), to
    /// demonstrate the failure; the summary records what was overridden.
    #[arg(long)]
    allow_unstable: bool,
}

#[derive(Args)]
struct SimArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Output directory (default: a new folder under runs/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Skip the figures (faster for sweeps).
    #[arg(long)]
    no_plots: bool,
}

#[derive(Subcommand)]
enum ConfigCommand {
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

/// A failure with the exit code it maps to.
struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    fn config(e: impl std::fmt::Display) -> Self {
        Self {
            code: exit::BAD_CONFIGURATION,
            message: e.to_string(),
        }
    }
    fn internal(e: impl std::fmt::Display) -> Self {
        Self {
            code: exit::INTERNAL_ERROR,
            message: e.to_string(),
        }
    }
}

fn load_scenario(args: &ScenarioArgs) -> Result<Scenario, Failure> {
    let mut c: ScenarioConfig = match &args.config {
        Some(path) => config::load(path).map_err(Failure::config)?,
        None => config::load_preset(&args.preset).map_err(Failure::config)?,
    };
    if let Some(rate) = args.rate {
        c.run.rate_hz = rate;
    }
    if let Some(duration) = args.duration {
        c.run.duration_s = Some(duration);
    }
    if let Some(seed) = args.seed {
        c.plant.noise.seed = seed;
    }
    validate::validate(c, args.allow_unstable).map_err(Failure::config)
}

fn run_sim(args: &SimArgs) -> Result<u8, Failure> {
    let scenario = load_scenario(&args.scenario)?;
    for forced in &scenario.forced {
        eprintln!("warning: --allow-unstable overrides: {forced}");
    }
    let result = sim::simulate(&scenario).map_err(Failure::config)?;
    let summary = Summary::of_sim(&scenario, &result);
    let dir = match &args.out {
        Some(dir) => dir.clone(),
        None => output::new_run_dir(std::path::Path::new("runs"), &scenario.config.name)
            .map_err(Failure::internal)?,
    };
    output::write_run(&dir, &summary, &result.rows, !args.no_plots).map_err(Failure::internal)?;
    print_summary(&summary, &dir);
    Ok(match result.end {
        RunEnd::Completed => exit::COMPLETED,
        RunEnd::Diverged { .. } => exit::DIVERGED,
    })
}

fn print_summary(s: &Summary, dir: &std::path::Path) {
    println!(
        "{} {} at {} Hz: {} of {} cycles in {:.3} s ({:.0} cycles/s)",
        s.preset,
        s.status,
        s.rate_hz,
        s.cycles,
        s.cycles_planned,
        s.performance.wall_time_s,
        s.performance.cycles_per_second
    );
    if let (Some(reason), Some(t)) = (&s.reason, s.t_s) {
        println!("  diverged at t = {t:.4} s: {reason}");
    }
    let mm = |v: [f64; 3]| {
        format!(
            "[{:.3}, {:.3}, {:.3}] mm",
            v[0] * 1e3,
            v[1] * 1e3,
            v[2] * 1e3
        )
    };
    println!(
        "  tracking rms {}  max {}",
        mm(s.tracking.rms_m),
        mm(s.tracking.max_m)
    );
    let e = &s.estimation.max_abs_after_s;
    let chain = |v: [f64; 4]| format!("[{:.2e}, {:.2e}, {:.2e}, {:.2e}]", v[0], v[1], v[2], v[3]);
    println!(
        "  estimation max |error| after {} s (pos m, vel m/s, acc m/s^2, jerk m/s^3):",
        s.estimation.settle_s
    );
    println!("    x {}  y {}  z {}", chain(e.x), chain(e.y), chain(e.z));
    println!("  wrote {}", dir.display());
}

fn run(cli: Cli) -> Result<u8, Failure> {
    match cli.command {
        Command::Sim(args) => run_sim(&args),
        Command::Config(ConfigCommand::Show { preset }) => {
            let c = config::load_preset(&preset).map_err(Failure::config)?;
            print!("{}", config::to_toml(&c));
            Ok(exit::COMPLETED)
        }
        Command::Config(ConfigCommand::List) => {
            for (name, what) in config::PRESETS {
                println!("{name:18} {what}");
            }
            Ok(exit::COMPLETED)
        }
        Command::Config(ConfigCommand::Check(args)) => {
            let s = load_scenario(&args)?;
            println!(
                "{}: valid at {} Hz for {} s ({} cycles){}",
                s.config.name,
                s.rate_hz,
                s.duration_s,
                s.cycles,
                if s.forced.is_empty() { "" } else { " (forced)" }
            );
            Ok(exit::COMPLETED)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => ExitCode::from(code),
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
