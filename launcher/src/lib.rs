//! `supervisor run`: the loop as three OS processes over iceoryx2.
//!
//! The supervisor validates, removes what dead earlier runs left, creates every service
//! of the run, starts `plant`, `estimator` and `controller` (found next to its own
//! executable) with the flags each documents in `--help`, waits until every port is
//! connected, says go, and then only watches: it subscribes to the truth, estimate and
//! command frames and assembles the same record `supervisor sim` writes. It never sits
//! in the data path.
//!
//! [`run`] reads as the steps of a run; each step is a part with one job:
//! `spawn` starts the processes, `handshake` waits for their ports, `supervise`
//! watches the flight to its end, [`report`] writes what it leaves behind.

#[macro_use]
extern crate quadloop_console;

pub mod children;

pub mod handshake;
pub mod report;
mod silence;
pub mod spawn;
mod supervise;
mod timing_files;
pub mod watch;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use bus::fault::Fault;
use bus::{apply_scheduling, Bus, Mode, Role, RunId, ServiceSet};
use frames::RunCommand;

pub use crate::children::ChildExit;
use crate::children::Children;
use handshake::NotConnected;
use quadloop_console::files::WriteError;
pub use report::{DeathReport, InjectedFault, LoopReport, SilenceWatchReport};
use scenario::record::kick::{AppliedKickAt, KickResponse, KickWatch};
use scenario::record::{RecordContext, RunEnd, RunOutcome};
use scenario::replay::{GrowthRate, RecordedTiming};
use scenario::validate::Scenario;
use silence::RunSilence;
use supervise::{Supervision, WatchedTopics};
pub use timing_files::TimingFiles;
use watch::Watch;

/// The fastest rate the real-time loop is run at: the highest it is measured and tested
/// at (docs/stability.md). A faster rate is refused with the bare ring measured at it
/// there and then (`quadloop_bench::probe_periodic_ring`): the transport's floor on that machine.
pub const MAX_REALTIME_RATE_HZ: f64 = 10_000.0;

/// How long the processes the supervisor starts have to connect, by default.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// The same when a role is started by hand (`--external`): time to read the command
/// line and start it.
pub const EXTERNAL_HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(300);

/// How long a run waits, once it has told its processes to stop, for an external
/// role's node to leave (its failsafe done) before it removes the run's files.
const EXTERNAL_EXIT_GRACE: Duration = Duration::from_secs(5);

/// How to run the processes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub mode: Mode,
    /// Where each process runs.
    pub placement: Placement,
    /// SCHED_FIFO priority of the loop processes (the supervisor takes 10 less);
    /// `None`: default scheduling.
    pub rt_priority: Option<i32>,
    /// Where the role binaries are.
    pub bin_dir: PathBuf,
    /// Roles started by someone else (a bridge to hardware or another simulator): the
    /// supervisor does not launch them and waits for them to connect.
    pub external: Vec<Role>,
    /// Roles the supervisor starts as a user's command instead of its own executable
    /// (`run --role-cmd`), with the same flags appended.
    pub role_commands: std::collections::BTreeMap<Role, String>,
    /// How long the processes have to connect.
    pub ready_timeout: Duration,
    /// Faults to inject; the processes apply theirs, the supervisor kill and freeze.
    pub faults: Vec<Fault>,
    /// Draw the latency figures.
    pub plots: bool,
    /// The live view to hand the record to as it is recorded (`run --live`).
    pub live: Option<viewer::live::LiveFeed>,
}

impl RunOptions {
    /// Defaults for this machine: with two or more cores the loop on core 1 and the
    /// supervisor on core 0 (a hop between processes costs several times more across
    /// cores than on one: docs/performance.md), SCHED_FIFO 80 where permitted,
    /// binaries next to the running executable.
    pub fn defaults(mode: Mode) -> Self {
        let loop_core = if core_count() >= 2 { 1 } else { 0 };
        Self {
            mode,
            placement: Placement {
                roles: [Some(loop_core); 3],
                supervisor: Some(0),
            },
            rt_priority: Some(80),
            bin_dir: default_bin_dir(),
            external: Vec::new(),
            role_commands: Default::default(),
            ready_timeout: HANDSHAKE_TIMEOUT,
            faults: Vec::new(),
            plots: true,
            live: None,
        }
    }
}

