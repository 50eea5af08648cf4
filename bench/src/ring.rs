//! The bare ring's parent: starts the three nodes ([`super::ring_node`]) on the
//! loop's cores, waits until they are connected, gives the go, waits for them to end
//! and reads A's numbers back from its report. The ring runs back to back (the goal's)
//! or on a clock ([`Pace`], [`super::periodic`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use bus::{apply_scheduling, Bus, RunControlOutput, RunId, Topic};
use frames::RunCommand;
use serde::Serialize;

use super::ring_node::RingRole;
use super::trips::{PeriodicTrips, RoundTrips};
use super::{BenchError, RING_NODE_EXECUTABLE, RING_WARMUP_ROUND_TRIPS};
use launcher::children::{ChildExit, Children};
use launcher::handshake::{self, ports, ExpectedPorts, NotConnected, Port};
use launcher::{spawn, RunOptions};
use quadloop_console::files::WriteError;
use timing::deadline::DeadlineConfig;
use timing::histogram::{Percentiles, StallReport};

/// The bare ring's numbers, as the JSON shows them.
#[derive(Debug, Serialize)]
pub struct RingNumbers {
    pub run_id: String,
    pub seconds_requested: f64,
    pub warmup_round_trips: u64,
    pub round_trips: u64,
    pub measured_s: f64,
    pub round_trips_per_s: f64,
    /// A's measurement published -> A's command received.
    pub rtt_us: Percentiles,
    /// The measured cycles (A's publish to its next), and which took over 1 ms (the
    /// host or the kernel's throttling took the core away).
    pub cycle_stalls: Option<StallReport>,
    pub connect_time_s: f64,
    /// Each node's report.
    pub processes: BTreeMap<String, serde_json::Value>,
    pub exits: Vec<ChildExit>,
    /// iceoryx2 files of the ring left after cleanup (0 on a clean run).
    pub resources_left: usize,
    /// On a clock: the rate, the ticks' jitter and every cycle's verdict by the loop's
    /// rule (`rtt_us` is then the loop's end-to-end measure: an answer after the next
    /// tick counts up to its publication).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub periodic: Option<PeriodicTrips>,
}

/// How A starts its round trips.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// Each as soon as the last one is answered, after [`RING_WARMUP_ROUND_TRIPS`]:
    /// the goal's ring.
    BackToBack,
    /// Each on an absolute-clock tick at this rate, Hz, as the realtime plant; the
    /// cycles of the loop's warm-up (`deadlines.warmup_ms`) are not judged.
    Clock { rate_hz: f64 },
}

impl Pace {
    /// What A is told to leave unmeasured: round trips, or ticks on a clock.
    fn warmup(self) -> u64 {
        match self {
            Pace::BackToBack => RING_WARMUP_ROUND_TRIPS,
            Pace::Clock { rate_hz } => DeadlineConfig::default()
                .first_judged_cycle(quadloop_core::clock::period_ns(rate_hz)),
        }
    }
}

/// One ring to run: its nodes' executable (`ring-node`), run, pace, length,
/// files and the options it takes its cores and priority from.
struct RingRun<'a> {
    exe: &'a Path,
    run: &'a RunId,
    pace: Pace,
    seconds: f64,
    files: NodeFiles<'a>,
    options: &'a RunOptions,
}

/// The ports the ring's handshake waits for: on each hop, the sender's publisher and
/// notifier and the receiver's subscriber and listener; and every node's subscriber of
/// the run control.
fn ring_ports() -> Vec<ExpectedPorts> {
    let hops = [
        (Topic::Measurement, "a", "b"),
        (Topic::Estimate, "b", "c"),
        (Topic::Command, "c", "a"),
    ];
    let mut table: Vec<ExpectedPorts> = hops
        .into_iter()
        .flat_map(|(topic, from, to)| {
            [
                ports(topic, Port::Publisher, 1, from),
                ports(topic, Port::Notifier, 1, from),
                ports(topic, Port::Subscriber, 1, to),
                ports(topic, Port::Listener, 1, to),
            ]
        })
        .collect();
    table.push(ports(Topic::Control, Port::Subscriber, 3, "a, b and c"));
    table
}

/// The ring's node executable, `ring-node`, which ships beside this one.
pub(super) fn ring_node_executable() -> Result<PathBuf, BenchError> {
    let exe = std::env::current_exe()
        .map_err(|e| BenchError::Failed(format!("cannot find this executable: {e}")))?;
    let node = exe.with_file_name(RING_NODE_EXECUTABLE);
    if node.is_file() {
        Ok(node)
    } else {
        Err(BenchError::Failed(format!(
            "the ring's node executable {} is not there: it is built with the supervisor \
             (`cargo build --release`) and must stay beside it",
            node.display()
        )))
    }
}

