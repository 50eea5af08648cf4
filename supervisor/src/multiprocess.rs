//! `supervisor run`: the loop as three OS processes over iceoryx2.
//!
//! The supervisor validates, removes what dead earlier runs left, creates every service
//! of the run, starts `plant`, `estimator` and `controller` (found next to its own
//! executable) with the flags each documents in `--help`, waits until every port is
//! connected, says go, and then only watches: it subscribes to the truth, estimate and
//! command frames and assembles the same record `supervisor sim` writes. It never sits
//! in the data path.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use bus::fault::Fault;
use bus::node::{apply_scheduling, Mode, Scheduling};
use bus::silence::SilenceWatch;
use bus::{Bus, RunId, ServiceSet, Topic};
use frames::{CommandFrame, EstimateFrame, MeasurementFrame, RunCommand, TruthFrame};
use quadloop_core::clock::ns_to_s;
use serde::Serialize;

pub use crate::children::ChildExit;
use crate::children::Children;
use crate::record::TrajectoryRow;
use crate::sim::{RecordContext, RunEnd};
use crate::summary::RunStatistics;
use crate::validate::Scenario;
use crate::watch::{DeadlineReport, Watch};

/// The three loop processes.
pub const ROLES: [&str; 3] = ["plant", "estimator", "controller"];

/// How to run the processes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub mode: Mode,
    /// Cores for plant, estimator, controller and the supervisor.
    pub cores: [Option<usize>; 4],
    /// SCHED_FIFO priority of the loop processes (the supervisor takes 10 less);
    /// `None`: default scheduling.
    pub rt_priority: Option<i32>,
    /// Where the role binaries are.
    pub bin_dir: PathBuf,
    /// Roles started by someone else (a bridge to hardware or another simulator): the
    /// supervisor does not launch them and waits for them to connect.
    pub external: Vec<String>,
    /// How long the processes have to connect.
    pub ready_timeout: Duration,
    /// Faults to inject (`bus::fault` specs); the processes apply theirs, the
    /// supervisor kill and freeze.
    pub faults: Vec<String>,
    /// Draw the latency figures.
    pub plots: bool,
}

impl RunOptions {
    /// Defaults for this machine: with two or more cores the loop on core 1 and the
    /// supervisor on core 0 (a hop between processes costs 25-35 us across cores and
    /// 4-5 us on one, measured here), SCHED_FIFO 80 where permitted, binaries next to
    /// the running executable.
    pub fn defaults(mode: Mode) -> Self {
        let n = core_count();
        let cores = if n >= 2 {
            [Some(1), Some(1), Some(1), Some(0)]
        } else {
            [Some(0); 4]
        };
        Self {
            mode,
            cores,
            rt_priority: Some(80),
            bin_dir: default_bin_dir(),
            external: Vec::new(),
            ready_timeout: Duration::from_secs(10),
            faults: Vec::new(),
            plots: true,
        }
    }
}

