//! `supervisor bench`: what the transport costs, measured side by side in one run.
//!
//! 1. A bare ring of three processes on the project's own bus and frame types but no
//!    mathematics: A publishes a measurement, B answers it with an estimate, C answers
//!    that with a command, and A, woken by the command, starts the next round trip at
//!    once. The nodes are this executable started as `supervisor ring-node`, on the
//!    core layout and priority `supervisor run` uses ([`RunOptions::defaults`]).
//! 2. The real loop (`paper` preset, 1 kHz) in lockstep: cycles per second.
//! 3. The real loop in realtime at 1 kHz: loop latency, tick jitter, late commands.
//!
//! Ring and lockstep run in rounds, back to back. Each counts its cycles one by one
//! ([`crate::histogram::StallCount`]): the goal compares the rates over the cycles of 1 ms or
//! less, since the host's steal and the kernel's real-time throttling (50 ms a second
//! on a core kept busy by SCHED_FIFO) fall into one phase's window and not the other's.
//!
//! The bench prints a table and writes the same numbers as JSON. Every stage removes
//! its iceoryx2 resources and its scratch files however it ends (a bench killed by a
//! signal leaves them to the stale-run cleanup of the next run); a stage that fails is
//! recorded with its error and the others still run (exit code 1 at the end).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use bus::{apply_scheduling, AllocationWindow, InputReport, Mode};
use bus::{now_ns, Bus, BusError, Input, Output, RunId, Topic};
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, Frame, FrameHeader, FrameKind, MeasurementFrame,
    RunCommand, FLAG_FINAL, NO_SEQUENCE,
};
use serde::{Deserialize, Serialize};

use crate::children::ChildExit;
use crate::config;
use crate::exit;
use crate::histogram::{LatencyHistogram, Percentiles, StallCount, StallReport};
use crate::multiprocess::handshake::{self, ports, ExpectedPorts, NotConnected, Port};
use crate::multiprocess::spawn;
use crate::multiprocess::{self, RunOptions};
use crate::record::RunEnd;
use crate::validate::{self, Scenario, MAX_CYCLES};

pub mod pool;

/// The loop's rate in both loop stages, Hz.
pub const RATE_HZ: f64 = 1000.0;
/// Round trips the ring runs before it starts measuring (page faults, first
/// connections, caches).
pub const RING_WARMUP_ROUND_TRIPS: u64 = 1000;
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
    /// Simulated time of the lockstep run at 1 kHz, s (100 s = 100,000 cycles, about
    /// 2 s of wall time here).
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
    /// rates over unstalled cycles, so that bursts of host load (which move single
    /// rounds here from 0.83 to 1.01) cannot decide it; a median of 7 moved by
    /// +-0.015 from run to run, which is why the default is 21 (about 2 minutes). With 6
    /// rounds or more, the interval that holds the median with at least 95% is given too.
    #[arg(long, default_value_t = 21, value_name = "N")]
    pub rounds: u32,
    /// Skip the realtime run.
    #[arg(long)]
    pub skip_realtime: bool,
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
        conflicts_with_all = ["ring_seconds", "lockstep_duration", "realtime_duration", "rounds", "skip_realtime", "no_rt"]
    )]
    pub pool: Vec<PathBuf>,
}

/// A node of the bare ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RingRole {
    /// Publishes measurements, waits for commands, times the round trip.
    A,
    /// Measurement in, estimate out.
    B,
    /// Estimate in, command out.
    C,
}

impl RingRole {
    pub const ALL: [RingRole; 3] = [RingRole::A, RingRole::B, RingRole::C];

    pub fn as_str(self) -> &'static str {
        match self {
            RingRole::A => "a",
            RingRole::B => "b",
            RingRole::C => "c",
        }
    }

    fn node_name(self) -> &'static str {
        match self {
            RingRole::A => "ring-a",
            RingRole::B => "ring-b",
            RingRole::C => "ring-c",
        }
    }
}

