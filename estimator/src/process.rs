//! `estimator`: the high-gain observer as a process.
//!
//! Wakes on each measurement, integrates the observer over the real interval since the
//! previous one with the snap command that drove it (which the plant echoes in the
//! measurement: the estimator reads nothing else), and publishes the estimate.

use std::process::ExitCode;

use crate::{HighGainObserver, ObserverConfig};
use bus::fault::FaultPlan;
use bus::{
    apply_scheduling, Bus, BusError, InputReport, Output, ProcessArgs, Role, RunId, Stage,
    StageLoop, Topic,
};
use clap::Parser;
use frames::{EstimateFrame, FrameHeader, FrameKind, MeasurementFrame};
use quadloop_core::clock::ns_to_s;
use quadloop_core::config_file;
use quadloop_core::ResolvedRun;
use serde::{Deserialize, Serialize};

#[derive(Parser)]
#[command(
    name = "estimator",
    about = "The high-gain observer process of a quadloop run."
)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

/// What the estimator reads of the run's scenario file, in one read: its own section
/// and the values the supervisor resolved (the nominal period the observer is
/// discretized for).
#[derive(Deserialize)]
struct EstimatorScenario {
    observer: ObserverConfig,
    #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
    resolved: ResolvedRun,
}

/// The estimator's own part of its report ([`bus::ProcessReport`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorReport {
    pub estimates_published: u64,
    /// Measurements the observer refused (non-increasing sample time).
    pub refused_samples: u64,
    pub measurement_input: InputReport,
    /// The kicks applied (`kick:estimator:...` faults): the cycle and the error added to
    /// each axis's `[position, velocity, acceleration, jerk]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub kicks: Vec<AppliedKick>,
    /// What the adaptive eps did (absent: eps is fixed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_eps: Option<crate::adaptive::AdaptiveEpsTrace>,
}

/// A kick as the estimator applied it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AppliedKick {
    /// The measurement whose estimate carries it.
    pub cycle: u64,
    /// The error added to each axis, chain units (m, m/s, m/s^2, m/s^3).
    pub error: [f64; 4],
}

/// The estimator's part of the stage loop: one observer step per measurement.
struct Estimation {
    estimator: Estimator,
    faults: FaultPlan,
    period_ns: u64,
    kicks: Vec<AppliedKick>,
    published: u64,
    refused: u64,
}

/// The estimator role without a transport: the estimate answering each measurement,
/// the observer integrated over the real interval since the previous one (what the
/// `estimator` process publishes; the peer runtimes' estimators in `peers/` call it
/// too).
pub struct Estimator {
    observer: HighGainObserver,
    /// The sample time of the last measurement the observer took.
    previous_ns: Option<u64>,
}

impl Estimator {
    pub fn new(observer: HighGainObserver) -> Self {
        Self {
            observer,
            previous_ns: None,
        }
    }

    pub fn observer(&self) -> &HighGainObserver {
        &self.observer
    }

    /// The estimate answering `m` (`None`: the observer refused it, a sample time that
    /// does not increase).
    pub fn answer(&mut self, m: &MeasurementFrame) -> Option<EstimateFrame> {
        let interval = self
            .previous_ns
            .map_or(0.0, |p| ns_to_s(m.header.sample_time_ns.saturating_sub(p)));
        let estimate = self
            .observer
            .step(m.position, interval, m.applied_snap_command)
            .ok()?;
        self.previous_ns = Some(m.header.sample_time_ns);
        Some(EstimateFrame {
            header: FrameHeader::new(
                FrameKind::Estimate,
                m.header.sequence,
                m.header.sample_time_ns,
                m.header.flags,
            ),
            chains: estimate.axes,
            measurement_sequence: m.header.sequence,
            interval_s: interval,
        })
    }

    /// Kicks the observer ([`HighGainObserver::kick`]) and `frame`'s estimate with it.
    fn kick(&mut self, metres: f64, frame: &mut EstimateFrame) -> Option<[f64; 4]> {
        let error = self.observer.kick(metres)?;
        frame.chains = self.observer.estimate().axes;
        Some(error)
    }
}

impl Stage<MeasurementFrame, EstimateFrame> for Estimation {
    type Error = BusError;
    const PRODUCER: &'static str = "plant";

    fn step(
        &mut self,
        m: &MeasurementFrame,
        estimates: &Output<EstimateFrame>,
    ) -> Result<Option<bus::LoopEnd>, BusError> {
        let begun = bus::now_ns();
        let answered = self.estimator.answer(m);
        let computed = bus::now_ns();
        let Some(mut frame) = answered else {
            self.refused += 1;
            return Ok(None);
        };
        let k = m.header.sequence;
        if let Some(metres) = self.faults.kick(k, self.period_ns) {
            if let Some(error) = self.estimator.kick(metres, &mut frame) {
                self.kicks.push(AppliedKick { cycle: k, error });
            }
        }
        // The supervisor's compute-time histogram is built from this.
        frame.header.set_compute_ns(computed - begun);
        if self
            .faults
            .publish(estimates, &mut frame, k, computed, |f| {
                f.chains[0][1] = f64::NAN
            })?
        {
            self.published += 1;
        }
        Ok(None)
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let process = &args.process;
    let role = Role::Estimator;
    let scheduling = apply_scheduling(role.as_str(), process.core, process.rt_priority);
    let scenario: EstimatorScenario = config_file::read(&process.scenario)?;
    let observer = HighGainObserver::new(&scenario.observer, scenario.resolved.period_s())
        .map_err(|e| anyhow::anyhow!("{e}"))?;

    let mut estimation = Estimation {
        estimator: Estimator::new(observer),
        faults: process.fault_plan(role, scenario.resolved.period_ns)?,
        period_ns: scenario.resolved.period_ns,
        kicks: Vec::new(),
        published: 0,
        refused: 0,
    };
    let run = RunId::new(&process.run_id)?;
    let bus = Bus::join(&run, role.as_str())?;
    let mut ports = StageLoop::open(&bus, process.mode, Topic::Measurement, Topic::Estimate)?;
    let end = ports.run(&mut estimation)?;
    let stage = EstimatorReport {
        estimates_published: estimation.published,
        refused_samples: estimation.refused,
        kicks: estimation.kicks,
        measurement_input: InputReport::from(&ports.input.counters),
        adaptive_eps: estimation.estimator.observer().adaptive_eps(),
    };
    let faults = estimation.faults.report();
    let report = ports.report(role, process.mode, end, faults, scheduling, stage);
    process.write_report(&report).map_err(anyhow::Error::msg)?;
    Ok(ExitCode::SUCCESS)
}

/// The process's entry point (the `estimator` executable is this function).
pub fn main() -> ExitCode {
    bus::process_main(Role::Estimator, run)
}
