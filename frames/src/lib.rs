//! The frame contract between quadloop's processes (docs/frames.md, byte by byte).
//!
//! Every frame is `#[repr(C)]`, holds only fixed-size numbers, starts with a
//! [`FrameHeader`] and carries an explicit iceoryx2 type name, versioned and ending in
//! its layout's fingerprint ([`layout`]), so a process written in another language
//! can match it and one with another layout cannot connect. Sizes and field offsets
//! are fixed by compile-time assertions below: changing a layout without changing
//! [`LAYOUT_VERSION`] does not compile.
//!
//! Times: `sample_time_ns` is the plant's physical time of the measurement a frame
//! derives from (what the observer integrates over); `publish_time_ns` is
//! CLOCK_MONOTONIC when the frame was published (what latency accounting uses).

use core::mem::{offset_of, size_of};

use iceoryx2::prelude::*;

#[macro_use]
pub mod layout;
mod validate;

pub use layout::{FieldType, FrameLayout, Layout};
pub use validate::{FrameCounters, RejectedFrame, Rejection, RejectionStreak, SequenceCheck};

/// For the macros ([`fingerprinted_type_name!`]) used outside this crate.
#[doc(hidden)]
pub use iceoryx2;

/// `"QLPF"` little-endian: marks a quadloop frame.
pub const MAGIC: u32 = u32::from_le_bytes(*b"QLPF");
/// Bumped on any layout change; part of every type name (before the layout's
/// fingerprint, which changes by itself).
pub const LAYOUT_VERSION: u16 = 4;
/// "No frame": the sequence a field holds when it refers to nothing yet.
pub const NO_SEQUENCE: u64 = u64::MAX;

/// What a frame is.
#[repr(u16)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    Measurement = 1,
    Estimate = 2,
    Command = 3,
    Truth = 4,
    Control = 5,
    TapBatch = 6,
}

/// Header flag: the last frame of the run from this publisher.
pub const FLAG_FINAL: u32 = 1 << 0;
/// Header flag: the frame was produced in lockstep mode.
pub const FLAG_LOCKSTEP: u32 = 1 << 1;
/// Measurement flag: the command answering the previous measurement had not arrived by
/// this tick, so the plant held the last one over the interval (a deadline miss).
pub const FLAG_COMMAND_LATE: u32 = 1 << 2;

/// The header every frame starts with (40 bytes).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct FrameHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`LAYOUT_VERSION`].
    pub layout_version: u16,
    /// [`FrameKind`] as a number.
    pub kind: u16,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// How long the producer computed this frame, ns, saturated at `u32::MAX` (about
    /// 4.3 s); 0 when it does not say. The supervisor builds each stage's compute-time
    /// histogram from it, so that a loop process keeps no histogram of its own.
    pub compute_ns: u32,
    /// Per publisher, +1 per frame; a frame that answers another carries its sequence.
    pub sequence: u64,
    /// Physical time of the measurement this frame derives from, ns since the run's start.
    pub sample_time_ns: u64,
    /// CLOCK_MONOTONIC at publication, ns (a loop stage: the reading that ended its
    /// computation, just before publishing).
    pub publish_time_ns: u64,
}

impl FrameHeader {
    pub fn new(kind: FrameKind, sequence: u64, sample_time_ns: u64, flags: u32) -> Self {
        Self {
            magic: MAGIC,
            layout_version: LAYOUT_VERSION,
            kind: kind as u16,
            flags,
            compute_ns: 0,
            sequence,
            sample_time_ns,
            publish_time_ns: 0,
        }
    }

    /// Sets [`FrameHeader::compute_ns`] from a span of `ns` nanoseconds.
    pub fn set_compute_ns(&mut self, ns: u64) {
        self.compute_ns = u32::try_from(ns).unwrap_or(u32::MAX);
    }
}

/// Validity bits of [`MeasurementFrame::valid`].
pub const VALID_POSITION: u32 = 1 << 0;
pub const VALID_ATTITUDE: u32 = 1 << 1;
pub const VALID_RATES: u32 = 1 << 2;