/// `supervisor ring-node`'s flags (the bench passes exactly these).
#[derive(Debug, Clone, clap::Args)]
pub struct RingNodeArgs {
    #[arg(long, value_enum)]
    pub role: RingRole,
    /// The run's id (its iceoryx2 namespace, prefix and root).
    #[arg(long)]
    pub run_id: String,
    /// Measured length of the ring after the warm-up, s (used by A).
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Round trips before measuring (used by A).
    #[arg(long, default_value_t = RING_WARMUP_ROUND_TRIPS)]
    pub warmup: u64,
    /// Where to write this node's JSON report.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Pin this process to one core.
    #[arg(long)]
    pub core: Option<usize>,
    /// Ask for SCHED_FIFO at this priority (and mlockall); falls back with a warning.
    #[arg(long)]
    pub rt_priority: Option<i32>,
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
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

impl BenchError {
    /// The exit code this error maps to ([`crate::exit`]).
    pub fn exit_code(&self) -> u8 {
        match self {
            BenchError::BadFlag(_) | BenchError::Config(_) => exit::BAD_CONFIGURATION,
            _ => exit::INTERNAL_ERROR,
        }
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> BenchError {
    let path = path.display().to_string();
    move |source| BenchError::Io { path, source }
}

fn check_seconds(
    flag: &str,
    value: f64,
    min_exclusive: bool,
    min: f64,
    max: f64,
) -> Result<(), BenchError> {
    let above = if min_exclusive {
        value > min
    } else {
        value >= min
    };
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

/// The most rounds accepted.
pub const MAX_ROUNDS: u32 = 100;

/// Checks every flag before anything runs.
pub fn check_args(args: &BenchArgs) -> Result<(), BenchError> {
    if !(1..=MAX_ROUNDS).contains(&args.rounds) {
        return Err(BenchError::BadFlag(format!(
            "`--rounds` = {}: give a whole number from 1 to {MAX_ROUNDS}",
            args.rounds
        )));
    }
    check_seconds(
        "ring-seconds",
        args.ring_seconds,
        true,
        0.0,
        MAX_RING_SECONDS,
    )?;
    check_seconds(
        "lockstep-duration",
        args.lockstep_duration,
        false,
        MIN_LOOP_SECONDS,
        MAX_LOOP_SECONDS,
    )?;
    check_seconds(
        "realtime-duration",
        args.realtime_duration,
        false,
        MIN_LOOP_SECONDS,
        MAX_LOOP_SECONDS,
    )?;
    Ok(())
}

/// The `paper` preset at [`RATE_HZ`] for `duration_s`, validated.
fn paper_scenario(flag: &str, duration_s: f64) -> Result<Scenario, BenchError> {
    let mut c = config::preset("paper")
        .ok_or_else(|| BenchError::Config("the `paper` preset is missing".to_owned()))?;
    c.run.rate_hz = RATE_HZ;
    c.run.duration_s = Some(duration_s);
    validate::validate(c, false).map_err(|e| {
        BenchError::Config(format!(
            "`--{flag}` = {duration_s}: the paper preset at {RATE_HZ} Hz for that long is refused: {e}"
        ))
    })
}

// ---------------------------------------------------------------------------------
// The ring's nodes (`supervisor ring-node`).
// ---------------------------------------------------------------------------------

/// What a ring node writes at exit.
#[derive(Debug, Serialize)]
struct RingNodeReport {
    role: RingRole,
    /// "completed", "stopped", "upstream-gone".
    end: &'static str,
    /// Frames this node published.
    published: u64,
    /// A only: round trips before measuring.
    warmup_round_trips: u64,
    /// A only: measured round trips.
    round_trips: u64,
    /// A only: from the first measured publish to the last receive, s.
    measured_s: f64,
    /// A only: `round_trips / measured_s`.
    round_trips_per_s: f64,
    /// A only: measurement published -> command received, measured round trips.
    rtt: Percentiles,
    /// A only: the measured cycles, and which took over 1 ms.
    cycle_stalls: Option<StallReport>,
    input: InputReport,
    /// Heap allocations inside the loop (null when the allocator does not count).
    loop_allocations: Option<u64>,
    scheduling: bus::Scheduling,
}

/// The part of A's report the bench reads back.
#[derive(Debug, Deserialize)]
struct RingMeasurement {
    warmup_round_trips: u64,
    round_trips: u64,
    measured_s: f64,
    round_trips_per_s: f64,
    rtt: Percentiles,
    cycle_stalls: Option<StallReport>,
}

/// How long a node waits for the go before it gives up.
const NODE_GO_TIMEOUT: Duration = Duration::from_secs(60);
/// How long B and C wait for a frame once running before they give up.
const NODE_IDLE_TIMEOUT: Duration = Duration::from_secs(30);
/// How long A waits for the command answering its measurement.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

/// Waits for the go (which wakes `input`): `Ok(true)` on Run, `Ok(false)` on Stop or
/// Failsafe.
fn wait_for_run<F: Frame>(
    input: &mut Input<F>,
    control: &mut Input<ControlFrame>,
) -> Result<bool, BenchError> {
    let since = Instant::now();
    loop {
        match control.latest_command()? {
            Some(RunCommand::Run) => return Ok(true),
            Some(RunCommand::Stop | RunCommand::Failsafe) => return Ok(false),
            _ => {}
        }
        if since.elapsed() > NODE_GO_TIMEOUT {
            return Err(BenchError::Failed(format!(
                "no run command within {NODE_GO_TIMEOUT:?}"
            )));
        }
        input.wait(Duration::from_millis(20))?;
    }
}

fn stop_requested(control: &mut Input<ControlFrame>) -> Result<bool, BusError> {
    Ok(matches!(
        control.latest_command()?,
        Some(RunCommand::Stop | RunCommand::Failsafe)
    ))
}

/// B and C: answer every input frame with one output frame until the final one.
/// Returns how it ended and how many frames it published.
fn forward<I: Frame, O: Frame>(
    input: &mut Input<I>,
    output: &Output<O>,
    control: &mut Input<ControlFrame>,
    answer: impl Fn(&I) -> O,
) -> Result<(&'static str, u64), BenchError> {
    let mut published = 0u64;
    let mut idle_since: Option<Instant> = None;
    loop {
        let wake = input.wait(Duration::from_millis(100))?;
        let mut last = false;
        let mut any = false;
        while let Some(frame) = input.receive()? {
            output.publish(&mut answer(&frame))?;
            published += 1;
            any = true;
            last |= frame.header().flags & FLAG_FINAL != 0;
        }
        if last {
            return Ok(("completed", published));
        }
        if any {
            idle_since = None;
            continue;
        }
        // Nothing arrived: only now look at anything else.
        if stop_requested(control)? {
            return Ok(("stopped", published));
        }
        if wake.producer_gone && input.producer_gone() {
            return Ok(("upstream-gone", published));
        }
        let since = *idle_since.get_or_insert_with(Instant::now);
        if since.elapsed() > NODE_IDLE_TIMEOUT {
            return Err(BenchError::Failed(format!(
                "no frame for {NODE_IDLE_TIMEOUT:?} after {published} frames"
            )));
        }
    }
}

/// B or C as a whole: opens `from` and `to`, waits for the go, then forwards with
/// `answer` to the end. Returns how it ended, the frames it published, its input's
/// counters and the loop's allocations.
fn forward_node<I: Frame, O: Frame>(
    bus: &Bus,
    control: &mut Input<ControlFrame>,
    from: Topic,
    to: Topic,
    answer: impl Fn(&I) -> O,
) -> Result<(&'static str, u64, InputReport, Option<u64>), BenchError> {
    let mut input = bus.input::<I>(from, 64)?;
    let output = bus.output::<O>(to)?;
    let (mut end, mut published, mut allocations) = ("stopped", 0, None);
    if wait_for_run(&mut input, control)? {
        let window = AllocationWindow::open();
        (end, published) = forward(&mut input, &output, control, answer)?;
        allocations = window.close();
    }
    Ok((
        end,
        published,
        InputReport::from(&input.counters),
        allocations,
    ))
}

/// A's numbers.
struct RingTiming {
    end: &'static str,
    published: u64,
    round_trips: u64,
    measured_s: f64,
    rtt: LatencyHistogram,
    /// The measured cycles (publish to publish), as the supervisor counts the lockstep
    /// plant's from its measurements' stamps.
    cycles: StallCount,
}

/// Waits for the command answering measurement `sequence`.
fn wait_for_answer(
    commands: &mut Input<CommandFrame>,
    control: &mut Input<ControlFrame>,
    sequence: u64,
    published_ns: u64,
) -> Result<Option<CommandFrame>, BenchError> {
    loop {
        let wake = commands.wait(Duration::from_millis(100))?;
        while let Some(c) = commands.receive()? {
            if c.estimate_sequence == sequence {
                return Ok(Some(c));
            }
        }
        // Not answered yet (off the fast path from here on).
        if now_ns().saturating_sub(published_ns) > ANSWER_TIMEOUT.as_nanos() as u64 {
            return Err(BenchError::Failed(format!(
                "no command answering measurement {sequence} within {ANSWER_TIMEOUT:?}"
            )));
        }
        if wake.data {
            continue;
        }
        if stop_requested(control)? {
            return Ok(None);
        }
        if commands.producer_gone() {
            return Err(BenchError::Failed(format!(
                "C is gone before answering measurement {sequence}"
            )));
        }
    }
}

/// A: the round trips, timed.
fn originate(
    measurements: &Output<MeasurementFrame>,
    commands: &mut Input<CommandFrame>,
    control: &mut Input<ControlFrame>,
    seconds: f64,
    warmup: u64,
) -> Result<RingTiming, BenchError> {
    let window_ns = (seconds * 1e9) as u64;
    let mut rtt = LatencyHistogram::new();
    let mut sequence = 0u64;
    let mut applied = NO_SEQUENCE;
    // Publish time of the first measured round trip; receive time of the last.
    let mut first_ns: Option<u64> = None;
    let mut last_received_ns = 0u64;
    let mut cycles = StallCount::default();
    loop {
        let last = first_ns.is_some_and(|f| last_received_ns >= f.saturating_add(window_ns));
        let flags = if last { FLAG_FINAL } else { 0 };
        let mut m = MeasurementFrame::new(sequence, sequence, [0.0; 3], applied, flags);
        measurements.publish(&mut m)?;
        let sent = m.header.publish_time_ns;
        if sequence >= warmup {
            cycles.mark(sent);
        }
        let Some(command) = wait_for_answer(commands, control, sequence, sent)? else {
            return Ok(RingTiming {
                end: "stopped",
                published: sequence + 1,
                round_trips: sequence.saturating_sub(warmup),
                measured_s: first_ns
                    .map_or(0.0, |f| last_received_ns.saturating_sub(f) as f64 / 1e9),
                rtt,
                cycles,
            });
        };
        let received = now_ns();
        applied = command.header.sequence;
        if sequence >= warmup {
            rtt.record_ns(received.saturating_sub(sent));
            first_ns.get_or_insert(sent);
            last_received_ns = received;
        }
        sequence += 1;
        if last {
            break;
        }
    }
    let first = first_ns.unwrap_or(last_received_ns);
    Ok(RingTiming {
        end: "completed",
        published: sequence,
        round_trips: sequence.saturating_sub(warmup),
        measured_s: last_received_ns.saturating_sub(first) as f64 / 1e9,
        rtt,
        cycles,
    })
}

fn estimate_for(m: &MeasurementFrame) -> EstimateFrame {
    EstimateFrame {
        header: FrameHeader::new(
            FrameKind::Estimate,
            m.header.sequence,
            m.header.sample_time_ns,
            m.header.flags,
        ),
        chains: [[0.0; 4]; 3],
        measurement_sequence: m.header.sequence,
        interval_s: 0.0,
    }
}

fn command_for(e: &EstimateFrame) -> CommandFrame {
    let header = FrameHeader::new(
        FrameKind::Command,
        e.header.sequence,
        e.header.sample_time_ns,
        e.header.flags,
    );
    CommandFrame::thrust_only(header, 0.0, e.header.sequence)
}

/// `supervisor ring-node`: one node of the bare ring.
pub fn ring_node(args: &RingNodeArgs) -> Result<u8, BenchError> {
    // A ring node is of no use without the bench that started it.
    // SAFETY: prctl(PR_SET_PDEATHSIG, signal) takes plain integers.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(BenchError::BadFlag(format!(
            "`--seconds` = {}: give a number of seconds greater than 0",
            args.seconds
        )));
    }
    let role = args.role;
    let scheduling = apply_scheduling(role.node_name(), args.core, args.rt_priority);
    let run = RunId::new(&args.run_id)?;
    let bus = Bus::join(&run, role.node_name())?;
    // Polled, as in the loop: a run command wakes a node through its input.
    let mut control = bus.polled_input::<ControlFrame>(Topic::Control, 8)?;
    let report = match role {
        RingRole::A => {
            let measurements = bus.output::<MeasurementFrame>(Topic::Measurement)?;
            let mut commands = bus.input::<CommandFrame>(Topic::Command, 64)?;
            let mut timing = RingTiming {
                end: "stopped",
                published: 0,
                round_trips: 0,
                measured_s: 0.0,
                rtt: LatencyHistogram::new(),
                cycles: StallCount::default(),
            };
            let mut allocations = None;
            if wait_for_run(&mut commands, &mut control)? {
                let window = AllocationWindow::open();
                timing = originate(
                    &measurements,
                    &mut commands,
                    &mut control,
                    args.seconds,
                    args.warmup,
                )?;
                allocations = window.close();
            }
            RingNodeReport {
                role,
                end: timing.end,
                published: timing.published,
                warmup_round_trips: args.warmup.min(timing.published),
                round_trips: timing.round_trips,
                measured_s: timing.measured_s,
                round_trips_per_s: if timing.measured_s > 0.0 {
                    timing.round_trips as f64 / timing.measured_s
                } else {
                    0.0
                },
                rtt: timing.rtt.percentiles_us(),
                cycle_stalls: Some(timing.cycles.report()),
                input: InputReport::from(&commands.counters),
                loop_allocations: allocations,
                scheduling,
            }
        }
        RingRole::B | RingRole::C => {
            let (end, published, input, allocations) = if role == RingRole::B {
                forward_node(
                    &bus,
                    &mut control,
                    Topic::Measurement,
                    Topic::Estimate,
                    estimate_for,
                )?
            } else {
                forward_node(
                    &bus,
                    &mut control,
                    Topic::Estimate,
                    Topic::Command,
                    command_for,
                )?
            };
            RingNodeReport {
                role,
                end,
                published,
                warmup_round_trips: 0,
                round_trips: 0,
                measured_s: 0.0,
                round_trips_per_s: 0.0,
                rtt: LatencyHistogram::new().percentiles_us(),
                cycle_stalls: None,
                input,
                loop_allocations: allocations,
                scheduling,
            }
        }
    };
    if let Some(path) = &args.report {
        bus::write_report(path, &report).map_err(io_error(path))?;
    }
    Ok(exit::COMPLETED)
}