/// Which core each process is pinned to (`None`: not pinned).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// The loop processes', by [`Role::index`].
    pub roles: [Option<usize>; 3],
    pub supervisor: Option<usize>,
}

impl Placement {
    pub fn core(&self, role: Role) -> Option<usize> {
        self.roles[role.index()]
    }

    /// The loop's cores, or `None` if one of the loop processes floats.
    pub fn loop_cores(&self) -> Option<Vec<usize>> {
        self.roles.iter().copied().collect()
    }
}

/// This machine's cores.
pub fn core_count() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The directory of the running executable (where `cargo build` puts all four).
pub fn default_bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Bus(#[from] bus::BusError),
    #[error("cannot start {role} ({path}): {source}; build the workspace first (`cargo build --release --workspace`) or pass --bin-dir")]
    Spawn {
        role: String,
        path: String,
        source: std::io::Error,
    },
    /// A process ended before every port was there.
    #[error("{0}")]
    NotReady(String),
    /// The handshake's time ran out.
    #[error("{0}")]
    NotConnected(String),
    /// A signal ended the supervisor during the handshake.
    #[error("signal {0} before every process connected: the run did not start")]
    Interrupted(i32),
    #[error(transparent)]
    Io(#[from] WriteError),
}

impl RunError {
    /// The supervisor's exit code for it ([`scenario::exit`]).
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::NotConnected(_) => scenario::exit::NOT_CONNECTED,
            RunError::Interrupted(_) => scenario::exit::INTERRUPTED,
            _ => scenario::exit::INTERNAL_ERROR,
        }
    }
}

/// A finished multi-process run: its outcome, as `sim`'s, the loop's report, and its
/// timing files, to be written after the summary.
pub struct MultiProcessRun {
    pub outcome: RunOutcome,
    pub report: LoopReport,
    pub timing_files: TimingFiles,
}

/// Runs `scenario` as three processes; every file of the run goes into `out_dir`.
pub fn run(
    scenario: &Scenario,
    options: &RunOptions,
    out_dir: &Path,
) -> Result<MultiProcessRun, RunError> {
    std::fs::create_dir_all(out_dir).map_err(WriteError::at(out_dir))?;
    let mut stale_removed = 0;
    for stale in bus::stale_runs() {
        stale_removed += bus::remove_run_resources(&stale)?;
    }
    let run = RunId::new(&spawn::new_run_id("r"))?;
    let result = spawn::claim(&run)
        .map_err(RunError::from)
        .and_then(|()| write_scenario(scenario, out_dir))
        .and_then(|scenario_path| {
            run_with_bus(
                scenario,
                options,
                out_dir,
                &run,
                &scenario_path,
                stale_removed,
            )
        });
    // Whatever happened, nothing of this run stays behind.
    let _ = bus::remove_run_resources(&run);
    result.map(|mut r| {
        r.report.resources_left = bus::run_resources(&run).len();
        r
    })
}

/// Writes the scenario exactly as validated, followed by its `[resolved]` section (the
/// values the supervisor derived, which the processes take as they are), for the
/// processes to read.
fn write_scenario(scenario: &Scenario, out_dir: &Path) -> Result<PathBuf, RunError> {
    let mut config = scenario.config.clone();
    config.run.duration_s = Some(scenario.duration_s);
    let text = format!(
        "{}\n{}",
        scenario::config::to_toml(&config),
        scenario.resolved().to_toml_section()
    );
    let path = out_dir.join("scenario.toml");
    std::fs::write(&path, text).map_err(WriteError::at(&path))?;
    Ok(path)
}

/// A run's services and the supervisor's own ports on them.
struct RunBus {
    services: ServiceSet,
    silence: RunSilence,
    topics: WatchedTopics,
    control: bus::RunControlOutput,
}

