//! Fuzzing every frame consumer's validation (docs/reliability.md, Fuzzing): frames
//! made of arbitrary bytes, and valid frames with their header, numbers and sequence
//! mutated, checked by `frames::FrameCounters` directly and received through the bus's
//! consumers (`Input::receive`, `Observer::drain` direct and through a tap,
//! `Input::<ControlFrame>::latest_command`) over iceoryx2.
//!
//! Asserted on every case: no panic; each frame's verdict is the one an independent
//! model of the contract (docs/frames.md) gives, in its order of checks (magic, layout
//! version, kind, shape, finiteness, then the sequence after the last accepted one);
//! every rejection is counted under its reason (received = accepted + the rejections,
//! each reason's count the model's); the gaps and missing counts add up; a consumer
//! hands on exactly the accepted frames, in order.
//!
//! `QUADLOOP_FUZZ_CASES=N` runs N cases per target instead of the defaults.

mod common;

use std::time::{Duration, Instant};

use bus::{Bus, Topic};
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, Frame, FrameCounters, FrameHeader, MeasurementFrame,
    Rejection, SequenceCheck, TapBatch, Tappable, TruthFrame, LAYOUT_VERSION, MAGIC,
    TAP_BATCH_CAPACITY, VALID_ATTITUDE, VALID_POSITION, VALID_RATES,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

/// 32 bytes from the clock and the process, for a campaign's cases.
fn rand_seed() -> [u8; 32] {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mut seed = [0u8; 32];
    seed[..16].copy_from_slice(&now.to_le_bytes());
    seed[16..20].copy_from_slice(&std::process::id().to_le_bytes());
    seed
}

/// Cases per target: `QUADLOOP_FUZZ_CASES`, or `default`.
fn cases(default: u32) -> u32 {
    match std::env::var("QUADLOOP_FUZZ_CASES") {
        Ok(text) => text
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("QUADLOOP_FUZZ_CASES = {text:?}: give a whole number")),
        Err(_) => default,
    }
}

/// Runs `test` on `cases` inputs of `strategy` and reports how many ran and how long.
fn fuzz<S: Strategy>(
    target: &str,
    default_cases: u32,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) where
    S::Value: std::fmt::Debug,
{
    // The suite's default run is the same every time (no failure by chance in CI); a
    // campaign (`QUADLOOP_FUZZ_CASES` set) draws new cases each time.
    let rng = if std::env::var_os("QUADLOOP_FUZZ_CASES").is_some() {
        TestRng::from_seed(RngAlgorithm::ChaCha, &rand_seed())
    } else {
        TestRng::deterministic_rng(RngAlgorithm::ChaCha)
    };
    let config = Config {
        cases: cases(default_cases),
        failure_persistence: None,
        // Shrinking a slow case could take longer than the campaign.
        max_shrink_iters: 256,
        max_shrink_time: 60_000,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(config, rng);
    let started = Instant::now();
    let ran = std::cell::Cell::new(0u64);
    let slowest = std::cell::Cell::new(Duration::ZERO);
    let result = runner.run(&strategy, |input| {
        ran.set(ran.get() + 1);
        let started = Instant::now();
        let verdict = test(input);
        slowest.set(slowest.get().max(started.elapsed()));
        verdict
    });
    eprintln!(
        "fuzz {target}: {} cases in {:.1} s (the slowest {:.3} s)",
        ran.get(),
        started.elapsed().as_secs_f64(),
        slowest.get().as_secs_f64()
    );
    if let Err(e) = result {
        panic!("fuzz {target}: {e}");
    }
}

// ---------------------------------------------------------------------------------
// Frames from bytes, and the model of the contract.
// ---------------------------------------------------------------------------------

/// A frame type of the contract, with the model's own reading of its numbers.
trait Fuzzed: Frame {
    /// Every number the contract requires finite is (read field by field, as
    /// docs/frames.md states it, not through `Frame::is_finite`).
    fn model_finite(&self) -> bool;
    /// Counts and kinds inside are consistent.
    fn model_shape(&self) -> bool {
        true
    }
}

fn finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl Fuzzed for MeasurementFrame {
    fn model_finite(&self) -> bool {
        (self.valid & VALID_POSITION == 0 || finite(&self.position))
            && (self.valid & VALID_ATTITUDE == 0 || finite(&self.attitude))
            && (self.valid & VALID_RATES == 0 || finite(&self.attitude_rate))
            && finite(&self.applied_snap_command)
    }
}

impl Fuzzed for EstimateFrame {
    fn model_finite(&self) -> bool {
        self.chains.iter().all(|c| finite(c)) && self.interval_s.is_finite()
    }
}

impl Fuzzed for CommandFrame {
    fn model_finite(&self) -> bool {
        finite(&[
            self.tau1,
            self.tau1_dot,
            self.tau1_ddot,
            self.tau2,
            self.tau3,
        ]) && finite(&self.snap_command)
            && finite(&self.attitude_estimate)
    }
}

impl Fuzzed for TruthFrame {
    fn model_finite(&self) -> bool {
        finite(&self.state) && self.tau4.is_finite()
    }
}

impl Fuzzed for ControlFrame {
    fn model_finite(&self) -> bool {
        true
    }
    /// docs/frames.md: 1 arm, 2 run, 3 stop, 4 failsafe; any other command is malformed.
    fn model_shape(&self) -> bool {
        (1..=4).contains(&self.command)
    }
}

impl<F: Tappable + Fuzzed> Fuzzed for TapBatch<F> {
    /// The frames inside are checked one by one, as their topic's.
    fn model_finite(&self) -> bool {
        true
    }
    fn model_shape(&self) -> bool {
        (1..=TAP_BATCH_CAPACITY as u32).contains(&self.count) && self.frame_kind == F::KIND as u16
    }
}

/// `bytes` (at least a frame's size) read as a frame of type `F`.
fn from_bytes<F: Frame>(bytes: &[u8]) -> F {
    assert!(bytes.len() >= size_of::<F>());
    // SAFETY: every frame type is `#[repr(C)]` of integers and floats without padding
    // (frames/src/lib.rs asserts each size at compile time), so every bit pattern of its
    // size is a valid value; the read is unaligned and within `bytes`.
    unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<F>()) }
}

