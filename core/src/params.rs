//! Physical parameters of the vehicle.

use serde::{Deserialize, Serialize};

use crate::field::FieldErrors;

/// Rigid-body parameters of a quadrotor, SI units.
///
/// The controller holds one set (its nominal model) and the simulated plant another
/// (the true vehicle): the two are independent so that mismatch can be studied.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Distance from the centre of gravity to each rotor, m.
    pub arm_m: f64,
    /// Moment of inertia about the body x (roll) axis, kg m^2.
    pub ix_kgm2: f64,
    /// Moment of inertia about the body y (pitch) axis, kg m^2.
    pub iy_kgm2: f64,
    /// Moment of inertia about the body z (yaw) axis, kg m^2.
    pub iz_kgm2: f64,
    /// Gravitational acceleration, m/s^2.
    pub gravity_mps2: f64,
}

impl VehicleParams {
    /// The AR-Drone of the paper's section V.
    pub const AR_DRONE: Self = Self {
        mass_kg: 0.4,
        arm_m: 0.3,
        ix_kgm2: 0.003,
        iy_kgm2: 0.003,
        iz_kgm2: 0.006,
        gravity_mps2: 9.81,
    };

    /// Thrust that holds the vehicle level in hover, N.
    pub fn hover_thrust_n(&self) -> f64 {
        self.mass_kg * self.gravity_mps2
    }

    /// The same vehicle with mass, arm length and inertias scaled independently.
    pub fn scaled(&self, mass: f64, arm: f64, inertia: [f64; 3]) -> Self {
        Self {
            mass_kg: self.mass_kg * mass,
            arm_m: self.arm_m * arm,
            ix_kgm2: self.ix_kgm2 * inertia[0],
            iy_kgm2: self.iy_kgm2 * inertia[1],
            iz_kgm2: self.iz_kgm2 * inertia[2],
            gravity_mps2: self.gravity_mps2,
        }
    }

    /// The range each parameter may take: from a 1 g micro drone to a 10 t vehicle,
    /// wide enough for any rotorcraft, narrow enough that the flatness map's products
    /// (thrust, inertia times angular acceleration) stay normal floating-point numbers
    /// (an inertia of 1e-300 or 1e300 diverges in the first cycle).
    pub const MASS_KG: (f64, f64) = (1e-3, 1e4);
    pub const ARM_M: (f64, f64) = (1e-3, 1e2);
    pub const INERTIA_KGM2: (f64, f64) = (1e-9, 1e6);
    /// Up to ten times the Earth's.
    pub const GRAVITY_MPS2: (f64, f64) = (1e-2, 1e2);

    /// Every parameter must be finite and within its range.
    pub fn validate(&self, prefix: &str, errors: &mut FieldErrors) {
        let field = |name: &str| format!("{prefix}.{name}");
        let (low, high) = Self::MASS_KG;
        errors.within(&field("mass_kg"), self.mass_kg, low, high, "kg");
        let (low, high) = Self::ARM_M;
        errors.within(&field("arm_m"), self.arm_m, low, high, "m");
        let (low, high) = Self::INERTIA_KGM2;
        errors.within(&field("ix_kgm2"), self.ix_kgm2, low, high, "kg m^2");
        errors.within(&field("iy_kgm2"), self.iy_kgm2, low, high, "kg m^2");
        errors.within(&field("iz_kgm2"), self.iz_kgm2, low, high, "kg m^2");
        let (low, high) = Self::GRAVITY_MPS2;
        errors.within(
            &field("gravity_mps2"),
            self.gravity_mps2,
            low,
            high,
            "m/s^2",
        );
        self.validate_inertia(prefix, errors);
    }