/// Runs the bare ring at `pace` for `seconds`, with the cores and priority of
/// `options`; its logs and reports go into `scratch`.
pub fn run_ring(
    options: &RunOptions,
    pace: Pace,
    seconds: f64,
    scratch: &Path,
) -> Result<RingNumbers, BenchError> {
    run_ring_of(&ring_node_executable()?, options, pace, seconds, scratch)
}

/// [`run_ring`] with the nodes started from `ring_node`, their executable.
pub(super) fn run_ring_of(
    ring_node: &Path,
    options: &RunOptions,
    pace: Pace,
    seconds: f64,
    scratch: &Path,
) -> Result<RingNumbers, BenchError> {
    std::fs::create_dir_all(scratch).map_err(WriteError::at(scratch))?;
    let run = RunId::new(&spawn::new_run_id("bench"))?;
    let ring = RingRun {
        exe: ring_node,
        run: &run,
        pace,
        seconds,
        files: NodeFiles(scratch),
        options,
    };
    let result = spawn::claim(&run)
        .map_err(BenchError::from)
        .and_then(|()| ring_with_bus(&ring));
    // Every node is reaped by now: nothing of the ring stays behind.
    let cleanup = bus::remove_run_resources(&run);
    let left = bus::run_resources(&run).len();
    let mut numbers = result?;
    cleanup?;
    numbers.resources_left = left;
    Ok(numbers)
}

/// Where the ring's nodes write their reports and logs: the scratch directory.
struct NodeFiles<'a>(&'a Path);

impl NodeFiles<'_> {
    fn report(&self, role: RingRole) -> PathBuf {
        self.0.join(format!("ring-{}.json", role.as_str()))
    }

    fn log(&self, role: RingRole) -> PathBuf {
        self.0.join(format!("ring-{}.log", role.as_str()))
    }

    /// The error of a node that ended `when` as `exit` says, with its log's last lines.
    fn node_ended(&self, exit: &ChildExit, when: &str) -> BenchError {
        let role = RingRole::ALL
            .into_iter()
            .find(|r| r.node_name() == exit.role)
            .unwrap_or(RingRole::A);
        let how = match (exit.code, exit.signal) {
            (Some(code), _) => format!("with exit code {code}"),
            (None, Some(signal)) => format!("killed by signal {signal}"),
            (None, None) => "for an unknown reason".to_owned(),
        };
        BenchError::Failed(format!(
            "ring node {} {when} {how}; {}",
            role.as_str(),
            log_tail(&self.log(role))
        ))
    }
}

/// The last lines of a node's log, for an error.
fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = lines[lines.len().saturating_sub(5)..].join(" | ");
    if tail.is_empty() {
        "its log is empty".to_owned()
    } else {
        format!("its log ends: {tail}")
    }
}

/// The ring on its claimed run: services, nodes, handshake, go, end, A's numbers.
fn ring_with_bus(ring: &RingRun) -> Result<RingNumbers, BenchError> {
    let RingRun {
        run,
        seconds,
        files,
        options,
        ..
    } = ring;
    let bus = Bus::join(run, "bench")?;
    // Bare: no event deadline (which the lockstep loop does not set either).
    let services = bus.create_services(None, false)?;
    let control = bus.run_control_output()?;
    // Declared after the services: dropped (children killed and reaped) before them.
    let mut nodes = Children::default();
    let spawned = Instant::now();
    start_nodes(&mut nodes, ring)?;
    // The parent only watches: off the loop's core, without real-time priority.
    apply_scheduling("bench", options.placement.supervisor, None);

    let ready_timeout = options.ready_timeout;
    let expected = ring_ports();
    let connect_time_s = handshake::await_connected(&mut nodes, spawned, ready_timeout, || {
        handshake::table_readiness(&expected, &services)
    })
    .map_err(|not| match not {
        NotConnected::Exited(dead) => files.node_ended(&dead, "ended before connecting"),
        NotConnected::TimedOut(missing) => BenchError::Failed(format!(
            "ring nodes did not connect within {ready_timeout:?}: {missing}"
        )),
        NotConnected::Interrupted(signal) => {
            BenchError::Failed(format!("signal {signal} before the ring connected"))
        }
    })?;
    control.send(RunCommand::Run)?;
    await_end(&mut nodes, &control, *seconds, files)?;

    let (processes, a) = read_reports(files)?;
    Ok(RingNumbers {
        run_id: run.as_str().to_owned(),
        seconds_requested: *seconds,
        warmup_round_trips: a.warmup_round_trips,
        round_trips: a.round_trips,
        measured_s: a.measured_s,
        round_trips_per_s: a.round_trips_per_s,
        rtt_us: a.rtt,
        cycle_stalls: a.cycle_stalls,
        connect_time_s,
        processes,
        exits: std::mem::take(&mut nodes.exits),
        resources_left: 0,
        periodic: a.periodic,
    })
}

