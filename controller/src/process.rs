//! `controller`: the flatness-based tracking controller as a process.
//!
//! Wakes on each estimate, evaluates the reference at the estimate's sample time and
//! publishes the command. If the estimate is infeasible it publishes the last good
//! command marked `COMMAND_INFEASIBLE` (the run must end) and computes nothing more.

use std::process::ExitCode;

use crate::{ControllerConfig, FlatnessController};
use bus::fault::FaultPlan;
use bus::node::{apply_scheduling, InputReport, Mode, NodeArgs, RunControl, Scheduling, Turn};
use bus::{Bus, RunId, Topic};
use clap::Parser;
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, FrameHeader, FrameKind, COMMAND_INFEASIBLE,
    COMMAND_OK,
};
use quadloop_core::clock::ns_to_s;
use quadloop_core::config_file::ScenarioFile;
use quadloop_core::{FlatState, TrajectorySpec, VehicleParams};
use serde::Serialize;

#[derive(Parser)]
#[command(
    name = "controller",
    about = "The tracking-controller process of a quadloop run."
)]
struct Args {
    #[command(flatten)]
    node: NodeArgs,
    /// Thrust the dynamic compensator starts from, N (default: the nominal hover thrust).
    #[arg(long)]
    initial_thrust_n: Option<f64>,
}

#[derive(Serialize)]
struct Report {
    role: &'static str,
    mode: Mode,
    commands_published: u64,
    /// Samples handed to iceoryx2: commands and their tap batches.
    samples_sent: u64,
    /// Why the controller stopped computing, if it did.
    infeasible: Option<String>,
    faults_applied: Vec<(String, u64)>,
    estimate_input: InputReport,
    control_input: InputReport,
    end: &'static str,
    /// Heap allocations from the go to the end (null when the allocator does not count).
    loop_allocations: Option<u64>,
    scheduling: Scheduling,
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let node = &args.node;
    let scheduling = apply_scheduling("controller", node.core, node.rt_priority);
    let file = ScenarioFile::read(&node.scenario)?;
    let vehicle: VehicleParams = file.section("vehicle")?;
    let config: ControllerConfig = file.section("controller")?;
    let trajectory = file
        .section::<TrajectorySpec>("trajectory")?
        .build("trajectory")
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let initial = args
        .initial_thrust_n
        .unwrap_or_else(|| vehicle.hover_thrust_n());
    let mut controller =
        FlatnessController::new(&config, &vehicle, initial).map_err(|e| anyhow::anyhow!("{e}"))?;

    let mut faults = FaultPlan::for_role(&node.fault, "controller")?;
    let run = RunId::new(&node.run_id)?;
    let bus = Bus::join(&run, "controller")?;
    let mut estimates = bus.input::<EstimateFrame>(Topic::Estimate, 64)?;
    // Polled: a run command wakes this process through its input (`EVENT_CONTROL`).
    let mut control = bus.polled_input::<ControlFrame>(Topic::Control, 8)?;
    let commands = node
        .mode
        .stage_output::<CommandFrame>(&bus, Topic::Command)?;

    let mut last_good: Option<CommandFrame> = None;
    let mut infeasible: Option<String> = None;
    let mut published = 0u64;
    let mut run_control = RunControl::default();
    let end = 'run: loop {
        let wake = match run_control.wait_for_input(&mut estimates, &mut control)? {
            Turn::Input(wake) => wake,
            Turn::Waiting => continue,
            Turn::End(end) => break 'run end,
        };
        while let Some(e) = estimates.receive()? {
            if infeasible.is_some() {
                continue;
            }
            let begun = bus::now_ns();
            let reference = trajectory.sample(ns_to_s(e.header.sample_time_ns));
            let header = FrameHeader::new(
                FrameKind::Command,
                e.header.sequence,
                e.header.sample_time_ns,
                e.header.flags,
            );
            let mut frame =
                match controller.step(&reference, &FlatState { axes: e.chains }, e.interval_s) {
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
                        infeasible = Some(format!(
                            "t = {:.4} s: {err}",
                            ns_to_s(e.header.sample_time_ns)
                        ));
                        let mut hold = last_good.unwrap_or(CommandFrame::thrust_only(
                            header,
                            initial,
                            e.header.sequence,
                        ));
                        hold.header = header;
                        hold.estimate_sequence = e.header.sequence;
                        hold.status = COMMAND_INFEASIBLE;
                        hold
                    }
                };
            let computed = bus::now_ns();
            // The supervisor's compute-time histogram is built from this.
            frame.header.set_compute_ns(computed - begun);
            if !faults.publish(&commands, &mut frame, e.header.sequence, computed, |f| {
                f.tau1 = f64::NAN
            })? {
                continue;
            }
            published += 1;
            if frame.status == COMMAND_OK {
                last_good = Some(frame);
            }
        }
        if !wake.data {
            // Quiet: what the tap holds goes to the supervisor now.
            commands.flush_tap()?;
        }
        if wake.producer_gone && estimates.producer_gone() {
            break 'run "estimator-gone";
        }
    };
    let report = Report {
        role: "controller",
        mode: node.mode,
        commands_published: published,
        samples_sent: commands.samples_sent(),
        infeasible,
        faults_applied: faults.report(),
        estimate_input: InputReport::from(&estimates.counters),
        control_input: InputReport::from(&control.counters),
        end,
        loop_allocations: run_control.loop_allocations(),
        scheduling,
    };
    if let Some(path) = &node.report {
        bus::node::write_process_report(path, &report).map_err(anyhow::Error::msg)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The process's entry point (the `controller` executable is this function).
pub fn main() -> ExitCode {
    bus::node::process_main("controller", run)
}