fn to_bytes<F: Frame>(frame: &F) -> Vec<u8> {
    // SAFETY: as in `from_bytes`: plain numbers without padding, read as bytes.
    unsafe { std::slice::from_raw_parts((frame as *const F).cast::<u8>(), size_of::<F>()) }.to_vec()
}

/// The model's verdict on `frame` after the last accepted sequence `last`.
fn model_verdict<F: Fuzzed>(frame: &F, last: Option<u64>) -> Result<SequenceCheck, Rejection> {
    let h = frame.header();
    if h.magic != MAGIC {
        return Err(Rejection::BadMagic);
    }
    if h.layout_version != LAYOUT_VERSION {
        return Err(Rejection::BadVersion);
    }
    if h.kind != F::KIND as u16 {
        return Err(Rejection::WrongKind);
    }
    if !frame.model_shape() {
        return Err(Rejection::BadShape);
    }
    if !frame.model_finite() {
        return Err(Rejection::NonFinite);
    }
    // Sequences only ever increase: a consumer never takes an older frame after a
    // newer one, and the first frame of a publisher is sequence 0.
    match last {
        None if h.sequence == 0 => Ok(SequenceCheck::First),
        None => Ok(SequenceCheck::Gap {
            missing: h.sequence,
        }),
        Some(last) if h.sequence <= last => Err(Rejection::StaleSequence),
        Some(last) if h.sequence == last + 1 => Ok(SequenceCheck::Next),
        Some(last) => Ok(SequenceCheck::Gap {
            missing: h.sequence - last - 1,
        }),
    }
}

/// The model's running counts, compared with a `FrameCounters` after every frame.
#[derive(Debug, Default)]
struct Model {
    last: Option<u64>,
    received: u64,
    accepted: u64,
    rejected: [u64; 6],
    missing: u64,
    gaps: u64,
    /// The sequences of the accepted frames, in order.
    accepted_sequences: Vec<u64>,
}

