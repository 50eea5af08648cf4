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
    ProcessReport, Role, RunId, Scheduling, SupervisorWatch, Topic,
};
use clap::Parser;
use frames::{
    CommandFrame, ControlFrame, FrameHeader, FrameKind, MeasurementFrame, RunCommand, TruthFrame,
    COMMAND_INFEASIBLE, FLAG_COMMAND_LATE, FLAG_FINAL, FLAG_LOCKSTEP, NO_SEQUENCE,
};
use quadloop_core::command_effects::{self, CommandEffects};
use quadloop_core::config_file;
use quadloop_core::{ActuatorCommand, ResolvedRun, RigidBodyState, VehicleParams};
use serde::{Deserialize, Serialize};

pub use crate::vehicle::FailsafeReport;
use crate::vehicle::{Sample, SimulatedVehicle, Vehicle, VehicleLinkReport};
use crate::{Plant, PlantConfig};

#[derive(Parser)]
#[command(
    name = "plant",
    about = "The simulated quadrotor process of a quadloop run."
)]
struct Args {
    #[command(flatten)]
    role: PlantRoleArgs,
}

/// The flags of every plant-role process (the simulated plant, a bridge): the run's,
/// and the failsafe hold.
#[derive(clap::Args)]
pub struct PlantRoleArgs {
    #[command(flatten)]
    pub process: ProcessArgs,
    /// How long the vehicle levels itself after a failsafe before the process ends, s.
    #[arg(long, default_value = "0.5")]
    pub failsafe_hold_s: f64,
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
    /// The loop could not go on: its vehicle or its ports failed (the error is in
    /// the report).
    Error,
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
            End::Error => "error",
        }
    }
}

/// The plant's own part of its report ([`bus::ProcessReport`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    pub cycles_planned: u64,
    pub cycles_completed: u64,
    /// Ticks at which the command answering the previous measurement had not arrived.
    pub commands_late: u64,
    /// Samples whose measurement reported a rotor at a limit.
    #[serde(default)]
    pub saturated_samples: u64,
    pub failsafe: Option<FailsafeReport>,
    pub command_input: InputReport,
    /// The link of a vehicle outside the process (a bridge), `None` for the simulated one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle_link: Option<VehicleLinkReport>,
    /// Why the loop ended with `error`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// What command `c` asks of the actuators.
pub fn actuator(c: &CommandFrame) -> ActuatorCommand {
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

struct Loop<V> {
    vehicle: V,
    ports: Ports,
    supervisor: SupervisorWatch,
    faults: FaultPlan,
    cycles: u64,
    period_ns: u64,
    flags: u32,
    commands_late: u64,
    saturated_samples: u64,
    completed: u64,
    /// The last command applied, which every measurement after it names and echoes
    /// the snap of (what drove the chains, for the observer).
    last_command_sequence: u64,
    last_command_snap: [f64; 3],
    /// When the command answering the previous measurement arrived (0: not yet).
    previous_command_received_ns: u64,
    /// When each cycle's command took effect, for a bit-for-bit replay of the run.
    command_effects: CommandEffects,
}

impl<V: Vehicle> Loop<V> {
    /// `c` drives the vehicle from `t_ns` (run time) on.
    fn apply(&mut self, t_ns: u64, c: &CommandFrame) -> anyhow::Result<()> {
        self.vehicle
            .command(t_ns, &actuator(c), c.header.sample_time_ns)?;
        self.command_effects.record(c.estimate_sequence, t_ns);
        self.last_command_sequence = c.header.sequence;
        self.last_command_snap = c.snap_command;
        Ok(())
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

    /// Publishes measurement and truth of `sample`, cycle `k`, stamped `computed_ns` (the clock reading that ended the integration up to this
    /// sample, which took `compute_ns`); returns the measurement's publish time. The
    /// loop's timing (latencies, tick jitter, compute times, stalls) is the
    /// supervisor's, from these stamps: the plant keeps no histogram.
    fn publish_sample(
        &mut self,
        k: u64,
        sample: &Sample,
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
            header: FrameHeader::new(FrameKind::Truth, k, sample.time_ns, flags),
            state: sample.state,
            tau4: sample.tau4,
            tick_lateness_ns,
            previous_command_received_ns: self.previous_command_received_ns,
        };
        truth.header.set_compute_ns(compute_ns);
        self.previous_command_received_ns = 0;
        let mut m = MeasurementFrame::new(
            k,
            sample.time_ns,
            sample.position,
            self.last_command_sequence,
            flags,
        );
        m.header.set_compute_ns(compute_ns);
        m.applied_snap_command = self.last_command_snap;
        m.saturation = sample.saturation;
        if sample.saturation != 0 {
            self.saturated_samples += 1;
        }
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
        // One clock reading ends each step and stamps the next cycle's frames, which
        // carry the step's time (none before the first).
        let mut sample = self.vehicle.sample(0)?;
        let mut computed = now_ns();
        let mut step_ns = 0;
        for k in 0..self.cycles {
            let t_ns = k * self.period_ns;
            let published = self.publish_sample(k, &sample, 0, computed, step_ns)?;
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
                    self.apply(t_ns, &c)?;
                }
                None => self.commands_late += 1,
            }
            sample = self.vehicle.sample(t_ns + self.period_ns)?;
            computed = now_ns();
            step_ns = computed - received;
            self.completed = k + 1;
        }
        Ok(End::Completed)
    }

    fn realtime(&mut self) -> anyhow::Result<End> {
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
            // Flown up to now with the command in effect.
            let sample = self.vehicle.sample(t_ns)?;
            let computed = now_ns();
            self.publish_sample(k, &sample, lateness, computed, computed - woke)?;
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
                    // In effect from its arrival.
                    let received = now_ns();
                    self.apply(received.saturating_sub(start), &c)?;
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
}

