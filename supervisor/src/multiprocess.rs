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
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use bus::node::{apply_scheduling, Mode, Scheduling};
use bus::{Bus, Connections, Input, RunId, ServiceSet, Topic, MAX_SUBSCRIBER_BUFFER};
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, RunCommand, TruthFrame, COMMAND_INFEASIBLE,
};
use quadloop_core::clock::ns_to_s;
use quadloop_core::{ActuatorCommand, FlatState, RigidBodyState};
use serde::Serialize;

use crate::record::TrajectoryRow;
use crate::sim::{ObservedCycle, RecordContext, RunEnd};
use crate::summary::RunStatistics;
use crate::validate::Scenario;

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

/// How one child ended.
#[derive(Debug, Clone, Serialize)]
pub struct ChildExit {
    pub role: String,
    pub pid: u32,
    /// Exit code, when it exited.
    pub code: Option<i32>,
    /// Signal number, when a signal ended it.
    pub signal: Option<i32>,
    /// The supervisor had to kill it at the end.
    pub killed_by_supervisor: bool,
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
}

/// A finished multi-process run.
pub struct MultiProcessResult {
    pub end: RunEnd,
    pub rows: Vec<TrajectoryRow>,
    pub statistics: RunStatistics,
    pub wall_time_s: f64,
    pub report: LoopReport,
}

struct Children {
    running: Vec<(String, Child)>,
    exits: Vec<ChildExit>,
}

impl Children {
    /// Reaps every child that has ended (an unreaped child is never seen as dead).
    fn reap(&mut self) -> Vec<ChildExit> {
        let mut ended = Vec::new();
        let mut i = 0;
        while i < self.running.len() {
            let status = self.running[i].1.try_wait().ok().flatten();
            if let Some(status) = status {
                let (role, child) = self.running.remove(i);
                let exit = child_exit(&role, child.id(), status, false);
                ended.push(exit.clone());
                self.exits.push(exit);
            } else {
                i += 1;
            }
        }
        ended
    }

    /// Waits up to `grace` for all to exit, then kills and reaps the rest.
    fn finish(&mut self, grace: Duration) {
        let until = Instant::now() + grace;
        while !self.running.is_empty() && Instant::now() < until {
            self.reap();
            std::thread::sleep(Duration::from_millis(5));
        }
        for (role, mut child) in self.running.drain(..) {
            let _ = child.kill();
            if let Ok(status) = child.wait() {
                self.exits.push(child_exit(&role, child.id(), status, true));
            }
        }
    }
}

fn child_exit(role: &str, pid: u32, status: ExitStatus, killed: bool) -> ChildExit {
    use std::os::unix::process::ExitStatusExt;
    ChildExit {
        role: role.to_owned(),
        pid,
        code: status.code(),
        signal: status.signal(),
        killed_by_supervisor: killed,
    }
}

fn new_run_id() -> String {
    let millis = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() % 1_000_000_000);
    format!("r{}-{millis}", std::process::id())
}

/// A port count the handshake waits for: on `topic`, at least `expected` ports of
/// kind `port`, which `from` opens.
struct ExpectedPorts {
    topic: Topic,
    port: &'static str,
    count: fn(&Connections) -> usize,
    expected: usize,
    from: &'static str,
}

const EXPECTED_PORTS: [ExpectedPorts; 9] = [
    ExpectedPorts {
        topic: Topic::Measurement,
        port: "publisher",
        count: |c| c.publishers,
        expected: 1,
        from: "plant",
    },
    ExpectedPorts {
        topic: Topic::Truth,
        port: "publisher",
        count: |c| c.publishers,
        expected: 1,
        from: "plant",
    },
    ExpectedPorts {
        topic: Topic::Estimate,
        port: "publisher",
        count: |c| c.publishers,
        expected: 1,
        from: "estimator",
    },
    ExpectedPorts {
        topic: Topic::Command,
        port: "publisher",
        count: |c| c.publishers,
        expected: 1,
        from: "controller",
    },
    ExpectedPorts {
        topic: Topic::Measurement,
        port: "subscriber",
        count: |c| c.subscribers,
        expected: 1,
        from: "estimator",
    },
    // The supervisor's own subscriptions count here too.
    ExpectedPorts {
        topic: Topic::Estimate,
        port: "subscriber",
        count: |c| c.subscribers,
        expected: 2,
        from: "controller",
    },
    ExpectedPorts {
        topic: Topic::Command,
        port: "subscriber",
        count: |c| c.subscribers,
        expected: 3,
        from: "plant and estimator",
    },
    ExpectedPorts {
        topic: Topic::Control,
        port: "subscriber",
        count: |c| c.subscribers,
        expected: 3,
        from: "plant, estimator and controller",
    },
    ExpectedPorts {
        topic: Topic::Command,
        port: "listener",
        count: |c| c.listeners,
        expected: 3,
        from: "plant and estimator",
    },
];

