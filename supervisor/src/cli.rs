//! `supervisor`: the quadloop command line (the `supervisor` executable is [`main`]).

use std::process::ExitCode;

use bus::Mode;
use clap::Parser;
use launcher::{RunOptions, MAX_REALTIME_RATE_HZ};
use run_files::output;
use run_files::summary::Summary;
use scenario::config;
use scenario::exit;
use scenario::replay::RecordedTiming;
use scenario::sim;
use scenario::validate::Scenario;

use crate::args::{Cli, Command, ConfigCommand, RunArgs, SimArgs};
use crate::failure::Failure;
use crate::printer::{print_live, print_loop, print_summary};
use crate::resolve::{load_scenario, run_dir, run_options, sweep_base};

fn run_sweep(command: &sweep::SweepCommand) -> Result<u8, Failure> {
    quadloop_console::signals::install();
    let sweep_failure = |e: sweep::SweepError| Failure::new(e.exit_code(), e);
    let started = std::time::Instant::now();
    let (results, out) = match &command.step {
        None => {
            let (base, out) = sweep_base(&command.grid)?;
            (
                sweep::run(&base, &command.grid, &out).map_err(sweep_failure)?,
                out,
            )
        }
        Some(sweep::SweepStep::Plan(grid)) => {
            let (base, out) = sweep_base(grid)?;
            let plan = sweep::write_plan(&base, grid, &out).map_err(sweep_failure)?;
            stdout_line!(
                "{} cells; wrote {}: run each with `supervisor sweep cell --plan {} --index N` (N = 0..{}), then `supervisor sweep merge {}`",
                plan.cells.len(),
                out.join("plan.json").display(),
                out.join("plan.json").display(),
                plan.cells.len().saturating_sub(1),
                out.display()
            );
            return Ok(exit::COMPLETED);
        }
        Some(sweep::SweepStep::Cell { plan, index }) => {
            let result = sweep::run_one_cell(plan, *index).map_err(sweep_failure)?;
            stdout_line!("{}", result.line());
            return Ok(exit::COMPLETED);
        }
        Some(sweep::SweepStep::Merge { dir }) => {
            (sweep::merge(dir).map_err(sweep_failure)?, dir.clone())
        }
    };
    stdout_line!(
        "{} cells in {:.1} s; wrote {}, {} and the maps (map_*.png, .svg)",
        results.len(),
        started.elapsed().as_secs_f64(),
        out.join("sweep.csv").display(),
        out.join("sweep.json").display()
    );
    Ok(exit::COMPLETED)
}

fn run_sim(args: &SimArgs) -> Result<u8, Failure> {
    quadloop_console::signals::install();
    let scenario = load_scenario(&args.scenario)?;
    for forced in &scenario.forced {
        stderr_line!("warning: --allow-unstable overrides: {forced}");
    }
    if !scenario.config.faults.is_empty() {
        stderr_line!(
            "warning: [faults] is for `supervisor run` (the processes apply them); the in-process simulation ignores {:?}",
            scenario.config.faults.inject
        );
    }
    let dir = run_dir(args.out.as_ref(), &scenario, false, args.allow_large_output)?;
    let (result, summary) = match &args.replay_timing {
        None => {
            let result = sim::simulate(&scenario).map_err(Failure::config)?;
            let summary = Summary::of(&scenario, &result, None);
            (result, summary)
        }
        Some(path) => {
            let timing = RecordedTiming::load(path).map_err(Failure::config)?;
            let source = Some(path.display().to_string());
            let replay = sim::replay(&scenario, &timing, source).map_err(Failure::config)?;
            let summary = Summary::of_replay(&scenario, &replay);
            (replay.outcome, summary)
        }
    };
    output::write_run(&dir, &summary, &result, None, !args.no_plots).map_err(Failure::internal)?;
    print_summary(&summary, &dir);
    Ok(exit::of(&result.end))
}

