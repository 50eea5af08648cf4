//! `plant`: the simulated vehicle as a process.
//!
//! Publishes a measurement (and, for evaluation only, the truth) every cycle and
//! applies the commands it receives. `--mode lockstep` steps once the command answering
//! the last measurement arrives; `--mode realtime` ticks on an absolute clock, applies
//! each command from the moment it arrives, holds the last one otherwise, and
//! integrates exactly the time that really passed, so a host stall reaches the physics
//! as it would reach a real vehicle. On `failsafe`, or when its controller goes away,
//! it levels itself at hover thrust ([`crate::failsafe::LevelHold`]) for
//! `--failsafe-hold-s` and ends. So it does when the supervisor is gone
//! ([`bus::SupervisorWatch`]): nobody is left to stop the run.

use std::process::ExitCode;
use std::time::Duration;

use bus::fault::FaultPlan;
use bus::{
    apply_scheduling, now_ns, AllocationWindow, Bus, Input, InputReport, Mode, Output, ProcessArgs,
    ProcessReport, Role, RunId, SupervisorWatch, Topic,
};
use clap::Parser;
use frames::{
    CommandFrame, ControlFrame, FrameHeader, FrameKind, MeasurementFrame, RunCommand, TruthFrame,
    COMMAND_INFEASIBLE, FLAG_COMMAND_LATE, FLAG_FINAL, FLAG_LOCKSTEP, NO_SEQUENCE,
};
use quadloop_core::clock::ns_to_s;
use quadloop_core::config_file;
use quadloop_core::{ActuatorCommand, ResolvedRun, RigidBodyState, VehicleParams};
use serde::{Deserialize, Serialize};

use crate::failsafe::LevelHold;
use crate::{Plant, PlantConfig};

#[derive(Parser)]
#[command(
    name = "plant",
    about = "The simulated quadrotor process of a quadloop run."
)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// How long the vehicle levels itself after a failsafe before the process ends, s.
    #[arg(long, default_value = "0.5")]
    failsafe_hold_s: f64,
}

/// How the plant's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    Completed,
    Stopped,
    Failsafe,
    ControllerInfeasible,
    ControllerGone,
    SupervisorGone,
}

impl End {
    /// Its name in the report.
    fn as_str(self) -> &'static str {
        match self {
            End::Completed => "completed",
            End::Stopped => "stopped",
            End::Failsafe => "failsafe",
            End::ControllerInfeasible => "controller-infeasible",
            End::ControllerGone => "controller-gone",
            End::SupervisorGone => bus::SUPERVISOR_GONE,
        }
    }
}

/// How the vehicle levelled itself after a failsafe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailsafeReport {
    pub held_s: f64,
    /// `[theta, phi]` at the end of the hold, rad.
    pub final_attitude: [f64; 2],
    /// Velocity at the end of the hold, m/s.
    pub final_velocity: [f64; 3],
}

/// The plant's own part of its report ([`bus::ProcessReport`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    pub cycles_planned: u64,
    pub cycles_completed: u64,
    /// Ticks at which the command answering the previous measurement had not arrived.
    pub commands_late: u64,
    pub failsafe: Option<FailsafeReport>,
    pub command_input: InputReport,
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

struct Loop {
    plant: Plant,
    ports: Ports,
    supervisor: SupervisorWatch,
    faults: FaultPlan,
    cycles: u64,
    period_ns: u64,
    flags: u32,
    commands_late: u64,
    completed: u64,
    /// The last command applied, which every measurement after it names and echoes
    /// the snap of (what drove the chains, for the observer).
    last_command_sequence: u64,
    last_command_snap: [f64; 3],
    /// When the command answering the previous measurement arrived (0: not yet).
    previous_command_received_ns: u64,
}

impl Loop {
    /// `c` is in effect from now on.
    fn applied(&mut self, c: &CommandFrame) {
        self.last_command_sequence = c.header.sequence;
        self.last_command_snap = c.snap_command;
    }

    /// Whether the loop must end because its supervisor is gone.
    fn supervisor_gone(&mut self) -> Option<End> {
        self.supervisor
            .gone(now_ns())
            .then_some(End::SupervisorGone)
    }

