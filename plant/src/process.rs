//! `plant`: the simulated vehicle as a process.
//!
//! Publishes a measurement (and, for evaluation only, the truth) every cycle and
//! applies the commands it receives. `--mode lockstep` steps once the command answering
//! the last measurement arrives; `--mode realtime` ticks on an absolute clock, applies
//! each command from the moment it arrives, holds the last one otherwise, and
//! integrates exactly the time that really passed, so a host stall reaches the physics
//! as it would reach a real vehicle.

use std::process::ExitCode;
use std::time::Duration;

use crate::{Plant, PlantConfig};
use anyhow::Context;
use bus::node::{
    apply_scheduling, sleep_until_ns, AllocationWindow, InputReport, LatencyHistogram, Mode,
    NodeArgs, Percentiles, Scheduling,
};
use bus::{now_ns, Bus, Input, Output, RunId, Topic};
use clap::Parser;
use frames::{
    CommandFrame, ControlFrame, FrameHeader, FrameKind, MeasurementFrame, RunCommand, TruthFrame,
    COMMAND_INFEASIBLE, FLAG_FINAL, FLAG_LOCKSTEP, NO_SEQUENCE,
};
use quadloop_core::clock::{cycles, ns_to_s, period_ns};
use quadloop_core::config_file::ScenarioFile;
use quadloop_core::{ActuatorCommand, RigidBodyState, TrajectorySpec, VehicleParams};
use serde::Serialize;

#[derive(Parser)]
#[command(
    name = "plant",
    about = "The simulated quadrotor process of a quadloop run."
)]
struct Args {
    #[command(flatten)]
    node: NodeArgs,
}

/// How the plant's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
enum End {
    Completed,
    Stopped,
    Failsafe,
    ControllerInfeasible,
    ControllerGone,
}

#[derive(Serialize)]
struct Report {
    role: &'static str,
    mode: Mode,
    end: End,
    cycles_planned: u64,
    cycles_completed: u64,
    /// Measurement published -> command answering it received, by the plant.
    loop_latency: Percentiles,
    /// Actual minus intended wake-up of each tick (realtime only).
    tick_jitter: Percentiles,
    /// Ticks at which the command answering the previous measurement had not arrived.
    commands_late: u64,
    /// Heap allocations inside the loop (null when the allocator does not count).
    loop_allocations: Option<u64>,
    command_input: InputReport,
    control_input: InputReport,
    scheduling: Scheduling,
}

fn actuator(c: &CommandFrame) -> ActuatorCommand {
    ActuatorCommand {
        tau1: c.tau1,
        tau1_dot: c.tau1_dot,
        tau1_ddot: c.tau1_ddot,
        tau2: c.tau2,
        tau3: c.tau3,
    }
}

struct Ports {
    measurement: Output<MeasurementFrame>,
    truth: Output<TruthFrame>,
    command: Input<CommandFrame>,
    control: Input<ControlFrame>,
}

/// The run-control command received, if any.
fn poll_control(control: &mut Input<ControlFrame>) -> anyhow::Result<Option<RunCommand>> {
    let mut last = None;
    while let Some(f) = control.receive()? {
        last = RunCommand::from_u32(f.command);
    }
    Ok(last)
}

struct Loop {
    plant: Plant,
    ports: Ports,
    cycles: u64,
    period_ns: u64,
    flags: u32,
    latency: LatencyHistogram,
    jitter: LatencyHistogram,
    commands_late: u64,
    completed: u64,
    last_command_sequence: u64,
}

impl Loop {
    /// Publishes truth and measurement for cycle `k` at physical time `t_ns`; returns
    /// the measurement's publish time.
    fn publish_sample(&mut self, k: u64, t_ns: u64) -> anyhow::Result<u64> {
        let flags = self.flags | if k + 1 == self.cycles { FLAG_FINAL } else { 0 };
        let mut truth = TruthFrame {
            header: FrameHeader::new(FrameKind::Truth, k, t_ns, flags),
            state: self.plant.truth().to_array(),
            tau4: self.plant.yaw_hold_torque(),
        };
        self.ports.truth.publish(&mut truth)?;
        let y = self.plant.measure();
        let mut m = MeasurementFrame::new(k, t_ns, y, self.last_command_sequence, flags);
        self.ports.measurement.publish(&mut m)?;
        Ok(m.header.publish_time_ns)
    }

    fn lockstep(&mut self) -> anyhow::Result<End> {
        let dt = ns_to_s(self.period_ns);
        for k in 0..self.cycles {
            let published = self.publish_sample(k, k * self.period_ns)?;
            let command = loop {
                if let Some(c) = self.ports.command.receive()? {
                    if c.estimate_sequence == k {
                        break c;
                    }
                    continue;
                }
                match poll_control(&mut self.ports.control)? {
                    Some(RunCommand::Stop) => return Ok(End::Stopped),
                    Some(RunCommand::Failsafe) => return Ok(End::Failsafe),
                    _ => {}
                }
                if self.ports.command.producer_gone() {
                    return Ok(End::ControllerGone);
                }
                self.ports.command.wait(Duration::from_millis(50))?;
            };
            self.latency.record_ns(now_ns().saturating_sub(published));
            if command.status == COMMAND_INFEASIBLE {
                return Ok(End::ControllerInfeasible);
            }
            self.plant.step(&actuator(&command), dt);
            self.last_command_sequence = command.header.sequence;
            self.completed = k + 1;
        }
        Ok(End::Completed)
    }