fn core_count() -> usize {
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
    #[error("{0}")]
    NotReady(String),
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// What the run's loop looked like, for summary.json's "loop" section.
#[derive(Debug, Clone, Serialize)]
pub struct LoopReport {
    pub run_id: String,
    pub mode: Mode,
    /// Stale iceoryx2 resources of dead earlier runs removed before this one.
    pub stale_resources_removed: usize,
    /// Time from spawning to every port connected, s.
    pub connect_time_s: f64,
    /// Frames the supervisor observed, per topic (its own passive subscriptions).
    pub observed: BTreeMap<String, bus::node::InputReport>,
    pub processes: BTreeMap<String, serde_json::Value>,
    pub exits: Vec<ChildExit>,
    pub supervisor_scheduling: Scheduling,
    /// iceoryx2 files of this run left after cleanup (0 on a clean run).
    pub resources_left: usize,
    /// The loop's latencies, compute times, tick jitter and cycles, from the frames'
    /// stamps (both modes).
    pub timing: crate::watch::TimingReport,
    /// Deadline accounting (realtime runs).
    pub deadlines: Option<DeadlineReport>,
    /// Cycles with a dropped frame, which have no row in trajectory.csv.
    pub cycles_without_record: u64,
    /// Every fault asked for.
    pub faults: Vec<String>,
    /// The faults the supervisor applied itself (kill, freeze), with when.
    pub faults_injected_by_supervisor: Vec<InjectedFault>,
    /// Children that died during the run, and how fast the supervisor acted.
    pub deaths: Vec<DeathReport>,
    /// iceoryx2's own silence detection (realtime runs; `None` in lockstep, or when it
    /// could not start, which the log says).
    pub silence_watch: Option<SilenceWatchReport>,
}

/// What iceoryx2's deadlines reported.
#[derive(Debug, Clone, Serialize)]
pub struct SilenceWatchReport {
    /// "iceoryx2 WaitSet::attach_deadline on the event services".
    pub mechanism: &'static str,
    pub deadline_ms: f64,
    /// Deadline misses iceoryx2 reported, per topic (a stage silent for the deadline,
    /// and again for every further deadline it stays silent).
    pub missed_deadlines: BTreeMap<&'static str, u64>,
    /// Why the watch stopped early, if it did.
    pub failure: Option<String>,
}

/// A fault the supervisor applied.
#[derive(Debug, Clone, Serialize)]
pub struct InjectedFault {
    pub spec: String,
    pub at_s: f64,
    #[serde(skip)]
    pub at_ns: u64,
}

/// A child that died during the run.
#[derive(Debug, Clone, Serialize)]
pub struct DeathReport {
    pub exit: ChildExit,
    /// The last cycle the supervisor saw a frame of it.
    pub last_cycle_seen: Option<u64>,
    /// From its death (the injected kill, else its last frame) to the supervisor's
    /// failsafe.
    pub detected_after_ms: f64,
    pub detected_after_cycles: f64,
    /// The nodes iceoryx2's own liveness check found dead (and cleaned up).
    pub iceoryx_dead_nodes: Vec<String>,
}

/// Writes the supervisor's latency histograms as .hgrm files (values in us), the
/// end-to-end latency's interval log (.hlog), and the latency figures.
fn write_histograms(
    out_dir: &Path,
    watch: &Watch<'_>,
    run_started: std::time::SystemTime,
) -> Result<(), RunError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| RunError::Io { path, source }
    };
    if !watch.intervals.is_empty() {
        let path = out_dir.join("latency_end_to_end.hlog");
        let intervals: Vec<bus::node::LogInterval<'_>> = watch
            .intervals
            .iter()
            .map(|(start, h)| bus::node::LogInterval {
                start_s: *start,
                duration_s: watch.interval_s,
                histogram: h.inner(),
            })
            .collect();
        bus::node::write_hlog(&path, run_started, "end-to-end", &intervals).map_err(io(&path))?;
    }
    let h = &watch.histograms;
    let files = [
        ("latency_plant_to_estimator.hgrm", &h.stages[0]),
        ("latency_estimator_to_controller.hgrm", &h.stages[1]),
        ("latency_controller_to_plant.hgrm", &h.stages[2]),
        ("latency_end_to_end.hgrm", &h.end_to_end),
        ("plant_compute.hgrm", &h.compute[0]),
        ("estimator_compute.hgrm", &h.compute[1]),
        ("controller_compute.hgrm", &h.compute[2]),
        ("plant_tick_jitter.hgrm", &h.tick_jitter),
    ];
    for (name, hist) in files {
        if hist.inner().is_empty() {
            continue;
        }
        let path = out_dir.join(name);
        std::fs::write(&path, bus::node::hgrm_text(hist.inner(), 1000.0)).map_err(|source| {
            RunError::Io {
                path: path.display().to_string(),
                source,
            }
        })?;
    }
    Ok(())
}