impl RunBus {
    fn open(bus: &Bus, scenario: &Scenario, options: &RunOptions) -> Result<Self, RunError> {
        let run = bus.run();
        // Event deadline: the longest silence allowed on a data service; it serves the
        // silence watch alone, so only real time sets one.
        let deadline = Duration::from_secs_f64(scenario.config.deadlines.failsafe_silence_ms / 1e3);
        let realtime = options.mode == Mode::Realtime;
        let services = bus.create_services(realtime.then_some(deadline), !realtime)?;
        let silence = RunSilence::start(run, options.mode, deadline, options.placement.supervisor);
        Ok(Self {
            services,
            silence,
            topics: WatchedTopics::open(bus, !realtime)?,
            control: bus.run_control_output()?,
        })
    }
}

fn run_with_bus(
    scenario: &Scenario,
    options: &RunOptions,
    out_dir: &Path,
    run: &RunId,
    scenario_path: &Path,
    stale_removed: usize,
) -> Result<MultiProcessRun, RunError> {
    let bus = Bus::join(run, "supervisor")?;
    let mut ports = RunBus::open(&bus, scenario, options)?;
    let spawned = Instant::now();
    let mut children = spawn_roles(options, run, scenario_path, out_dir)?;
    // Only now, so that the children do not inherit the supervisor's core and priority.
    let supervisor_scheduling = apply_scheduling(
        "supervisor",
        options.placement.supervisor,
        options.rt_priority.map(|p| (p - 10).max(1)),
    );
    announce_external(options, run, scenario_path, out_dir);
    let connect_time_s = connect(&ports, &mut children, options, run, spawned, out_dir)?;
    let mut flight = fly(scenario, options, run, &mut ports, &mut children)?;
    let silence_watch = ports.silence.finish();
    stop(&ports.control, &mut children, &flight.end);
    await_externals_gone(run, options);
    let timing = land(&mut flight, &mut ports.topics);
    let report = LoopReport {
        run_id: run.as_str().to_owned(),
        mode: options.mode,
        stale_resources_removed: stale_removed,
        connect_time_s,
        observed: ports.topics.report(),
        processes: report::ProcessReports::read(out_dir),
        exits: std::mem::take(&mut children.exits),
        supervisor_scheduling,
        resources_left: 0,
        timing: flight.supervision.watch.timing_report(),
        deadlines: flight
            .supervision
            .deadline_report(&scenario.config.deadlines),
        cycles_without_record: flight.supervision.watch.cycles_without_record,
        measurements_saturated: flight.supervision.watch.measurements_saturated,
        console_lines_dropped: quadloop_console::progress::lines_dropped(),
        faults: options.faults.iter().map(Fault::to_string).collect(),
        kills_and_freezes: std::mem::take(&mut flight.supervision.injected),
        deaths: std::mem::take(&mut flight.supervision.deaths),
        silence_watch,
        growth_rate: GrowthRate::of_run(scenario, &timing),
    };
    Ok(take_results(scenario, options, &mut flight, timing, report))
}

/// The run's outcome and its timing files, taken from its watch.
fn take_results(
    scenario: &Scenario,
    options: &RunOptions,
    flight: &mut Flight<'_>,
    timing: RecordedTiming,
    report: LoopReport,
) -> MultiProcessRun {
    let adaptive_eps = report
        .processes
        .estimator
        .as_ref()
        .and_then(|r| r.stage.adaptive_eps);
    let kick = kick_response(scenario, &report, flight.supervision.watch.kick.as_ref());
    let watch = &mut flight.supervision.watch;
    let outcome = RunOutcome {
        end: flight.end.clone(),
        rows: std::mem::take(&mut watch.rows),
        statistics: watch.statistics.clone(),
        wall_time_s: flight.wall_time_s,
        adaptive_eps,
        deadline_misses: watch.miss_times(),
        kick,
    };
    let title = format!(
        "{} - {} Hz, {}",
        scenario.config.name,
        scenario.rate_hz,
        options.mode.as_str()
    );
    MultiProcessRun {
        outcome,
        report,
        timing_files: TimingFiles::take(watch, timing, flight.started_at, title),
    }
}