impl Model {
    fn take<F: Fuzzed>(&mut self, frame: &F) -> Result<SequenceCheck, Rejection> {
        let verdict = model_verdict(frame, self.last);
        self.received += 1;
        match verdict {
            Ok(check) => {
                self.accepted += 1;
                self.last = Some(frame.header().sequence);
                self.accepted_sequences.push(frame.header().sequence);
                if let SequenceCheck::Gap { missing } = check {
                    self.missing = self.missing.saturating_add(missing);
                    self.gaps += 1;
                }
            }
            Err(r) => {
                let i = Rejection::ALL.iter().position(|x| *x == r).unwrap_or(0);
                self.rejected[i] += 1;
            }
        }
        verdict
    }

    /// The counts agree with `counters`, which add up on their own too.
    fn agrees(&self, counters: &FrameCounters) -> Result<(), TestCaseError> {
        prop_assert_eq!(counters.received, self.received);
        prop_assert_eq!(counters.accepted, self.accepted);
        prop_assert_eq!(counters.rejected, self.rejected);
        prop_assert_eq!(counters.missing, self.missing);
        prop_assert_eq!(counters.gaps, self.gaps);
        prop_assert_eq!(
            counters.received,
            counters.accepted + counters.rejected_total(),
            "a frame neither accepted nor counted as rejected"
        );
        let by_reason: u64 = counters.rejected_by_reason().map(|(_, n)| n).sum();
        prop_assert_eq!(by_reason, counters.rejected_total());
        Ok(())
    }
}

// ---------------------------------------------------------------------------------
// The generators.
// ---------------------------------------------------------------------------------

/// Floats at every edge, and the non-finite ones.
const EDGE_FLOATS: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e300,
    -1e300,
    1e-300,
    5e-324,
    f64::MAX,
    f64::MIN,
    f64::NAN,
    -f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
];

/// How a case's next sequence relates to the previous frame's.
#[derive(Debug, Clone, Copy)]
enum SequenceStep {
    Next,
    Same,
    Back(u64),
    Jump(u64),
    Absolute(u64),
}

fn sequence_step() -> impl Strategy<Value = SequenceStep> {
    prop_oneof![
        6 => Just(SequenceStep::Next),
        1 => Just(SequenceStep::Same),
        1 => (1u64..10).prop_map(SequenceStep::Back),
        2 => prop_oneof![1u64..10, Just(1u64 << 40)].prop_map(SequenceStep::Jump),
        // Sequence u64::MAX too: nothing after it is next
        // (`a_sequence_after_the_largest_is_stale_not_next`).
        1 => prop_oneof![Just(0u64), Just(u64::MAX - 1), Just(u64::MAX), any::<u64>()]
            .prop_map(SequenceStep::Absolute),
    ]
}

/// One corruption of a valid frame's bytes.
#[derive(Debug, Clone)]
enum Corruption {
    Magic(u32),
    Version(u16),
    Kind(u16),
    /// The 8 bytes at a float-sized slot after the header set to this float.
    Float(usize, f64),
    /// The 4 bytes at a word-sized slot after the header (flags, counts, kinds).
    Word(usize, u32),
    /// A byte anywhere.
    Byte(usize, u8),
}

fn corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        1 => prop_oneof![Just(0u32), Just(MAGIC.swap_bytes()), any::<u32>()].prop_map(Corruption::Magic),
        1 => prop_oneof![Just(0u16), Just(LAYOUT_VERSION - 1), Just(LAYOUT_VERSION + 1), any::<u16>()]
            .prop_map(Corruption::Version),
        1 => prop_oneof![1u16..=6, any::<u16>()].prop_map(Corruption::Kind),
        4 => (0usize..4096, proptest::sample::select(EDGE_FLOATS)).prop_map(|(i, f)| Corruption::Float(i, f)),
        1 => (0usize..4096, prop_oneof![Just(0u32), Just(1), Just(7), Just(128), Just(129), Just(u32::MAX), any::<u32>()])
            .prop_map(|(i, w)| Corruption::Word(i, w)),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Corruption::Byte(i, b)),
    ]
}

/// One frame of a case: made of arbitrary bytes, or a valid frame at the next
/// sequence with some corruptions.
#[derive(Debug, Clone)]
enum FrameSpec {
    Bytes(Vec<u8>),
    Valid(SequenceStep, Vec<Corruption>),
}