/// The four topics the supervisor watches, each through its tap (lockstep: batches,
/// one sample per 128 frames to read from the other core) or by subscribing to it
/// (real time).
struct WatchedTopics {
    measurements: bus::Observer<MeasurementFrame>,
    truth: bus::Observer<TruthFrame>,
    estimates: bus::Observer<EstimateFrame>,
    commands: bus::Observer<CommandFrame>,
}

impl WatchedTopics {
    fn open(bus: &Bus, tapped: bool) -> Result<Self, bus::BusError> {
        Ok(Self {
            measurements: bus.observer(Topic::Measurement, tapped)?,
            truth: bus.observer(Topic::Truth, tapped)?,
            estimates: bus.observer(Topic::Estimate, tapped)?,
            commands: bus.observer(Topic::Command, tapped)?,
        })
    }

    /// Hands `watch` every frame received since the last call.
    fn drain_into(&mut self, watch: &mut Watch<'_>) -> Result<(), bus::BusError> {
        self.measurements.drain(|f| watch.put_measurement(f))?;
        self.truth.drain(|f| watch.put_truth(f))?;
        self.estimates.drain(|f| watch.put_estimate(f))?;
        self.commands.drain(|f| watch.put_command(f))
    }

    /// The frame counts per topic, as the report's `observed` shows them.
    fn report(&self) -> BTreeMap<String, bus::node::InputReport> {
        [
            ("measurement", self.measurements.counters()),
            ("truth", self.truth.counters()),
            ("estimate", self.estimates.counters()),
            ("command", self.commands.counters()),
        ]
        .into_iter()
        .map(|(k, c)| (k.to_owned(), bus::node::InputReport::from(c)))
        .collect()
    }
}

/// A finished multi-process run.
pub struct MultiProcessResult {
    pub end: RunEnd,
    pub rows: Vec<TrajectoryRow>,
    pub statistics: RunStatistics,
    pub wall_time_s: f64,
    pub report: LoopReport,
}

fn new_run_id() -> String {
    let millis = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() % 1_000_000_000);
    format!("r{}-{millis}", std::process::id())
}

/// A kind of port a handshake counts (this run's, and the bench's ring's).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Port {
    Publisher,
    /// A publisher on the topic's tap service (lockstep).
    TapPublisher,
    Notifier,
    Subscriber,
    Listener,
}

impl Port {
    fn name(self) -> &'static str {
        match self {
            Port::Publisher => "publisher",
            Port::TapPublisher => "tap publisher",
            Port::Notifier => "notifier",
            Port::Subscriber => "subscriber",
            Port::Listener => "listener",
        }
    }

    /// How many ports of this kind `topic` has.
    fn count(self, services: &ServiceSet, topic: Topic) -> usize {
        let c = services.connections(topic);
        match self {
            Port::Publisher => c.publishers,
            Port::TapPublisher => services.tap_connections(topic).publishers,
            Port::Notifier => c.notifiers,
            Port::Subscriber => c.subscribers,
            Port::Listener => c.listeners,
        }
    }
}

/// A port count the handshake waits for: on `topic`, at least `expected` ports of
/// kind `port`, which `from` opens; in `only` that mode, if set.
pub(crate) struct ExpectedPorts {
    topic: Topic,
    port: Port,
    only: Option<Mode>,
    expected: usize,
    from: &'static str,
}

/// The service whose silence iceoryx2's deadline watches: the commands, the end of the
/// chain, which stop whichever stage goes silent. One listener, so one more datagram
/// per cycle (a listener per stage cost the realtime loop about 10 us of latency at
/// p50 here); which stage went silent the frames' own times tell.
const SILENCE_TOPIC: Topic = Topic::Command;

pub(crate) const fn ports(
    topic: Topic,
    port: Port,
    expected: usize,
    from: &'static str,
) -> ExpectedPorts {
    ExpectedPorts {
        topic,
        port,
        only: None,
        expected,
        from,
    }
}