/// plant -> estimator: what the vehicle's sensors measured at `sample_time_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct MeasurementFrame {
    pub header: FrameHeader,
    /// `[x, y, z]`, m.
    pub position: [f64; 3],
    /// `[theta, phi, psi]`, rad (room for attitude sensors; see `valid`).
    pub attitude: [f64; 3],
    /// `[theta_dot, phi_dot, psi_dot]`, rad/s.
    pub attitude_rate: [f64; 3],
    /// `VALID_*` bits: which of the fields above hold a measurement.
    pub valid: u32,
    /// Bit i set: rotor i (in the vehicle's own rotor order) was at a thrust limit
    /// at some time over the interval ending at this sample. 0 from a vehicle without
    /// rotor limits, such as the simulated plant.
    pub saturation: u32,
    /// Sequence of the last command the plant applied before this sample
    /// ([`NO_SEQUENCE`] before the first).
    pub applied_command_sequence: u64,
    /// That command's `snap_command` (zero before the first): the input `v` that drove
    /// the chains over the interval ending here, which the observer integrates. The
    /// plant echoes it so that the estimator needs no command subscription of its own
    /// (which cost every cycle a receive and the controller a second delivery).
    pub applied_snap_command: [f64; 3],
}

/// estimator -> controller: the three chain estimates at `sample_time_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct EstimateFrame {
    pub header: FrameHeader,
    /// `chains[axis][k]`: the k-th derivative (0 position .. 3 jerk) of axis x, y, z.
    pub chains: [[f64; 4]; 3],
    /// The measurement this estimate answers.
    pub measurement_sequence: u64,
    /// The sample interval the observer integrated over, s (0 on the first sample).
    pub interval_s: f64,
}

/// Command status: the controller produced a command.
pub const COMMAND_OK: u32 = 0;
/// Command status: the controller could not (infeasible estimate); the fields hold the
/// last good command and the run must end.
pub const COMMAND_INFEASIBLE: u32 = 1;

/// controller -> plant: what to apply from now on.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct CommandFrame {
    pub header: FrameHeader,
    /// Thrust at the sample time, N.
    pub tau1: f64,
    /// Its rate, N/s (the compensator's state).
    pub tau1_dot: f64,
    /// Its second derivative, N/s^2 (the linearizing input).
    pub tau1_ddot: f64,
    /// Pitch input, N (`thetadd = (l / Iy) tau2`).
    pub tau2: f64,
    /// Roll input, N.
    pub tau3: f64,
    /// The outer law's snap command `v`, m/s^4: the observer's input for the interval.
    pub snap_command: [f64; 3],
    /// `[theta, phi, theta_dot, phi_dot]` the controller read from the estimate.
    pub attitude_estimate: [f64; 4],
    /// The estimate this command answers.
    pub estimate_sequence: u64,
    /// `SaturationFlags` bits of the peaking guard.
    pub saturation: u32,
    /// `COMMAND_*`.
    pub status: u32,
}

/// simulated plant -> supervisor: the true state, for evaluation only. Never read by
/// the estimator or the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct TruthFrame {
    pub header: FrameHeader,
    /// `[x, y, z, xd, yd, zd, theta, phi, psi, thetad, phid, psid]`.
    pub state: [f64; 12],
    /// The yaw hold's torque at the sample, N m.
    pub tau4: f64,
    /// How late the plant woke for this tick, ns (0 in lockstep).
    pub tick_lateness_ns: u64,
    /// CLOCK_MONOTONIC when the command answering the previous measurement reached the
    /// plant, ns; 0 if it had not by this tick.
    pub previous_command_received_ns: u64,
}

/// Run-control commands.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunCommand {
    Arm = 1,
    Run = 2,
    Stop = 3,
    Failsafe = 4,
}

impl RunCommand {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Arm),
            2 => Some(Self::Run),
            3 => Some(Self::Stop),
            4 => Some(Self::Failsafe),
            _ => None,
        }
    }
}