fn frame_spec(max_bytes: usize) -> impl Strategy<Value = FrameSpec> {
    prop_oneof![
        1 => proptest::collection::vec(any::<u8>(), max_bytes).prop_map(FrameSpec::Bytes),
        4 => (sequence_step(), proptest::collection::vec(corruption(), 0..3))
            .prop_map(|(s, c)| FrameSpec::Valid(s, c)),
    ]
}

/// A valid frame of type `F` at `sequence`: zeros but for its header (and, for a tap
/// batch, one frame inside).
trait Blank: Fuzzed {
    fn valid(sequence: u64) -> Self;
}

fn valid_of<F: Frame>(sequence: u64) -> F {
    let zero = vec![0u8; size_of::<F>()];
    let mut frame: F = from_bytes(&zero);
    *frame.header_mut() = FrameHeader::new(F::KIND, sequence, sequence * 1_000_000, 0);
    frame
}

macro_rules! blank {
    ($($t:ty),*) => {$(
        impl Blank for $t {
            fn valid(sequence: u64) -> Self {
                valid_of(sequence)
            }
        }
    )*};
}
blank!(
    MeasurementFrame,
    EstimateFrame,
    CommandFrame,
    TruthFrame,
    ControlFrame
);

impl<F: Tappable + Fuzzed> Blank for TapBatch<F> {
    fn valid(sequence: u64) -> Self {
        let mut batch = TapBatch::<F>::empty();
        batch.header.sequence = sequence;
        let mut inner = valid_of::<F>(0);
        inner.header_mut().sequence = 0;
        batch.push(&inner, u64::MAX);
        batch
    }
}

/// The frames of one case, built in order (each valid one's sequence from the one
/// before).
fn build<F: Blank>(specs: &[FrameSpec]) -> Vec<F> {
    let mut previous: u64 = 0;
    let mut first = true;
    specs
        .iter()
        .map(|spec| match spec {
            FrameSpec::Bytes(bytes) => {
                let mut padded = bytes.clone();
                padded.resize(size_of::<F>().max(bytes.len()), 0);
                from_bytes::<F>(&padded)
            }
            FrameSpec::Valid(step, corruptions) => {
                let sequence = match (first, step) {
                    (true, SequenceStep::Absolute(s)) => *s,
                    (true, _) => 0,
                    (false, SequenceStep::Next) => previous.saturating_add(1),
                    (false, SequenceStep::Same) => previous,
                    (false, SequenceStep::Back(n)) => previous.saturating_sub(*n),
                    (false, SequenceStep::Jump(n)) => previous.saturating_add(*n),
                    (false, SequenceStep::Absolute(s)) => *s,
                };
                first = false;
                previous = sequence;
                let mut bytes = to_bytes(&F::valid(sequence));
                let header = size_of::<FrameHeader>();
                let body = bytes.len() - header;
                for c in corruptions {
                    match *c {
                        Corruption::Magic(m) => bytes[0..4].copy_from_slice(&m.to_le_bytes()),
                        Corruption::Version(v) => bytes[4..6].copy_from_slice(&v.to_le_bytes()),
                        Corruption::Kind(k) => bytes[6..8].copy_from_slice(&k.to_le_bytes()),
                        Corruption::Float(i, f) => {
                            let at = header + (i * 8) % (body - 7);
                            let at = at - (at % 8);
                            bytes[at..at + 8].copy_from_slice(&f.to_le_bytes());
                        }
                        Corruption::Word(i, w) => {
                            let at = header + (i * 4) % (body - 3);
                            let at = at - (at % 4);
                            bytes[at..at + 4].copy_from_slice(&w.to_le_bytes());
                        }
                        Corruption::Byte(i, b) => {
                            let n = bytes.len();
                            bytes[i % n] = b;
                        }
                    }
                }
                from_bytes::<F>(&bytes)
            }
        })
        .collect()
}

fn case(max_bytes: usize, frames: std::ops::Range<usize>) -> impl Strategy<Value = Vec<FrameSpec>> {
    proptest::collection::vec(frame_spec(max_bytes), frames)
}

// ---------------------------------------------------------------------------------
// The targets.
// ---------------------------------------------------------------------------------