/// How the estimate came back after the run's kick, from what the supervisor recorded
/// around it and the kick the estimator reports it applied; `None` without a kick.
fn kick_response(
    scenario: &Scenario,
    report: &LoopReport,
    watch: Option<&KickWatch>,
) -> Option<KickResponse> {
    let watch = watch?;
    let observer =
        estimator::HighGainObserver::new(&scenario.config.observer, scenario.period_s).ok()?;
    let applied = report
        .processes
        .estimator
        .as_ref()
        .and_then(|r| r.stage.kicks.first())
        .map(|k| AppliedKickAt {
            cycle: k.cycle,
            error: k.error,
            period_s: scenario.period_s,
        });
    Some(match applied {
        Some(applied) => watch.response(
            &applied,
            &observer,
            scenario.config.observer.interval,
            report.growth_rate.as_ref().map(|g| g.observer_per_s),
        ),
        None => KickResponse::not_applied(
            watch.metres(),
            "the estimator did not report applying the kick (it ended first, or it is not \
             the built-in estimator)",
        ),
    })
}

/// A run from the go to its end: the supervisor's watch of it and how it ended.
struct Flight<'a> {
    supervision: Supervision<'a>,
    end: RunEnd,
    /// From the go to the end, s.
    wall_time_s: f64,
    /// The go, on the wall clock (the latency log's epoch).
    started_at: std::time::SystemTime,
}

/// Watches the run from the go until it ends.
fn fly<'a>(
    scenario: &'a Scenario,
    options: &RunOptions,
    run: &'a RunId,
    ports: &mut RunBus,
    children: &mut Children,
) -> Result<Flight<'a>, RunError> {
    // The watch (its record and one slot per cycle, locked into memory: seconds for
    // millions of cycles) is set up before the go, so that the supervisor drains the
    // frames from the first one on.
    let plant_params = scenario.config.plant.true_params(&scenario.config.vehicle);
    let mut watch = Watch::new(
        RecordContext::new(scenario, &plant_params),
        scenario.config.evaluation.settle_s,
        scenario.cycles as usize,
        &scenario.config.deadlines,
        scenario.period_ns,
        options.mode == Mode::Realtime,
        bus::now_ns(),
    );
    if let Some(feed) = &options.live {
        watch.set_live(feed.clone());
    }
    if let Some((cycle, metres)) = options
        .faults
        .iter()
        .find_map(|f| f.kick(scenario.period_ns))
    {
        watch.kick = Some(KickWatch::new(
            cycle,
            metres,
            scenario.period_s,
            scenario.config.observer.eps,
        ));
    }
    ports.control.send(RunCommand::Run)?;
    // The run's wall time starts at the go, when the processes do.
    let started = Instant::now();
    ports.silence.go();
    let go_ns = bus::now_ns();
    watch.go(go_ns);
    let started_at = std::time::SystemTime::now();
    let mut supervision = Supervision::new(
        watch,
        run,
        &options.faults,
        options.placement.loop_cores(),
        scenario.period_ns,
        go_ns,
    );
    let end = supervision.until_end(&mut ports.topics, children, &ports.silence)?;
    Ok(Flight {
        supervision,
        end,
        wall_time_s: started.elapsed().as_secs_f64(),
        started_at,
    })
}

/// After the processes stopped: what the stages sent last (their last tap batches)
/// and the timing of every cycle left, however the run ended; returns the timing of
/// the measurements received.
fn land(flight: &mut Flight<'_>, topics: &mut WatchedTopics) -> RecordedTiming {
    let watch = &mut flight.supervision.watch;
    if let Err(e) = topics.drain_into(watch) {
        stderr_line!("warning: the frames after the run's end could not be read: {e}");
    }
    watch.account_remaining();
    watch.close_intervals();
    watch.recorded_timing()
}

/// Starts every role the supervisor launches; if one cannot start, stops those that
/// did.
fn spawn_roles(
    options: &RunOptions,
    run: &RunId,
    scenario_path: &Path,
    out_dir: &Path,
) -> Result<Children, RunError> {
    let mut children = Children::default();
    for role in Role::ALL
        .into_iter()
        .filter(|r| !options.external.contains(r))
    {
        match spawn::spawn_role(role, options, run, scenario_path, out_dir) {
            Ok(child) => children.push(role.as_str(), child),
            Err(e) => {
                children.finish(Duration::from_millis(500));
                return Err(e);
            }
        }
    }
    Ok(children)
}

