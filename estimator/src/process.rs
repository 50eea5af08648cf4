//! `estimator`: the high-gain observer as a process.
//!
//! Wakes on each measurement, integrates the observer over the real interval since the
//! previous one with the snap command that drove it (which the plant echoes in the
//! measurement: the estimator reads nothing else), and publishes the estimate.

use std::process::ExitCode;

use crate::{HighGainObserver, ObserverConfig};
use bus::fault::FaultPlan;
use bus::node::{apply_scheduling, InputReport, Mode, NodeArgs, RunControl, Scheduling, Turn};
use bus::{Bus, RunId, Topic};
use clap::Parser;
use frames::{ControlFrame, EstimateFrame, FrameHeader, FrameKind, MeasurementFrame};
use quadloop_core::clock::{ns_to_s, period_ns};
use quadloop_core::config_file::ScenarioFile;
use serde::Serialize;

#[derive(Parser)]
#[command(
    name = "estimator",
    about = "The high-gain observer process of a quadloop run."
)]
struct Args {
    #[command(flatten)]
    node: NodeArgs,
}

#[derive(Serialize)]
struct Report {
    role: &'static str,
    mode: Mode,
    estimates_published: u64,
    /// Samples handed to iceoryx2: estimates and their tap batches.
    samples_sent: u64,
    /// Measurements the observer refused (non-increasing sample time).
    refused_samples: u64,
    faults_applied: Vec<(String, u64)>,
    measurement_input: InputReport,
    control_input: InputReport,
    end: &'static str,
    /// Heap allocations from the go to the end (null when the allocator does not count).
    loop_allocations: Option<u64>,
    scheduling: Scheduling,
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let node = &args.node;
    let scheduling = apply_scheduling("estimator", node.core, node.rt_priority);
    let file = ScenarioFile::read(&node.scenario)?;
    let config: ObserverConfig = file.section("observer")?;
    let rate_hz: f64 = file.section("loop.rate_hz")?;
    let mut observer = HighGainObserver::new(&config, ns_to_s(period_ns(rate_hz)))
        .map_err(|e| anyhow::anyhow!("{e}"))?;

    let mut faults = FaultPlan::for_role(&node.fault, "estimator")?;
    let run = RunId::new(&node.run_id)?;
    let bus = Bus::join(&run, "estimator")?;
    let mut measurements = bus.input::<MeasurementFrame>(Topic::Measurement, 64)?;
    // Polled: a run command wakes this process through its input (`EVENT_CONTROL`).
    let mut control = bus.polled_input::<ControlFrame>(Topic::Control, 8)?;
    let estimates = node
        .mode
        .stage_output::<EstimateFrame>(&bus, Topic::Estimate)?;

    let mut previous_ns: Option<u64> = None;
    let (mut published, mut refused) = (0u64, 0u64);
    let mut run_control = RunControl::default();
    let end = 'run: loop {
        let wake = match run_control.wait_for_input(&mut measurements, &mut control)? {
            Turn::Input(wake) => wake,
            Turn::Waiting => continue,
            Turn::End(end) => break 'run end,
        };
        while let Some(m) = measurements.receive()? {
            let interval =
                previous_ns.map_or(0.0, |p| ns_to_s(m.header.sample_time_ns.saturating_sub(p)));
            let begun = bus::now_ns();
            let stepped = observer.step(m.position, interval, m.applied_snap_command);
            let computed = bus::now_ns();
            let estimate = match stepped {
                Ok(e) => e,
                Err(_) => {
                    refused += 1;
                    continue;
                }
            };
            previous_ns = Some(m.header.sample_time_ns);
            let mut frame = EstimateFrame {
                header: FrameHeader::new(
                    FrameKind::Estimate,
                    m.header.sequence,
                    m.header.sample_time_ns,
                    m.header.flags,
                ),
                chains: estimate.axes,
                measurement_sequence: m.header.sequence,
                interval_s: interval,
            };
            // The supervisor's compute-time histogram is built from this.
            frame.header.set_compute_ns(computed - begun);
            if faults.publish(&estimates, &mut frame, m.header.sequence, computed, |f| {
                f.chains[0][1] = f64::NAN
            })? {
                published += 1;
            }
        }
        if !wake.data {
            // Quiet: what the tap holds goes to the supervisor now.
            estimates.flush_tap()?;
        }
        if wake.producer_gone && measurements.producer_gone() {
            break 'run "plant-gone";
        }
    };
    let report = Report {
        role: "estimator",
        mode: node.mode,
        estimates_published: published,
        samples_sent: estimates.samples_sent(),
        refused_samples: refused,
        faults_applied: faults.report(),
        measurement_input: InputReport::from(&measurements.counters),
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

/// The process's entry point (the `estimator` executable is this function).
pub fn main() -> ExitCode {
    bus::node::process_main("estimator", run)
}
