//! The motor mixer of a "+" quadrotor: the paper's inputs (total thrust `tau1`, the
//! pitch and roll inputs `tau2`, `tau3`, the yaw torque `tau4`) to four rotor thrusts
//! and back, with each rotor's thrust limits.
//!
//! Geometry (body axes x forward, y left, z up, as the model's): rotor 0 at `+x`
//! (front), 1 at `+y` (left), 2 at `-x` (back), 3 at `-y` (right), each at the arm
//! length `l` from the centre. A rotor at `r` with thrust `f` along `+z` gives the
//! torque `r x (0, 0, f)`: the front rotor `-l f` about y, the left one `+l f` about x.
//! With the model's `thetadd = (l / Iy) tau2` and `phidd = (l / Ix) tau3`:
//!
//! ```text
//! tau1 = f0 + f1 + f2 + f3
//! tau2 = f2 - f0                      (back minus front)
//! tau3 = f1 - f3                      (left minus right)
//! tau4 = kappa (f0 + f2 - f1 - f3)    (front and back spin clockwise seen from above:
//!                                      their drag turns the body counter-clockwise)
//! ```
//!
//! `kappa` is the rotors' drag-to-thrust ratio, m (torque per unit thrust).

/// What saturated: bit `i` set when rotor `i`'s thrust was clipped to a limit.
pub type SaturationBits = u32;

/// The four rotors' thrusts, N, in rotor order (front, left, back, right).
pub type RotorThrusts = [f64; 4];

/// The paper's inputs: `[tau1, tau2, tau3, tau4]` (N, N, N, N m).
pub type Inputs = [f64; 4];

/// A mixer that cannot be built from its parameters: the field, its value, and what
/// would be accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {accepted}")]
pub struct MixerError {
    pub field: &'static str,
    pub value: f64,
    pub accepted: &'static str,
}

/// The mixer of one vehicle: its drag ratio and each rotor's thrust limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorMixer {
    kappa_m: f64,
    max_thrust_n: f64,
}

impl MotorMixer {
    /// A mixer for rotors of drag-to-thrust ratio `kappa_m` (m) and thrust in
    /// `[0, max_thrust_n]` (N) each.
    pub fn new(kappa_m: f64, max_thrust_n: f64) -> Result<Self, MixerError> {
        if !(kappa_m.is_finite() && kappa_m > 0.0) {
            return Err(MixerError {
                field: "kappa_m",
                value: kappa_m,
                accepted: "a finite drag-to-thrust ratio above 0 m",
            });
        }
        if !(max_thrust_n.is_finite() && max_thrust_n > 0.0) {
            return Err(MixerError {
                field: "max_thrust_n",
                value: max_thrust_n,
                accepted: "a finite rotor thrust limit above 0 N",
            });
        }
        Ok(Self {
            kappa_m,
            max_thrust_n,
        })
    }

    /// Each rotor's upper thrust limit, N.
    pub fn max_thrust_n(&self) -> f64 {
        self.max_thrust_n
    }

    /// The rotor thrusts that give `inputs` exactly, limits not applied.
    pub fn unlimited(&self, inputs: &Inputs) -> RotorThrusts {
        let [tau1, tau2, tau3, tau4] = *inputs;
        let collective = tau1 / 4.0;
        let yaw = tau4 / (4.0 * self.kappa_m);
        [
            collective - tau2 / 2.0 + yaw,
            collective + tau3 / 2.0 - yaw,
            collective + tau2 / 2.0 + yaw,
            collective - tau3 / 2.0 - yaw,
        ]
    }

    /// The rotor thrusts for `inputs`, each clipped to `[0, max_thrust_n]`, and which
    /// were clipped. A clipped rotor changes the inputs the vehicle gets:
    /// [`MotorMixer::inputs`] of the result says which it got.
    pub fn mix(&self, inputs: &Inputs) -> (RotorThrusts, SaturationBits) {
        let mut thrusts = self.unlimited(inputs);
        let mut saturated = 0;
        for (i, f) in thrusts.iter_mut().enumerate() {
            let clipped = f.clamp(0.0, self.max_thrust_n);
            if clipped != *f {
                saturated |= 1 << i;
                *f = clipped;
            }
        }
        (thrusts, saturated)
    }

    /// The inputs that rotor thrusts `f` give the vehicle.
    pub fn inputs(&self, f: &RotorThrusts) -> Inputs {
        [
            f[0] + f[1] + f[2] + f[3],
            f[2] - f[0],
            f[1] - f[3],
            self.kappa_m * (f[0] + f[2] - f[1] - f[3]),
        ]
    }

    /// Rotor thrusts as MAVLink's normalised actuator outputs, each in `[0, 1]`.
    pub fn normalised(&self, f: &RotorThrusts) -> [f32; 4] {
        f.map(|f| (f / self.max_thrust_n) as f32)
    }