    /// How the loop ends with its controller gone: because the supervisor is, when
    /// it is (whose children all end at once).
    fn controller_gone(&self) -> End {
        if self.supervisor.gone_now() {
            End::SupervisorGone
        } else {
            End::ControllerGone
        }
    }

    /// How the loop must end by the run control received, if it must.
    fn run_control_end(&mut self) -> anyhow::Result<Option<End>> {
        Ok(match self.ports.control.latest_command()? {
            Some(RunCommand::Stop) => Some(End::Stopped),
            Some(RunCommand::Failsafe) => Some(End::Failsafe),
            _ => None,
        })
    }

    /// Publishes measurement and truth for cycle `k` at physical time `t_ns`, stamped
    /// `computed_ns` (the clock reading that ended the integration up to this sample,
    /// which took `compute_ns`); returns the measurement's publish time. The loop's
    /// timing (latencies, tick jitter, compute times, stalls) is the supervisor's,
    /// from these stamps: the plant keeps no histogram.
    fn publish_sample(
        &mut self,
        k: u64,
        t_ns: u64,
        tick_lateness_ns: u64,
        computed_ns: u64,
        compute_ns: u64,
    ) -> anyhow::Result<u64> {
        let late = if k > 0 && self.previous_command_received_ns == 0 {
            FLAG_COMMAND_LATE
        } else {
            0
        };
        let flags = self.flags | late | if k + 1 == self.cycles { FLAG_FINAL } else { 0 };
        let mut truth = TruthFrame {
            header: FrameHeader::new(FrameKind::Truth, k, t_ns, flags),
            state: self.plant.truth().to_array(),
            tau4: self.plant.yaw_hold_torque(),
            tick_lateness_ns,
            previous_command_received_ns: self.previous_command_received_ns,
        };
        truth.header.set_compute_ns(compute_ns);
        self.previous_command_received_ns = 0;
        let y = self.plant.measure();
        let mut m = MeasurementFrame::new(k, t_ns, y, self.last_command_sequence, flags);
        m.header.set_compute_ns(compute_ns);
        m.applied_snap_command = self.last_command_snap;
        // The measurement first: it is what the loop waits for.
        let published =
            self.faults
                .publish(&self.ports.measurement, &mut m, k, computed_ns, |f| {
                    f.position[0] = f64::NAN
                })?;
        self.ports.truth.publish_at(&mut truth, computed_ns)?;
        Ok(if published {
            m.header.publish_time_ns
        } else {
            now_ns()
        })
    }

