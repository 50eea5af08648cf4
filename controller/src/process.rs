//! `controller`: the flatness-based tracking controller as a process.
//!
//! Wakes on each estimate, evaluates the reference at the estimate's sample time and
//! publishes the command. If the estimate is infeasible it publishes the last good
//! command marked `COMMAND_INFEASIBLE` (the run must end) and computes nothing more.

use std::process::ExitCode;

use crate::{ControllerConfig, FlatnessController};
use bus::fault::FaultPlan;
use bus::{
    apply_scheduling, Bus, BusError, InputReport, Output, ProcessArgs, Role, RunId, Stage,
    StageLoop, Topic,
};
use clap::Parser;
use frames::{CommandFrame, EstimateFrame, FrameHeader, FrameKind, COMMAND_INFEASIBLE, COMMAND_OK};
use quadloop_core::clock::ns_to_s;
use quadloop_core::config_file;
use quadloop_core::{FlatState, ResolvedRun, Trajectory, TrajectorySpec, VehicleParams};
use serde::{Deserialize, Serialize};

#[derive(Parser)]
#[command(
    name = "controller",
    about = "The tracking-controller process of a quadloop run."
)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

/// What the controller reads of the run's scenario file, in one read: its nominal
/// model of the vehicle, its own section, the reference, and the values the
/// supervisor resolved (the thrust its compensator starts from).
#[derive(Deserialize)]
struct ControllerScenario {
    vehicle: VehicleParams,
    controller: ControllerConfig,
    trajectory: TrajectorySpec,
    #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
    resolved: ResolvedRun,
}

/// The controller's own part of its report ([`bus::ProcessReport`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerReport {
    pub commands_published: u64,
    /// Why the controller stopped computing, if it did.
    pub infeasible: Option<String>,
    pub estimate_input: InputReport,
}

/// The controller's part of the stage loop: one command per estimate.
struct Control {
    commander: Commander,
    faults: FaultPlan,
    published: u64,
}

/// The controller role without a transport: the command answering each estimate
/// (what the `controller` process publishes; the peer runtimes' controllers in
/// `peers/` call it too).
pub struct Commander {
    controller: FlatnessController,
    trajectory: Trajectory,
    /// The thrust the compensator started from: the command held if the first
    /// estimate is already infeasible.
    initial_thrust_n: f64,
    last_good: Option<CommandFrame>,
    /// Why the controller stopped computing, if it did.
    infeasible: Option<String>,
}

impl Stage<EstimateFrame, CommandFrame> for Control {
    type Error = BusError;
    const PRODUCER: &'static str = "estimator";

    fn step(
        &mut self,
        e: &EstimateFrame,
        commands: &Output<CommandFrame>,
    ) -> Result<Option<bus::LoopEnd>, BusError> {
        if self.commander.infeasible.is_some() {
            return Ok(None);
        }
        let begun = bus::now_ns();
        let mut frame = self.commander.command(e);
        let computed = bus::now_ns();
        // The supervisor's compute-time histogram is built from this.
        frame.header.set_compute_ns(computed - begun);
        if !self
            .faults
            .publish(commands, &mut frame, e.header.sequence, computed, |f| {
                f.tau1 = f64::NAN
            })?
        {
            return Ok(None);
        }
        self.published += 1;
        Ok(None)
    }
}

impl Commander {
    /// For `vehicle`'s nominal model flying `trajectory`, its thrust compensator
    /// starting from `initial_thrust_n`.
    pub fn new(
        config: &ControllerConfig,
        vehicle: &VehicleParams,
        trajectory: Trajectory,
        initial_thrust_n: f64,
    ) -> Result<Self, quadloop_core::field::FieldErrors> {
        Ok(Self {
            controller: FlatnessController::new(config, vehicle, initial_thrust_n)?,
            trajectory,
            initial_thrust_n,
            last_good: None,
            infeasible: None,
        })
    }

    /// Why the controller stopped computing, if it did: from then on each command is
    /// the last good one, marked infeasible.
    pub fn infeasible(&self) -> Option<&str> {
        self.infeasible.as_deref()
    }

    /// The command answering `e`; if the controller cannot compute one, the last good
    /// command marked infeasible (and the controller computes nothing more).
    pub fn command(&mut self, e: &EstimateFrame) -> CommandFrame {
        let frame = self.computed(e);
        if frame.status == COMMAND_OK {
            self.last_good = Some(frame);
        }
        frame
    }

    fn computed(&mut self, e: &EstimateFrame) -> CommandFrame {
        let reference = self.trajectory.sample(ns_to_s(e.header.sample_time_ns));
        let header = FrameHeader::new(
            FrameKind::Command,
            e.header.sequence,
            e.header.sample_time_ns,
            e.header.flags,
        );
        match self
            .controller
            .step(&reference, &FlatState { axes: e.chains }, e.interval_s)
        {
            Ok(out) => CommandFrame {
                header,
                tau1: out.command.tau1,
                tau1_dot: out.command.tau1_dot,
                tau1_ddot: out.command.tau1_ddot,
                tau2: out.command.tau2,
                tau3: out.command.tau3,
                snap_command: out.snap_command,
                attitude_estimate: [
                    out.attitude.theta,
                    out.attitude.phi,
                    out.attitude.theta_dot,
                    out.attitude.phi_dot,
                ],
                estimate_sequence: e.header.sequence,
                saturation: out.saturated.0,
                status: COMMAND_OK,
            },
            Err(err) => {
                self.infeasible = Some(format!(
                    "t = {:.4} s: {err}",
                    ns_to_s(e.header.sample_time_ns)
                ));
                let mut hold = self.last_good.unwrap_or(CommandFrame::thrust_only(
                    header,
                    self.initial_thrust_n,
                    e.header.sequence,
                ));
                hold.header = header;
                hold.estimate_sequence = e.header.sequence;
                hold.status = COMMAND_INFEASIBLE;
                hold
            }
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let process = &args.process;
    let role = Role::Controller;
    let scheduling = apply_scheduling(role.as_str(), process.core, process.rt_priority);
    let scenario: ControllerScenario = config_file::read(&process.scenario)?;
    let trajectory = scenario
        .trajectory
        .build("trajectory")
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let commander = Commander::new(
        &scenario.controller,
        &scenario.vehicle,
        trajectory,
        scenario.resolved.initial_thrust_n,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut control = Control {
        commander,
        faults: process.fault_plan(role, scenario.resolved.period_ns)?,
        published: 0,
    };
    let run = RunId::new(&process.run_id)?;
    let bus = Bus::join(&run, role.as_str())?;
    let mut ports = StageLoop::open(&bus, process.mode, Topic::Estimate, Topic::Command)?;
    let end = ports.run(&mut control)?;
    let stage = ControllerReport {
        commands_published: control.published,
        infeasible: control.commander.infeasible,
        estimate_input: InputReport::from(&ports.input.counters),
    };
    let faults = control.faults.report();
    let report = ports.report(role, process.mode, end, faults, scheduling, stage);
    process.write_report(&report).map_err(anyhow::Error::msg)?;
    Ok(ExitCode::SUCCESS)
}

/// The process's entry point (the `controller` executable is this function).
pub fn main() -> ExitCode {
    bus::process_main(Role::Controller, run)
}
