//! The simulated vehicle.
//!
//! [`model`] is the full Newton-Euler model of the paper, eqs (1)-(6), with the
//! gyroscopic signs corrected (docs/paper.md, Gyroscopic signs); [`Plant`] integrates it
//! with RK4 under a held [`ActuatorCommand`], closes an onboard yaw-hold loop for
//! `tau4`, and measures position with seeded Gaussian noise. Truth and measurement are
//! separate calls: evaluation reads [`Plant::truth`], the estimator only ever sees
//! [`Plant::measure`].

pub mod failsafe;
pub mod model;
mod noise;
pub mod process;
pub mod vehicle;

use quadloop_core::field::FieldErrors;
use quadloop_core::integrate::{rk4_span, rk4_step};
use quadloop_core::{ActuatorCommand, RigidBodyState, VehicleParams};
use serde::{Deserialize, Serialize};

pub use model::YawHold;
pub use noise::PositionNoise;

/// How the simulated vehicle differs from the controller's nominal model, and how it is
/// integrated and measured. This is the `[plant]` section of the configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// True mass = nominal mass x this (the paper's robustness case: 1.3).
    pub mass_scale: f64,
    /// True arm length = nominal arm x this.
    pub arm_scale: f64,
    /// True `[Ix, Iy, Iz]` = nominal x these, component by component.
    pub inertia_scale: [f64; 3],
    /// RK4 sub-steps per control period. One by default: at the paper's 1 kHz one RK4
    /// step per period gives the same run as sixteen, to the closed loop's own rounding
    /// noise (scenario/tests/integration_step.rs), and the plant's step is on every
    /// lockstep cycle's critical path.
    pub substeps: u32,
    /// Initial yaw, rad (the controller's reduced model assumes 0; the yaw hold brings
    /// it back).
    pub initial_yaw_rad: f64,
    /// The vehicle's onboard yaw loop, which produces `tau4`.
    pub yaw_hold: YawHold,
    /// Apply the thrust's within-period profile (`tau1_dot`, `tau1_ddot`) rather than
    /// holding `tau1`.
    pub follow_thrust_profile: bool,
    /// Position-measurement noise.
    pub noise: NoiseConfig,
}

/// Gaussian position noise, identical on every machine for one seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Standard deviation per axis, m (0: noise-free).
    pub std_m: f64,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            mass_scale: 1.0,
            arm_scale: 1.0,
            inertia_scale: [1.0; 3],
            substeps: 1,
            initial_yaw_rad: 0.0,
            yaw_hold: YawHold::default(),
            follow_thrust_profile: true,
            noise: NoiseConfig {
                std_m: 0.0,
                seed: 1,
            },
        }
    }
}

impl PlantConfig {
    /// The true vehicle this configuration simulates.
    pub fn true_params(&self, nominal: &VehicleParams) -> VehicleParams {
        nominal.scaled(self.mass_scale, self.arm_scale, self.inertia_scale)
    }

    pub fn validate(&self, errors: &mut FieldErrors) {
        // The true vehicle is the nominal one scaled: a factor of 100 either way is far
        // beyond any mismatch study and keeps the true parameters normal numbers.
        let (low, high) = (1e-2, 1e2);
        errors.within("plant.mass_scale", self.mass_scale, low, high, "");
        errors.within("plant.arm_scale", self.arm_scale, low, high, "");
        for (i, s) in self.inertia_scale.iter().enumerate() {
            errors.within(&format!("plant.inertia_scale[{i}]"), *s, low, high, "");
        }
        if self.substeps == 0 || self.substeps > 1000 {
            errors.push(quadloop_core::FieldError::new(
                "plant.substeps",
                self.substeps,
                "must be an integer in 1..=1000",
            ));
        }
        errors.in_range(
            "plant.initial_yaw_rad",
            self.initial_yaw_rad,
            -std::f64::consts::PI,
            std::f64::consts::PI,
        );
        errors.non_negative("plant.yaw_hold.kp_nm_per_rad", self.yaw_hold.kp_nm_per_rad);
        errors.non_negative(
            "plant.yaw_hold.kd_nms_per_rad",
            self.yaw_hold.kd_nms_per_rad,
        );
        errors.non_negative("plant.noise.std_m", self.noise.std_m);
    }
}

/// The simulated vehicle: true parameters, state, sub-stepped RK4 and a noisy sensor.
#[derive(Debug, Clone)]
pub struct Plant {
    params: VehicleParams,
    state: [f64; 12],
    yaw_hold: YawHold,
    substeps: u32,
    follow_thrust_profile: bool,
    noise: PositionNoise,
    time_s: f64,
    last_tau4: f64,
}

impl Plant {
    /// A plant at `initial` (its yaw replaced by `config.initial_yaw_rad`).
    ///
    /// `config` must have passed [`PlantConfig::validate`]; a noise level it would have
    /// refused is refused here too.
    pub fn new(
        config: &PlantConfig,
        nominal: &VehicleParams,
        initial: RigidBodyState,
    ) -> Result<Self, FieldErrors> {
        let mut errors = FieldErrors::default();
        config.validate(&mut errors);
        errors.into_result()?;
        let mut state = initial.to_array();
        state[8] = config.initial_yaw_rad;
        Ok(Self {
            params: config.true_params(nominal),
            state,
            yaw_hold: config.yaw_hold,
            substeps: config.substeps,
            follow_thrust_profile: config.follow_thrust_profile,
            noise: PositionNoise::new(config.noise.std_m, config.noise.seed),
            time_s: 0.0,
            last_tau4: 0.0,
        })
    }