/// `FrameCounters::check` on every frame of every case: the model's verdict, counts.
fn counters_agree_with_the_model<F: Blank>(target: &str, default_cases: u32) {
    fuzz(
        target,
        default_cases,
        case(size_of::<F>(), 1..40),
        |specs| {
            let frames = build::<F>(&specs);
            let mut counters = FrameCounters::default();
            let mut model = Model::default();
            for frame in &frames {
                let got = counters.check(frame);
                let expected = model.take(frame);
                prop_assert_eq!(got, expected, "frame {:?}", frame.header());
                model.agrees(&counters)?;
                if let Err(r) = got {
                    prop_assert!(!r.name().is_empty() && !r.to_string().is_empty());
                }
            }
            Ok(())
        },
    );
}

#[test]
fn every_frame_type_is_judged_as_the_contract_says() {
    counters_agree_with_the_model::<MeasurementFrame>("frames measurement", 5000);
    counters_agree_with_the_model::<EstimateFrame>("frames estimate", 4000);
    counters_agree_with_the_model::<CommandFrame>("frames command", 4000);
    counters_agree_with_the_model::<TruthFrame>("frames truth", 4000);
    counters_agree_with_the_model::<ControlFrame>("frames control", 4000);
}

#[test]
fn tap_batches_and_the_frames_inside_are_judged_as_the_contract_says() {
    // Batches are 19.5 KiB: fewer cases, each a few batches.
    fuzz(
        "frames tap batch",
        1000,
        (
            case(size_of::<TapBatch<MeasurementFrame>>(), 1..6),
            case(size_of::<MeasurementFrame>(), 0..20),
        ),
        |(batches, inner)| {
            let mut batches = build::<TapBatch<MeasurementFrame>>(&batches);
            // The frames inside: a case's frames spread over the batches.
            let inner = build::<MeasurementFrame>(&inner);
            let n = batches.len();
            for (i, f) in inner.iter().enumerate() {
                let batch = &mut batches[i % n];
                let slot = (i / n) % TAP_BATCH_CAPACITY;
                batch.frames[slot] = *f;
            }
            let mut batch_counters = FrameCounters::default();
            let mut batch_model = Model::default();
            let mut frame_counters = FrameCounters::default();
            let mut frame_model = Model::default();
            for batch in &batches {
                let got = batch_counters.check(batch);
                prop_assert_eq!(got, batch_model.take(batch));
                batch_model.agrees(&batch_counters)?;
                if got.is_ok() {
                    // As `Observer::drain` reads an accepted batch.
                    let held = batch.frames();
                    prop_assert!(
                        held.is_some(),
                        "an accepted batch whose count is out of range"
                    );
                    for f in held.unwrap_or(&[]) {
                        prop_assert_eq!(frame_counters.check(f), frame_model.take(f));
                        frame_model.agrees(&frame_counters)?;
                    }
                }
            }
            Ok(())
        },
    );
}

/// A defect this fuzzing found (frames/src/validate.rs, now fixed): after a frame
/// numbered u64::MAX, sequence 0 was taken as the next frame (the check wrapped), so
/// an older frame was used after a newer one, and the missing-frame count then
/// overflowed: a panic in a debug build, a wrapped count in release.
#[test]
fn a_sequence_after_the_largest_is_stale_not_next() {
    let mut counters = FrameCounters::default();
    let frame = |s: u64| valid_of::<MeasurementFrame>(s);
    assert_eq!(
        counters.check(&frame(u64::MAX)),
        Ok(SequenceCheck::Gap { missing: u64::MAX })
    );
    assert_eq!(counters.check(&frame(0)), Err(Rejection::StaleSequence));
    assert_eq!(counters.check(&frame(2)), Err(Rejection::StaleSequence));
    assert_eq!(counters.missing, u64::MAX);
}

// ---------------------------------------------------------------------------------
// Through iceoryx2: the bus's consumers.
// ---------------------------------------------------------------------------------