impl ExpectedPorts {
    /// What is missing, if `topic` has fewer than `expected` such ports besides `own`
    /// ones of the caller's.
    pub(crate) fn missing(&self, services: &ServiceSet, own: usize) -> Option<String> {
        let have = self.port.count(services, self.topic);
        (have < self.expected + own).then(|| {
            format!(
                "{} has {} of {} {}s (from {})",
                self.topic.short_name(),
                have.saturating_sub(own),
                self.expected,
                self.port.name(),
                self.from
            )
        })
    }
}

const fn tap_publisher(topic: Topic, from: &'static str) -> ExpectedPorts {
    ExpectedPorts {
        only: Some(Mode::Lockstep),
        ..ports(topic, Port::TapPublisher, 1, from)
    }
}

/// The other processes' ports (the supervisor's own are added by [`readiness`]).
const EXPECTED_PORTS: [ExpectedPorts; 15] = [
    ports(Topic::Measurement, Port::Publisher, 1, "plant"),
    ports(Topic::Estimate, Port::Publisher, 1, "estimator"),
    ports(Topic::Command, Port::Publisher, 1, "controller"),
    // In lockstep the truth goes through its tap alone.
    ExpectedPorts {
        only: Some(Mode::Realtime),
        ..ports(Topic::Truth, Port::Publisher, 1, "plant")
    },
    tap_publisher(Topic::Measurement, "plant"),
    tap_publisher(Topic::Truth, "plant"),
    tap_publisher(Topic::Estimate, "estimator"),
    tap_publisher(Topic::Command, "controller"),
    ports(Topic::Measurement, Port::Subscriber, 1, "estimator"),
    ports(Topic::Estimate, Port::Subscriber, 1, "controller"),
    ports(Topic::Command, Port::Subscriber, 1, "plant"),
    ports(
        Topic::Control,
        Port::Subscriber,
        3,
        "plant, estimator and controller",
    ),
    // Each loop process sleeps on its input's listener, which the run control wakes
    // too.
    ports(Topic::Measurement, Port::Listener, 1, "estimator"),
    ports(Topic::Estimate, Port::Listener, 1, "controller"),
    ports(Topic::Command, Port::Listener, 1, "plant"),
];

/// Checks that every port of the run is connected; otherwise says who is missing.
/// The supervisor's own ports are counted apart: in real time a subscriber on each
/// data topic and the silence watch's listener (`watched`); in lockstep it is on the
/// taps, which the other processes only publish to.
fn readiness(
    services: &ServiceSet,
    mode: Mode,
    external: &[String],
    watched: &[Topic],
) -> Result<(), String> {
    let missing: Vec<String> = EXPECTED_PORTS
        .iter()
        .filter(|e| e.only.is_none_or(|m| m == mode))
        .filter_map(|e| {
            let own = match e.port {
                Port::Subscriber => {
                    usize::from(mode == Mode::Realtime && e.topic != Topic::Control)
                }
                Port::Listener => usize::from(watched.contains(&e.topic)),
                Port::Publisher | Port::TapPublisher | Port::Notifier => 0,
            };
            e.missing(services, own)
        })
        .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        let ext = if external.is_empty() {
            String::new()
        } else {
            format!(" (started externally: {})", external.join(", "))
        };
        Err(format!("{}{ext}", missing.join("; ")))
    }
}