    /// The principal moments of any rigid body satisfy the triangle inequalities
    /// (each at most the sum of the other two): a vehicle that breaks one exists
    /// nowhere, and its simulation leaves the numbers within cycles (found by fuzzing,
    /// scenario/tests/config_fuzz.rs: `ix_kgm2 = 3000` with the AR-Drone's others).
    /// Checked only once each moment is within its range.
    pub fn validate_inertia(&self, prefix: &str, errors: &mut FieldErrors) {
        let (low, high) = Self::INERTIA_KGM2;
        let moments = [
            ("ix_kgm2", self.ix_kgm2),
            ("iy_kgm2", self.iy_kgm2),
            ("iz_kgm2", self.iz_kgm2),
        ];
        if !moments.iter().all(|(_, i)| (low..=high).contains(i)) {
            return;
        }
        for k in 0..3 {
            let (name, moment) = moments[k];
            let (a, ia) = moments[(k + 1) % 3];
            let (b, ib) = moments[(k + 2) % 3];
            // A relative margin for rounding: the AR-Drone's iz is exactly ix + iy.
            if moment > (ia + ib) * (1.0 + 1e-9) {
                errors.push(crate::FieldError::new(
                    format!("{prefix}.{name}"),
                    moment,
                    format!(
                        "a rigid body's principal moments satisfy {name} <= {a} + {b} \
                         = {}: no vehicle has this inertia",
                        ia + ib
                    ),
                ));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_every_bad_field() {
        let mut p = VehicleParams::AR_DRONE;
        p.mass_kg = -1.0;
        p.iz_kgm2 = f64::NAN;
        let mut errors = FieldErrors::default();
        p.validate("vehicle", &mut errors);
        let text = errors.to_string();
        assert_eq!(errors.0.len(), 2, "{text}");
        assert!(text.contains("`vehicle.mass_kg` = -1.0"), "{text}");
        assert!(text.contains("`vehicle.iz_kgm2` = NaN"), "{text}");
    }

    #[test]
    fn parameters_beyond_any_vehicle_are_refused_naming_the_range() {
        for (set, field) in [
            (
                (|p: &mut VehicleParams| p.mass_kg = 1e308) as fn(&mut VehicleParams),
                "mass_kg",
            ),
            (|p| p.ix_kgm2 = 1e300, "ix_kgm2"),
            (|p| p.ix_kgm2 = 1e-300, "ix_kgm2"),
            (|p| p.gravity_mps2 = 1e-300, "gravity_mps2"),
        ] {
            let mut p = VehicleParams::AR_DRONE;
            set(&mut p);
            let mut errors = FieldErrors::default();
            p.validate("vehicle", &mut errors);
            let text = errors.to_string();
            assert_eq!(errors.0.len(), 1, "{text}");
            assert!(
                text.contains(&format!("`vehicle.{field}`"))
                    && text.contains("must be a finite number in ["),
                "{text}"
            );
        }
        let mut errors = FieldErrors::default();
        VehicleParams::AR_DRONE.validate("vehicle", &mut errors);
        assert!(errors.is_empty(), "{errors}");
    }

    #[test]
    fn an_inertia_no_rigid_body_has_is_refused_naming_the_moment() {
        let mut p = VehicleParams::AR_DRONE;
        p.ix_kgm2 = 3000.0;
        let mut errors = FieldErrors::default();
        p.validate("vehicle", &mut errors);
        let text = errors.to_string();
        assert_eq!(errors.0.len(), 1, "{text}");
        assert!(
            text.contains("`vehicle.ix_kgm2` = 3000.0")
                && text.contains("ix_kgm2 <= iy_kgm2 + iz_kgm2 = 0.009"),
            "{text}"
        );
        // At the bound (the AR-Drone's iz is ix + iy) and a flat plate: accepted.
        let mut plate = VehicleParams::AR_DRONE;
        plate.iz_kgm2 = plate.ix_kgm2 + plate.iy_kgm2;
        let mut errors = FieldErrors::default();
        plate.validate("vehicle", &mut errors);
        assert!(errors.is_empty(), "{errors}");
    }

    #[test]
    fn scaling_is_independent_per_parameter() {
        let p = VehicleParams::AR_DRONE.scaled(1.3, 0.7, [1.0, 2.0, 1.0]);
        assert!((p.mass_kg - 0.52).abs() < 1e-12);
        assert!((p.arm_m - 0.21).abs() < 1e-12);
        assert_eq!(p.ix_kgm2, 0.003);
        assert_eq!(p.iy_kgm2, 0.006);
    }
}
