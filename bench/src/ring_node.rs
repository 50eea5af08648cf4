//! A node of the bare ring (`ring-node`): A publishes measurements and
//! times the round trips, B answers each measurement with an estimate, C each
//! estimate with a command. B and C are [`bus::StageLoop`]s, as the estimator and the
//! controller are, with an answer that does no mathematics. With `--rate`, A ticks
//! on a clock instead of starting each round trip at once ([`super::periodic`]).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use bus::{apply_scheduling, AllocationWindow, InputReport, LoopEnd, Stage, StageLoop};
use bus::{now_ns, Bus, Input, Output, RunId, SupervisorWatch, Topic};
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, Frame, FrameHeader, FrameKind, MeasurementFrame,
    RunCommand, FLAG_FINAL, NO_SEQUENCE,
};
use serde::Serialize;

use super::periodic::{carry_estimate_stamp, originate_on_clock, Clock, Ports};
use super::trips::{stop_requested, RoundTrips, ANSWER_TIMEOUT};
use super::{BenchError, RING_WARMUP_ROUND_TRIPS};
use quadloop_console::files::WriteError;
use scenario::exit;
use timing::histogram::{LatencyHistogram, StallCount};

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

    pub(super) fn node_name(self) -> &'static str {
        match self {
            RingRole::A => "ring-a",
            RingRole::B => "ring-b",
            RingRole::C => "ring-c",
        }
    }
}

/// `ring-node`'s flags (the bench passes exactly these).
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
    /// Round trips before measuring (used by A); with `--rate`, the first ticks whose
    /// cycles are not judged.
    #[arg(long, default_value_t = RING_WARMUP_ROUND_TRIPS)]
    pub warmup: u64,
    /// Tick at this rate, Hz: A publishes each measurement on an absolute-clock tick,
    /// as the realtime plant does, for `--seconds` x rate ticks, and C carries the
    /// estimate's stamp to A (the periodic ring). Without it A starts each round trip
    /// as soon as the last one is answered.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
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

/// What a ring node writes at exit.
#[derive(Debug, Serialize)]
struct RingNodeReport {
    role: RingRole,
    #[serde(flatten)]
    run: NodeRun,
    scheduling: bus::Scheduling,
}

/// How a node's run went: its report but for its role and scheduling.
#[derive(Debug, Serialize)]
struct NodeRun {
    /// Completed, stopped, upstream gone (B and C: failsafe on a failsafe command,
    /// which the bench does not send).
    end: LoopEnd,
    /// Frames this node published.
    published: u64,
    #[serde(flatten)]
    round_trips: RoundTrips,
    input: InputReport,
    /// Heap allocations inside the loop (null when the allocator does not count).
    loop_allocations: Option<u64>,
}

/// How long a node waits for the go before it gives up.
const NODE_GO_TIMEOUT: Duration = Duration::from_secs(60);
/// How long B and C wait for a frame once running before they give up.
const NODE_IDLE_TIMEOUT: Duration = Duration::from_secs(30);

fn no_go() -> BenchError {
    BenchError::Failed(format!("no run command within {NODE_GO_TIMEOUT:?}"))
}

/// Refuses a length or a rate that gives A nothing to do.
fn check_node_args(args: &RingNodeArgs) -> Result<(), BenchError> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(BenchError::BadFlag(format!(
            "`--seconds` = {}: give a number of seconds greater than 0",
            args.seconds
        )));
    }
    if let Some(rate) = args.rate.filter(|r| !(r.is_finite() && *r > 0.0)) {
        return Err(BenchError::BadFlag(format!(
            "`--rate` = {rate}: give a rate in Hz greater than 0"
        )));
    }
    if clock_of(args).is_some_and(|c| c.ticks == 0) {
        return Err(BenchError::BadFlag(format!(
            "`--seconds` = {} at `--rate` = {}: no tick; give a longer time or a higher rate",
            args.seconds,
            args.rate.unwrap_or_default()
        )));
    }
    Ok(())
}