// ---------------------------------------------------------------------------------
// The ring's parent.
// ---------------------------------------------------------------------------------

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
}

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

/// The ports the ring's handshake waits for.
const RING_PORTS: [ExpectedPorts; 13] = [
    ports(Topic::Measurement, Port::Publisher, 1, "a"),
    ports(Topic::Measurement, Port::Notifier, 1, "a"),
    ports(Topic::Measurement, Port::Subscriber, 1, "b"),
    ports(Topic::Measurement, Port::Listener, 1, "b"),
    ports(Topic::Estimate, Port::Publisher, 1, "b"),
    ports(Topic::Estimate, Port::Notifier, 1, "b"),
    ports(Topic::Estimate, Port::Subscriber, 1, "c"),
    ports(Topic::Estimate, Port::Listener, 1, "c"),
    ports(Topic::Command, Port::Publisher, 1, "c"),
    ports(Topic::Command, Port::Notifier, 1, "c"),
    ports(Topic::Command, Port::Subscriber, 1, "a"),
    ports(Topic::Command, Port::Listener, 1, "a"),
    ports(Topic::Control, Port::Subscriber, 3, "a, b and c"),
];

/// Runs the bare ring for `seconds`, with the cores and priority of `options`; its
/// logs and reports go into `scratch`.
pub fn run_ring(
    options: &RunOptions,
    seconds: f64,
    scratch: &Path,
) -> Result<RingNumbers, BenchError> {
    let exe = std::env::current_exe()
        .map_err(|e| BenchError::Failed(format!("cannot find this executable: {e}")))?;
    std::fs::create_dir_all(scratch).map_err(io_error(scratch))?;
    let run = RunId::new(&spawn::new_run_id("bench"))?;
    let result = spawn::claim(&run)
        .map_err(|e| BenchError::Io {
            path: e.path,
            source: e.source,
        })
        .and_then(|()| ring_with_bus(options, seconds, scratch, &exe, &run));
    // Every node is reaped by now: nothing of the ring stays behind.
    let cleanup = bus::remove_run_resources(&run);
    let left = bus::run_resources(&run).len();
    let mut numbers = result?;
    cleanup?;
    numbers.resources_left = left;
    Ok(numbers)
}