/// supervisor -> all: arm, run, stop, failsafe.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct ControlFrame {
    pub header: FrameHeader,
    /// [`RunCommand`] as a number.
    pub command: u32,
    /// Why (for stop and failsafe); free-form code, 0 = none.
    pub reason: u32,
}

/// The most frames one [`TapBatch`] holds. Each batch sent costs the stage a whole
/// iceoryx2 publish to the supervisor's core; 128 frames a batch instead of 32 made the
/// lockstep loop about 1.2% faster against the bare ring (0.906 and 0.905 against 0.888
/// and 0.896, medians of 21-round `supervisor bench` runs, alternately).
pub const TAP_BATCH_CAPACITY: usize = 128;

/// A frame type the supervisor can watch through a stage's tap: a stage in lockstep
/// copies each frame it publishes into a [`TapBatch`] and publishes the batch on the
/// topic's tap service, so the supervisor, on another core, reads one sample per
/// batch instead of subscribing to the data topic itself.
pub trait Tappable: Frame {
    /// The iceoryx2 type name of `TapBatch<Self>` (with its layout's fingerprint).
    fn tap_type_name() -> &'static str;
    /// An all-zero frame, to fill a batch's unused slots.
    fn blank() -> Self;
}

/// Up to [`TAP_BATCH_CAPACITY`] frames of one stage, in publish order, as that stage
/// published them (each with its own header and times).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct TapBatch<F> {
    /// Kind 6; `sequence`: the batch's number (per publisher, from 0); `sample_time_ns`:
    /// the first frame's; `publish_time_ns`: when the batch was sent; `flags`: `FINAL`
    /// when it holds the stage's final frame.
    pub header: FrameHeader,
    /// How many of `frames` hold frames (1 ..= capacity).
    pub count: u32,
    /// The [`FrameKind`] of the frames, as a number.
    pub frame_kind: u16,
    pub reserved: u16,
    pub frames: [F; TAP_BATCH_CAPACITY],
}

// SAFETY: `#[repr(C)]` of fixed-size numbers and frames that are themselves
// `ZeroCopySend`; the type name names the frame type, the layout version and the
// batch's layout fingerprint.
unsafe impl<F: Tappable> ZeroCopySend for TapBatch<F> {
    unsafe fn type_name() -> &'static str {
        F::tap_type_name()
    }
}

impl<F: Tappable> FieldType for TapBatch<F> {
    fn base_name() -> String {
        format!("TapBatch<{}>", F::base_name())
    }
    fn structs(out: &mut Vec<layout::StructLayout>) {
        layout::push_structs::<Self>(out)
    }
}

impl<F: Tappable> Layout for TapBatch<F> {
    fn struct_layout() -> layout::StructLayout {
        let _every_field_is_listed = |b: Self| {
            let TapBatch {
                header: _,
                count: _,
                frame_kind: _,
                reserved: _,
                frames: _,
            } = b;
        };
        layout::StructLayout::new(
            Self::base_name(),
            size_of::<Self>(),
            core::mem::align_of::<Self>(),
            vec![
                layout::field("header", offset_of!(Self, header), |b: &Self| &b.header),
                layout::field("count", offset_of!(Self, count), |b: &Self| &b.count),
                layout::field("frame_kind", offset_of!(Self, frame_kind), |b: &Self| {
                    &b.frame_kind
                }),
                layout::field("reserved", offset_of!(Self, reserved), |b: &Self| {
                    &b.reserved
                }),
                layout::field("frames", offset_of!(Self, frames), |b: &Self| &b.frames),
            ],
        )
    }
    fn nested(out: &mut Vec<layout::StructLayout>) {
        layout::nested_in(|b: &Self| &b.header, out);
        layout::nested_in(|b: &Self| &b.frames, out);
    }
}