/// What a plant-role process reads of the run's scenario file, in one read: the
/// vehicle's nominal parameters, the `[plant]` section, and the values the supervisor
/// resolved (period, cycles, starting position).
#[derive(Deserialize)]
pub struct PlantScenario {
    pub vehicle: VehicleParams,
    pub plant: PlantConfig,
    #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
    pub resolved: ResolvedRun,
}

impl PlantScenario {
    /// The scenario file the run's flags name.
    pub fn read(process: &ProcessArgs) -> anyhow::Result<Self> {
        Ok(config_file::read(&process.scenario)?)
    }
}

/// The loop a plant-role process flies, as the scenario and the flags say.
pub struct LoopPlan {
    pub faults: FaultPlan,
    pub cycles: u64,
    pub period_ns: u64,
    /// How long the vehicle levels itself after a failsafe, s.
    pub failsafe_hold_s: f64,
}

impl LoopPlan {
    /// Checks the flags against the resolved run.
    pub fn new(args: &PlantRoleArgs, resolved: &ResolvedRun) -> anyhow::Result<Self> {
        let (process, failsafe_hold_s) = (&args.process, args.failsafe_hold_s);
        anyhow::ensure!(
            failsafe_hold_s.is_finite() && failsafe_hold_s >= 0.0,
            "--failsafe-hold-s = {failsafe_hold_s}: must be a number of seconds >= 0"
        );
        let faults = process.fault_plan(Role::Plant, resolved.period_ns)?;
        Ok(Self {
            faults,
            cycles: resolved.cycles,
            period_ns: resolved.period_ns,
            failsafe_hold_s,
        })
    }
}

/// Joins the run, flies `vehicle` through `plan` from the supervisor's go to its end,
/// levels it after a failsafe and writes the report: the plant role's process around
/// any [`Vehicle`].
pub fn fly<V: Vehicle>(
    process: &ProcessArgs,
    scheduling: Scheduling,
    vehicle: V,
    plan: LoopPlan,
) -> anyhow::Result<ExitCode> {
    let role = Role::Plant;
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
        vehicle,
        ports,
        supervisor: SupervisorWatch::of(&run),
        faults: plan.faults,
        cycles: plan.cycles,
        period_ns: plan.period_ns,
        flags: if process.mode == Mode::Lockstep {
            FLAG_LOCKSTEP
        } else {
            0
        },
        commands_late: 0,
        saturated_samples: 0,
        completed: 0,
        last_command_sequence: NO_SEQUENCE,
        last_command_snap: [0.0; 3],
        previous_command_received_ns: 0,
        command_effects: CommandEffects::new(plan.cycles),
    };
    // A failed loop still reports (its counts say how far it came), then fails.
    let (end, loop_allocations, error) = match lp.run_from_go(process.mode) {
        Ok((end, allocations)) => (end, allocations, None),
        Err(e) => (End::Error, None, Some(e)),
    };
    // The supervisor's failsafe, a controller or a supervisor that went away: the
    // vehicle levels itself rather than fly on with the last command.
    let failsafe = if matches!(
        end,
        End::Failsafe | End::ControllerGone | End::SupervisorGone
    ) {
        Some(lp.vehicle.hold_level(plan.failsafe_hold_s, lp.period_ns)?)
    } else {
        None
    };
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
            saturated_samples: lp.saturated_samples,
            failsafe,
            command_input: InputReport::from(&lp.ports.command.counters),
            vehicle_link: lp.vehicle.link_report(),
            error: error.as_ref().map(|e| format!("{e:#}")),
        },
    };
    process.write_report(&report).map_err(anyhow::Error::msg)?;
    if let Some(report) = &process.report {
        let path = report.with_file_name(command_effects::FILE_NAME);
        if let Err(e) = std::fs::write(&path, lp.command_effects.to_csv()) {
            eprintln!(
                "plant: warning: {} not written ({e}): the run cannot be replayed bit for bit",
                path.display()
            );
        }
    }
    match error {
        Some(e) => Err(e),
        None => Ok(ExitCode::SUCCESS),
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse().role;
    let process = &args.process;
    let scheduling = apply_scheduling(Role::Plant.as_str(), process.core, process.rt_priority);
    // Read and checked in this order, which decides the error a run with several
    // problems reports.
    let scenario = PlantScenario::read(process)?;
    let plan = LoopPlan::new(&args, &scenario.resolved)?;
    let start = RigidBodyState::at_rest(scenario.resolved.initial_position_m);
    let plant = Plant::new(&scenario.plant, &scenario.vehicle, start)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    fly(
        process,
        scheduling,
        SimulatedVehicle::new(plant, plan.period_ns),
        plan,
    )
}

/// The process's entry point (the `plant` executable is this function).
pub fn main() -> ExitCode {
    bus::process_main(Role::Plant, run)
}
