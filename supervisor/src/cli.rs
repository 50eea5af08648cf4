//! `supervisor`: the quadloop command line (the `supervisor` executable is [`main`]).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::bench;
use crate::config::{self, ScenarioConfig};
use crate::exit;
use crate::multiprocess::{self, RunOptions, MAX_REALTIME_RATE_HZ};
use crate::output;
use crate::replay::RecordedTiming;
use crate::sim;
use crate::summary::Summary;
use crate::sweep;
use crate::validate::{self, Scenario};
use bus::Mode;
use clap::{Args, Parser, Subcommand};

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
    Bench(bench::BenchArgs),
    /// A grid over loop rate, eps, discretization, interval policy, noise and mass
    /// mismatch: each cell's sampled closed-loop spectral radius (theory), the
    /// in-process loop on a real run's recorded timing (replay) or a short realtime
    /// multi-process run (real); writes sweep.csv, sweep.json and heat maps. `sweep
    /// plan`, `sweep cell` and `sweep merge` run a grid as separate tasks.
    #[command(after_help = exit::HELP)]
    Sweep(Box<sweep::SweepCommand>),
    /// One node of `supervisor bench`'s bare ring (the bench starts it).
    #[command(hide = true)]
    RingNode(bench::RingNodeArgs),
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
    /// Output directory (default: a new folder under runs/); refused if it already
    /// holds a run.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Skip the figures (faster for sweeps).
    #[arg(long)]
    no_plots: bool,
    /// Run even if its files would exceed 2 GB (docs/outputs.md).
    #[arg(long)]
    allow_large_output: bool,
    /// Time the cycles on a real run's recorded timing (its folder, or its
    /// sample_times.csv) instead of the nominal period: its jitter, stalls and command
    /// delays, at this scenario's rate and length (docs/stability.md).
    #[arg(long, value_name = "RUN_DIR")]
    replay_timing: Option<PathBuf>,
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// realtime: the plant ticks on an absolute clock; lockstep: it waits for each
    /// command, nothing sleeps, the run is deterministic.
    #[arg(long, value_enum, default_value = "realtime")]
    mode: Mode,
    /// Cores for plant,estimator,controller,supervisor, e.g. 1,1,1,0 (the default on
    /// two or more cores: the loop on one core, the supervisor on the other).
    #[arg(long, value_delimiter = ',')]
    cores: Option<Vec<usize>>,
    /// Do not ask for SCHED_FIFO and mlockall.
    #[arg(long)]
    no_rt: bool,
    /// Where the plant, estimator and controller binaries are (default: next to this one).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// A role (plant, estimator or controller) started by someone else (a bridge to
    /// hardware or another simulator); repeatable. The supervisor prints the flags it
    /// must be started with.
    #[arg(long)]
    external: Vec<bus::Role>,
    /// Start ROLE as COMMAND instead of the built-in process, e.g.
    /// `--role-cmd plant='python3 my_plant.py'` (repeatable): a shell command line whose
    /// first word is the program (`env VAR=1 prog` for variables), run by `sh -c` as
    /// `exec COMMAND "$@"` with the run's flags appended (`--run-id`, `--scenario`, `--mode`, `--report`, `--core`,
    /// `--rt-priority`, faults), and placed, reaped and stopped like the built-in
    /// processes (docs/bridge.md).
    #[arg(long, value_name = "ROLE=COMMAND", value_parser = parse_role_command)]
    role_cmd: Vec<(bus::Role, String)>,
    /// How long every process has to connect before the run is given up (exit 6), s.
    /// Default: 10, or 300 when a role is --external (started by hand).
    #[arg(long, value_name = "SECONDS", value_parser = parse_handshake_timeout)]
    handshake_timeout: Option<std::time::Duration>,
    /// Output directory (default: a new folder under runs/); refused if it already
    /// holds a run.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Skip the figures.
    #[arg(long)]
    no_plots: bool,
    /// Run even if its files would exceed 2 GB (docs/outputs.md).
    #[arg(long)]
    allow_large_output: bool,
    /// Inject a fault (repeatable): delay:<role>:<ms>:every=<n>, drop:<role>:every=<n>,
    /// corrupt:<role>:<nan|version|sequence>:at=<k>, kill:<role>:t=<s>,
    /// freeze:<role>:t=<s>; <role> is plant, estimator or controller. Added to the
    /// configuration's own `[faults] inject = [...]`.
    #[arg(long)]
    fault: Vec<String>,
    /// Serve the run as it is recorded over Foxglove's WebSocket protocol, at ADDR
    /// (default 127.0.0.1:8765): in Foxglove, Open connection -> Foxglove WebSocket ->
    /// ws://ADDR. Each channel at 50 Hz of sample time; the loop is not touched.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = crate::live::DEFAULT_ADDRESS,
        value_parser = crate::live::parse_address,
    )]
    live: Option<std::net::SocketAddr>,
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