impl<F: Tappable> TapBatch<F> {
    /// An empty batch (sequence 0).
    pub fn empty() -> Self {
        Self {
            header: FrameHeader::new(FrameKind::TapBatch, 0, 0, 0),
            count: 0,
            frame_kind: F::KIND as u16,
            reserved: 0,
            frames: [F::blank(); TAP_BATCH_CAPACITY],
        }
    }

    /// The frames it holds; `None` if `count` is out of range (a corrupt batch).
    pub fn frames(&self) -> Option<&[F]> {
        self.frames.get(..self.count as usize)
    }

    /// Adds `frame`; returns whether the batch must be sent now: it is full, `frame` is
    /// the stage's final one, or the batch's first frame was published `max_age_ns` or
    /// more before `frame` (so that a slow loop's frames still reach the supervisor
    /// soon). Call only on a batch that is not full.
    pub fn push(&mut self, frame: &F, max_age_ns: u64) -> bool {
        let n = self.count as usize;
        self.frames[n.min(TAP_BATCH_CAPACITY - 1)] = *frame;
        self.count = (n + 1).min(TAP_BATCH_CAPACITY) as u32;
        let h = frame.header();
        if n == 0 {
            self.header.sample_time_ns = h.sample_time_ns;
        }
        if h.flags & FLAG_FINAL != 0 {
            self.header.flags |= FLAG_FINAL;
        }
        let age = h
            .publish_time_ns
            .saturating_sub(self.frames[0].header().publish_time_ns);
        self.count as usize == TAP_BATCH_CAPACITY
            || self.header.flags & FLAG_FINAL != 0
            || age >= max_age_ns
    }

    /// After sending: empty, with the next batch number.
    pub fn restart(&mut self) {
        self.header.sequence += 1;
        self.header.flags = 0;
        self.count = 0;
    }
}

// The contract, checked at compile time. docs/frames.md lists the same numbers.
const _: () = {
    assert!(size_of::<FrameHeader>() == 40);
    assert!(offset_of!(FrameHeader, kind) == 6);
    assert!(offset_of!(FrameHeader, flags) == 8);
    assert!(offset_of!(FrameHeader, compute_ns) == 12);
    assert!(offset_of!(FrameHeader, sequence) == 16);
    assert!(offset_of!(FrameHeader, sample_time_ns) == 24);
    assert!(offset_of!(FrameHeader, publish_time_ns) == 32);

    assert!(size_of::<MeasurementFrame>() == 152);
    assert!(offset_of!(MeasurementFrame, position) == 40);
    assert!(offset_of!(MeasurementFrame, attitude) == 64);
    assert!(offset_of!(MeasurementFrame, attitude_rate) == 88);
    assert!(offset_of!(MeasurementFrame, valid) == 112);
    assert!(offset_of!(MeasurementFrame, applied_command_sequence) == 120);
    assert!(offset_of!(MeasurementFrame, applied_snap_command) == 128);

    assert!(size_of::<EstimateFrame>() == 152);
    assert!(offset_of!(EstimateFrame, chains) == 40);
    assert!(offset_of!(EstimateFrame, measurement_sequence) == 136);
    assert!(offset_of!(EstimateFrame, interval_s) == 144);

    assert!(size_of::<CommandFrame>() == 152);
    assert!(offset_of!(CommandFrame, tau1) == 40);
    assert!(offset_of!(CommandFrame, tau3) == 72);
    assert!(offset_of!(CommandFrame, snap_command) == 80);
    assert!(offset_of!(CommandFrame, attitude_estimate) == 104);
    assert!(offset_of!(CommandFrame, estimate_sequence) == 136);
    assert!(offset_of!(CommandFrame, saturation) == 144);
    assert!(offset_of!(CommandFrame, status) == 148);

    assert!(size_of::<TruthFrame>() == 160);
    assert!(offset_of!(TruthFrame, state) == 40);
    assert!(offset_of!(TruthFrame, tau4) == 136);
    assert!(offset_of!(TruthFrame, tick_lateness_ns) == 144);
    assert!(offset_of!(TruthFrame, previous_command_received_ns) == 152);

    assert!(size_of::<ControlFrame>() == 48);
    assert!(offset_of!(ControlFrame, command) == 40);

    assert!(offset_of!(TapBatch<MeasurementFrame>, count) == 40);
    assert!(offset_of!(TapBatch<MeasurementFrame>, frame_kind) == 44);
    assert!(offset_of!(TapBatch<MeasurementFrame>, frames) == 48);
    assert!(TAP_BATCH_CAPACITY == 128);
    assert!(size_of::<TapBatch<MeasurementFrame>>() == 48 + 128 * 152);
    assert!(size_of::<TapBatch<EstimateFrame>>() == 48 + 128 * 152);
    assert!(size_of::<TapBatch<CommandFrame>>() == 48 + 128 * 152);
    assert!(size_of::<TapBatch<TruthFrame>>() == 48 + 128 * 160);
};