fn ring_with_bus(
    options: &RunOptions,
    seconds: f64,
    scratch: &Path,
    exe: &Path,
    run: &RunId,
) -> Result<RingNumbers, BenchError> {
    let bus = Bus::join(run, "bench")?;
    // Bare: no event deadline (which the lockstep loop does not set either).
    let services = bus.create_services(None, false)?;
    let control = bus.run_control_output()?;
    // Declared after the services: dropped (children killed and reaped) before them.
    let mut nodes = crate::children::Children::default();
    let report_path = |role: RingRole| scratch.join(format!("ring-{}.json", role.as_str()));
    let log_path = |role: RingRole| scratch.join(format!("ring-{}.log", role.as_str()));
    let spawned = Instant::now();
    for (i, role) in RingRole::ALL.into_iter().enumerate() {
        let mut cmd = Command::new(exe);
        cmd.arg("ring-node")
            .arg("--role")
            .arg(role.as_str())
            .arg("--run-id")
            .arg(run.as_str())
            .arg("--seconds")
            .arg(seconds.to_string())
            .arg("--warmup")
            .arg(RING_WARMUP_ROUND_TRIPS.to_string())
            .arg("--report")
            .arg(report_path(role));
        if let Some(core) = options.placement.roles[i] {
            cmd.arg("--core").arg(core.to_string());
        }
        if let Some(p) = options.rt_priority {
            cmd.arg("--rt-priority").arg(p.to_string());
        }
        let log_file = log_path(role);
        let child = spawn::spawn_logged(&mut cmd, &log_file).map_err(|e| match e {
            spawn::SpawnError::Log(source) => io_error(&log_file)(source),
            spawn::SpawnError::Start(e) => BenchError::Failed(format!(
                "cannot start ring node {} ({}): {e}",
                role.as_str(),
                exe.display()
            )),
        })?;
        nodes.push(role.node_name(), child);
    }
    // The parent only watches: off the loop's core, without real-time priority.
    apply_scheduling("bench", options.placement.supervisor, None);

    let failed = |exit: &ChildExit, when: &str| {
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
            log_tail(&log_path(role))
        ))
    };

    let ready_timeout = options.ready_timeout;
    let connect_time_s = handshake::await_connected(&mut nodes, spawned, ready_timeout, || {
        handshake::table_readiness(&RING_PORTS, &services)
    })
    .map_err(|not| match not {
        NotConnected::Exited(dead) => failed(&dead, "ended before connecting"),
        NotConnected::TimedOut(missing) => BenchError::Failed(format!(
            "ring nodes did not connect within {ready_timeout:?}: {missing}"
        )),
    })?;
    control.send(RunCommand::Run)?;

    // Warm-up plus window, with a generous margin for a loaded machine.
    let limit = Duration::from_secs_f64(seconds) + Duration::from_secs(30);
    let started = Instant::now();
    let mut stop_sent = false;
    while !nodes.pids().is_empty() {
        let ended = nodes.reap();
        if let Some(bad) = ended.iter().find(|e| e.code != Some(0)) {
            let _ = control.send(RunCommand::Stop);
            nodes.finish(Duration::from_secs(2));
            return Err(failed(bad, "ended"));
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

    let processes: BTreeMap<String, serde_json::Value> = RingRole::ALL
        .into_iter()
        .filter_map(|role| {
            let value = spawn::read_report(&report_path(role))?;
            Some((role.node_name().to_owned(), value))
        })
        .collect();
    let a = processes
        .get(RingRole::A.node_name())
        .ok_or_else(|| {
            BenchError::Failed(format!(
                "ring node a wrote no readable report at {}",
                report_path(RingRole::A).display()
            ))
        })
        .and_then(|v| {
            serde_json::from_value::<RingMeasurement>(v.clone()).map_err(|e| {
                BenchError::Failed(format!("ring node a's report is not as expected: {e}"))
            })
        })?;
    if a.round_trips == 0 {
        return Err(BenchError::Failed(
            "the ring measured no round trip".to_owned(),
        ));
    }
    let exits = std::mem::take(&mut nodes.exits);
    Ok(RingNumbers {
        run_id: run.as_str().to_owned(),
        seconds_requested: seconds,
        warmup_round_trips: a.warmup_round_trips,
        round_trips: a.round_trips,
        measured_s: a.measured_s,
        round_trips_per_s: a.round_trips_per_s,
        rtt_us: a.rtt,
        cycle_stalls: a.cycle_stalls,
        connect_time_s,
        processes,
        exits,
        resources_left: 0,
    })
}

// ---------------------------------------------------------------------------------
// The real loop.
// ---------------------------------------------------------------------------------

/// One run of the real loop, as the JSON shows it.
#[derive(Debug, Serialize)]
pub struct LoopNumbers {
    pub mode: Mode,
    pub rate_hz: f64,
    /// Simulated time, s.
    pub duration_s: f64,
    pub cycles_planned: u64,
    /// Rows the supervisor recorded.
    pub cycles_completed: usize,
    /// From the go to the last record, s.
    pub wall_time_s: f64,
    /// Lockstep: the plant's cycles per second from its first measurement published to
    /// its last (their stamps), as the ring's A counts its round trips from its first
    /// publish (the supervisor's wall time also holds its start-up and its last
    /// drain); realtime: `cycles_completed / wall_time_s`.
    pub cycles_per_s: f64,
    /// "completed", or why not.
    pub end: String,
    /// Measurement published -> command received by the plant (the supervisor's
    /// accounting from the frames' stamps).
    pub loop_latency_us: Percentiles,
    /// Actual minus intended wake-up of the plant's ticks (realtime only).
    pub tick_jitter_us: Option<Percentiles>,
    /// Ticks at which the answer to the previous measurement had not arrived.
    pub commands_late: Option<u64>,
    /// Lockstep: the plant's cycles, and which took over 1 ms (the host or the
    /// kernel's throttling took the core away).
    pub cycle_stalls: Option<StallReport>,
    pub connect_time_s: f64,
    /// Frames the supervisor missed or rejected.
    pub frames_lost_by_supervisor: u64,
    /// Each process's scheduling as it reported it.
    pub scheduling: BTreeMap<String, serde_json::Value>,
    /// iceoryx2 files of the run left after cleanup (0 on a clean run).
    pub resources_left: usize,
}

/// Runs `scenario` as three processes in `mode`, in a scratch directory removed after.
pub fn run_loop(
    scenario: &Scenario,
    options: &RunOptions,
    scratch: &Path,
) -> Result<LoopNumbers, BenchError> {
    let out_dir = scratch.join(options.mode.as_str());
    let result = multiprocess::run(scenario, options, &out_dir);
    let _ = std::fs::remove_dir_all(&out_dir);
    let result = result.map_err(|e| BenchError::Failed(e.to_string()))?;
    let report = result.report;
    let result = result.outcome;
    let plant = report.processes.get("plant");
    let timing = &report.timing;
    let end = match &result.end {
        RunEnd::Completed => "completed".to_owned(),
        RunEnd::Diverged { reason, t_s } => format!("diverged at t = {t_s:.4} s: {reason}"),
        RunEnd::Failed { reason } => format!("failed: {reason}"),
        RunEnd::Failsafe { reason, t_s } => format!("failsafe at t = {t_s:.4} s: {reason}"),
        RunEnd::Interrupted { signal } => format!("interrupted by signal {signal}"),
    };
    let cycles_completed = result.rows.len();
    let scheduling = report
        .processes
        .iter()
        .filter_map(|(role, r)| Some((role.clone(), r.get("scheduling")?.clone())))
        .collect();
    let cycle_stalls = timing.cycles;
    let cycles_per_s = match cycle_stalls {
        Some(s) if s.window_s > 0.0 => s.cycles as f64 / s.window_s,
        _ => cycles_completed as f64 / result.wall_time_s.max(1e-12),
    };
    Ok(LoopNumbers {
        mode: options.mode,
        rate_hz: scenario.rate_hz,
        duration_s: scenario.duration_s,
        cycles_planned: scenario.cycles,
        cycles_completed,
        wall_time_s: result.wall_time_s,
        cycles_per_s,
        end,
        loop_latency_us: timing.end_to_end,
        tick_jitter_us: timing.tick_jitter,
        commands_late: plant
            .and_then(|p| p.get("commands_late"))
            .and_then(|v| v.as_u64()),
        cycle_stalls,
        connect_time_s: report.connect_time_s,
        frames_lost_by_supervisor: report
            .observed
            .values()
            .map(|i| i.missing + i.rejected)
            .sum(),
        scheduling,
        resources_left: report.resources_left,
    })
}

// ---------------------------------------------------------------------------------
// `supervisor bench`.
// ---------------------------------------------------------------------------------

/// /proc/loadavg's first three numbers.
fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|s| s.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// A scratch directory removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// One stage in the JSON: its numbers or its error, with the load it started under.
#[derive(Serialize)]
#[serde(untagged)]
enum Stage<'a, T: Serialize> {
    Done {
        load_average_before: Option<[f64; 3]>,
        #[serde(flatten)]
        numbers: &'a T,
    },
    Failed {
        load_average_before: Option<[f64; 3]>,
        error: String,
    },
    Skipped {
        skipped: bool,
    },
}

fn stage<T: Serialize>(outcome: &Result<T, BenchError>, load: Option<[f64; 3]>) -> Stage<'_, T> {
    match outcome {
        Ok(numbers) => Stage::Done {
            load_average_before: load,
            numbers,
        },
        Err(e) => Stage::Failed {
            load_average_before: load,
            error: e.to_string(),
        },
    }
}

/// The options a bench ran with, for the JSON.
#[derive(Serialize)]
struct BenchOptions {
    ring_seconds: f64,
    ring_warmup_round_trips: u64,
    lockstep_duration_s: f64,
    realtime_duration_s: f64,
    rounds: u32,
    skip_realtime: bool,
    preset: &'static str,
    rate_hz: f64,
    rt_priority: Option<i32>,
    /// plant (ring A), estimator (B), controller (C), supervisor (the bench).
    cores: [Option<usize>; 4],
}

