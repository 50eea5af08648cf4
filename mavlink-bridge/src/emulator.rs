//! The vehicle behind the messages: the model of docs/paper.md driven by four rotor
//! outputs, as a simulator behind PX4's simulator interface would be. It holds each
//! set of outputs from the time it takes effect until the next (zero-order hold, as
//! real motor controllers do), integrates the rigid body with RK4 in between, and
//! reports its state at each message's time.

use quadloop_core::integrate::rk4_span;
use quadloop_core::VehicleParams;

use crate::mixer::{Inputs, MixerError, MotorMixer};
use crate::ned::{to_ned, NedState};

/// An actuator message the vehicle cannot act on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActuateError {
    #[error("time_usec = {time_usec}: earlier than the vehicle's time {now_usec} us; expected a later time, or 0 to start a new flight")]
    TimeBackwards { time_usec: u64, now_usec: u64 },
    #[error(transparent)]
    Output(#[from] MixerError),
}

/// The emulated vehicle.
#[derive(Debug, Clone)]
pub struct VehicleEmulator {
    params: VehicleParams,
    mixer: MotorMixer,
    start: [f64; 12],
    state: [f64; 12],
    /// The inputs the rotors give from `now_usec` on.
    held: Inputs,
    /// The time of the last message (`None` before the first of a flight).
    now_usec: Option<u64>,
    max_step_s: f64,
}

impl VehicleEmulator {
    /// A vehicle of true parameters `params` and rotors `mixer`, at `start` (the
    /// model's state order), integrating in steps of at most `max_step_s`.
    pub fn new(
        params: VehicleParams,
        mixer: MotorMixer,
        start: [f64; 12],
        max_step_s: f64,
    ) -> Self {
        Self {
            params,
            mixer,
            start,
            state: start,
            held: [0.0; 4],
            now_usec: None,
            max_step_s,
        }
    }

    /// Acts on rotor outputs `outputs` (normalised) taking effect at `time_usec`:
    /// integrates up to then under the outputs held before, then holds these. The
    /// state at `time_usec`, in MAVLink's frames. Time 0 after a flight starts a new
    /// one from the starting state. A refused message changes nothing.
    pub fn actuate(
        &mut self,
        time_usec: u64,
        outputs: &[f32; 4],
    ) -> Result<NedState, ActuateError> {
        let thrusts = self.mixer.from_normalised(outputs)?;
        match self.now_usec {
            Some(now) if time_usec == 0 && now > 0 => self.state = self.start,
            Some(now) if time_usec < now => {
                return Err(ActuateError::TimeBackwards {
                    time_usec,
                    now_usec: now,
                })
            }
            Some(now) => self.integrate(1e-6 * (time_usec - now) as f64),
            None => {}
        }
        self.now_usec = Some(time_usec);
        self.held = self.mixer.inputs(&thrusts);
        Ok(to_ned(&self.state))
    }

    /// The state in the model's order (for tests and the emulator's own report).
    pub fn state(&self) -> &[f64; 12] {
        &self.state
    }

