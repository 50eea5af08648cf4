//! The simulated vehicle's failsafe: when the supervisor declares failsafe, the vehicle
//! stops following commands and levels itself at hover thrust, as an onboard attitude
//! loop would (it knows its own mass and inertias; yaw stays with the yaw hold).

use quadloop_core::{ActuatorCommand, VehicleParams};

/// Levels pitch and roll with a critically damped PD loop (5 rad/s) and holds thrust at
/// hover, corrected for the current tilt so the vehicle neither climbs nor sinks much.
#[derive(Debug, Clone, Copy)]
pub struct LevelHold {
    params: VehicleParams,
    omega: f64,
}

impl LevelHold {
    pub fn new(params: &VehicleParams) -> Self {
        Self {
            params: *params,
            omega: 5.0,
        }
    }

    /// The command for state `x` (the plant's 12-state array).
    pub fn command(&self, x: &[f64; 12]) -> ActuatorCommand {
        let p = &self.params;
        let (kp, kd) = (self.omega * self.omega, 2.0 * self.omega);
        let (theta, phi) = (x[6], x[7]);
        let tilt_cos = (theta.cos() * phi.cos()).max(0.5);
        ActuatorCommand {
            tau1: p.hover_thrust_n() / tilt_cos,
            tau1_dot: 0.0,
            tau1_ddot: 0.0,
            tau2: p.iy_kgm2 / p.arm_m * (-kp * theta - kd * x[9]),
            tau3: p.ix_kgm2 / p.arm_m * (-kp * phi - kd * x[10]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Plant, PlantConfig};
    use quadloop_core::RigidBodyState;

    #[test]
    fn a_tilted_vehicle_levels_and_stops_sinking() {
        let config = PlantConfig::default();
        let params = VehicleParams::AR_DRONE;
        let mut state = RigidBodyState::at_rest([0.0, 0.0, 5.0]);
        state.attitude = [0.3, -0.2, 0.0];
        state.attitude_rate = [1.0, 0.5, 0.0];
        let mut plant = Plant::new(&config, &params, state).expect("valid");
        let hold = LevelHold::new(plant.params());
        for _ in 0..3000 {
            let c = hold.command(&plant.truth().to_array());
            plant.step(&c, 1e-3);
        }
        let s = plant.truth();
        assert!(
            s.attitude[0].abs() < 1e-3 && s.attitude[1].abs() < 1e-3,
            "{s:?}"
        );
        assert!(
            s.velocity[2].abs() < 0.05,
            "still sinking or climbing: {s:?}"
        );
    }
}