    fn lockstep(&mut self) -> anyhow::Result<End> {
        let dt = ns_to_s(self.period_ns);
        let mut current = ActuatorCommand::hover(self.plant.params().hover_thrust_n());
        // One clock reading ends each step and stamps the next cycle's frames, which
        // carry the step's time (none before the first).
        let mut computed = now_ns();
        let mut step_ns = 0;
        for k in 0..self.cycles {
            let published = self.publish_sample(k, k * self.period_ns, 0, computed, step_ns)?;
            // The answer cannot be there yet: sleep first, then look.
            let command = 'answer: loop {
                let wake = self.ports.command.wait(Duration::from_millis(50))?;
                while let Some(c) = self.ports.command.receive()? {
                    if c.estimate_sequence == k {
                        break 'answer Some(c);
                    }
                }
                if !wake.data {
                    // Quiet: what the taps hold goes to the supervisor now.
                    self.ports.measurement.flush_tap()?;
                    self.ports.truth.flush_tap()?;
                }
                if wake.control {
                    if let Some(end) = self.run_control_end()? {
                        return Ok(end);
                    }
                }
                if self.ports.command.producer_gone() {
                    return Ok(self.controller_gone());
                }
                if let Some(end) = self.supervisor_gone() {
                    return Ok(end);
                }
                if now_ns().saturating_sub(published) > bus::LOCKSTEP_COMMAND_WAIT_NS {
                    break None;
                }
            };
            let received = now_ns();
            match command {
                Some(c) => {
                    self.previous_command_received_ns = received;
                    if c.status == COMMAND_INFEASIBLE {
                        return Ok(End::ControllerInfeasible);
                    }
                    current = actuator(&c);
                    self.applied(&c);
                }
                None => self.commands_late += 1,
            }
            self.plant.step(&current, dt);
            computed = now_ns();
            step_ns = computed - received;
            self.completed = k + 1;
        }
        Ok(End::Completed)
    }

    fn realtime(&mut self) -> anyhow::Result<End> {
        let max_substep = ns_to_s(self.period_ns) / f64::from(self.plant.substeps());
        // Until the first command arrives the vehicle hovers, as the scenario starts.
        let mut current = ActuatorCommand::hover(self.plant.params().hover_thrust_n());
        let mut current_origin_ns = 0u64;
        let mut integrated_ns = 0u64;
        let start = now_ns();
        for k in 0..self.cycles {
            let tick = start + k * self.period_ns;
            let (t_ns, lateness, woke) = if k == 0 {
                (0, 0, start)
            } else {
                bus::sleep_until_ns(tick);
                let woke = now_ns();
                (woke - start, woke.saturating_sub(tick), woke)
            };
            // Integrate up to now with the command in effect.
            let offset = ns_to_s(integrated_ns.saturating_sub(current_origin_ns));
            self.plant
                .advance(&current, offset, ns_to_s(t_ns - integrated_ns), max_substep);
            integrated_ns = t_ns;
            let computed = now_ns();
            self.publish_sample(k, t_ns, lateness, computed, computed - woke)?;
            let next_tick = start + (k + 1) * self.period_ns;
            let mut answered = false;
            loop {
                // Sleep first (the answer cannot be there yet); a zero timeout after a
                // late wake-up still reports what is pending, the run control included.
                let timeout = Duration::from_nanos(next_tick.saturating_sub(now_ns()));
                let wake = self.ports.command.wait(timeout)?;
                while let Some(c) = self.ports.command.receive()? {
                    if c.status == COMMAND_INFEASIBLE {
                        return Ok(End::ControllerInfeasible);
                    }
                    // Apply it from its arrival: first integrate up to now with the old one.
                    let received = now_ns();
                    let arrival = received.saturating_sub(start).max(integrated_ns);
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
                    self.applied(&c);
                    if c.estimate_sequence == k {
                        answered = true;
                        self.previous_command_received_ns = received;
                    }
                }
                if wake.control {
                    if let Some(end) = self.run_control_end()? {
                        return Ok(end);
                    }
                }
                if answered || now_ns() >= next_tick {
                    break;
                }
                if self.ports.command.producer_gone() {
                    return Ok(self.controller_gone());
                }
            }
            if !answered {
                self.commands_late += 1;
            }
            self.completed = k + 1;
            if let Some(end) = self.supervisor_gone() {
                return Ok(end);
            }
        }
        Ok(End::Completed)
    }

    /// Waits for the supervisor's go, then runs the loop in `mode`: how it ended, and
    /// the loop's heap allocations (`None` without a go, or when not counted).
    fn run_from_go(&mut self, mode: Mode) -> anyhow::Result<(End, Option<u64>)> {
        loop {
            match self.ports.control.latest_command()? {
                Some(RunCommand::Run) => {
                    let window = AllocationWindow::open();
                    let end = match mode {
                        Mode::Lockstep => self.lockstep()?,
                        Mode::Realtime => self.realtime()?,
                    };
                    return Ok((end, window.close()));
                }
                Some(RunCommand::Stop) => return Ok((End::Stopped, None)),
                Some(RunCommand::Failsafe) => return Ok((End::Failsafe, None)),
                _ if self.supervisor_gone().is_some() => return Ok((End::SupervisorGone, None)),
                _ => {
                    // The go wakes the command input (`Event::Control`).
                    self.ports.command.wait(bus::INPUT_WAIT)?;
                }
            }
        }
    }

    /// The failsafe behaviour: level at hover thrust for `hold_s` of simulated time.
    fn hold_level(&mut self, hold_s: f64) -> FailsafeReport {
        let hold = LevelHold::new(self.plant.params());
        let dt = ns_to_s(self.period_ns);
        let steps = (hold_s / dt).round() as u64;
        for _ in 0..steps {
            let command = hold.command(&self.plant.truth().to_array());
            self.plant.step(&command, dt);
        }
        let s = self.plant.truth();
        FailsafeReport {
            held_s: steps as f64 * dt,
            final_attitude: [s.attitude[0], s.attitude[1]],
            final_velocity: s.velocity,
        }
    }
}