fn spawn_role(
    role: &str,
    options: &RunOptions,
    run: &RunId,
    scenario_path: &Path,
    out_dir: &Path,
    initial_thrust_n: f64,
) -> Result<Child, RunError> {
    let path = options.bin_dir.join(role);
    let index = ROLES.iter().position(|r| *r == role).unwrap_or(0);
    let mut cmd = Command::new(&path);
    cmd.arg("--run-id")
        .arg(run.as_str())
        .arg("--scenario")
        .arg(scenario_path)
        .arg("--mode")
        .arg(options.mode.as_str())
        .arg("--report")
        .arg(out_dir.join(format!("{role}.json")));
    if let Some(core) = options.cores[index] {
        cmd.arg("--core").arg(core.to_string());
    }
    if let Some(p) = options.rt_priority {
        cmd.arg("--rt-priority").arg(p.to_string());
    }
    if role == "controller" {
        cmd.arg("--initial-thrust-n")
            .arg(initial_thrust_n.to_string());
    }
    for fault in &options.faults {
        cmd.arg("--fault").arg(fault);
    }
    // Its own process group: a Ctrl-C at the terminal reaches the supervisor only,
    // which then stops the children in order.
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let log_path = out_dir.join(format!("{role}.log"));
    let log = std::fs::File::create(&log_path).map_err(|source| RunError::Io {
        path: log_path.display().to_string(),
        source,
    })?;
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
    cmd.spawn().map_err(|source| RunError::Spawn {
        role: role.to_owned(),
        path: path.display().to_string(),
        source,
    })
}

/// Runs `scenario` as three processes; every file of the run goes into `out_dir`.
pub fn run(
    scenario: &Scenario,
    options: &RunOptions,
    out_dir: &Path,
) -> Result<MultiProcessResult, RunError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| RunError::Io { path, source }
    };
    std::fs::create_dir_all(out_dir).map_err(io(out_dir))?;

    let mut stale_removed = 0;
    for stale in bus::stale_runs() {
        stale_removed += bus::remove_run_resources(&stale)?;
    }
    let run = RunId::new(&new_run_id())?;
    std::fs::create_dir_all(run.root_dir()).map_err(io(&run.root_dir()))?;
    let owner = run.root_dir().join(bus::OWNER_FILE);
    std::fs::write(&owner, std::process::id().to_string()).map_err(io(&owner))?;

    // The scenario exactly as validated, for the processes to read.
    let mut config = scenario.config.clone();
    config.run.duration_s = Some(scenario.duration_s);
    let scenario_path = out_dir.join("scenario.toml");
    std::fs::write(&scenario_path, crate::config::to_toml(&config)).map_err(io(&scenario_path))?;

    let result = run_with_bus(
        scenario,
        options,
        out_dir,
        &run,
        &scenario_path,
        stale_removed,
    );
    // Whatever happened, nothing of this run stays behind.
    let _ = bus::remove_run_resources(&run);
    result.map(|mut r| {
        r.report.resources_left = bus::run_resources(&run).len();
        r
    })
}