/// `ring-node`: one node of the bare ring.
pub fn ring_node(args: &RingNodeArgs) -> Result<u8, BenchError> {
    // A ring node is of no use without the bench that started it.
    // SAFETY: prctl(PR_SET_PDEATHSIG, signal) takes plain integers.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    check_node_args(args)?;
    let role = args.role;
    let scheduling = apply_scheduling(role.node_name(), args.core, args.rt_priority);
    let run = RunId::new(&args.run_id)?;
    let bus = Bus::join(&run, role.node_name())?;
    // Polled, as in the loop: a run command wakes a node through its input.
    let control = bus.polled_input::<ControlFrame>(Topic::Control, 8)?;
    let run = match role {
        RingRole::A => originator(&bus, control, args)?,
        RingRole::B => forwarder(
            &bus,
            control,
            Topic::Measurement,
            Topic::Estimate,
            estimate_for,
        )?,
        RingRole::C if args.rate.is_some() => {
            forwarder(&bus, control, Topic::Estimate, Topic::Command, |e| {
                carry_estimate_stamp(command_for(e), e)
            })?
        }
        RingRole::C => forwarder(&bus, control, Topic::Estimate, Topic::Command, command_for)?,
    };
    let report = RingNodeReport {
        role,
        run,
        scheduling,
    };
    if let Some(path) = &args.report {
        bus::write_report(path, &report).map_err(WriteError::at(path))?;
    }
    Ok(exit::COMPLETED)
}

// ---------------------------------------------------------------------------------
// B and C.
// ---------------------------------------------------------------------------------

/// B or C as a stage: answers every input frame with `answer(frame)`, done on the
/// final one.
struct Forwarder<A> {
    answer: A,
    published: u64,
    /// When the ports were open: the go is awaited from here.
    opened: Instant,
    /// The first turn without a frame since frames last came, and the frames published
    /// by then.
    silent_since: Option<(Instant, u64)>,
}

impl<I: Frame, O: Frame, A: Fn(&I) -> O> Stage<I, O> for Forwarder<A> {
    type Error = BenchError;
    const PRODUCER: &'static str = "upstream";

    fn step(&mut self, input: &I, output: &Output<O>) -> Result<Option<LoopEnd>, BenchError> {
        output.publish(&mut (self.answer)(input))?;
        self.published += 1;
        Ok((input.header().flags & FLAG_FINAL != 0).then_some(LoopEnd::Completed))
    }

    fn idle(&mut self, running: bool) -> Result<(), BenchError> {
        if !running {
            if self.opened.elapsed() > NODE_GO_TIMEOUT {
                return Err(no_go());
            }
            return Ok(());
        }
        match self.silent_since {
            Some((since, published)) if published == self.published => {
                if since.elapsed() > NODE_IDLE_TIMEOUT {
                    return Err(BenchError::Failed(format!(
                        "no frame for {NODE_IDLE_TIMEOUT:?} after {published} frames"
                    )));
                }
            }
            // The first silent turn, or frames came since the last one: the silence
            // starts now.
            _ => self.silent_since = Some((Instant::now(), self.published)),
        }
        Ok(())
    }
}