/// The side-by-side numbers, from the median round.
#[derive(Serialize)]
struct Comparison {
    /// Which round (0-based) is the median one by `lockstep_over_ring_unstalled`.
    median_round: Option<usize>,
    ring_round_trips_per_s: Option<f64>,
    lockstep_cycles_per_s: Option<f64>,
    /// The median over the rounds of `lockstep cycles_per_s / ring round_trips_per_s`.
    lockstep_over_ring: Option<f64>,
    /// The median over the rounds of the ratio with each rate counted per second the
    /// loop's core really had (the hypervisor's steal time taken out of each phase's
    /// wall time).
    lockstep_over_ring_unstolen: Option<f64>,
    /// The goal's ratio, of the median round: each phase's cycles of 1 ms or less per
    /// second of the time they took (steal and the kernel's real-time throttling of
    /// 50 ms a second both make stalls, which land in one phase's window and not the
    /// other's).
    lockstep_over_ring_unstalled: Option<f64>,
    /// Where the true median of the unstalled ratio lies, with the coverage it states:
    /// the rounds scatter widely on this shared host, so a median near the goal says
    /// little by itself.
    lockstep_over_ring_unstalled_interval: Option<MedianInterval>,
    goal: &'static str,
    goal_met: Option<bool>,
    /// "met" or "not met" when the whole interval is on one side of the goal,
    /// "undecided" when it straddles it (null with too few rounds for an interval).
    goal_verdict_of_interval: Option<&'static str>,
    ring_rtt_us: Option<Percentiles>,
    lockstep_loop_latency_us: Option<Percentiles>,
    realtime_loop_latency_us: Option<Percentiles>,
    realtime_tick_jitter_us: Option<Percentiles>,
    realtime_commands_late: Option<u64>,
}

/// One round: the bare ring, then the lockstep loop, back to back.
#[derive(Serialize)]
struct RoundReport<'a> {
    /// Whether the ring ran before the lockstep loop in this round (odd rounds).
    ring_first: bool,
    ring: Stage<'a, RingNumbers>,
    lockstep: Stage<'a, LoopNumbers>,
    /// Share of each phase's wall time the hypervisor took from the loop's core
    /// (`/proc/stat` steal; null where it cannot be read).
    ring_steal_fraction: Option<f64>,
    lockstep_steal_fraction: Option<f64>,
    lockstep_over_ring: Option<f64>,
    lockstep_over_ring_unstolen: Option<f64>,
    lockstep_over_ring_unstalled: Option<f64>,
}

/// What `--out` receives.
#[derive(Serialize)]
struct BenchReport<'a> {
    bench: &'static str,
    started: String,
    cores: usize,
    options: BenchOptions,
    comparison: Comparison,
    rounds: Vec<RoundReport<'a>>,
    realtime: Stage<'a, LoopNumbers>,
}

/// One phase's outcome, its load average before and the steal during it.
struct Phase<T> {
    outcome: Result<T, BenchError>,
    load: Option<[f64; 3]>,
    steal_fraction: Option<f64>,
}

/// Runs `f` and measures the share of its wall time stolen from the loop's core.
fn phase<T>(
    steal: &mut Option<crate::steal::StealClock>,
    f: impl FnOnce() -> Result<T, BenchError>,
) -> Phase<T> {
    let load = load_average();
    if let Some(s) = steal.as_mut() {
        s.sample();
    }
    let started = Instant::now();
    let outcome = f();
    let wall_s = started.elapsed().as_secs_f64();
    let steal_fraction = steal
        .as_mut()
        .map(|s| s.sample() as f64 / 1e9 / wall_s.max(1e-9));
    Phase {
        outcome,
        load,
        steal_fraction,
    }
}

/// A rate counted per second the core really had: `rate / (1 - stolen share)`.
fn unstolen(rate: f64, steal_fraction: Option<f64>) -> Option<f64> {
    steal_fraction
        .filter(|f| *f < 1.0)
        .map(|f| rate / (1.0 - f))
}

/// Whether round `round` (from 1) runs the ring before the lockstep loop: odd rounds
/// do, even rounds run it after, so that a host that slows down or speeds up through
/// the bench favours neither.
fn ring_first(round: u32) -> bool {
    round % 2 == 1
}

/// One round's lockstep-over-ring ratios.
struct RoundRatios {
    /// Cycles per second of wall time over round trips per second: the goal's.
    raw: Option<f64>,
    /// Each rate per second the loop's core really had.
    unstolen: Option<f64>,
    /// Each phase's unstalled rate ([`StallReport::unstalled_per_s`]).
    unstalled: Option<f64>,
}

impl RoundRatios {
    fn of(ring: &Phase<RingNumbers>, lockstep: &Phase<LoopNumbers>) -> Self {
        let (Ok(r), Ok(l)) = (&ring.outcome, &lockstep.outcome) else {
            return Self {
                raw: None,
                unstolen: None,
                unstalled: None,
            };
        };
        let over = |l: f64, r: f64| (r > 0.0).then(|| l / r);
        Self {
            raw: over(l.cycles_per_s, r.round_trips_per_s),
            unstolen: unstolen(l.cycles_per_s, lockstep.steal_fraction)
                .zip(unstolen(r.round_trips_per_s, ring.steal_fraction))
                .and_then(|(l, r)| over(l, r)),
            unstalled: l
                .cycle_stalls
                .and_then(|s| s.unstalled_per_s)
                .zip(r.cycle_stalls.and_then(|s| s.unstalled_per_s))
                .and_then(|(l, r)| over(l, r)),
        }
    }
}

/// The index of the median of `values` (the lower one of an even count).
fn median_index(values: &[(usize, f64)]) -> Option<usize> {
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| a.1.total_cmp(&b.1));
    sorted.get(sorted.len().saturating_sub(1) / 2).map(|v| v.0)
}

/// A distribution-free confidence interval for the median of some values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MedianInterval {
    pub low: f64,
    pub high: f64,
    /// The chance that an interval so chosen holds the true median (at least the
    /// confidence asked; exact for continuous values).
    pub coverage: f64,
}

impl MedianInterval {
    /// "met" or "not met" when the whole interval is on one side of `goal`, else
    /// "undecided".
    pub fn verdict(&self, goal: f64) -> &'static str {
        if self.low >= goal {
            "met"
        } else if self.high < goal {
            "not met"
        } else {
            "undecided"
        }
    }
}

/// The interval from the k-th smallest to the k-th largest of `values`, k the largest
/// for which fewer than k of them fall below the true median with a chance of at most
/// `(1 - confidence) / 2` (a binomial with p = 1/2; no assumption about how the values
/// are distributed). `None` for too few values (under 6 for 95%), a NaN among them, or
/// a confidence outside (0, 1).
pub fn median_interval(values: &[f64], confidence: f64) -> Option<MedianInterval> {
    if !(confidence > 0.0 && confidence < 1.0) || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let n = values.len();
    let tail = (1.0 - confidence) / 2.0;
    // P(X <= j) for X ~ Binomial(n, 1/2), j = 0, 1, ...: the chance that at most j
    // values fall below the median. k - 1 is the largest j with P <= tail. The terms
    // in logarithms: 2^-n underflows beyond n = 1074.
    let mut ln_pmf = n as f64 * 0.5f64.ln();
    let mut cdf = 0.0;
    let mut k = 0;
    let mut outside = 0.0;
    for j in 0..n / 2 {
        cdf += ln_pmf.exp();
        if cdf > tail {
            break;
        }
        k = j + 1;
        outside = cdf;
        ln_pmf += ((n - j) as f64 / (j + 1) as f64).ln();
    }
    if k == 0 {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    Some(MedianInterval {
        low: sorted[k - 1],
        high: sorted[n - k],
        coverage: 1.0 - 2.0 * outside,
    })
}

/// The line that gives `interval` of the median over `values` ("rounds", "runs") and
/// the goal's verdict on it, followed by `if_undecided` when it straddles the goal.
fn interval_line(interval: Option<MedianInterval>, values: &str, if_undecided: &str) -> String {
    let Some(i) = interval else {
        return format!(
            "  too few {values} for a {:.0}% interval of the median (6 at least)",
            MEDIAN_CONFIDENCE * 1e2
        );
    };
    let verdict = i.verdict(GOAL_RATIO);
    let hint = if verdict == "undecided" {
        if_undecided
    } else {
        ""
    };
    format!(
        "  the median's {:.1}% interval over the {values}: {:.3} to {:.3}; judged on it, the goal is {verdict}{hint}",
        i.coverage * 1e2,
        i.low,
        i.high,
    )
}

fn default_out() -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now())
        .to_string()
        .replace(':', "-");
    let base = Path::new("runs").join(format!("bench-{stamp}"));
    let mut path = base.with_extension("json");
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = PathBuf::from(format!("{}-{n}.json", base.display()));
    }
    path
}

