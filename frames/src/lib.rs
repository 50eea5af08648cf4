//! The frame contract between quadloop's processes (docs/frames.md, byte by byte).
//!
//! Every frame is `#[repr(C)]`, holds only fixed-size numbers, starts with a
//! [`FrameHeader`] and carries an explicit, versioned iceoryx2 type name, so a process
//! written in another language can match it. Sizes and field offsets are fixed by
//! compile-time assertions below: changing a layout without changing
//! [`LAYOUT_VERSION`] and the type names does not compile.
//!
//! Times: `sample_time_ns` is the plant's physical time of the measurement a frame
//! derives from (what the observer integrates over); `publish_time_ns` is
//! CLOCK_MONOTONIC when the frame was published (what latency accounting uses).

use core::mem::{offset_of, size_of};

use iceoryx2::prelude::*;

mod validate;

pub use validate::{FrameCounters, Rejection, SequenceCheck};

/// `"QLPF"` little-endian: marks a quadloop frame.
pub const MAGIC: u32 = u32::from_le_bytes(*b"QLPF");
/// Bumped on any layout change; part of every type name.
pub const LAYOUT_VERSION: u16 = 1;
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
}

/// Header flag: the last frame of the run from this publisher.
pub const FLAG_FINAL: u32 = 1 << 0;
/// Header flag: the frame was produced in lockstep mode.
pub const FLAG_LOCKSTEP: u32 = 1 << 1;
/// Measurement flag: the command answering the previous measurement had not arrived by
/// this tick, so the plant held the last one over the interval (a deadline miss).
pub const FLAG_COMMAND_LATE: u32 = 1 << 2;
/// Measurement flag: the plant is in its failsafe behaviour.
pub const FLAG_FAILSAFE: u32 = 1 << 3;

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
    pub reserved: u32,
    /// Per publisher, +1 per frame; a frame that answers another carries its sequence.
    pub sequence: u64,
    /// Physical time of the measurement this frame derives from, ns since the run's start.
    pub sample_time_ns: u64,
    /// CLOCK_MONOTONIC at publication, ns.
    pub publish_time_ns: u64,
}

impl FrameHeader {
    pub fn new(kind: FrameKind, sequence: u64, sample_time_ns: u64, flags: u32) -> Self {
        Self {
            magic: MAGIC,
            layout_version: LAYOUT_VERSION,
            kind: kind as u16,
            flags,
            reserved: 0,
            sequence,
            sample_time_ns,
            publish_time_ns: 0,
        }
    }
}

/// Validity bits of [`MeasurementFrame::valid`].
pub const VALID_POSITION: u32 = 1 << 0;
pub const VALID_ATTITUDE: u32 = 1 << 1;
pub const VALID_RATES: u32 = 1 << 2;

/// plant -> estimator: what the vehicle's sensors measured at `sample_time_ns`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("quadloop::MeasurementFrame/v1")]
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
    pub reserved: u32,
    /// Sequence of the last command the plant applied before this sample
    /// ([`NO_SEQUENCE`] before the first): tells the observer which snap command drove
    /// the interval that ends here.
    pub applied_command_sequence: u64,
}

/// estimator -> controller: the three chain estimates at `sample_time_ns`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("quadloop::EstimateFrame/v1")]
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

/// controller -> plant (and estimator): what to apply from now on.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("quadloop::CommandFrame/v1")]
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
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("quadloop::TruthFrame/v1")]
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
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("quadloop::ControlFrame/v1")]
#[repr(C)]
pub struct ControlFrame {
    pub header: FrameHeader,
    /// [`RunCommand`] as a number.
    pub command: u32,
    /// Why (for stop and failsafe); free-form code, 0 = none.
    pub reason: u32,
}

// The contract, checked at compile time. docs/frames.md lists the same numbers.
const _: () = {
    assert!(size_of::<FrameHeader>() == 40);
    assert!(offset_of!(FrameHeader, kind) == 6);
    assert!(offset_of!(FrameHeader, sequence) == 16);
    assert!(offset_of!(FrameHeader, sample_time_ns) == 24);
    assert!(offset_of!(FrameHeader, publish_time_ns) == 32);

    assert!(size_of::<MeasurementFrame>() == 128);
    assert!(offset_of!(MeasurementFrame, position) == 40);
    assert!(offset_of!(MeasurementFrame, attitude) == 64);
    assert!(offset_of!(MeasurementFrame, attitude_rate) == 88);
    assert!(offset_of!(MeasurementFrame, valid) == 112);
    assert!(offset_of!(MeasurementFrame, applied_command_sequence) == 120);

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
};

/// A frame type of the contract: its kind and the numbers validation checks.
pub trait Frame: Copy + core::fmt::Debug + ZeroCopySend + 'static {
    const KIND: FrameKind;
    fn header(&self) -> &FrameHeader;
    fn header_mut(&mut self) -> &mut FrameHeader;
    /// Every floating-point field is finite.
    fn is_finite(&self) -> bool;
}

fn all_finite<'a>(values: impl IntoIterator<Item = &'a f64>) -> bool {
    values.into_iter().all(|v| v.is_finite())
}

macro_rules! frame_impl {
    ($t:ty, $kind:expr, |$s:ident| $finite:expr) => {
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
        }
    };
}

frame_impl!(MeasurementFrame, FrameKind::Measurement, |s| {
    // Only fields marked valid must be numbers.
    (s.valid & VALID_POSITION == 0 || all_finite(&s.position))
        && (s.valid & VALID_ATTITUDE == 0 || all_finite(&s.attitude))
        && (s.valid & VALID_RATES == 0 || all_finite(&s.attitude_rate))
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
frame_impl!(ControlFrame, FrameKind::Control, |_s| true);

impl MeasurementFrame {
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
            reserved: 0,
            applied_command_sequence,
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