/// B or C as a whole: opens `from` and `to` and forwards with `answer` from the go to
/// the end.
fn forwarder<I: Frame, O: Frame>(
    bus: &Bus,
    control: Input<ControlFrame>,
    from: Topic,
    to: Topic,
    answer: impl Fn(&I) -> O,
) -> Result<NodeRun, BenchError> {
    let input = bus.input::<I>(from, 64)?;
    // Bare: no tap, as the ring has no supervisor to copy frames to.
    let output = bus.output::<O>(to)?;
    let mut ports = StageLoop::new(input, output, control, SupervisorWatch::of(bus.run()));
    let mut stage = Forwarder {
        answer,
        published: 0,
        opened: Instant::now(),
        silent_since: None,
    };
    let end = ports.run(&mut stage)?;
    Ok(NodeRun {
        end,
        published: stage.published,
        round_trips: RoundTrips::none(),
        input: InputReport::from(&ports.input.counters),
        loop_allocations: ports.loop_allocations(),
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

// ---------------------------------------------------------------------------------
// A.
// ---------------------------------------------------------------------------------

/// A as a whole: opens its ports, waits for the go, then times the round trips.
fn originator(
    bus: &Bus,
    mut control: Input<ControlFrame>,
    args: &RingNodeArgs,
) -> Result<NodeRun, BenchError> {
    let measurements = bus.output::<MeasurementFrame>(Topic::Measurement)?;
    let mut commands = bus.input::<CommandFrame>(Topic::Command, 64)?;
    let (end, published, round_trips, loop_allocations) =
        if wait_for_run(&mut commands, &mut control)? {
            let window = AllocationWindow::open();
            let (end, published, trips) = match clock_of(args) {
                Some(clock) => {
                    let ports = Ports {
                        measurements: &measurements,
                        commands: &mut commands,
                        control: &mut control,
                    };
                    originate_on_clock(ports, &clock)?
                }
                None => originate(
                    &measurements,
                    &mut commands,
                    &mut control,
                    args.seconds,
                    args.warmup,
                )?,
            };
            (end, published, trips, window.close())
        } else {
            // Stopped before the go: nothing measured.
            let nothing = RoundTrips {
                cycle_stalls: Some(StallCount::default().report()),
                ..RoundTrips::none()
            };
            (LoopEnd::Stopped, 0, nothing, None)
        };
    Ok(NodeRun {
        end,
        published,
        round_trips,
        input: InputReport::from(&commands.counters),
        loop_allocations,
    })
}

/// A's clock, with `--rate`: `--seconds` x rate ticks, the first `--warmup` not judged.
fn clock_of(args: &RingNodeArgs) -> Option<Clock> {
    let rate_hz = args.rate?;
    Some(Clock {
        rate_hz,
        period_ns: quadloop_core::clock::period_ns(rate_hz),
        ticks: quadloop_core::clock::cycles(args.seconds, rate_hz) as u64,
        warmup_cycles: args.warmup,
    })
}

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
            return Err(no_go());
        }
        input.wait(Duration::from_millis(20))?;
    }
}

/// A: the round trips, timed; how they ended, the measurements published (the last
/// one unanswered on a stop) and what they measured.
fn originate(
    measurements: &Output<MeasurementFrame>,
    commands: &mut Input<CommandFrame>,
    control: &mut Input<ControlFrame>,
    seconds: f64,
    warmup: u64,
) -> Result<(LoopEnd, u64, RoundTrips), BenchError> {
    let window_ns = (seconds * 1e9) as u64;
    let mut rtt = LatencyHistogram::new();
    let mut sequence = 0u64;
    let mut applied = NO_SEQUENCE;
    // Publish time of the first measured round trip; receive time of the last.
    let mut first_ns: Option<u64> = None;
    let mut last_received_ns = 0u64;
    let mut cycles = StallCount::default();
    let (end, published) = loop {
        let last = first_ns.is_some_and(|f| last_received_ns >= f.saturating_add(window_ns));
        let flags = if last { FLAG_FINAL } else { 0 };
        let mut m = MeasurementFrame::new(sequence, sequence, [0.0; 3], applied, flags);
        measurements.publish(&mut m)?;
        let sent = m.header.publish_time_ns;
        if sequence >= warmup {
            cycles.mark(sent);
        }
        let Some(command) = wait_for_answer(commands, control, sequence, sent)? else {
            break (LoopEnd::Stopped, sequence + 1);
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
            break (LoopEnd::Completed, sequence);
        }
    };
    // `sequence`: the measurements answered.
    let round_trips = sequence.saturating_sub(warmup);
    let measured_s = first_ns.map_or(0.0, |f| last_received_ns.saturating_sub(f) as f64 / 1e9);
    let trips = RoundTrips {
        warmup_round_trips: warmup.min(published),
        round_trips,
        measured_s,
        round_trips_per_s: if measured_s > 0.0 {
            round_trips as f64 / measured_s
        } else {
            0.0
        },
        rtt: rtt.percentiles_us(),
        // The measured cycles (publish to publish), as the supervisor counts the
        // lockstep plant's from its measurements' stamps.
        cycle_stalls: Some(cycles.report()),
        periodic: None,
    };
    Ok((end, published, trips))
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

#[cfg(test)]
mod tests {
    use super::*;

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