    fn integrate(&mut self, span_s: f64) {
        let (inputs, params) = (self.held, self.params);
        self.state = rk4_span(&self.state, 0.0, span_s, self.max_step_s, |_, x| {
            plant::model::derivative(x, &inputs, &params)
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::{Plant, PlantConfig};
    use quadloop_core::{ActuatorCommand, RigidBodyState};

    fn params() -> VehicleParams {
        VehicleParams::AR_DRONE
    }

    fn mixer() -> MotorMixer {
        MotorMixer::new(0.016, 3.0).expect("valid mixer")
    }

    fn emulator(start: [f64; 12]) -> VehicleEmulator {
        VehicleEmulator::new(params(), mixer(), start, 1e-3)
    }

    fn outputs_for(inputs: &Inputs) -> [f32; 4] {
        let m = mixer();
        let (f, saturated) = m.mix(inputs);
        assert_eq!(saturated, 0, "inputs within the rotors' limits");
        m.normalised(&f)
    }

    #[test]
    fn hover_outputs_hold_the_vehicle_where_it_is() {
        let mut start = [0.0; 12];
        start[2] = 1.0;
        let mut v = emulator(start);
        let hover = outputs_for(&[params().hover_thrust_n(), 0.0, 0.0, 0.0]);
        for k in 0..=1000u64 {
            v.actuate(k * 1000, &hover).expect("valid");
        }
        // float32 outputs: the thrust is hover to ~1e-7 relative.
        assert!((v.state()[2] - 1.0).abs() < 1e-5, "{:?}", v.state());
    }

    #[test]
    fn the_vehicle_moves_as_the_simulated_plant_under_the_same_held_inputs() {
        let inputs = [params().hover_thrust_n() * 1.05, 0.01, -0.008, 0.0];
        let mut v = emulator([0.0; 12]);
        let outputs = outputs_for(&inputs);
        // What the rotors give, after float32 rounding of the outputs.
        let given = mixer().inputs(&mixer().from_normalised(&outputs).expect("in range"));
        let config = PlantConfig {
            follow_thrust_profile: false,
            yaw_hold: plant::YawHold {
                kp_nm_per_rad: 0.0,
                kd_nms_per_rad: 0.0,
            },
            ..PlantConfig::default()
        };
        let mut p =
            Plant::new(&config, &params(), RigidBodyState::at_rest([0.0; 3])).expect("plant");
        let command = ActuatorCommand {
            tau1: given[0],
            tau2: given[1],
            tau3: given[2],
            ..ActuatorCommand::default()
        };
        v.actuate(0, &outputs).expect("valid");
        for k in 1..=500u64 {
            v.actuate(k * 1000, &outputs).expect("valid");
            p.step(&command, 1e-3);
        }
        let (a, b) = (v.state(), p.truth().to_array());
        for i in 0..12 {
            // The same RK4 on the same inputs, but for tau4: the plant's yaw hold is off
            // and the mixer's tau4 is float32 rounding of 0.
            assert!(
                (a[i] - b[i]).abs() < 1e-6 * (1.0 + b[i].abs()),
                "component {i}: {} vs {}",
                a[i],
                b[i]
            );
        }
        assert!(a[0].abs() > 1e-3, "the vehicle did move: {a:?}");
    }

    #[test]
    fn new_outputs_take_effect_at_their_time_not_before() {
        let hover = outputs_for(&[params().hover_thrust_n(), 0.0, 0.0, 0.0]);
        let climb = outputs_for(&[params().hover_thrust_n() * 1.2, 0.0, 0.0, 0.0]);
        let mut v = emulator([0.0; 12]);
        v.actuate(0, &hover).expect("valid");
        let at_switch = v.actuate(100_000, &climb).expect("valid");
        assert!(
            at_switch.position_ned[2].abs() < 1e-6,
            "still level at the switch: {at_switch:?}"
        );
        let later = v.actuate(200_000, &climb).expect("valid");
        // 0.2 g up for 0.1 s: 0.5 a t^2 = 9.81 mm (NED z is down).
        let expected = -0.5 * 0.2 * params().gravity_mps2 * 0.01;
        assert!((later.position_ned[2] - expected).abs() < 1e-5, "{later:?}");
    }

    #[test]
    fn time_backwards_is_refused_and_time_zero_starts_a_new_flight() {
        let hover = outputs_for(&[params().hover_thrust_n() * 1.2, 0.0, 0.0, 0.0]);
        let mut v = emulator([0.0; 12]);
        v.actuate(0, &hover).expect("valid");
        v.actuate(50_000, &hover).expect("valid");
        let before = *v.state();
        let e = v.actuate(40_000, &hover).expect_err("backwards");
        assert_eq!(
            e,
            ActuateError::TimeBackwards {
                time_usec: 40_000,
                now_usec: 50_000
            }
        );
        assert!(e.to_string().contains("time_usec = 40000"), "{e}");
        assert_eq!(*v.state(), before, "a refused message changes nothing");
        v.actuate(0, &hover).expect("a new flight");
        assert_eq!(*v.state(), [0.0; 12]);
    }

    #[test]
    fn an_output_outside_its_range_is_refused_naming_the_rotor() {
        let mut v = emulator([0.0; 12]);
        let e = v
            .actuate(0, &[0.2, 1.5, 0.2, 0.2])
            .expect_err("1.5 refused");
        assert!(e.to_string().contains("left rotor"), "{e}");
    }
}
