//! A vehicle on the other end of a MAVLink link, as the plant role's loop drives it
//! ([`plant::vehicle::Vehicle`]): each sample sends the rotor outputs in effect and
//! waits for the vehicle's `ODOMETRY` of that time; each command sends new outputs
//! from its arrival on. The mixer turns the paper's inputs into rotor outputs within
//! the rotors' limits, and which rotors it clipped goes into the next measurement.

use std::time::Duration;

use anyhow::Context;
use mavlink::dialects::common::MavMessage;
use plant::failsafe::LevelHold;
use plant::vehicle::{FailsafeReport, Sample, Vehicle, VehicleLinkReport};
use plant::YawHold;
use quadloop_core::clock::ns_to_s;
use quadloop_core::{ActuatorCommand, VehicleParams};

use crate::mixer::{MotorMixer, SaturationBits};
use crate::ned::from_ned;
use crate::wire::{actuator_controls, state_of, Link};

/// What the bridge knows of the vehicle it flies.
#[derive(Debug, Clone, Copy)]
pub struct VehicleModel {
    /// The vehicle's parameters: its hover thrust drives it until the first command,
    /// and the failsafe's level hold is tuned for them.
    pub params: VehicleParams,
    pub mixer: MotorMixer,
    /// The onboard yaw loop, which the bridge closes from the vehicle's last state.
    pub yaw_hold: YawHold,
    /// Whether the rotor outputs follow each command's thrust profile (`tau1_dot`,
    /// `tau1_ddot`) from one message to the next, rather than hold `tau1`.
    pub follow_thrust_profile: bool,
}

/// The vehicle over MAVLink.
pub struct MavlinkVehicle {
    link: Link,
    model: VehicleModel,
    lockstep: bool,
    answer_timeout: Duration,
    current: ActuatorCommand,
    current_origin_ns: u64,
    /// The vehicle's last state, in the model's order (the yaw loop's input).
    last_state: [f64; 12],
    /// The time of the last message sent, us (messages go out in time order).
    last_time_usec: u64,
    /// Rotors clipped since the last sample.
    saturation: SaturationBits,
    counts: VehicleLinkReport,
}

impl MavlinkVehicle {
    /// A vehicle on `link` (`describe` says where, for the report), believed at
    /// `start`, answering each message within `answer_timeout`.
    pub fn new(
        link: Link,
        describe: String,
        model: VehicleModel,
        start: [f64; 12],
        lockstep: bool,
        answer_timeout: Duration,
    ) -> Self {
        Self {
            link,
            model,
            lockstep,
            answer_timeout,
            current: ActuatorCommand::hover(model.params.hover_thrust_n()),
            current_origin_ns: 0,
            last_state: start,
            last_time_usec: 0,
            saturation: 0,
            counts: VehicleLinkReport {
                link: describe,
                ..VehicleLinkReport::default()
            },
        }
    }

    /// Sends the outputs of the command in effect at `t_ns`; returns the message's time.
    fn send_outputs(&mut self, t_ns: u64) -> anyhow::Result<u64> {
        let time_usec = (t_ns / 1000).max(self.last_time_usec);
        let tau1 = if self.model.follow_thrust_profile {
            self.current.thrust_at(ns_to_s(
                (time_usec * 1000).saturating_sub(self.current_origin_ns),
            ))
        } else {
            self.current.tau1
        };
        let tau4 = self.model.yaw_hold.torque(&self.last_state);
        let inputs = [tau1, self.current.tau2, self.current.tau3, tau4];
        let (thrusts, clipped) = self.model.mixer.mix(&inputs);
        self.saturation |= clipped;
        let outputs = self.model.mixer.normalised(&thrusts);
        self.link
            .send(&actuator_controls(time_usec, &outputs, self.lockstep))
            .with_context(|| format!("sending actuator outputs to {}", self.counts.link))?;
        self.counts.messages_sent += 1;
        self.last_time_usec = time_usec;
        Ok(time_usec)
    }

    /// Waits for the vehicle's state at `time_usec`, skipping earlier answers.
    fn await_state(&mut self, time_usec: u64) -> anyhow::Result<[f64; 12]> {
        let deadline = std::time::Instant::now() + self.answer_timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            anyhow::ensure!(
                !left.is_zero(),
                "{} did not answer the actuator outputs of t = {time_usec} us within {} ms \
                 (--answer-timeout-ms): no ODOMETRY of that time",
                self.counts.link,
                self.answer_timeout.as_millis()
            );
            let message = match self.link.receive(Some(left)) {
                Ok(Some(m)) => m,
                Ok(None) => continue,
                Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                    self.refused(format!("a datagram that is not MAVLink v2: {e}"));
                    continue;
                }
                Err(e) => {
                    return Err(e).with_context(|| format!("receiving from {}", self.counts.link))
                }
            };
            let MavMessage::ODOMETRY(odometry) = message else {
                // Heartbeats and the like: not the bridge's business.
                continue;
            };
            if odometry.time_usec != time_usec {
                self.counts.answers_skipped += 1;
                continue;
            }
            self.counts.answers_received += 1;
            let state = state_of(&odometry)
                .map_err(anyhow::Error::from)
                .and_then(|s| from_ned(&s).map_err(anyhow::Error::from));
            return state.with_context(|| format!("the vehicle's ODOMETRY of t = {time_usec} us"));
        }
    }

    fn refused(&mut self, why: String) {
        self.counts.messages_refused += 1;
        self.counts.first_refusal.get_or_insert(why);
    }
}

impl Vehicle for MavlinkVehicle {
    fn command(
        &mut self,
        t_ns: u64,
        command: &ActuatorCommand,
        origin_ns: u64,
    ) -> anyhow::Result<()> {
        self.current = *command;
        self.current_origin_ns = origin_ns;
        // Its answer (the state at the switch) is not needed: the next sample skips it.
        self.send_outputs(t_ns)?;
        Ok(())
    }

    fn sample(&mut self, t_ns: u64) -> anyhow::Result<Sample> {
        let time_usec = self.send_outputs(t_ns)?;
        let state = self.await_state(time_usec)?;
        self.last_state = state;
        Ok(Sample {
            time_ns: time_usec * 1000,
            state,
            tau4: self.model.yaw_hold.torque(&state),
            position: [state[0], state[1], state[2]],
            saturation: std::mem::take(&mut self.saturation),
        })
    }

    /// In real time: a vehicle outside the process is held for as long as it takes.
    fn hold_level(&mut self, hold_s: f64, period_ns: u64) -> anyhow::Result<FailsafeReport> {
        let hold = LevelHold::new(&self.model.params);
        let steps = (hold_s / ns_to_s(period_ns)).round() as u64;
        let wall_start = bus::now_ns();
        let t0 = self.last_time_usec * 1000;
        for i in 1..=steps {
            bus::sleep_until_ns(wall_start + i * period_ns);
            let t = t0 + i * period_ns;
            let s = self.sample(t)?;
            let level = hold.command(&s.state);
            self.command(t, &level, t)?;
        }
        Ok(FailsafeReport::after(
            steps as f64 * ns_to_s(period_ns),
            &self.last_state,
        ))
    }

    fn link_report(&self) -> Option<VehicleLinkReport> {
        Some(self.counts.clone())
    }
}
