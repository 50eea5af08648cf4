//! What the plant role's loop ([`crate::process`]) drives: a vehicle it samples at each
//! tick and commands as commands arrive. The simulated vehicle ([`SimulatedVehicle`])
//! is one; a bridge to a real vehicle or another simulator (the `mavlink-bridge`
//! crate) is another, and shares the loop, its timing, faults, failsafe and report.

use quadloop_core::clock::ns_to_s;
use quadloop_core::ActuatorCommand;
use serde::{Deserialize, Serialize};

use crate::failsafe::LevelHold;
use crate::Plant;

/// The vehicle at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// When the vehicle was in this state, ns of run time: the time asked for, or
    /// the nearest a vehicle's own clock resolves (MAVLink's microseconds).
    pub time_ns: u64,
    /// The best full state known, `[x, y, z, xd, yd, zd, theta, phi, psi, thetad,
    /// phid, psid]`: the truth of a simulation, a real vehicle's own estimate.
    pub state: [f64; 12],
    /// The yaw torque its onboard yaw loop applies, N m.
    pub tau4: f64,
    /// The position measurement, m.
    pub position: [f64; 3],
    /// Which rotors were at a limit over the interval ending here (bit i: rotor i;
    /// 0 for a vehicle without rotor limits).
    pub saturation: u32,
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

impl FailsafeReport {
    /// The report of a hold of `held_s` that ended at `state`.
    pub fn after(held_s: f64, state: &[f64; 12]) -> Self {
        Self {
            held_s,
            final_attitude: [state[6], state[7]],
            final_velocity: [state[3], state[4], state[5]],
        }
    }
}

/// A link to a vehicle outside the process, as its report counts it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleLinkReport {
    /// What the link is, e.g. "MAVLink over UDP to 127.0.0.1:14560 (the emulator)".
    pub link: String,
    pub messages_sent: u64,
    pub answers_received: u64,
    /// Answers that were not the one awaited (an earlier message's), skipped.
    pub answers_skipped: u64,
    /// Messages received that the link could not use, and the first such reason.
    pub messages_refused: u64,
    pub first_refusal: Option<String>,
}

/// What the plant role's loop drives. Times are the run's (ns since the loop's first
/// sample); both calls see them in order.
pub trait Vehicle {
    /// From `t_ns` on, `command` drives the vehicle (it flew the previous one until
    /// then); its thrust profile counts from `origin_ns`, the sample it answers.
    fn command(
        &mut self,
        t_ns: u64,
        command: &ActuatorCommand,
        origin_ns: u64,
    ) -> anyhow::Result<()>;

    /// The vehicle at `t_ns`, flown up to then under the command in effect.
    fn sample(&mut self, t_ns: u64) -> anyhow::Result<Sample>;

    /// After a failsafe: the vehicle levels itself at hover thrust for `hold_s`, at
    /// the loop's period `period_ns`.
    fn hold_level(&mut self, hold_s: f64, period_ns: u64) -> anyhow::Result<FailsafeReport>;

    /// Its link's counts, for a vehicle outside the process.
    fn link_report(&self) -> Option<VehicleLinkReport> {
        None
    }
}

/// The simulated vehicle ([`Plant`]) as the loop's vehicle: it integrates exactly the
/// time between the loop's calls, switching commands at the moment they are given.
pub struct SimulatedVehicle {
    plant: Plant,
    current: ActuatorCommand,
    current_origin_ns: u64,
    integrated_ns: u64,
    max_substep_s: f64,
}

impl SimulatedVehicle {
    /// `plant`, integrated in steps of at most `period_ns / substeps`, at hover thrust
    /// until the first command.
    pub fn new(plant: Plant, period_ns: u64) -> Self {
        let max_substep_s = ns_to_s(period_ns) / f64::from(plant.substeps());
        let current = ActuatorCommand::hover(plant.params().hover_thrust_n());
        Self {
            plant,
            current,
            current_origin_ns: 0,
            integrated_ns: 0,
            max_substep_s,
        }
    }

    fn integrate_to(&mut self, t_ns: u64) {
        let t_ns = t_ns.max(self.integrated_ns);
        let offset = ns_to_s(self.integrated_ns.saturating_sub(self.current_origin_ns));
        self.plant.advance(
            &self.current,
            offset,
            ns_to_s(t_ns - self.integrated_ns),
            self.max_substep_s,
        );
        self.integrated_ns = t_ns;
    }
}

impl Vehicle for SimulatedVehicle {
    fn command(
        &mut self,
        t_ns: u64,
        command: &ActuatorCommand,
        origin_ns: u64,
    ) -> anyhow::Result<()> {
        self.integrate_to(t_ns);
        self.current = *command;
        self.current_origin_ns = origin_ns;
        Ok(())
    }

    fn sample(&mut self, t_ns: u64) -> anyhow::Result<Sample> {
        self.integrate_to(t_ns);
        let state = self.plant.truth().to_array();
        Ok(Sample {
            time_ns: t_ns,
            state,
            tau4: self.plant.yaw_hold_torque(),
            position: self.plant.measure(),
            saturation: 0,
        })
    }

    /// In simulated time: the hold costs no wall-clock time.
    fn hold_level(&mut self, hold_s: f64, period_ns: u64) -> anyhow::Result<FailsafeReport> {
        let hold = LevelHold::new(self.plant.params());
        let dt = ns_to_s(period_ns);
        let steps = (hold_s / dt).round() as u64;
        for _ in 0..steps {
            let command = hold.command(&self.plant.truth().to_array());
            self.plant.step(&command, dt);
        }
        Ok(FailsafeReport::after(
            steps as f64 * dt,
            &self.plant.truth().to_array(),
        ))
    }
}