// The field tables, from the types themselves (`layout!`): the layout text and the
// fingerprint in each type name are derived from these.
layout!(
    FrameHeader as "FrameHeader",
    FrameHeader {
        magic,
        layout_version,
        kind,
        flags,
        compute_ns,
        sequence,
        sample_time_ns,
        publish_time_ns,
    }
);
layout!(
    MeasurementFrame as "MeasurementFrame",
    MeasurementFrame {
        header,
        position,
        attitude,
        attitude_rate,
        valid,
        saturation,
        applied_command_sequence,
        applied_snap_command,
    }
);
layout!(
    EstimateFrame as "EstimateFrame",
    EstimateFrame {
        header,
        chains,
        measurement_sequence,
        interval_s,
    }
);
layout!(
    CommandFrame as "CommandFrame",
    CommandFrame {
        header,
        tau1,
        tau1_dot,
        tau1_ddot,
        tau2,
        tau3,
        snap_command,
        attitude_estimate,
        estimate_sequence,
        saturation,
        status,
    }
);
layout!(
    TruthFrame as "TruthFrame",
    TruthFrame {
        header,
        state,
        tau4,
        tick_lateness_ns,
        previous_command_received_ns,
    }
);
layout!(
    ControlFrame as "ControlFrame",
    ControlFrame {
        header,
        command,
        reason,
    }
);

fingerprinted_type_name!(MeasurementFrame, "quadloop::MeasurementFrame");
fingerprinted_type_name!(EstimateFrame, "quadloop::EstimateFrame");
fingerprinted_type_name!(CommandFrame, "quadloop::CommandFrame");
fingerprinted_type_name!(TruthFrame, "quadloop::TruthFrame");
fingerprinted_type_name!(ControlFrame, "quadloop::ControlFrame");

/// A frame type of the contract: its kind, its layout and the numbers validation
/// checks.
pub trait Frame: Copy + core::fmt::Debug + ZeroCopySend + Layout + 'static {
    const KIND: FrameKind;
    fn header(&self) -> &FrameHeader;
    fn header_mut(&mut self) -> &mut FrameHeader;
    /// Every floating-point field is finite.
    fn is_finite(&self) -> bool;
    /// Counts and kinds inside the frame are consistent (a batch's `count`).
    fn shape_ok(&self) -> bool {
        true
    }
}

fn all_finite<'a>(values: impl IntoIterator<Item = &'a f64>) -> bool {
    values.into_iter().all(|v| v.is_finite())
}

macro_rules! frame_impl {
    ($t:ty, $kind:expr, |$s:ident| $finite:expr) => {
        frame_impl!($t, $kind, |$s| $finite, shape: |_s| true);
    };
    ($t:ty, $kind:expr, |$s:ident| $finite:expr, shape: |$sh:ident| $shape:expr) => {
        impl Frame for $t {
            const KIND: FrameKind = $kind;
            fn header(&self) -> &FrameHeader {
                &self.header
            }
            fn header_mut(&mut self) -> &mut FrameHeader {
                &mut self.header
            }
            fn is_finite(&self) -> bool {
                let $s = self;
                $finite
            }
            fn shape_ok(&self) -> bool {
                let $sh = self;
                $shape
            }
        }
    };
}