/// What the plant reads of the run's scenario file, in one read: the vehicle's nominal
/// parameters, its own section, and the values the supervisor resolved (period,
/// cycles, starting position).
#[derive(Deserialize)]
struct PlantScenario {
    vehicle: VehicleParams,
    plant: PlantConfig,
    #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
    resolved: ResolvedRun,
}

/// The vehicle, its faults and the loop's length, as the scenario and the flags say.
struct Setup {
    plant: Plant,
    faults: FaultPlan,
    cycles: u64,
    period_ns: u64,
}

/// Reads and checks the scenario and the flags (in this order, which decides the
/// error a run with several problems reports).
fn setup(process: &ProcessArgs, failsafe_hold_s: f64) -> anyhow::Result<Setup> {
    let scenario: PlantScenario = config_file::read(&process.scenario)?;
    let resolved = scenario.resolved;
    anyhow::ensure!(
        failsafe_hold_s.is_finite() && failsafe_hold_s >= 0.0,
        "--failsafe-hold-s = {failsafe_hold_s}: must be a number of seconds >= 0"
    );
    let faults = FaultPlan::for_role(
        &process.fault,
        Role::Plant,
        process.mode,
        resolved.period_ns,
    )?;
    let start = RigidBodyState::at_rest(resolved.initial_position_m);
    let plant = Plant::new(&scenario.plant, &scenario.vehicle, start)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(Setup {
        plant,
        faults,
        cycles: resolved.cycles,
        period_ns: resolved.period_ns,
    })
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let process = &args.process;
    let role = Role::Plant;
    let scheduling = apply_scheduling(role.as_str(), process.core, process.rt_priority);
    let setup = setup(process, args.failsafe_hold_s)?;

    let run = RunId::new(&process.run_id)?;
    let bus = Bus::join(&run, role.as_str())?;
    let ports = Ports {
        measurement: process.mode.stage_output(&bus, Topic::Measurement)?,
        truth: process.mode.truth_output(&bus)?,
        command: bus.input(Topic::Command, 64)?,
        // Polled: a run command wakes the plant through its command input.
        control: bus.polled_input(Topic::Control, 8)?,
    };
    let mut lp = Loop {
        plant: setup.plant,
        ports,
        supervisor: SupervisorWatch::of(&run),
        faults: setup.faults,
        cycles: setup.cycles,
        period_ns: setup.period_ns,
        flags: if process.mode == Mode::Lockstep {
            FLAG_LOCKSTEP
        } else {
            0
        },
        commands_late: 0,
        completed: 0,
        last_command_sequence: NO_SEQUENCE,
        last_command_snap: [0.0; 3],
        previous_command_received_ns: 0,
    };
    let (end, loop_allocations) = lp.run_from_go(process.mode)?;
    // The supervisor's failsafe, a controller or a supervisor that went away: the
    // vehicle levels itself rather than fly on with the last command.
    let failsafe = matches!(
        end,
        End::Failsafe | End::ControllerGone | End::SupervisorGone
    )
    .then(|| lp.hold_level(args.failsafe_hold_s));
    let report = ProcessReport {
        role,
        mode: process.mode,
        end: end.as_str().to_owned(),
        samples_sent: lp.ports.measurement.samples_sent() + lp.ports.truth.samples_sent(),
        loop_allocations,
        faults_applied: lp.faults.report(),
        control_input: InputReport::from(&lp.ports.control.counters),
        scheduling,
        stage: PlantReport {
            cycles_planned: lp.cycles,
            cycles_completed: lp.completed,
            commands_late: lp.commands_late,
            failsafe,
            command_input: InputReport::from(&lp.ports.command.counters),
        },
    };
    if let Some(path) = &process.report {
        bus::write_process_report(path, &report).map_err(anyhow::Error::msg)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The process's entry point (the `plant` executable is this function).
pub fn main() -> ExitCode {
    bus::process_main(Role::Plant, run)
}