/// Checks that every port of the run is connected; otherwise says who is missing.
fn readiness(services: &ServiceSet, external: &[String]) -> Result<(), String> {
    let missing: Vec<String> = EXPECTED_PORTS
        .iter()
        .filter_map(|e| {
            let have = (e.count)(&services.connections(e.topic));
            (have < e.expected).then(|| {
                format!(
                    "{} has {have} of {} {}s (from {})",
                    e.topic.short_name(),
                    e.expected,
                    e.port,
                    e.from
                )
            })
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

/// One cycle's frames as they arrive.
#[derive(Clone, Copy, Default)]
struct Slot {
    truth: Option<TruthFrame>,
    estimate: Option<EstimateFrame>,
    command: Option<CommandFrame>,
}

impl Slot {
    fn observed(&self) -> Option<(ObservedCycle, bool)> {
        let (t, e, c) = (self.truth?, self.estimate?, self.command?);
        let observed = ObservedCycle {
            t_ns: t.header.sample_time_ns,
            truth: RigidBodyState::from_array(&t.state),
            tau4: t.tau4,
            estimate: FlatState { axes: e.chains },
            command: ActuatorCommand {
                tau1: c.tau1,
                tau1_dot: c.tau1_dot,
                tau1_ddot: c.tau1_ddot,
                tau2: c.tau2,
                tau3: c.tau3,
            },
            attitude_hat: c.attitude_estimate,
            saturated: c.saturation != 0,
        };
        Some((observed, c.status == COMMAND_INFEASIBLE))
    }
}

fn drain<F: frames::Frame>(
    input: &mut Input<F>,
    slots: &mut [Slot],
    put: impl Fn(&mut Slot, F),
) -> Result<bool, bus::BusError> {
    let mut any = false;
    while let Some(f) = input.receive()? {
        if let Some(slot) = slots.get_mut(f.header().sequence as usize) {
            put(slot, f);
            any = true;
        }
    }
    Ok(any)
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
    // Event deadline: the longest silence expected on a data service.
    let deadline = Duration::from_nanos((20 * scenario.period_ns).max(100_000_000));
    let services = bus.create_services(deadline)?;
    let mut truth = bus.input::<TruthFrame>(Topic::Truth, MAX_SUBSCRIBER_BUFFER)?;
    let mut estimates = bus.input::<EstimateFrame>(Topic::Estimate, MAX_SUBSCRIBER_BUFFER)?;
    let mut commands = bus.input::<CommandFrame>(Topic::Command, MAX_SUBSCRIBER_BUFFER)?;
    let control = bus.output::<ControlFrame>(Topic::Control)?;

    let mut children = Children {
        running: Vec::new(),
        exits: Vec::new(),
    };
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
            Ok(child) => children.running.push((role.to_owned(), child)),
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
        match readiness(&services, &options.external) {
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
    control.publish(&mut ControlFrame::new(0, RunCommand::Run, 0))?;

    let cycles = scenario.cycles as usize;
    let mut slots = vec![Slot::default(); cycles];
    let mut rows = Vec::with_capacity(cycles);
    let mut statistics = RunStatistics::new(scenario.config.evaluation.settle_s);
    let plant_params = scenario.config.plant.true_params(&scenario.config.vehicle);
    let context = RecordContext::new(scenario, &plant_params);
    let started = Instant::now();
    let mut last_progress = Instant::now();
    let mut end = RunEnd::Completed;
    'watch: while rows.len() < cycles {
        truth.wait(Duration::from_millis(10))?;
        let mut progressed = drain(&mut truth, &mut slots, |s, f| s.truth = Some(f))?;
        progressed |= drain(&mut estimates, &mut slots, |s, f| s.estimate = Some(f))?;
        progressed |= drain(&mut commands, &mut slots, |s, f| s.command = Some(f))?;
        while let Some((observed, infeasible)) = slots.get(rows.len()).and_then(Slot::observed) {
            let k = rows.len();
            if infeasible {
                end = RunEnd::Diverged {
                    reason: "controller: the estimate left the feasible set (see the controller's report)".to_owned(),
                    t_s: ns_to_s(observed.t_ns),
                };
                break 'watch;
            }
            match observed.record(&context) {
                Ok(record) => {
                    statistics.add(&record);
                    rows.push(record.row);
                }
                Err(divergence) => {
                    end = RunEnd::Diverged {
                        reason: divergence.to_string(),
                        t_s: ns_to_s(slots[k].truth.map_or(0, |t| t.header.sample_time_ns)),
                    };
                    break 'watch;
                }
            }
        }
        if progressed {
            last_progress = Instant::now();
        }
        let ended = children.reap();
        if let Some(dead) = ended.iter().find(|e| e.code != Some(0)) {
            end = RunEnd::Failed {
                reason: format!(
                    "{} ended (code {:?}, signal {:?}) at cycle {}",
                    dead.role,
                    dead.code,
                    dead.signal,
                    rows.len()
                ),
            };
            break;
        }
        if last_progress.elapsed() > Duration::from_secs(5) {
            end = RunEnd::Failed {
                reason: format!("no frames for 5 s at cycle {}", rows.len()),
            };
            break;
        }
    }
    let wall_time_s = started.elapsed().as_secs_f64();
    let _ = control.publish(&mut ControlFrame::new(1, RunCommand::Stop, 0));
    children.finish(Duration::from_secs(5));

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
    let observed = [
        ("truth", bus::node::InputReport::from(&truth.counters)),
        (
            "estimate",
            bus::node::InputReport::from(&estimates.counters),
        ),
        ("command", bus::node::InputReport::from(&commands.counters)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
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
            exits: children.exits,
            supervisor_scheduling,
            resources_left: 0,
        },
    })
}
