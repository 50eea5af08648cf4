//! The flatness-based tracking controller of the paper, corrected (docs/paper.md: The
//! flatness map, The snap equation, The control law).
//!
//! Each step takes the observer's chain estimate and the reference, and:
//! 1. saturates the estimate fed to the inverse flatness map (peaking guard),
//! 2. computes the outer law `v = d'''' + K4 (d''' - s4) + ... + K1 (d - s1)`,
//!    saturated too (saturating `v` alone does not stop peaking: docs/paper.md, Peaking),
//! 3. maps the estimate to attitude and thrust ([`flatness`]) and inverts the snap
//!    equation, `U = B^-1 (v - A)` ([`snap`]),
//! 4. integrates `U[0] = tau1_ddot` in the dynamic compensator, which holds `tau1` and
//!    `tau1_dot` (the actuators take thrust, not its second derivative).
//!
//! Infeasible points (thrust too low, tilt beyond the limit, non-finite numbers) are
//! typed errors: a command never carries NaN or infinity.

pub mod flatness;
pub mod process;
pub mod snap;

use quadloop_core::field::FieldErrors;
use quadloop_core::{
    ActuatorCommand, FieldError, FlatReference, FlatState, GainPolynomial, VehicleParams,
};
use serde::{Deserialize, Serialize};

use flatness::{attitude_from_flat, FeasibleSet, FlatAttitude};

/// Why the controller could not produce a command.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("specific thrust {specific_thrust} m/s^2 below the minimum {minimum} m/s^2 (the flatness map is singular at zero thrust)")]
    ThrustTooLow { specific_thrust: f64, minimum: f64 },
    #[error("tilt {:.1} deg beyond the limit {:.1} deg", tilt_rad.to_degrees(), maximum_rad.to_degrees())]
    TiltTooLarge { tilt_rad: f64, maximum_rad: f64 },
    #[error("compensator thrust {thrust_n} N is not positive")]
    CompensatorThrustNonPositive { thrust_n: f64 },
    #[error("linearizing input {input:?} is not finite")]
    NonFiniteInput { input: [f64; 3] },
    #[error("estimate or reference is not finite")]
    NonFiniteState,
}

/// Which thrust the dynamic compensator starts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialThrust {
    /// `m g` with the controller's nominal mass.
    NominalHover,
    /// The true vehicle's hover thrust, known to a real vehicle at take-off.
    PlantHover,
}

/// The peaking guard: bounds on the estimated chain derivatives fed to the inverse
/// flatness map and on the snap command, per axis. Set them from the vehicle's
/// operating envelope, well above the estimates' noise spread: it is a guard against
/// peaking, not a filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeakingGuard {
    pub enabled: bool,
    pub velocity_mps: f64,
    pub acceleration_mps2: f64,
    pub jerk_mps3: f64,
    pub snap_mps4: f64,
}

impl PeakingGuard {
    /// Bounds `factor` times the trajectory's own maxima (`max_abs[1..=4]`, as from
    /// `Trajectory::max_abs_derivatives`), but never below the envelope `floor`
    /// (velocity, acceleration, jerk, snap).
    pub fn from_trajectory(max_abs: [f64; 5], factor: f64, floor: [f64; 4]) -> Self {
        let bound = |k: usize| (factor * max_abs[k + 1]).max(floor[k]);
        Self {
            enabled: true,
            velocity_mps: bound(0),
            acceleration_mps2: bound(1),
            jerk_mps3: bound(2),
            snap_mps4: bound(3),
        }
    }

    /// The bounds the presets use for `trajectory`: five times its own maxima (sampled
    /// every millisecond), never below [`PeakingGuard::ENVELOPE_FLOOR`].
    pub fn for_trajectory(trajectory: &quadloop_core::Trajectory) -> Self {
        let max_abs = trajectory.max_abs_derivatives(trajectory.duration_s(), 1e-3);
        Self::from_trajectory(max_abs, 5.0, Self::ENVELOPE_FLOOR)
    }

    /// The default envelope floor for a small quadrotor: 5 m/s, 0.5 g, 50 m/s^3,
    /// 500 m/s^4.
    pub const ENVELOPE_FLOOR: [f64; 4] = [5.0, 4.905, 50.0, 500.0];

    fn validate(&self, errors: &mut FieldErrors) {
        errors.positive("controller.saturation.velocity_mps", self.velocity_mps);
        errors.positive(
            "controller.saturation.acceleration_mps2",
            self.acceleration_mps2,
        );
        errors.positive("controller.saturation.jerk_mps3", self.jerk_mps3);
        errors.positive("controller.saturation.snap_mps4", self.snap_mps4);
    }
}