fn run_processes(args: &RunArgs) -> Result<u8, Failure> {
    let scenario = load_scenario(&args.scenario)?;
    if args.mode == Mode::Realtime && scenario.rate_hz > MAX_REALTIME_RATE_HZ {
        return Err(Failure::config(quadloop_bench::rate_refusal(
            scenario.rate_hz,
            MAX_REALTIME_RATE_HZ,
        )));
    }
    for forced in &scenario.forced {
        stderr_line!("warning: --allow-unstable overrides: {forced}");
    }
    let mut options = run_options(args, &scenario)?;
    let live = start_live(args, &scenario, &mut options)?;
    quadloop_console::signals::install();
    let dir = run_dir(args.out.as_ref(), &scenario, true, args.allow_large_output)?;
    let run =
        launcher::run(&scenario, &options, &dir).map_err(|e| Failure::new(e.exit_code(), e))?;
    let mut summary = Summary::of(&scenario, &run.outcome, Some(&run.report));
    // The viewer hears the end as soon as it is known, before the files are written.
    let live = live.map(|server| finish_live(server, &summary, &run.outcome));
    summary.live = live.clone();
    output::write_run(
        &dir,
        &summary,
        &run.outcome,
        Some(&run.timing_files),
        !args.no_plots,
    )
    .map_err(Failure::internal)?;
    print_summary(&summary, &dir);
    print_loop(
        &run.report,
        summary.cycles,
        scenario
            .config
            .deadlines
            .first_judged_cycle(scenario.period_ns),
    );
    if let Some(report) = &live {
        print_live(report);
    }
    Ok(exit::of(&run.outcome.end))
}

/// Starts the live view (`--live`), listening before anything of the run starts: a
/// port in use refuses the run.
fn start_live(
    args: &RunArgs,
    scenario: &Scenario,
    options: &mut RunOptions,
) -> Result<Option<viewer::live::LiveServer>, Failure> {
    Ok(match args.live {
        Some(address) => {
            let name = format!(
                "quadloop supervisor: {} at {} Hz, {}",
                scenario.config.name,
                scenario.rate_hz,
                args.mode.as_str()
            );
            let server =
                viewer::live::LiveServer::start(address, options.placement.supervisor, &name)
                    .map_err(Failure::config)?;
            stderr_line!(
                "live view on ws://{} (Foxglove: Open connection -> Foxglove WebSocket), each channel at {} Hz",
                server.address(),
                viewer::live::LIVE_RATE_HZ
            );
            options.live = Some(server.feed());
            Some(server)
        }
        None => None,
    })
}

/// Ends the live view with the run's end, logged when run.mcap logs it.
fn finish_live(
    server: viewer::live::LiveServer,
    summary: &Summary,
    outcome: &scenario::record::RunOutcome,
) -> viewer::live::LiveReport {
    let last_row_t = outcome.rows.last().map_or(0.0, |r| r.t);
    server.finish(
        &summary.end_note(),
        summary.t_s.unwrap_or(last_row_t).max(last_row_t),
    )
}

fn run(cli: Cli) -> Result<u8, Failure> {
    match cli.command {
        Command::Sim(args) => run_sim(&args),
        Command::Run(args) => run_processes(&args),
        Command::Bench(args) => quadloop_bench::run(&args).map_err(Failure::bench),
        Command::Sweep(args) => run_sweep(&args),
        Command::Config(ConfigCommand::Show { preset }) => {
            let c = config::load_preset(&preset).map_err(Failure::config)?;
            let text = config::to_toml(&c);
            stdout_line!("{}", text.trim_end_matches('\n'));
            Ok(exit::COMPLETED)
        }
        Command::Config(ConfigCommand::List) => {
            for (name, what) in config::PRESETS {
                stdout_line!("{name:18} {what}");
            }
            Ok(exit::COMPLETED)
        }
        Command::Config(ConfigCommand::Check(args)) => {
            let s = load_scenario(&args)?;
            stdout_line!(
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

/// The supervisor's entry point.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let code = match run(cli) {
        Ok(code) => code,
        Err(f) => {
            stderr_line!("error: {}", f.message());
            f.code()
        }
    };
    // The console's writer thread may still hold lines; a console nobody reads gets
    // 2 s, not the rest of time (the run's outcome is in its files and the code).
    quadloop_console::progress::flush(std::time::Duration::from_secs(2));
    ExitCode::from(code)
}