frame_impl!(MeasurementFrame, FrameKind::Measurement, |s| {
    // Only fields marked valid must be numbers.
    (s.valid & VALID_POSITION == 0 || all_finite(&s.position))
        && (s.valid & VALID_ATTITUDE == 0 || all_finite(&s.attitude))
        && (s.valid & VALID_RATES == 0 || all_finite(&s.attitude_rate))
        && all_finite(&s.applied_snap_command)
});
frame_impl!(EstimateFrame, FrameKind::Estimate, |s| {
    all_finite(s.chains.iter().flatten()) && s.interval_s.is_finite()
});
frame_impl!(CommandFrame, FrameKind::Command, |s| {
    all_finite(&[s.tau1, s.tau1_dot, s.tau1_ddot, s.tau2, s.tau3])
        && all_finite(&s.snap_command)
        && all_finite(&s.attitude_estimate)
});
frame_impl!(TruthFrame, FrameKind::Truth, |s| all_finite(&s.state)
    && s.tau4.is_finite());
// A command no consumer knows is a malformed frame, counted as such, not a silent no-op.
frame_impl!(ControlFrame, FrameKind::Control, |_s| true, shape: |s| {
    RunCommand::from_u32(s.command).is_some()
});

impl<F: Tappable> Frame for TapBatch<F> {
    const KIND: FrameKind = FrameKind::TapBatch;
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
    /// The frames inside are checked one by one, as their own topic's.
    fn is_finite(&self) -> bool {
        true
    }
    fn shape_ok(&self) -> bool {
        self.count >= 1 && self.frames().is_some() && self.frame_kind == F::KIND as u16
    }
}

macro_rules! tappable {
    ($t:ty, $prefix:literal) => {
        impl Tappable for $t {
            fn tap_type_name() -> &'static str {
                static NAME: std::sync::OnceLock<String> = std::sync::OnceLock::new();
                NAME.get_or_init(|| layout::type_name_of::<TapBatch<$t>>($prefix))
            }
            fn blank() -> Self {
                // SAFETY: the frame is `#[repr(C)]` of integers and floats only, for
                // which all-zero bytes are a valid value.
                unsafe { core::mem::zeroed() }
            }
        }
    };
}

tappable!(MeasurementFrame, "quadloop::TapBatch<MeasurementFrame>");
tappable!(EstimateFrame, "quadloop::TapBatch<EstimateFrame>");
tappable!(CommandFrame, "quadloop::TapBatch<CommandFrame>");
tappable!(TruthFrame, "quadloop::TapBatch<TruthFrame>");

impl MeasurementFrame {
    /// A position measurement; the applied command's snap is zero until the caller
    /// sets [`MeasurementFrame::applied_snap_command`].
    pub fn new(
        sequence: u64,
        sample_time_ns: u64,
        position: [f64; 3],
        applied_command_sequence: u64,
        flags: u32,
    ) -> Self {
        Self {
            header: FrameHeader::new(FrameKind::Measurement, sequence, sample_time_ns, flags),
            position,
            attitude: [0.0; 3],
            attitude_rate: [0.0; 3],
            valid: VALID_POSITION,
            saturation: 0,
            applied_command_sequence,
            applied_snap_command: [0.0; 3],
        }
    }
}

impl CommandFrame {
    /// A command of thrust `tau1` alone (no thrust rate, no torque, no snap), status
    /// OK, answering estimate `estimate_sequence`.
    pub fn thrust_only(header: FrameHeader, tau1: f64, estimate_sequence: u64) -> Self {
        Self {
            header,
            tau1,
            tau1_dot: 0.0,
            tau1_ddot: 0.0,
            tau2: 0.0,
            tau3: 0.0,
            snap_command: [0.0; 3],
            attitude_estimate: [0.0; 4],
            estimate_sequence,
            saturation: 0,
            status: COMMAND_OK,
        }
    }
}