/// Frames published as they are (corrupt ones included) reach `Input::receive` and
/// the supervisor's observers, direct and tapped: each hands on exactly the frames the
/// model accepts, in order, and counts every other under its reason. Each case opens
/// its consumers afresh (a publisher's frames start again at sequence 0).
fn consumers_agree_with_the_model<F: Blank + Tappable>(
    bus: &Bus,
    topic: Topic,
    target: &str,
    default_cases: u32,
) {
    let output = bus.tapped_output::<F>(topic).expect("output");
    fuzz(
        target,
        default_cases,
        case(size_of::<F>(), 1..64),
        |specs| {
            let mut input = bus.input::<F>(topic, 256).expect("input");
            let mut direct = bus.observer::<F>(topic, false).expect("direct observer");
            let mut tapped = bus.observer::<F>(topic, true).expect("tapped observer");
            // The tap's batches hold only this case's frames.
            output.flush_tap().expect("flush the tap");
            let frames = build::<F>(&specs);
            let mut model = Model::default();
            let mut expected = Vec::new();
            for f in &frames {
                output.publish_as_is(f).expect("publish");
                if model.take(f).is_ok() {
                    expected.push(f.header().sequence);
                }
            }
            output.flush_tap().expect("flush the tap");
            let mut got = Vec::new();
            while let Some(f) = input.receive().expect("receive") {
                got.push(f.header().sequence);
            }
            prop_assert_eq!(&got, &expected, "Input::receive");
            model.agrees(&input.counters)?;
            let mut seen = Vec::new();
            direct
                .drain(|f| seen.push(f.header().sequence))
                .expect("drain");
            prop_assert_eq!(&seen, &expected, "a direct observer");
            model.agrees(direct.counters())?;
            let mut seen = Vec::new();
            tapped
                .drain(|f| seen.push(f.header().sequence))
                .expect("drain");
            prop_assert_eq!(&seen, &expected, "a tapped observer");
            model.agrees(tapped.counters())?;
            Ok(())
        },
    );
}

#[test]
fn the_bus_consumers_take_exactly_the_valid_frames_and_count_the_rest() {
    common::in_own_run("frame-fuzz", |run| {
        let bus = Bus::join(run, "fuzz").expect("node");
        let _services = bus.create_services(None, true).expect("services");
        consumers_agree_with_the_model::<MeasurementFrame>(
            &bus,
            Topic::Measurement,
            "bus measurement",
            150,
        );
        consumers_agree_with_the_model::<EstimateFrame>(&bus, Topic::Estimate, "bus estimate", 100);
        consumers_agree_with_the_model::<CommandFrame>(&bus, Topic::Command, "bus command", 100);
        consumers_agree_with_the_model::<TruthFrame>(&bus, Topic::Truth, "bus truth", 100);
    });
}

#[test]
fn the_run_command_is_the_last_valid_frames_known_command() {
    common::in_own_run("control-fuzz", |run| {
        let bus = Bus::join(run, "fuzz").expect("node");
        let _services = bus.create_services(None, true).expect("services");
        let output = bus.output::<ControlFrame>(Topic::Control).expect("output");
        let commands = prop_oneof![1u32..=4, Just(0u32), Just(5u32), any::<u32>()];
        // The control service keeps its last frame for a subscriber that joins late:
        // each case's fresh input receives the previous case's last frame first.
        let history = std::cell::Cell::new(None::<ControlFrame>);
        fuzz(
            "bus control",
            150,
            (
                case(size_of::<ControlFrame>(), 1..32),
                proptest::collection::vec(commands, 32),
            ),
            |(specs, commands)| {
                let mut input = bus
                    .input::<ControlFrame>(Topic::Control, 256)
                    .expect("input");
                let mut model = Model::default();
                let mut expected = None;
                if let Some(f) = history.get() {
                    if model.take(&f).is_ok() {
                        expected = frames::RunCommand::from_u32(f.command);
                    }
                }
                let frames = build::<ControlFrame>(&specs);
                for ((mut f, spec), command) in frames.into_iter().zip(&specs).zip(&commands) {
                    if matches!(spec, FrameSpec::Valid(..)) {
                        f.command = *command;
                    }
                    output.publish_as_is(&f).expect("publish");
                    history.set(Some(f));
                    if model.take(&f).is_ok() {
                        expected = frames::RunCommand::from_u32(f.command).or(expected);
                    }
                }
                let got = input.latest_command().expect("latest command");
                prop_assert_eq!(got, expected);
                model.agrees(&input.counters)?;
                Ok(())
            },
        );
    });
}