/// Starts A, B and C into `nodes`, on the plant's, the estimator's and the
/// controller's cores, each with its log.
fn start_nodes(nodes: &mut Children, ring: &RingRun) -> Result<(), BenchError> {
    let (exe, files) = (ring.exe, &ring.files);
    for (role, core) in RingRole::ALL.into_iter().zip(ring.options.placement.roles) {
        let mut cmd = node_command(ring, role, core);
        let log_file = files.log(role);
        let child = spawn::spawn_logged(&mut cmd, &log_file).map_err(|e| match e {
            spawn::SpawnError::Log(source) => WriteError::at(&log_file)(source).into(),
            spawn::SpawnError::Start(e) => BenchError::Failed(format!(
                "cannot start ring node {} ({}): {e}",
                role.as_str(),
                exe.display()
            )),
        })?;
        nodes.push(role.node_name(), child);
    }
    Ok(())
}

/// A `ring-node` as `role` of `ring`, pinned to `core`, at the priority of
/// its options.
fn node_command(ring: &RingRun, role: RingRole, core: Option<usize>) -> Command {
    let mut cmd = Command::new(ring.exe);
    cmd.arg("--role")
        .arg(role.as_str())
        .arg("--run-id")
        .arg(ring.run.as_str())
        .arg("--seconds")
        .arg(ring.seconds.to_string())
        .arg("--warmup")
        .arg(ring.pace.warmup().to_string())
        .arg("--report")
        .arg(ring.files.report(role));
    if let Pace::Clock { rate_hz } = ring.pace {
        cmd.arg("--rate").arg(rate_hz.to_string());
    }
    spawn::placement_args(&mut cmd, core, ring.options.rt_priority);
    cmd
}

/// Waits, after the go, until every node has ended: an error for a node that failed
/// or a ring that runs past its time (the nodes are then stopped and killed).
fn await_end(
    nodes: &mut Children,
    control: &RunControlOutput,
    seconds: f64,
    files: &NodeFiles,
) -> Result<(), BenchError> {
    // Warm-up plus window, with a generous margin for a loaded machine.
    let limit = Duration::from_secs_f64(seconds) + Duration::from_secs(30);
    let started = Instant::now();
    let mut stop_sent = false;
    while !nodes.pids().is_empty() {
        let ended = nodes.reap();
        if let Some(bad) = ended.iter().find(|e| e.code != Some(0)) {
            let _ = control.send(RunCommand::Stop);
            nodes.finish(Duration::from_secs(2));
            return Err(files.node_ended(bad, "ended"));
        }
        // A is done: B and C end on its final frame; the stop is for safety.
        if !stop_sent && nodes.pid_of(RingRole::A.node_name()).is_none() {
            let _ = control.send(RunCommand::Stop);
            stop_sent = true;
        }
        if started.elapsed() > limit {
            if !stop_sent {
                let _ = control.send(RunCommand::Stop);
            }
            nodes.finish(Duration::from_secs(2));
            return Err(BenchError::Failed(format!(
                "the ring did not finish within {limit:?} (nodes killed)"
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}

/// Every node's report as it wrote it, and A's round trips from its own.
fn read_reports(
    files: &NodeFiles,
) -> Result<(BTreeMap<String, serde_json::Value>, RoundTrips), BenchError> {
    let processes: BTreeMap<String, serde_json::Value> = RingRole::ALL
        .into_iter()
        .filter_map(|role| {
            let value = spawn::read_report(&files.report(role))?;
            Some((role.node_name().to_owned(), value))
        })
        .collect();
    let a = processes
        .get(RingRole::A.node_name())
        .ok_or_else(|| {
            BenchError::Failed(format!(
                "ring node a wrote no readable report at {}",
                files.report(RingRole::A).display()
            ))
        })
        .and_then(|v| {
            serde_json::from_value::<RoundTrips>(v.clone()).map_err(|e| {
                BenchError::Failed(format!("ring node a's report is not as expected: {e}"))
            })
        })?;
    if a.round_trips == 0 {
        return Err(BenchError::Failed(
            "the ring measured no round trip".to_owned(),
        ));
    }
    Ok((processes, a))
}