impl ControlFrame {
    pub fn new(sequence: u64, command: RunCommand, reason: u32) -> Self {
        Self {
            header: FrameHeader::new(FrameKind::Control, sequence, 0, 0),
            command: command as u32,
            reason,
        }
    }
}

#[cfg(test)]
mod header_tests {
    use super::*;

    #[test]
    fn compute_time_is_kept_to_the_nanosecond_and_saturates_past_u32() {
        let mut h = FrameHeader::new(FrameKind::Estimate, 0, 0, 0);
        assert_eq!(h.compute_ns, 0, "a new header says nothing");
        for ns in [1, 70, 4_294_967_295] {
            h.set_compute_ns(ns);
            assert_eq!(u64::from(h.compute_ns), ns);
        }
        for ns in [4_294_967_296, u64::MAX] {
            h.set_compute_ns(ns);
            assert_eq!(h.compute_ns, u32::MAX, "{ns}");
        }
    }
}

#[cfg(test)]
mod tap_batch_tests {
    use super::*;

    fn measurement(seq: u64, published_ns: u64, flags: u32) -> MeasurementFrame {
        let mut m =
            MeasurementFrame::new(seq, seq * 1000, [seq as f64, 0.0, 0.0], NO_SEQUENCE, flags);
        m.header.publish_time_ns = published_ns;
        m
    }

    #[test]
    fn a_batch_is_due_when_full_final_or_old_and_keeps_order() {
        let n = TAP_BATCH_CAPACITY as u64;
        let mut b = TapBatch::<MeasurementFrame>::empty();
        for k in 0..n - 1 {
            assert!(
                !b.push(&measurement(k, 100 + k, 0), 1_000_000),
                "due at {k}"
            );
        }
        assert!(
            b.push(&measurement(n - 1, 100 + n - 1, 0), 1_000_000),
            "full"
        );
        let frames = b.frames().expect("count in range");
        assert_eq!(frames.len(), TAP_BATCH_CAPACITY);
        assert!(frames
            .iter()
            .enumerate()
            .all(|(i, f)| f.header.sequence == i as u64));
        assert_eq!(b.header.sample_time_ns, 0);
        assert!(b.shape_ok());

        b.restart();
        assert_eq!((b.count, b.header.sequence, b.header.flags), (0, 1, 0));
        assert!(!b.push(&measurement(n, 1_000, 0), 1_000_000));
        assert_eq!(b.header.sample_time_ns, n * 1000);
        // The final frame sends at once, and marks the batch.
        assert!(b.push(&measurement(n + 1, 1_001, FLAG_FINAL), 1_000_000));
        assert_ne!(b.header.flags & FLAG_FINAL, 0);

        b.restart();
        assert!(!b.push(&measurement(n + 2, 5_000, 0), 1_000_000));
        // A frame published max_age after the batch's first sends it.
        assert!(b.push(&measurement(n + 3, 1_005_000, 0), 1_000_000));
        assert_eq!(b.frames().map(<[_]>::len), Some(2));
    }

    #[test]
    fn a_corrupt_count_or_kind_is_refused_by_the_checks() {
        let mut counters = FrameCounters::default();
        let mut b = TapBatch::<MeasurementFrame>::empty();
        b.push(&measurement(0, 1, 0), 1_000_000);
        assert!(counters.check(&b).is_ok());
        for corrupt in [0u32, TAP_BATCH_CAPACITY as u32 + 1] {
            let mut bad = b;
            bad.header.sequence += 1 + u64::from(corrupt);
            bad.count = corrupt;
            assert!(bad.frames().is_none() || corrupt == 0);
            assert_eq!(
                counters.check(&bad),
                Err(Rejection::BadShape),
                "count {corrupt}"
            );
        }
        let mut bad = b;
        bad.header.sequence = 10;
        bad.frame_kind = FrameKind::Command as u16;
        assert_eq!(counters.check(&bad), Err(Rejection::BadShape));
        assert_eq!(counters.rejected_total(), 3);
    }
}