fn run_with_bus(
    scenario: &Scenario,
    options: &RunOptions,
    out_dir: &Path,
    run: &RunId,
    scenario_path: &Path,
    stale_removed: usize,
) -> Result<MultiProcessResult, RunError> {
    let bus = Bus::join(run, "supervisor")?;
    // Event deadline: the longest silence allowed on a data service.
    let deadline = Duration::from_secs_f64(scenario.config.deadlines.failsafe_silence_ms / 1e3);
    // The deadline serves the silence watch alone, so only real time sets one.
    let realtime = options.mode == Mode::Realtime;
    let services = bus.create_services(realtime.then_some(deadline), !realtime)?;
    // iceoryx2 tells of a silent stage (WaitSet deadlines, in a thread of its own), in
    // real time. Not in lockstep: its listeners make every notify send one more
    // datagram, which cost lockstep a quarter of its throughput (measured: 37k against
    // 49k cycles/s); there the frames' times, polled every 1 ms, judge silence alone.
    let silence = if options.mode == Mode::Realtime {
        match SilenceWatch::start(run, &[SILENCE_TOPIC], deadline, options.cores[3]) {
            Ok(w) => Some(w),
            Err(e) => {
                eprintln!("warning: no iceoryx2 silence watch ({e}); silence is judged from the frames' times alone");
                None
            }
        }
    } else {
        None
    };
    let mut watched = WatchedTopics::open(&bus, !realtime)?;
    let control = bus.run_control_output()?;

    let mut children = Children::default();
    let spawned = Instant::now();
    for role in ROLES {
        if options.external.iter().any(|e| e == role) {
            continue;
        }
        match spawn_role(
            role,
            options,
            run,
            scenario_path,
            out_dir,
            scenario.initial_thrust_n,
        ) {
            Ok(child) => children.push(role, child),
            Err(e) => {
                children.finish(Duration::from_millis(500));
                return Err(e);
            }
        }
    }
    // Only now, so that the children do not inherit the supervisor's core and priority.
    let supervisor_scheduling = apply_scheduling(
        "supervisor",
        options.cores[3],
        options.rt_priority.map(|p| (p - 10).max(1)),
    );
    for role in &options.external {
        eprintln!(
            "waiting for external {role}: start it with --run-id {} --scenario {} --mode {}{}",
            run.as_str(),
            scenario_path.display(),
            options.mode.as_str(),
            if role == "controller" {
                format!(" --initial-thrust-n {}", scenario.initial_thrust_n)
            } else {
                String::new()
            }
        );
    }

    // Handshake: iceoryx2 connects lazily, so go only once every port is there.
    loop {
        let watched: &[Topic] = if silence.is_some() {
            &[SILENCE_TOPIC]
        } else {
            &[]
        };
        match readiness(&services, options.mode, &options.external, watched) {
            Ok(()) => break,
            Err(missing) => {
                let ended = children.reap();
                if let Some(dead) = ended.first() {
                    children.finish(Duration::from_millis(500));
                    return Err(RunError::NotReady(format!(
                        "{} exited before connecting (code {:?}, signal {:?}); see {}",
                        dead.role,
                        dead.code,
                        dead.signal,
                        out_dir.join(format!("{}.log", dead.role)).display()
                    )));
                }
                if spawned.elapsed() > options.ready_timeout {
                    children.finish(Duration::from_millis(500));
                    return Err(RunError::NotReady(format!(
                        "processes did not connect within {:?}: {missing}",
                        options.ready_timeout
                    )));
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }
    let connect_time_s = spawned.elapsed().as_secs_f64();
    control.send(RunCommand::Run)?;
    // The run's wall time starts at the go, when the processes do: setting up the
    // watch below (its rows, locked into memory) takes tens of milliseconds of it.
    let started = Instant::now();
    // Deadlines missed while the processes were starting are not the run's.
    let missed_before_go = silence
        .as_ref()
        .map(SilenceWatch::missed_deadlines)
        .unwrap_or_default();

    let cycles = scenario.cycles as usize;
    let plant_params = scenario.config.plant.true_params(&scenario.config.vehicle);
    let deadlines = scenario.config.deadlines;
    let go_ns = bus::now_ns();
    let run_started = std::time::SystemTime::now();
    let mut watch = Watch::new(
        RecordContext::new(scenario, &plant_params),
        scenario.config.evaluation.settle_s,
        cycles,
        &deadlines,
        scenario.period_ns,
        options.mode == Mode::Realtime,
        go_ns,
    );
    let mut pending_faults: Vec<Fault> = options
        .faults
        .iter()
        .filter_map(|f| Fault::parse(f).ok())
        .filter(|f| !f.applied_by_process())
        .collect();
    let mut injected: Vec<InjectedFault> = Vec::new();
    let mut deaths: Vec<DeathReport> = Vec::new();
    let tick_ns = 1_000_000u64.min(scenario.period_ns.max(100_000));
    let mut next_tick = go_ns + tick_ns;
    let mut end = RunEnd::Completed;
    // The loop's cores (every core if one of them floats): what the hypervisor takes
    // from them is a host stall the supervisor's own wake-ups cannot see.
    let loop_cores: Option<Vec<usize>> = options.cores[..3].iter().copied().collect();
    let mut steal = crate::steal::StealClock::new(loop_cores);
    if steal.is_none() {
        eprintln!("warning: no vCPU steal time in /proc/stat: misses while the host takes only the loop's core away are not told apart");
    }
    let mut progress = crate::progress::Progress::new(cycles as u64);
    let mut last_progress_ns = go_ns;
    loop {
        // The supervisor's own clock: a late wake-up is a host stall.
        bus::node::sleep_until_ns(next_tick);
        let woke = bus::now_ns();
        watch.monitor.observe_wakeup(next_tick, woke);
        if let Some(steal) = steal.as_mut() {
            watch.monitor.observe_steal(woke, steal.sample());
        }
        next_tick = (next_tick + tick_ns).max(woke + tick_ns / 2);

        watched.drain_into(&mut watch)?;
        let now = bus::now_ns();
        if let Some(e) = watch.record_ready(now) {
            end = e;
            break;
        }
        watch.account_cycles();
        if watch.done() {
            break;
        }
        if now.saturating_sub(last_progress_ns) > 200_000_000 {
            last_progress_ns = now;
            let p99 = watch.histograms.end_to_end.inner().value_at_quantile(0.99) as f64 / 1e3;
            progress.update(
                watch.rows.len() as u64,
                watch.monitor.counts().misses(),
                p99,
            );
        }
        let t_s = ns_to_s(now.saturating_sub(go_ns));

        // Faults the supervisor applies itself.
        let mut i = 0;
        while i < pending_faults.len() {
            let (role, at_s, signal) = match &pending_faults[i] {
                Fault::Kill { role, at_s } => (role.clone(), *at_s, libc::SIGKILL),
                Fault::Freeze { role, at_s } => (role.clone(), *at_s, libc::SIGSTOP),
                _ => (String::new(), f64::INFINITY, 0),
            };
            if t_s >= at_s {
                if let Some(pid) = children.pid_of(&role) {
                    // SAFETY: signalling our own child by pid.
                    unsafe { libc::kill(pid as i32, signal) };
                }
                injected.push(InjectedFault {
                    spec: format!("{:?}", pending_faults[i]),
                    at_s: t_s,
                    at_ns: now,
                });
                pending_faults.remove(i);
            } else {
                i += 1;
            }
        }

        // A dead child: waitpid says so; iceoryx2's dead-node scan cleans up after it.
        let ended = children.reap();
        if let Some(dead) = ended.iter().find(|e| e.code != Some(0)) {
            let index = ROLES.iter().position(|r| *r == dead.role).unwrap_or(0);
            let dead_nodes = bus::cleanup_dead_nodes(run).unwrap_or_default();
            let since = injected
                .iter()
                .rev()
                .find(|f| f.spec.contains(&format!("\"{}\"", dead.role)))
                .map_or(watch.last_seen[index], |f| f.at_ns);
            deaths.push(DeathReport {
                exit: dead.clone(),
                last_cycle_seen: watch.last_cycle[index],
                detected_after_ms: now.saturating_sub(since) as f64 / 1e6,
                detected_after_cycles: now.saturating_sub(since) as f64 / scenario.period_ns as f64,
                iceoryx_dead_nodes: dead_nodes
                    .iter()
                    .map(|d| format!("{} (pid {})", d.name, d.pid))
                    .collect(),
            });
            end = RunEnd::Failsafe {
                reason: format!(
                    "{} died ({}) at about cycle {}",
                    dead.role,
                    match (dead.code, dead.signal) {
                        (_, Some(sig)) => format!("signal {sig}"),
                        (Some(code), None) => format!("exit code {code}"),
                        (None, None) => "unknown status".to_owned(),
                    },
                    watch.last_cycle[index].map_or(0, |c| c + 1)
                ),
                t_s,
            };
            break;
        }
        // A watch whose thread has ended reports nothing: then the frames' times
        // alone judge silence, as in lockstep.
        let silence_reported = silence
            .as_ref()
            .filter(|w| w.is_watching())
            .map(|w| [w.silent_since_report(SILENCE_TOPIC).is_some(); 3]);
        if let Some(reason) = watch.failsafe_due(now, silence_reported) {
            end = RunEnd::Failsafe {
                reason: reason.to_string(),
                t_s,
            };
            break;
        }
        if let Some(signal) = crate::signals::received() {
            end = RunEnd::Interrupted { signal };
            break;
        }
        if now.saturating_sub(watch.last_seen.into_iter().max().unwrap_or(go_ns)) > 5_000_000_000 {
            end = RunEnd::Failed {
                reason: format!("no frames for 5 s at cycle {}", watch.rows.len()),
            };
            break;
        }
    }
    progress.finish();
    let wall_time_s = started.elapsed().as_secs_f64();
    // What iceoryx2 reported during the run (stopping the processes silences all).
    let silence_report = silence.as_ref().map(|w| SilenceWatchReport {
        mechanism: "iceoryx2 WaitSet::attach_deadline on the event services",
        deadline_ms: deadline.as_secs_f64() * 1e3,
        missed_deadlines: w
            .missed_deadlines()
            .into_iter()
            .map(|(t, n)| {
                let before = missed_before_go
                    .iter()
                    .find(|(b, _)| *b == t)
                    .map_or(0, |(_, n)| *n);
                (t.short_name(), n - before)
            })
            .collect(),
        failure: w.failure(),
    });
    drop(silence);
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
    // What the stages sent before they stopped (their last tap batches), then the
    // timing of every cycle left, however the run ended.
    if let Err(e) = watched.drain_into(&mut watch) {
        eprintln!("warning: the frames after the run's end could not be read: {e}");
    }
    watch.account_remaining();
    watch.close_intervals();
    write_histograms(out_dir, &watch, run_started)?;
    if options.plots {
        let h = &watch.histograms;
        let named = [
            ("plant -> estimator", &h.stages[0]),
            ("estimator -> controller", &h.stages[1]),
            ("controller -> plant", &h.stages[2]),
            ("end to end", &h.end_to_end),
        ];
        let histograms: Vec<crate::plots::NamedHistogram<'_>> = named
            .iter()
            .map(|(label, hist)| crate::plots::NamedHistogram {
                label,
                histogram: hist.inner(),
            })
            .collect();
        let misses = watch.miss_times();
        let series = crate::plots::LatencySeries {
            end_to_end: &watch.end_to_end_series,
            misses: &misses,
            // Lockstep runs against no clock: no deadline line.
            deadline_us: if watch.timed() {
                watch.monitor.deadline_ns() as f64 / 1e3
            } else {
                f64::NAN
            },
        };
        let title = format!(
            "{} - {} Hz, {}",
            scenario.config.name,
            scenario.rate_hz,
            options.mode.as_str()
        );
        // The numbers are already written: a figure that fails is a warning, not a lost run.
        if let Err(e) = crate::plots::write_latency_figures(out_dir, &histograms, &series, &title) {
            eprintln!("warning: latency figures: {e}");
        }
    }

    let mut processes = BTreeMap::new();
    for role in ROLES {
        let path = out_dir.join(format!("{role}.json"));
        if let Some(value) = std::fs::read_to_string(&path)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        {
            processes.insert(role.to_owned(), value);
        }
    }
    let observed = watched.report();
    let deadline_report = watch.deadline_report(&deadlines, steal.is_some());
    let timing = watch.timing_report();
    let cycles_without_record = watch.cycles_without_record;
    let Watch {
        rows, statistics, ..
    } = watch;
    Ok(MultiProcessResult {
        end,
        rows,
        statistics,
        wall_time_s,
        report: LoopReport {
            run_id: run.as_str().to_owned(),
            mode: options.mode,
            stale_resources_removed: stale_removed,
            connect_time_s,
            observed,
            processes,
            exits: std::mem::take(&mut children.exits),
            supervisor_scheduling,
            resources_left: 0,
            timing,
            deadlines: deadline_report,
            cycles_without_record,
            faults: options.faults.clone(),
            faults_injected_by_supervisor: injected,
            deaths,
            silence_watch: silence_report,
        },
    })
}