/// Groups digits by thousands: 62813 -> "62,813".
fn thousands(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    let digits = format!("{:.0}", v.abs());
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    if v < 0.0 {
        format!("-{out}")
    } else {
        out
    }
}

fn table_row(label: &str, rate: Option<f64>, p: Option<&Percentiles>) -> String {
    let rate = rate.map_or_else(|| "-".to_owned(), thousands);
    match p {
        Some(p) => format!(
            "  {label:<28} {rate:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10}",
            p.p50_us,
            p.p99_us,
            p.p999_us,
            p.max_us,
            thousands(p.count as f64)
        ),
        None => format!(
            "  {label:<28} {rate:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
            "-", "-", "-", "-", "-"
        ),
    }
}

fn failed_row(label: &str, e: &BenchError) -> String {
    format!("  {label:<28} FAILED: {e}")
}

fn loop_label(mode: &str, n: &LoopNumbers) -> String {
    format!("{mode} loop, {} s", n.duration_s)
}

fn load_text(load: Option<[f64; 3]>) -> String {
    load.map_or_else(|| "?".to_owned(), |l| format!("{:.2}", l[0]))
}

/// `supervisor bench`.
pub fn run(args: &BenchArgs) -> Result<u8, BenchError> {
    if !args.pool.is_empty() {
        return pool::run(&args.pool, args.out.as_deref());
    }
    check_args(args)?;
    let lockstep_scenario = paper_scenario("lockstep-duration", args.lockstep_duration)?;
    let realtime_scenario = if args.skip_realtime {
        None
    } else {
        Some(paper_scenario("realtime-duration", args.realtime_duration)?)
    };
    let out = args.out.clone().unwrap_or_else(default_out);
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io_error(parent))?;
    }
    // Before anything pins this process to one core.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let scratch =
        Scratch(std::env::temp_dir().join(format!("quadloop-{}", spawn::new_run_id("bench"))));

    let mut ring_options = RunOptions::defaults(Mode::Lockstep);
    // The runs' directories are scratch, removed after: figures would be drawn for no one.
    ring_options.plots = false;
    if args.no_rt {
        ring_options.rt_priority = None;
    }
    let options_for = |mode: Mode| RunOptions {
        mode,
        ..ring_options.clone()
    };
    let mut steal = crate::steal::StealClock::new(ring_options.placement.loop_cores());

    let started = std::time::SystemTime::now();
    let mut rounds: Vec<(Phase<RingNumbers>, Phase<LoopNumbers>)> = Vec::new();
    for round in 1..=args.rounds {
        let ring_phase = |steal: &mut Option<crate::steal::StealClock>| {
            eprintln!(
                "bench: round {round} of {}: bare ring, {} s ...",
                args.rounds, args.ring_seconds
            );
            phase(steal, || {
                run_ring(&ring_options, args.ring_seconds, &scratch.0.join("ring"))
            })
        };
        let early_ring = ring_first(round).then(|| ring_phase(&mut steal));
        eprintln!(
            "bench: round {round} of {}: lockstep loop, {} s simulated ...",
            args.rounds, args.lockstep_duration
        );
        let lockstep = phase(&mut steal, || {
            run_loop(&lockstep_scenario, &options_for(Mode::Lockstep), &scratch.0)
        });
        let ring = match early_ring {
            Some(ring) => ring,
            None => ring_phase(&mut steal),
        };
        rounds.push((ring, lockstep));
    }
    let realtime = realtime_scenario.as_ref().map(|s| {
        eprintln!("bench: realtime loop, {} s ...", args.realtime_duration);
        phase(&mut steal, || {
            run_loop(s, &options_for(Mode::Realtime), &scratch.0)
        })
    });
    drop(scratch);

    let ratios: Vec<RoundRatios> = rounds
        .iter()
        .map(|(ring, lockstep)| RoundRatios::of(ring, lockstep))
        .collect();
    let column = |pick: fn(&RoundRatios) -> Option<f64>| -> Vec<(usize, f64)> {
        ratios
            .iter()
            .enumerate()
            .filter_map(|(i, r)| pick(r).map(|v| (i, v)))
            .collect()
    };
    // The goal's ratio is the unstalled one: the kernel throttles a core kept busy
    // by SCHED_FIFO for 50 ms once 950 ms of a 1 s period are used, which a 2 s ring
    // phase always pays and a ~1.2 s lockstep phase, starting into a fresh budget,
    // mostly does not; the raw ratio then favours the loop by about 3%.
    let valid = column(|r| r.unstalled);
    let median = median_index(&valid);
    let median_ring = median.and_then(|i| rounds[i].0.outcome.as_ref().ok());
    let median_lockstep = median.and_then(|i| rounds[i].1.outcome.as_ref().ok());
    let ratio = median.and_then(|i| ratios[i].unstalled);
    let interval = median_interval(
        &valid.iter().map(|v| v.1).collect::<Vec<_>>(),
        MEDIAN_CONFIDENCE,
    );
    let median_of = |pick: fn(&RoundRatios) -> Option<f64>| {
        median_index(&column(pick)).and_then(|i| pick(&ratios[i]))
    };
    let ratio_raw = median_of(|r| r.raw);
    let ratio_unstolen = median_of(|r| r.unstolen);
    let realtime_ok = realtime.as_ref().and_then(|r| r.outcome.as_ref().ok());

    // The table.
    let rt_text = match ring_options.rt_priority {
        Some(p) => format!("SCHED_FIFO {p} asked"),
        None => "default scheduling (--no-rt)".to_owned(),
    };
    let core_text = |c: Option<usize>| c.map_or_else(|| "any".to_owned(), |c| c.to_string());
    println!(
        "quadloop bench: {cores} cores; loop on core {}, supervisor on core {}; {rt_text}",
        core_text(ring_options.placement.roles[0]),
        core_text(ring_options.placement.supervisor),
    );
    let percent = |f: Option<f64>| f.map_or_else(|| "?".to_owned(), |f| format!("{:.1}%", f * 1e2));
    let ratio_text = |r: Option<f64>| r.map_or_else(|| "-".to_owned(), |r| format!("{r:.3}"));
    println!(
        "  {:<6} {:>12} {:>12} {:>7} {:>11} {:>15} {:>15} {:>13} {:>16} {:>6}",
        "round",
        "ring /s",
        "lockstep /s",
        "ratio",
        "ring steal",
        "lockstep steal",
        "ratio unstolen",
        "ring stalls",
        "ratio unstalled",
        "load"
    );
    for (i, ((ring, lockstep), r)) in rounds.iter().zip(&ratios).enumerate() {
        let rate = |o: Option<f64>| o.map_or_else(|| "FAILED".to_owned(), thousands);
        let stalled_ms = |s: Option<StallReport>| {
            s.map_or_else(
                || "?".to_owned(),
                |s| format!("{:.0} ms", s.stalled_s * 1e3),
            )
        };
        println!(
            "  {:<6} {:>12} {:>12} {:>7} {:>11} {:>15} {:>15} {:>13} {:>16} {:>6}",
            i + 1,
            rate(ring.outcome.as_ref().ok().map(|r| r.round_trips_per_s)),
            rate(lockstep.outcome.as_ref().ok().map(|l| l.cycles_per_s)),
            ratio_text(r.raw),
            percent(ring.steal_fraction),
            percent(lockstep.steal_fraction),
            ratio_text(r.unstolen),
            format!(
                "{} / {}",
                stalled_ms(ring.outcome.as_ref().ok().and_then(|r| r.cycle_stalls)),
                stalled_ms(lockstep.outcome.as_ref().ok().and_then(|l| l.cycle_stalls))
            ),
            ratio_text(r.unstalled),
            load_text(ring.load),
        );
    }
    for (label, e) in rounds
        .iter()
        .flat_map(|(r, l)| {
            [
                r.outcome.as_ref().err().map(|e| ("bare ring", e)),
                l.outcome.as_ref().err().map(|e| ("lockstep loop", e)),
            ]
        })
        .flatten()
    {
        println!("{}", failed_row(label, e));
    }
    println!(
        "  latency: ring = A's measurement published -> A's command received; loops = measurement published -> command at the plant"
    );
    println!(
        "  {:<28} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "", "per s", "p50 us", "p99 us", "p99.9 us", "max us", "samples"
    );
    if let (Some(r), Some(l)) = (median_ring, median_lockstep) {
        println!(
            "{}",
            table_row(
                &format!("bare ring, {} s (median)", args.ring_seconds),
                Some(r.round_trips_per_s),
                Some(&r.rtt_us)
            )
        );
        println!(
            "{}",
            table_row(
                &format!("{} (median)", loop_label("lockstep", l)),
                Some(l.cycles_per_s),
                Some(&l.loop_latency_us)
            )
        );
    }
    match realtime.as_ref().map(|r| &r.outcome) {
        Some(Ok(l)) => println!(
            "{}",
            table_row(
                &format!("realtime loop, {} s @ 1 kHz", l.duration_s),
                Some(l.cycles_per_s),
                Some(&l.loop_latency_us)
            )
        ),
        Some(Err(e)) => println!("{}", failed_row("realtime loop", e)),
        None => println!("  {:<28} skipped", "realtime loop"),
    }
    if let Some(ratio) = ratio {
        println!(
            "  lockstep cycles/s over ring round trips/s, unstalled cycles, median of {} rounds: {ratio:.3} (goal: within 10%, >= {GOAL_RATIO}): {}; medians of the raw ratio {}, per unstolen second {}",
            valid.len(),
            if ratio >= GOAL_RATIO { "met" } else { "NOT met" },
            ratio_text(ratio_raw),
            ratio_text(ratio_unstolen),
        );
        println!(
            "{}",
            interval_line(
                interval,
                "rounds",
                " (one run's rounds share the host's moment: pool several runs with `supervisor bench --pool`)"
            )
        );
    }
    if let Some(r) = median_ring {
        println!(
            "  median ring: {} round trips in {:.3} s, {} of them over 1 ms ({:.1} ms together)",
            thousands(r.round_trips as f64),
            r.measured_s,
            r.cycle_stalls.map_or(0, |s| s.stalls_over_1ms),
            r.cycle_stalls.map_or(0.0, |s| s.stalled_s) * 1e3
        );
    }
    if let Some(l) = median_lockstep {
        println!(
            "  median lockstep: {} cycles, {:.3} s from the first measurement to the last ({:.3} s of wall time), {} of them over 1 ms ({:.1} ms together)",
            thousands(l.cycles_completed as f64),
            l.cycle_stalls.map_or(0.0, |s| s.window_s),
            l.wall_time_s,
            l.cycle_stalls.map_or(0, |s| s.stalls_over_1ms),
            l.cycle_stalls.map_or(0.0, |s| s.stalled_s) * 1e3
        );
    }
    if let Some(l) = realtime_ok {
        if let Some(j) = &l.tick_jitter_us {
            println!(
                "  realtime tick jitter: p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us; commands late: {} of {} cycles; steal {}",
                j.p50_us,
                j.p99_us,
                j.p999_us,
                j.max_us,
                l.commands_late.map_or_else(|| "?".to_owned(), |n| n.to_string()),
                l.cycles_completed,
                percent(realtime.as_ref().and_then(|r| r.steal_fraction)),
            );
        }
    }
    let incomplete = rounds
        .iter()
        .filter_map(|(_, l)| l.outcome.as_ref().ok())
        .chain(realtime_ok)
        .filter(|l| l.end != "completed");
    for l in incomplete {
        println!("  {} loop did not complete: {}", l.mode.as_str(), l.end);
    }

    // The JSON.
    let report = BenchReport {
        bench: pool::REPORT_KIND,
        started: humantime::format_rfc3339_seconds(started).to_string(),
        cores,
        options: BenchOptions {
            ring_seconds: args.ring_seconds,
            ring_warmup_round_trips: RING_WARMUP_ROUND_TRIPS,
            lockstep_duration_s: args.lockstep_duration,
            realtime_duration_s: args.realtime_duration,
            rounds: args.rounds,
            skip_realtime: args.skip_realtime,
            preset: "paper",
            rate_hz: RATE_HZ,
            rt_priority: ring_options.rt_priority,
            cores: {
                let p = ring_options.placement;
                [p.roles[0], p.roles[1], p.roles[2], p.supervisor]
            },
        },
        comparison: Comparison {
            median_round: median,
            ring_round_trips_per_s: median_ring.map(|r| r.round_trips_per_s),
            lockstep_cycles_per_s: median_lockstep.map(|l| l.cycles_per_s),
            lockstep_over_ring: ratio_raw,
            lockstep_over_ring_unstolen: ratio_unstolen,
            lockstep_over_ring_unstalled: ratio,
            goal: "lockstep cycles/s within 10% of the bare ring's round trips/s, each over its unstalled cycles (median round's ratio >= 0.9)",
            lockstep_over_ring_unstalled_interval: interval,
            goal_met: ratio.map(|r| r >= GOAL_RATIO),
            goal_verdict_of_interval: interval.map(|i| i.verdict(GOAL_RATIO)),
            ring_rtt_us: median_ring.map(|r| r.rtt_us),
            lockstep_loop_latency_us: median_lockstep.map(|l| l.loop_latency_us),
            realtime_loop_latency_us: realtime_ok.map(|l| l.loop_latency_us),
            realtime_tick_jitter_us: realtime_ok.and_then(|l| l.tick_jitter_us),
            realtime_commands_late: realtime_ok.and_then(|l| l.commands_late),
        },
        rounds: rounds
            .iter()
            .zip(&ratios)
            .enumerate()
            .map(|(i, ((ring, lockstep), r))| RoundReport {
                ring_first: ring_first(i as u32 + 1),
                ring: stage(&ring.outcome, ring.load),
                lockstep: stage(&lockstep.outcome, lockstep.load),
                ring_steal_fraction: ring.steal_fraction,
                lockstep_steal_fraction: lockstep.steal_fraction,
                lockstep_over_ring: r.raw,
                lockstep_over_ring_unstolen: r.unstolen,
                lockstep_over_ring_unstalled: r.unstalled,
            })
            .collect(),
        realtime: match &realtime {
            Some(p) => stage(&p.outcome, p.load),
            None => Stage::Skipped { skipped: true },
        },
    };
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| BenchError::Failed(format!("cannot serialize the results: {e}")))?;
    std::fs::write(&out, text + "\n").map_err(io_error(&out))?;
    println!("  wrote {}", out.display());

    let completed = |l: &Phase<LoopNumbers>| l.outcome.as_ref().is_ok_and(|l| l.end == "completed");
    let all_ok = rounds
        .iter()
        .all(|(r, l)| r.outcome.is_ok() && completed(l))
        && realtime.as_ref().is_none_or(completed);
    Ok(if all_ok {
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
            no_rt: false,
            out: None,
            pool: Vec::new(),
        }
    }

    /// A report as [`run`] writes it, with no rounds: for the readers of reports.
    pub(super) fn report_json(ratio: Option<f64>, interval: Option<MedianInterval>) -> String {
        let report = BenchReport {
            bench: pool::REPORT_KIND,
            started: "2026-12-15T09:29:18Z".to_owned(),
            cores: 2,
            options: BenchOptions {
                ring_seconds: 2.0,
                ring_warmup_round_trips: RING_WARMUP_ROUND_TRIPS,
                lockstep_duration_s: 100.0,
                realtime_duration_s: 10.0,
                rounds: 21,
                skip_realtime: true,
                preset: "paper",
                rate_hz: RATE_HZ,
                rt_priority: Some(80),
                cores: [Some(1), Some(1), Some(1), Some(0)],
            },
            comparison: Comparison {
                median_round: Some(0),
                ring_round_trips_per_s: None,
                lockstep_cycles_per_s: None,
                lockstep_over_ring: None,
                lockstep_over_ring_unstolen: None,
                lockstep_over_ring_unstalled: ratio,
                lockstep_over_ring_unstalled_interval: interval,
                goal: "",
                goal_met: None,
                goal_verdict_of_interval: None,
                ring_rtt_us: None,
                lockstep_loop_latency_us: None,
                realtime_loop_latency_us: None,
                realtime_tick_jitter_us: None,
                realtime_commands_late: None,
            },
            rounds: Vec::new(),
            realtime: Stage::Skipped { skipped: true },
        };
        serde_json::to_string_pretty(&report).unwrap_or_default()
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
    fn the_median_round_is_the_middle_ratio() {
        assert_eq!(median_index(&[(0, 0.9), (1, 0.7), (2, 0.8)]), Some(2));
        assert_eq!(median_index(&[(0, 0.9), (3, 0.7)]), Some(3));
        assert_eq!(median_index(&[]), None);
        // A phase that lost a fifth of its time to the hypervisor ran at 5/4 the rate
        // per second it really had.
        assert_eq!(unstolen(80.0, Some(0.2)), Some(100.0));
        assert_eq!(unstolen(80.0, None), None);
        assert_eq!(unstolen(80.0, Some(1.0)), None);
    }

    #[test]
    fn the_median_interval_is_the_binomial_order_statistics() {
        // 21 values: P(at most 5 of 21 below the median) = 27,896 / 2^21 = 0.0133, and
        // at most 6: 0.0392 > 0.025, so the 6th smallest to the 6th largest.
        let values: Vec<f64> = (1..=21).rev().map(f64::from).collect();
        let i = median_interval(&values, 0.95).expect("21 values");
        assert_eq!((i.low, i.high), (6.0, 16.0));
        assert!((i.coverage - (1.0 - 2.0 * 27_896.0 / 2_097_152.0)).abs() < 1e-12);
        // Six values: only the extremes, 1 - 2/64; five cannot give 95%.
        let six = median_interval(&[3.0, 1.0, 2.0, 6.0, 5.0, 4.0], 0.95).expect("6 values");
        assert_eq!(
            (six.low, six.high, six.coverage),
            (1.0, 6.0, 1.0 - 2.0 / 64.0)
        );
        assert_eq!(median_interval(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.95), None);
        assert_eq!(median_interval(&[], 0.95), None);
        let mut nan = values.clone();
        nan[3] = f64::NAN;
        assert_eq!(median_interval(&nan, 0.95), None);
        for confidence in [0.0, 1.0, f64::NAN] {
            assert_eq!(median_interval(&values, confidence), None, "{confidence}");
        }
        // Many values (where 2^-n underflows): 2,001 values 0..=2000 give the normal
        // approximation's 1000 -+ 1.96 sqrt(2001) / 2, about 956 to 1044.
        let many: Vec<f64> = (0..=2000).map(f64::from).collect();
        let wide = median_interval(&many, 0.95).expect("2,001 values");
        assert!((954.0..=958.0).contains(&wide.low), "{wide:?}");
        assert_eq!(wide.low + wide.high, 2000.0);
        // The verdict: only an interval wholly on one side decides.
        let at = |low, high| MedianInterval {
            low,
            high,
            coverage: 0.97,
        };
        assert_eq!(at(0.90, 0.95).verdict(0.9), "met");
        assert_eq!(at(0.85, 0.899).verdict(0.9), "not met");
        assert_eq!(at(0.885, 0.915).verdict(0.9), "undecided");
    }

    #[test]
    fn the_median_interval_holds_the_true_median_as_often_as_it_says() {
        use rand_core::{RngCore, SeedableRng};
        // Rounds from a skewed distribution whose median is known: exponential with
        // mean 1 has median ln 2.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut uniform = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let trials = 4000;
        let mut held = 0;
        let mut coverage = 0.0;
        for _ in 0..trials {
            let values: Vec<f64> = (0..21).map(|_| -(1.0 - uniform()).ln()).collect();
            let i = median_interval(&values, 0.95).expect("21 values");
            coverage = i.coverage;
            held += usize::from(i.low <= 2f64.ln() && 2f64.ln() <= i.high);
        }
        let seen = held as f64 / trials as f64;
        // 0.9734 stated; 4000 trials give a standard error of 0.0025.
        assert!(
            (seen - coverage).abs() < 0.01,
            "held {seen}, stated {coverage}"
        );
    }

    proptest::proptest! {
        #[test]
        fn the_median_interval_brackets_the_median_and_narrows_with_less_confidence(
            values in proptest::collection::vec(0.5f64..1.2, 6..100),
        ) {
            let wide = median_interval(&values, 0.95).expect("6 or more values");
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[(sorted.len() - 1) / 2];
            proptest::prop_assert!(wide.low <= median && median <= wide.high);
            proptest::prop_assert!(wide.coverage >= 0.95);
            if let Some(narrow) = median_interval(&values, 0.8) {
                proptest::prop_assert!(wide.low <= narrow.low && narrow.high <= wide.high);
                proptest::prop_assert!(narrow.coverage >= 0.8);
            }
        }
    }

    #[test]
    fn defaults_are_accepted() {
        assert!(check_args(&args()).is_ok());
        assert!(paper_scenario("lockstep-duration", 10.0).is_ok_and(|s| s.cycles == 10_000));
    }

    #[test]
    fn bad_durations_name_the_flag_the_value_and_what_is_accepted() {
        type Set = fn(&mut BenchArgs, f64);
        let cases: [(Set, &str, f64); 6] = [
            (|a, v| a.ring_seconds = v, "--ring-seconds", 0.0),
            (|a, v| a.ring_seconds = v, "--ring-seconds", -1.0),
            (|a, v| a.ring_seconds = v, "--ring-seconds", f64::NAN),
            (|a, v| a.lockstep_duration = v, "--lockstep-duration", 0.0),
            (|a, v| a.lockstep_duration = v, "--lockstep-duration", -2.5),
            (|a, v| a.realtime_duration = v, "--realtime-duration", 0.0),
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

    #[test]
    fn thousands_groups_digits() {
        assert_eq!(thousands(0.0), "0");
        assert_eq!(thousands(999.4), "999");
        assert_eq!(thousands(62813.0), "62,813");
        assert_eq!(thousands(1234567.0), "1,234,567");
    }

    #[test]
    fn ring_frames_answer_the_frame_they_derive_from() {
        let m = MeasurementFrame::new(7, 7, [0.0; 3], NO_SEQUENCE, FLAG_FINAL);
        let e = estimate_for(&m);
        let c = command_for(&e);
        assert_eq!((e.header.sequence, e.measurement_sequence), (7, 7));
        assert_eq!((c.header.sequence, c.estimate_sequence), (7, 7));
        assert_ne!(c.header.flags & FLAG_FINAL, 0);
        let mut counters = frames::FrameCounters::default();
        assert!(counters.check(&c).is_ok());
    }
}