    fn realtime(&mut self, hover_thrust_n: f64) -> anyhow::Result<End> {
        let max_substep = ns_to_s(self.period_ns) / f64::from(self.plant.substeps());
        // Until the first command arrives the vehicle hovers, as the scenario starts.
        let mut current = ActuatorCommand::hover(hover_thrust_n);
        let mut current_origin_ns = 0u64;
        let mut integrated_ns = 0u64;
        let start = now_ns();
        for k in 0..self.cycles {
            let tick = start + k * self.period_ns;
            let t_ns = if k == 0 {
                0
            } else {
                sleep_until_ns(tick);
                let woke = now_ns();
                self.jitter.record_ns(woke.saturating_sub(tick));
                woke - start
            };
            // Integrate up to now with the command in effect.
            let offset = ns_to_s(integrated_ns.saturating_sub(current_origin_ns));
            self.plant
                .advance(&current, offset, ns_to_s(t_ns - integrated_ns), max_substep);
            integrated_ns = t_ns;
            let published = self.publish_sample(k, t_ns)?;
            let next_tick = start + (k + 1) * self.period_ns;
            let mut answered = false;
            loop {
                while let Some(c) = self.ports.command.receive()? {
                    if c.status == COMMAND_INFEASIBLE {
                        return Ok(End::ControllerInfeasible);
                    }
                    // Apply it from its arrival: first integrate up to now with the old one.
                    let arrival = now_ns().saturating_sub(start).max(integrated_ns);
                    let offset = ns_to_s(integrated_ns.saturating_sub(current_origin_ns));
                    self.plant.advance(
                        &current,
                        offset,
                        ns_to_s(arrival - integrated_ns),
                        max_substep,
                    );
                    integrated_ns = arrival;
                    current = actuator(&c);
                    current_origin_ns = c.header.sample_time_ns;
                    self.last_command_sequence = c.header.sequence;
                    if c.estimate_sequence == k {
                        answered = true;
                        self.latency.record_ns(now_ns().saturating_sub(published));
                    }
                }
                match poll_control(&mut self.ports.control)? {
                    Some(RunCommand::Stop) => return Ok(End::Stopped),
                    Some(RunCommand::Failsafe) => return Ok(End::Failsafe),
                    _ => {}
                }
                let now = now_ns();
                if answered || now >= next_tick {
                    break;
                }
                if self.ports.command.producer_gone() {
                    return Ok(End::ControllerGone);
                }
                self.ports
                    .command
                    .wait(Duration::from_nanos(next_tick - now))?;
            }
            if !answered {
                self.commands_late += 1;
            }
            self.completed = k + 1;
        }
        Ok(End::Completed)
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let node = &args.node;
    let scheduling = apply_scheduling("plant", node.core, node.rt_priority);
    let text = std::fs::read_to_string(&node.scenario)
        .with_context(|| format!("cannot read scenario {}", node.scenario.display()))?;
    let file = ScenarioFile::parse(&text, &node.scenario.display().to_string())?;
    let vehicle: VehicleParams = file.section("vehicle")?;
    let config: PlantConfig = file.section("plant")?;
    let trajectory = file
        .section::<TrajectorySpec>("trajectory")?
        .build("trajectory")
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let rate_hz: f64 = file.section("loop.rate_hz")?;
    let duration_s: f64 = file
        .section::<Option<f64>>("loop.duration_s")
        .ok()
        .flatten()
        .unwrap_or_else(|| trajectory.duration_s());
    anyhow::ensure!(
        rate_hz.is_finite() && rate_hz > 0.0,
        "loop.rate_hz = {rate_hz}: must be > 0"
    );
    let start = trajectory.sample(0.0).derivative(0);
    let plant = Plant::new(&config, &vehicle, RigidBodyState::at_rest(start))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let hover = plant.params().hover_thrust_n();

    let run = RunId::new(&node.run_id)?;
    let bus = Bus::join(&run, "plant")?;
    let ports = Ports {
        measurement: bus.output(Topic::Measurement)?,
        truth: bus.output(Topic::Truth)?,
        command: bus.input(Topic::Command, 64)?,
        control: bus.input(Topic::Control, 8)?,
    };
    let mut lp = Loop {
        plant,
        ports,
        cycles: cycles(duration_s, rate_hz) as u64,
        period_ns: period_ns(rate_hz),
        flags: if node.mode == Mode::Lockstep {
            FLAG_LOCKSTEP
        } else {
            0
        },
        latency: LatencyHistogram::new(),
        jitter: LatencyHistogram::new(),
        commands_late: 0,
        completed: 0,
        last_command_sequence: NO_SEQUENCE,
    };
    // Wait for the supervisor's go.
    let mut loop_allocations = None;
    let end = loop {
        match poll_control(&mut lp.ports.control)? {
            Some(RunCommand::Run) => {
                let window = AllocationWindow::open();
                let end = match node.mode {
                    Mode::Lockstep => lp.lockstep()?,
                    Mode::Realtime => lp.realtime(hover)?,
                };
                loop_allocations = window.close();
                break end;
            }
            Some(RunCommand::Stop) => break End::Stopped,
            Some(RunCommand::Failsafe) => break End::Failsafe,
            _ => {
                lp.ports.control.wait(Duration::from_millis(20))?;
            }
        }
    };
    let report = Report {
        role: "plant",
        mode: node.mode,
        end,
        cycles_planned: lp.cycles,
        cycles_completed: lp.completed,
        loop_latency: lp.latency.percentiles_us(),
        tick_jitter: lp.jitter.percentiles_us(),
        commands_late: lp.commands_late,
        loop_allocations,
        command_input: InputReport::from(&lp.ports.command.counters),
        control_input: InputReport::from(&lp.ports.control.counters),
        scheduling,
    };
    if let Some(path) = &node.report {
        bus::node::write_report(path, &report)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The process's entry point (the `plant` executable is this function).
pub fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("plant: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