/// The controller's flight envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightLimits {
    /// Largest tilt accepted from the estimate or the reference, deg (< 90).
    pub max_tilt_deg: f64,
    /// Smallest thrust accepted, as a fraction of hover thrust.
    pub min_thrust_fraction: f64,
}

impl Default for FlightLimits {
    fn default() -> Self {
        Self {
            max_tilt_deg: 60.0,
            min_thrust_fraction: 0.1,
        }
    }
}

impl FlightLimits {
    pub fn feasible_set(&self, gravity: f64) -> FeasibleSet {
        FeasibleSet {
            min_specific_thrust: self.min_thrust_fraction * gravity,
            max_tilt_rad: self.max_tilt_deg.to_radians(),
        }
    }
}

/// The `[controller]` section of the configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// `K1..K4` as the paper numbers them: `v = d'''' + K4 (d''' - s4) + K3 (d'' - s3)
    /// + K2 (d' - s2) + K1 (d - s1)`; the error polynomial is `s^4 + K4 s^3 + K3 s^2 + K2 s + K1`.
    pub gains_k: [f64; 4],
    pub initial_thrust: InitialThrust,
    pub limits: FlightLimits,
    pub saturation: PeakingGuard,
}

impl ControllerConfig {
    /// The outer loop's error polynomial.
    pub fn error_polynomial(&self) -> GainPolynomial {
        let [k1, k2, k3, k4] = self.gains_k;
        GainPolynomial([k4, k3, k2, k1])
    }

    /// Field checks that no flag can override (the Hurwitz check is separate).
    pub fn validate_fields(&self, errors: &mut FieldErrors) {
        for (i, k) in self.gains_k.iter().enumerate() {
            errors.finite(&format!("controller.gains_k[{i}]"), *k);
        }
        errors.in_range(
            "controller.limits.max_tilt_deg",
            self.limits.max_tilt_deg,
            0.0,
            89.0,
        );
        errors.in_range(
            "controller.limits.min_thrust_fraction",
            self.limits.min_thrust_fraction,
            0.0,
            1.0,
        );
        self.saturation.validate(errors);
    }

    /// The Hurwitz check of `K`, as a field error.
    pub fn hurwitz_error(&self) -> Option<FieldError> {
        self.error_polynomial().hurwitz().err().map(|failure| {
            FieldError::new(
                "controller.gains_k",
                self.gains_k,
                format!(
                    "the tracking-error polynomial s^4 + K4 s^3 + K3 s^2 + K2 s + K1 must be \
                     Hurwitz, but Routh-Hurwitz condition `{}` fails with c = (K4, K3, K2, K1) \
                     ({} <= {}); the paper's K = (625, 500, 150, 20) = (s + 5)^4 passes",
                    failure.condition, failure.lhs, failure.rhs
                ),
            )
        })
    }
}

/// Which saturations acted in one step (bit set, as the command frame carries it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SaturationFlags(pub u32);

impl SaturationFlags {
    pub const VELOCITY: u32 = 1 << 0;
    pub const ACCELERATION: u32 = 1 << 1;
    pub const JERK: u32 = 1 << 2;
    pub const SNAP: u32 = 1 << 3;

    pub fn any(&self) -> bool {
        self.0 != 0
    }
}

/// One step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    pub command: ActuatorCommand,
    /// The outer law's `v` (after saturation): the observer's input for the next interval.
    pub snap_command: [f64; 3],
    /// Attitude and thrust the controller read from the (saturated) estimate.
    pub attitude: FlatAttitude,
    pub saturated: SaturationFlags,
}

/// Holds thrust and its rate, integrating the linearizing input `tau1_ddot` exactly
/// (it is constant over each interval).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustCompensator {
    pub tau1: f64,
    pub tau1_dot: f64,
}

impl ThrustCompensator {
    pub fn advance(&mut self, tau1_ddot: f64, h: f64) {
        self.tau1 += h * (self.tau1_dot + 0.5 * h * tau1_ddot);
        self.tau1_dot += h * tau1_ddot;
    }
}