    /// Normalised actuator outputs back to thrusts, N; a value outside `[0, 1]` or
    /// not finite is refused, naming the rotor.
    pub fn from_normalised(&self, u: &[f32; 4]) -> Result<RotorThrusts, MixerError> {
        let mut f = [0.0; 4];
        for (i, (&u, f)) in u.iter().zip(f.iter_mut()).enumerate() {
            if !(u.is_finite() && (0.0..=1.0).contains(&u)) {
                return Err(MixerError {
                    field: ROTOR_FIELDS[i],
                    value: f64::from(u),
                    accepted: "a normalised actuator output in [0, 1]",
                });
            }
            *f = f64::from(u) * self.max_thrust_n;
        }
        Ok(f)
    }
}

/// The actuator outputs' names, for errors.
const ROTOR_FIELDS: [&str; 4] = [
    "controls[0] (front rotor)",
    "controls[1] (left rotor)",
    "controls[2] (back rotor)",
    "controls[3] (right rotor)",
];

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mixer() -> MotorMixer {
        MotorMixer::new(0.016, 4.0).expect("valid")
    }

    /// Inputs around hover that no rotor limit touches.
    fn within_limits() -> impl Strategy<Value = Inputs> {
        (4.0..8.0f64, -1.0..1.0f64, -1.0..1.0f64, -0.01..0.01f64)
            .prop_map(|(a, b, c, d)| [a, b, c, d])
    }

    proptest! {
        #[test]
        fn unsaturated_inputs_come_back_exactly(u in within_limits()) {
            let m = mixer();
            let (f, saturated) = m.mix(&u);
            prop_assert_eq!(saturated, 0);
            let back = m.inputs(&f);
            for (a, b) in u.iter().zip(back.iter()) {
                prop_assert!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "{u:?} -> {back:?}");
            }
        }

        #[test]
        fn every_rotor_stays_within_its_limits_and_each_clip_is_reported(
            tau1 in -10.0..40.0f64, tau2 in -20.0..20.0f64, tau3 in -20.0..20.0f64, tau4 in -1.0..1.0f64,
        ) {
            let m = mixer();
            let wanted = m.unlimited(&[tau1, tau2, tau3, tau4]);
            let (f, saturated) = m.mix(&[tau1, tau2, tau3, tau4]);
            for i in 0..4 {
                prop_assert!((0.0..=m.max_thrust_n()).contains(&f[i]));
                let clipped = !(0.0..=m.max_thrust_n()).contains(&wanted[i]);
                prop_assert_eq!(saturated & (1 << i) != 0, clipped, "rotor {}: {:?}", i, wanted);
            }
        }

        #[test]
        fn normalised_outputs_round_trip_to_float_precision(u in within_limits()) {
            let m = mixer();
            let (f, _) = m.mix(&u);
            let back = m.from_normalised(&m.normalised(&f)).expect("in range");
            for (a, b) in f.iter().zip(back.iter()) {
                prop_assert!((a - b).abs() <= 1e-6 * m.max_thrust_n());
            }
        }
    }

    #[test]
    fn each_input_moves_the_rotors_the_geometry_says() {
        let m = mixer();
        let hover = m.unlimited(&[4.0, 0.0, 0.0, 0.0]);
        assert_eq!(hover, [1.0; 4]);
        // Pitch up (nose toward +x tilts the thrust forward): back rotor harder.
        let pitch = m.unlimited(&[4.0, 0.2, 0.0, 0.0]);
        assert!(pitch[2] > pitch[0] && pitch[1] == pitch[3]);
        // Roll positive: left rotor harder.
        let roll = m.unlimited(&[4.0, 0.0, 0.2, 0.0]);
        assert!(roll[1] > roll[3] && roll[0] == roll[2]);
        // Yaw positive: the clockwise pair (front, back) harder.
        let yaw = m.unlimited(&[4.0, 0.0, 0.0, 0.004]);
        assert!(yaw[0] > yaw[1] && yaw[0] == yaw[2] && yaw[1] == yaw[3]);
    }

    #[test]
    fn bad_parameters_and_outputs_are_refused_by_name() {
        let e = MotorMixer::new(0.0, 4.0).expect_err("kappa 0");
        assert_eq!(e.field, "kappa_m");
        let e = MotorMixer::new(0.016, f64::NAN).expect_err("NaN limit");
        assert_eq!(e.field, "max_thrust_n");
        let e = mixer()
            .from_normalised(&[0.5, 1.5, 0.5, 0.5])
            .expect_err("1.5");
        assert!(
            e.to_string().contains("controls[1] (left rotor) = 1.5"),
            "{e}"
        );
    }
}