    /// Advances the vehicle by `dt` seconds under `command`.
    pub fn step(&mut self, command: &ActuatorCommand, dt: f64) {
        let h = dt / f64::from(self.substeps);
        let params = self.params;
        let yaw_hold = self.yaw_hold;
        let profile = self.follow_thrust_profile;
        self.last_tau4 = yaw_hold.torque(&self.state);
        for i in 0..self.substeps {
            let t0 = f64::from(i) * h;
            self.state = rk4_step(&self.state, t0, h, |tau, x| {
                let tau1 = if profile {
                    command.thrust_at(tau)
                } else {
                    command.tau1
                };
                let inputs = [tau1, command.tau2, command.tau3, yaw_hold.torque(x)];
                model::derivative(x, &inputs, &params)
            });
        }
        self.time_s += dt;
    }

    /// Advances the vehicle by `dt` seconds under `command`, starting `offset_s` into the
    /// command's thrust profile, with sub-steps no longer than `max_substep_s`. The
    /// real-time plant uses this to integrate exactly the time that passed, switching
    /// commands at the moment they arrive.
    pub fn advance(
        &mut self,
        command: &ActuatorCommand,
        offset_s: f64,
        dt: f64,
        max_substep_s: f64,
    ) {
        if !(dt > 0.0) {
            return;
        }
        let params = self.params;
        let yaw_hold = self.yaw_hold;
        let profile = self.follow_thrust_profile;
        self.last_tau4 = yaw_hold.torque(&self.state);
        self.state = rk4_span(&self.state, offset_s, dt, max_substep_s, |tau, x| {
            let tau1 = if profile {
                command.thrust_at(tau)
            } else {
                command.tau1
            };
            model::derivative(
                x,
                &[tau1, command.tau2, command.tau3, yaw_hold.torque(x)],
                &params,
            )
        });
        self.time_s += dt;
    }

    /// The yaw hold's torque at the current state, N m.
    pub fn yaw_hold_torque(&self) -> f64 {
        self.yaw_hold.torque(&self.state)
    }

    /// RK4 sub-steps per control period.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// The true state (for evaluation only).
    pub fn truth(&self) -> RigidBodyState {
        RigidBodyState::from_array(&self.state)
    }

    /// A position measurement of the current state.
    pub fn measure(&mut self) -> [f64; 3] {
        let p = [self.state[0], self.state[1], self.state[2]];
        self.noise.corrupt(p)
    }

    /// The yaw hold's torque at the start of the last step, N m.
    pub fn last_tau4(&self) -> f64 {
        self.last_tau4
    }

    /// Physical time simulated so far, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The true parameters being simulated.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_thrust_holds_the_true_vehicle_still() {
        let config = PlantConfig {
            mass_scale: 1.3,
            ..PlantConfig::default()
        };
        let nominal = VehicleParams::AR_DRONE;
        let mut plant =
            Plant::new(&config, &nominal, RigidBodyState::at_rest([1.0, 2.0, 3.0])).expect("ok");
        let hover = ActuatorCommand::hover(plant.params().hover_thrust_n());
        for _ in 0..1000 {
            plant.step(&hover, 1e-3);
        }
        let truth = plant.truth();
        assert!((truth.position[2] - 3.0).abs() < 1e-12, "{truth:?}");
        // The nominal hover thrust is 30% short for the heavier true vehicle: it sinks.
        let mut plant =
            Plant::new(&config, &nominal, RigidBodyState::at_rest([0.0; 3])).expect("ok");
        for _ in 0..1000 {
            plant.step(&ActuatorCommand::hover(nominal.hover_thrust_n()), 1e-3);
        }
        let expected = -0.5 * 9.81 * (1.0 - 1.0 / 1.3);
        assert!((plant.truth().position[2] - expected).abs() < 1e-9);
    }

    #[test]
    fn thrust_profile_is_followed_within_the_period() {
        let config = PlantConfig::default();
        let nominal = VehicleParams::AR_DRONE;
        let m = nominal.mass_kg;
        let g = nominal.gravity_mps2;
        let command = ActuatorCommand {
            tau1: m * g,
            tau1_dot: 0.0,
            tau1_ddot: 6.0 * m,
            ..ActuatorCommand::default()
        };
        let mut plant = Plant::new(&config, &nominal, RigidBodyState::default()).expect("ok");
        plant.step(&command, 0.1);
        // zdd = 3 t^2  ->  z = t^4 / 4, exactly integrable by RK4 sub-steps up to rounding.
        let z = plant.truth().position[2];
        assert!((z - 0.1f64.powi(4) / 4.0).abs() < 1e-10, "z = {z}");
    }

    #[test]
    fn invalid_config_is_refused_with_field_names() {
        let config = PlantConfig {
            substeps: 0,
            noise: NoiseConfig {
                std_m: -1.0,
                seed: 0,
            },
            ..PlantConfig::default()
        };
        let err = Plant::new(&config, &VehicleParams::AR_DRONE, RigidBodyState::default())
            .expect_err("invalid");
        let text = err.to_string();
        assert!(text.contains("plant.substeps"), "{text}");
        assert!(text.contains("plant.noise.std_m"), "{text}");
    }
}