/// `--role-cmd ROLE=COMMAND`.
fn parse_role_command(text: &str) -> Result<(bus::Role, String), String> {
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
fn parse_handshake_timeout(text: &str) -> Result<std::time::Duration, String> {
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

/// A failure with the exit code it maps to.
struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    fn new(code: u8, e: impl std::fmt::Display) -> Self {
        Self {
            code,
            message: e.to_string(),
        }
    }
    fn config(e: impl std::fmt::Display) -> Self {
        Self::new(exit::BAD_CONFIGURATION, e)
    }
    fn internal(e: impl std::fmt::Display) -> Self {
        Self::new(exit::INTERNAL_ERROR, e)
    }
    fn bench(e: bench::BenchError) -> Self {
        Self::new(e.exit_code(), e)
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
    if c.resolved.take().is_some() {
        stderr_line!("warning: the configuration's [resolved] section (a run's record) is ignored: a run resolves it again from the other sections");
    }
    let scenario = validate::validate(c, args.allow_unstable).map_err(Failure::config)?;
    for warning in &scenario.warnings {
        stderr_line!("warning: {warning}");
    }
    Ok(scenario)
}

/// Takes `--out`, or a new folder under runs/ named for the time and the scenario
/// (refused if it holds a run, or if the run's files would be too large without
/// `--allow-large-output`), before anything runs.
fn run_dir(
    out: Option<&PathBuf>,
    scenario: &Scenario,
    multiprocess: bool,
    allow_large: bool,
) -> Result<PathBuf, Failure> {
    let refused = |e: output::OutputError| Failure::new(e.exit_code(), e);
    let size = output::ExpectedSize::of(scenario.cycles, multiprocess);
    if let Some(warning) = size.check(allow_large).map_err(refused)? {
        stderr_line!("warning: {warning}");
    }
    output::claim_run_dir(
        out.map(PathBuf::as_path),
        Path::new("runs"),
        &scenario.config.name,
    )
    .map_err(refused)
}

fn run_sweep(command: &sweep::SweepCommand) -> Result<u8, Failure> {
    crate::signals::install();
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

/// The scenario a grid varies, and the folder it writes to.
fn sweep_base(grid: &sweep::SweepArgs) -> Result<(ScenarioConfig, PathBuf), Failure> {
    let base = match &grid.config {
        Some(path) => config::load(path).map_err(Failure::config)?,
        None => config::load_preset(&grid.preset).map_err(Failure::config)?,
    };
    // The name names the folder before any cell is validated.
    validate::check_name(&base.name).map_err(Failure::config)?;
    let out = match &grid.out {
        Some(dir) => dir.clone(),
        None => output::new_run_dir(Path::new("runs"), &format!("sweep-{}", base.name))
            .map_err(Failure::internal)?,
    };
    Ok((base, out))
}

fn run_sim(args: &SimArgs) -> Result<u8, Failure> {
    crate::signals::install();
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
    output::write_run(&dir, &summary, &result, !args.no_plots).map_err(Failure::internal)?;
    print_summary(&summary, &dir);
    Ok(exit::of(&result.end))
}

fn run_processes(args: &RunArgs) -> Result<u8, Failure> {
    let scenario = load_scenario(&args.scenario)?;
    if args.mode == Mode::Realtime && scenario.rate_hz > MAX_REALTIME_RATE_HZ {
        return Err(Failure::config(refuse_rate(scenario.rate_hz)));
    }
    for forced in &scenario.forced {
        stderr_line!("warning: --allow-unstable overrides: {forced}");
    }
    let mut options = run_options(args, &scenario)?;
    let live = start_live(args, &scenario, &mut options)?;
    crate::signals::install();
    let dir = run_dir(args.out.as_ref(), &scenario, true, args.allow_large_output)?;
    let run =
        multiprocess::run(&scenario, &options, &dir).map_err(|e| Failure::new(e.exit_code(), e))?;
    let mut summary = Summary::of(&scenario, &run.outcome, Some(&run.report));
    summary.files_not_written = run.files_not_written;
    // The viewer hears the end as soon as it is known, before the files are written.
    let live = live.map(|server| finish_live(server, &summary, &run.outcome));
    summary.live = live.clone();
    output::write_run(&dir, &summary, &run.outcome, !args.no_plots).map_err(Failure::internal)?;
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

/// The run's options from the command line (and the configuration's faults), each
/// refused with the flag named.
fn run_options(args: &RunArgs, scenario: &Scenario) -> Result<RunOptions, Failure> {
    let mut options = RunOptions::defaults(args.mode);
    if let Some(cores) = &args.cores {
        options.placement = placement_of(cores)?;
    }
    if args.no_rt {
        options.rt_priority = None;
    }
    if let Some(dir) = &args.bin_dir {
        options.bin_dir = dir.clone();
    }
    options.external = args.external.clone();
    for (role, command) in &args.role_cmd {
        if options.external.contains(role) {
            return Err(Failure::config(format!(
                "`--role-cmd` {role}: {role} is also --external; give it one of the two"
            )));
        }
        if options
            .role_commands
            .insert(*role, command.clone())
            .is_some()
        {
            return Err(Failure::config(format!(
                "`--role-cmd` {role}: given twice; give each role one command"
            )));
        }
    }
    options.ready_timeout = args
        .handshake_timeout
        .unwrap_or(if options.external.is_empty() {
            multiprocess::HANDSHAKE_TIMEOUT
        } else {
            multiprocess::EXTERNAL_HANDSHAKE_TIMEOUT
        });
    // The configuration's faults (validated with it), then the command line's.
    options.faults = scenario
        .config
        .faults
        .inject
        .iter()
        .chain(&args.fault)
        .map(|spec| bus::fault::Fault::parse(spec))
        .collect::<Result<_, _>>()
        .map_err(Failure::config)?;
    options.plots = !args.no_plots;
    Ok(options)
}

/// `--cores P,E,C,S` as a placement, refused with the flag named.
fn placement_of(cores: &[usize]) -> Result<multiprocess::Placement, Failure> {
    if cores.len() != 4 {
        return Err(Failure::config(format!(
            "`--cores` = {cores:?}: give four cores, for plant,estimator,controller,supervisor"
        )));
    }
    for (process, core) in ["plant", "estimator", "controller", "supervisor"]
        .iter()
        .zip(cores)
    {
        bus::core_exists(*core).map_err(|e| {
            Failure::config(format!(
                "`--cores` = {}: the {process}'s {e}",
                cores
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            ))
        })?;
    }
    Ok(multiprocess::Placement {
        roles: [Some(cores[0]), Some(cores[1]), Some(cores[2])],
        supervisor: Some(cores[3]),
    })
}

/// Starts the live view (`--live`), listening before anything of the run starts: a
/// port in use refuses the run.
fn start_live(
    args: &RunArgs,
    scenario: &Scenario,
    options: &mut RunOptions,
) -> Result<Option<crate::live::LiveServer>, Failure> {
    Ok(match args.live {
        Some(address) => {
            let name = format!(
                "quadloop supervisor: {} at {} Hz, {}",
                scenario.config.name,
                scenario.rate_hz,
                args.mode.as_str()
            );
            let server =
                crate::live::LiveServer::start(address, options.placement.supervisor, &name)
                    .map_err(Failure::config)?;
            stderr_line!(
                "live view on ws://{} (Foxglove: Open connection -> Foxglove WebSocket), each channel at {} Hz",
                server.address(),
                crate::live::LIVE_RATE_HZ
            );
            options.live = Some(server.feed());
            Some(server)
        }
        None => None,
    })
}

/// Ends the live view with the run's end, logged when run.mcap logs it.
fn finish_live(
    server: crate::live::LiveServer,
    summary: &Summary,
    outcome: &crate::record::RunOutcome,
) -> crate::live::LiveReport {
    let last_row_t = outcome.rows.last().map_or(0.0, |r| r.t);
    let end = crate::viewer::RunEndNote {
        status: summary.status,
        reason: summary.reason.as_deref(),
        cycles: summary.cycles,
        cycles_planned: summary.cycles_planned,
    };
    server.finish(&end, summary.t_s.unwrap_or(last_row_t).max(last_row_t))
}

fn print_live(r: &crate::live::LiveReport) {
    let clients = match r.clients {
        1 => "1 client".to_owned(),
        n => format!("{n} clients"),
    };
    stdout_line!(
        "  live view on {}: {clients}, {} messages sent (each channel at {} Hz); dropped for the live view only (the record is whole): {} records the server was behind on, {} messages a client read too slowly{}",
        r.address,
        r.messages_sent,
        r.rate_hz,
        r.records_dropped,
        r.messages_dropped,
        if r.connections_refused > 0 {
            format!("; {} connections refused (not the Foxglove protocol)", r.connections_refused)
        } else {
            String::new()
        }
    );
    if let Some(e) = &r.error {
        stdout_line!("  live view: {e}");
    }
}

/// Why a realtime rate above the limit is refused, measured now: the bare periodic
/// ring (the transport alone, no mathematics) run for a second at that rate.
fn refuse_rate(rate_hz: f64) -> String {
    stderr_line!(
        "measuring the bare ring at {rate_hz} Hz for 1 s, to say why this rate is refused ..."
    );
    let measured = match bench::probe_periodic_ring(rate_hz, 1.0) {
        // The ring is the floor: a loop can only do worse than its transport alone.
        Ok(probe) if probe.missed_fraction > 0.01 => format!(
            "measured now on this machine, {probe}: the transport alone cannot keep this period here"
        ),
        Ok(probe) => format!(
            "measured now on this machine, {probe}: the transport alone keeps up, but the loop adds three \
             stages' computation and wake-ups to every round trip, and {MAX_REALTIME_RATE_HZ} Hz is the \
             highest rate it is measured and tested at (docs/stability.md; compare the two at rate with \
             `supervisor bench`)"
        ),
        Err(e) => format!("the bare ring could not be measured at this rate ({e})"),
    };
    format!(
        "`loop.rate_hz` = {rate_hz}: realtime mode runs at most {MAX_REALTIME_RATE_HZ} Hz; {measured}. \
         Lockstep (`--mode lockstep`) runs any rate"
    )
}

/// `cycles`: the run's recorded cycles; `first_judged`: the first cycle after the
/// warm-up, from which latencies and deadlines are counted.
fn print_loop(r: &multiprocess::LoopReport, cycles: u64, first_judged: u64) {
    let t = &r.timing;
    let e = &t.end_to_end;
    stdout_line!(
        "  loop latency (measurement published -> command at the plant): p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
        e.p50_us, e.p99_us, e.p999_us, e.max_us
    );
    // Why the count differs from the run's cycles, said once: the deadline lines
    // count the same cycles.
    let unjudged = cycles.saturating_sub(e.count);
    let others = unjudged.saturating_sub(first_judged + 1);
    stdout_line!(
        "    over {} of the {cycles} cycles: not the {first_judged} of the warm-up, nor the last (no later sample reports its command){}",
        e.count,
        if others > 0 {
            format!(", nor {others} with a frame dropped or never recorded")
        } else {
            String::new()
        }
    );
    let c = &t.compute;
    stdout_line!(
        "  compute p50 / p99: plant {:.2} / {:.2} us, estimator {:.2} / {:.2} us, controller {:.2} / {:.2} us",
        c.plant.p50_us, c.plant.p99_us, c.estimator.p50_us, c.estimator.p99_us, c.controller.p50_us, c.controller.p99_us
    );
    if let Some(j) = &t.tick_jitter {
        stdout_line!(
            "  plant tick jitter: p50 {:.1} us  p99 {:.1} us  max {:.1} us",
            j.p50_us,
            j.p99_us,
            j.max_us
        );
    }
    for (role, s) in r.processes.scheduling() {
        stdout_line!("  {role}: {} on cores {:?}", s.policy, s.cores_allowed);
        for f in &s.fallbacks {
            stdout_line!("  {role}: fell back: {f}");
        }
    }
    if let Some(g) = &r.growth_rate {
        print_growth_rate(g);
    }
    if let Some(plant) = &r.processes.plant {
        if let Some(link) = &plant.stage.vehicle_link {
            stdout_line!(
                "  plant: {}: {} messages sent, {} answers awaited and received, {} skipped, {} refused",
                link.link,
                link.messages_sent,
                link.answers_received,
                link.answers_skipped,
                link.messages_refused
            );
        }
        if let Some(error) = &plant.stage.error {
            stdout_line!("  plant: its loop failed: {error}");
        }
    }
    if r.measurements_saturated > 0 {
        stdout_line!(
            "  rotor saturation: {} measurements said a rotor was at its thrust limit",
            r.measurements_saturated
        );
    }
    if let Some(d) = &r.deadlines {
        print_deadlines(d);
    }
    let lost: u64 = r.observed.values().map(|i| i.missing + i.rejected).sum();
    stdout_line!(
        "  run {}: connected in {:.3} s, frames the supervisor missed or rejected: {lost}, iceoryx2 files left: {}",
        r.run_id, r.connect_time_s, r.resources_left
    );
}

/// The deadline counts, each said once with what it counts (docs/outputs.md has the
/// same words for summary.json's `loop.deadlines`).
fn print_deadlines(d: &multiprocess::watch::DeadlineReport) {
    let c = &d.counts;
    let [to_estimator, to_controller, to_plant] = c.stage_late;
    stdout_line!(
        "  deadlines ({:.0} us from sample to command at the plant): {} of {} judged cycles missed",
        d.deadline_us,
        c.misses(),
        c.cycles_checked
    );
    stdout_line!(
        "    the loop's {}: a stage over its budget {} (plant->estimator {to_estimator}, estimator->controller {to_controller}, controller->plant {to_plant}), a frame lost on the way {}",
        c.stage_late.iter().sum::<u64>() + c.lost,
        c.stage_late.iter().sum::<u64>(),
        c.lost
    );
    stdout_line!(
        "    the host's {}: in a host stall {} ({} stretches of stalled cycles), after a late tick of the plant's timer {}",
        c.host_stall + c.tick_late,
        c.host_stall,
        c.stall_episodes,
        c.tick_late
    );
    stdout_line!(
        "    host stalls seen, missed cycle or not: {} wake-ups over {} ms late; longest without a fresh command: {:.1} ms (failsafe at {} ms)",
        c.stalls_detected,
        d.config.stall_threshold_ms,
        c.longest_stale_us as f64 / 1e3,
        d.config.failsafe_stale_ms
    );
    if d.steal_monitored {
        stdout_line!(
            "    the hypervisor took {:.0} ms from the loop's cores (vCPU steal, seen growing in {} of the supervisor's ticks)",
            c.stolen_ns as f64 / 1e6,
            c.steal_events
        );
    }
}

fn print_summary(s: &Summary, dir: &Path) {
    stdout_line!(
        "{} {} at {} Hz: {} of {} cycles in {:.3} s ({:.0} cycles/s)",
        s.preset,
        s.status,
        s.rate_hz,
        s.cycles,
        s.cycles_planned,
        s.performance.wall_time_s,
        s.performance.cycles_per_second
    );
    stdout_line!("  verdict: {}", s.verdict.says);
    let mm = |v: [f64; 3]| {
        format!(
            "[{:.3}, {:.3}, {:.3}] mm",
            v[0] * 1e3,
            v[1] * 1e3,
            v[2] * 1e3
        )
    };
    stdout_line!(
        "  tracking rms {}  max {}",
        mm(s.tracking.rms_m),
        mm(s.tracking.max_m)
    );
    let e = &s.estimation.max_abs_after_s;
    let chain = |v: [f64; 4]| format!("[{:.2e}, {:.2e}, {:.2e}, {:.2e}]", v[0], v[1], v[2], v[3]);
    if s.estimation.cycles_after_settle == 0 {
        stdout_line!(
            "  estimation error not measured: the run ended before evaluation.settle_s = {} s",
            s.estimation.settle_s
        );
    } else {
        stdout_line!(
            "  estimation max |error| after {} s (pos m, vel m/s, acc m/s^2, jerk m/s^3):",
            s.estimation.settle_s
        );
        stdout_line!("    x {}  y {}  z {}", chain(e.x), chain(e.y), chain(e.z));
    }
    if let Some(a) = &s.observer.adaptive_eps_result {
        stdout_line!(
            "  adaptive eps: {:.4} at the end (from {:.4} to {:.4}, {} changes), measured noise {}",
            a.eps_final,
            a.eps_smallest,
            a.eps_largest,
            a.changes,
            a.noise_std_m
                .map_or("not yet measured".to_owned(), |n| format!("{n:.2e} m"))
        );
    }
    if let Some(r) = &s.replayed_timing {
        stdout_line!(
            "  on the timing of {} ({} samples over {:.3} s{})",
            r.source.as_deref().unwrap_or("a recorded run"),
            r.recorded_samples,
            r.recorded_span_s,
            if r.repeated { ", repeated" } else { "" }
        );
        if let Some(g) = &r.growth_rate {
            print_growth_rate(g);
        }
    }
    stdout_line!("  wrote {}", dir.display());
}

fn print_growth_rate(g: &crate::replay::GrowthRate) {
    stdout_line!(
        "  closed-loop growth rate under these {} intervals: {:.3} /s (observer on the nominal period instead: {:.3} /s; negative is stable)",
        g.intervals, g.configured_per_s, g.nominal_interval_per_s
    );
}

fn run(cli: Cli) -> Result<u8, Failure> {
    match cli.command {
        Command::Sim(args) => run_sim(&args),
        Command::Run(args) => run_processes(&args),
        Command::Bench(args) => bench::run(&args).map_err(Failure::bench),
        Command::RingNode(args) => bench::ring_node(&args).map_err(Failure::bench),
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
            stderr_line!("error: {}", f.message);
            f.code
        }
    };
    // The console's writer thread may still hold lines; a console nobody reads gets
    // 2 s, not the rest of time (the run's outcome is in its files and the code).
    crate::progress::flush(std::time::Duration::from_secs(2));
    ExitCode::from(code)
}