#[cfg(test)]
mod layout_tests {
    use super::layout::all_layouts;
    use super::*;
    use iceoryx2::constants::{MAX_ATTRIBUTE_VALUE_LENGTH, MAX_TYPE_NAME_LENGTH};

    #[test]
    fn the_field_tables_are_the_types_byte_for_byte() {
        for (layout, _) in all_layouts() {
            for s in &layout.structs {
                // Each field starts where the one before ends and the last ends at the
                // struct's size: no byte of a frame is outside its table.
                let mut end = 0;
                for f in &s.fields {
                    assert_eq!(f.offset, end, "{}.{} after padding", s.name, f.name);
                    end = f.offset + f.size;
                }
                assert_eq!(end, s.size, "{}", s.name);
            }
        }
        let m = FrameLayout::of::<MeasurementFrame>();
        assert_eq!(
            m.structs
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>(),
            ["MeasurementFrame", "FrameHeader"]
        );
        let b = FrameLayout::of::<TapBatch<TruthFrame>>();
        assert_eq!(
            b.structs
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>(),
            ["TapBatch<TruthFrame>", "FrameHeader", "TruthFrame"]
        );
        assert_eq!(
            b.frame().map(|s| s.line()),
            Some(
                "TapBatch<TruthFrame>=20528/8:header:FrameHeader@0;count:u32@40;\
                 frame_kind:u16@44;reserved:u16@46;frames:TruthFrame[128]@48;"
                    .to_owned()
            )
        );
    }

    #[test]
    fn every_type_name_ends_in_its_fingerprint_and_fits_iceoryx2() {
        let mut fingerprints = Vec::new();
        for (layout, name) in all_layouts() {
            let frame = layout.frame().expect("a frame");
            let expected = format!(
                "quadloop::{}/v{LAYOUT_VERSION}/{:016x}",
                frame.name,
                layout.fingerprint()
            );
            assert_eq!(name, expected);
            assert!(name.len() <= MAX_TYPE_NAME_LENGTH);
            // Each line is one service attribute value.
            for line in layout.lines() {
                assert!(line.len() <= MAX_ATTRIBUTE_VALUE_LENGTH, "{line}");
            }
            fingerprints.push(layout.fingerprint());
        }
        fingerprints.sort_unstable();
        fingerprints.dedup();
        assert_eq!(
            fingerprints.len(),
            all_layouts().len(),
            "two layouts share a fingerprint"
        );
    }

    #[test]
    fn a_reordered_field_changes_the_fingerprint_and_is_named() {
        /// The measurement with `position` and `attitude` swapped: the same size.
        #[derive(Debug, Clone, Copy)]
        #[repr(C)]
        struct Swapped {
            header: FrameHeader,
            attitude: [f64; 3],
            position: [f64; 3],
            attitude_rate: [f64; 3],
            valid: u32,
            saturation: u32,
            applied_command_sequence: u64,
            applied_snap_command: [f64; 3],
        }
        layout!(
            Swapped as "MeasurementFrame",
            Swapped {
                header,
                attitude,
                position,
                attitude_rate,
                valid,
                saturation,
                applied_command_sequence,
                applied_snap_command,
            }
        );
        let ours = FrameLayout::of::<Swapped>();
        let theirs = FrameLayout::of::<MeasurementFrame>();
        assert_eq!(size_of::<Swapped>(), size_of::<MeasurementFrame>());
        assert_ne!(ours.fingerprint(), theirs.fingerprint());
        let parsed = FrameLayout::parse(theirs.text().lines()).expect("parses");
        assert_eq!(
            ours.differences(&parsed, "this process's", "the run's"),
            [
                "this process's MeasurementFrame has attitude at offset 40 (f64[3]), the run's has it at 64 (f64[3])",
                "this process's MeasurementFrame has position at offset 64 (f64[3]), the run's has it at 40 (f64[3])",
            ]
        );
        assert!(theirs.differences(&theirs, "a", "b").is_empty());
    }
}