/// The outer law for one set of gains: `v = d'''' + sum_k K_{k+1} (d^(k) - s_{k+1})`.
pub fn outer_law(gains_k: &[f64; 4], reference: &FlatReference, estimate: &FlatState) -> [f64; 3] {
    let mut v = [0.0; 3];
    for (axis, out) in v.iter_mut().enumerate() {
        let r = &reference.axes[axis];
        let s = &estimate.axes[axis];
        *out = r[4] + (0..4).map(|k| gains_k[k] * (r[k] - s[k])).sum::<f64>();
    }
    v
}

fn clamp_tracked(x: f64, bound: f64, flag: u32, flags: &mut u32) -> f64 {
    if x > bound {
        *flags |= flag;
        bound
    } else if x < -bound {
        *flags |= flag;
        -bound
    } else {
        x
    }
}

/// The tracking controller with its dynamic compensator.
#[derive(Debug, Clone)]
pub struct FlatnessController {
    params: VehicleParams,
    config: ControllerConfig,
    feasible: FeasibleSet,
    compensator: ThrustCompensator,
    last_tau1_ddot: f64,
    started: bool,
}

impl FlatnessController {
    /// A controller with nominal model `params`, its compensator at `initial_thrust_n`.
    pub fn new(
        config: &ControllerConfig,
        params: &VehicleParams,
        initial_thrust_n: f64,
    ) -> Result<Self, FieldErrors> {
        let mut errors = FieldErrors::default();
        config.validate_fields(&mut errors);
        params.validate("vehicle", &mut errors);
        errors.positive("controller.initial_thrust (N)", initial_thrust_n);
        errors.into_result()?;
        Ok(Self {
            params: *params,
            config: config.clone(),
            feasible: config.limits.feasible_set(params.gravity_mps2),
            compensator: ThrustCompensator {
                tau1: initial_thrust_n,
                tau1_dot: 0.0,
            },
            last_tau1_ddot: 0.0,
            started: false,
        })
    }

    /// Applies the peaking guard to an estimate.
    pub fn saturate(&self, estimate: &FlatState, flags: &mut u32) -> FlatState {
        let guard = &self.config.saturation;
        if !guard.enabled {
            return *estimate;
        }
        let bounds = [
            (guard.velocity_mps, SaturationFlags::VELOCITY),
            (guard.acceleration_mps2, SaturationFlags::ACCELERATION),
            (guard.jerk_mps3, SaturationFlags::JERK),
        ];
        let mut out = *estimate;
        for axis in out.axes.iter_mut() {
            for (k, (bound, flag)) in bounds.iter().enumerate() {
                axis[k + 1] = clamp_tracked(axis[k + 1], *bound, *flag, flags);
            }
        }
        out
    }

    /// One control step: `estimate` answers the measurement taken `interval_s` after
    /// the previous one (ignored on the first step).
    pub fn step(
        &mut self,
        reference: &FlatReference,
        estimate: &FlatState,
        interval_s: f64,
    ) -> Result<ControlOutput, ControlError> {
        if !estimate.is_finite() || !reference.axes.iter().flatten().all(|v| v.is_finite()) {
            return Err(ControlError::NonFiniteState);
        }
        if self.started {
            self.compensator.advance(self.last_tau1_ddot, interval_s);
        }
        self.started = true;
        let mut flags = 0;
        let guarded = self.saturate(estimate, &mut flags);
        let mut v = outer_law(&self.config.gains_k, reference, &guarded);
        if self.config.saturation.enabled {
            let bound = self.config.saturation.snap_mps4;
            for x in v.iter_mut() {
                *x = clamp_tracked(*x, bound, SaturationFlags::SNAP, &mut flags);
            }
        }
        let attitude = attitude_from_flat(
            guarded.derivative(2),
            guarded.derivative(3),
            self.params.gravity_mps2,
            &self.feasible,
        )?;
        let [tau1_ddot, tau2, tau3] = snap::linearizing_input(&attitude, v, &self.params)?;
        if !(self.compensator.tau1 > 0.0) {
            return Err(ControlError::CompensatorThrustNonPositive {
                thrust_n: self.compensator.tau1,
            });
        }
        self.last_tau1_ddot = tau1_ddot;
        Ok(ControlOutput {
            command: ActuatorCommand {
                tau1: self.compensator.tau1,
                tau1_dot: self.compensator.tau1_dot,
                tau1_ddot,
                tau2,
                tau3,
            },
            snap_command: v,
            attitude,
            saturated: SaturationFlags(flags),
        })
    }

    pub fn compensator(&self) -> &ThrustCompensator {
        &self.compensator
    }

    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    pub fn feasible_set(&self) -> &FeasibleSet {
        &self.feasible
    }
}

#[cfg(test)]
mod tests;