/// Tells how to start each external role: the complete flags, as the supervisor would
/// pass them to its own process in that role (the scenario file carries everything
/// else, its `[resolved]` section included), and how long it has.
fn announce_external(options: &RunOptions, run: &RunId, scenario_path: &Path, out_dir: &Path) {
    for &role in &options.external {
        let flags = spawn::role_args(role, options, run, scenario_path, out_dir);
        let state = std::env::var_os(bus::STATE_DIR_ENV)
            .map(|dir| format!("{}={} ", bus::STATE_DIR_ENV, Path::new(&dir).display()))
            .unwrap_or_default();
        stderr_line!(
            "waiting {:.0} s for external {role}: start it, as this user, with\n  {state}<your {role}> {}",
            options.ready_timeout.as_secs_f64(),
            spawn::shell_words(&flags),
        );
    }
}

/// Waits, up to [`EXTERNAL_EXIT_GRACE`], until no external role's node is left on the
/// run's bus: an external told to fail safe finishes its failsafe before the run's
/// files, which it still uses, are removed.
fn await_externals_gone(run: &RunId, options: &RunOptions) {
    if options.external.is_empty() {
        return;
    }
    let until = Instant::now() + EXTERNAL_EXIT_GRACE;
    loop {
        let live = bus::live_node_names(run).unwrap_or_default();
        let waiting: Vec<&str> = options
            .external
            .iter()
            .map(|r| r.as_str())
            .filter(|r| live.iter().any(|n| n == r))
            .collect();
        if waiting.is_empty() {
            return;
        }
        if Instant::now() >= until {
            stderr_line!(
                "warning: external {} still connected {:.0} s after the run ended; removing the run's files",
                waiting.join(", "),
                EXTERNAL_EXIT_GRACE.as_secs_f64()
            );
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The handshake: go only once every port is there; a child that dies first, or the
/// time running out, ends the run before it starts.
fn connect(
    ports: &RunBus,
    children: &mut Children,
    options: &RunOptions,
    run: &RunId,
    spawned: Instant,
    out_dir: &Path,
) -> Result<f64, RunError> {
    let watched = ports.silence.watched_topics();
    let connected = handshake::await_connected(children, spawned, options.ready_timeout, || {
        handshake::run_readiness(&ports.services, options.mode, &options.external, watched)
    });
    connected.map_err(|not| {
        children.finish(Duration::from_millis(500));
        // What a process was refused at its open (a frame layout, a second process in
        // a role), which it recorded in the run's folder: the cause, where there is one.
        let refused = bus::refusals(run);
        let refused = if refused.is_empty() {
            String::new()
        } else {
            format!("; refused: {}", refused.join("; "))
        };
        match not {
            NotConnected::Exited(dead) => RunError::NotReady(format!(
                "{} exited before connecting (code {:?}, signal {:?}); see {}{refused}",
                dead.role,
                dead.code,
                dead.signal,
                out_dir.join(format!("{}.log", dead.role)).display()
            )),
            NotConnected::TimedOut(missing) => RunError::NotConnected(format!(
                "processes did not connect within {:.1} s (--handshake-timeout): {missing}{refused}",
                options.ready_timeout.as_secs_f64()
            )),
            NotConnected::Interrupted(signal) => RunError::Interrupted(signal),
        }
    })
}

/// Tells the processes how the run ended (stop, or failsafe) and waits for them.
fn stop(control: &bus::RunControlOutput, children: &mut Children, end: &RunEnd) {
    let command = match end {
        RunEnd::Failsafe { .. } => RunCommand::Failsafe,
        _ => RunCommand::Stop,
    };
    let _ = control.send(command);
    // A frozen child cannot stop: let it continue so that it can, or be killed.
    for pid in children.pids() {
        // SAFETY: signalling our own child by pid.
        unsafe { libc::kill(pid as i32, libc::SIGCONT) };
    }
    children.finish(Duration::from_secs(5));
}
