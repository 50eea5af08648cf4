//! One cycle as an observer of the loop sees it, and how it becomes a record: the
//! in-process loop fills an [`ObservedCycle`] directly, the supervisor's watch from the
//! frames; both turn it into a [`CycleRecord`] here, the same way, so that `sim` and
//! `run` write the same record.

use controller::flatness::FeasibleSet;
use controller::ControlError;
use estimator::ObserverError;
use quadloop_core::clock::ns_to_s;
use quadloop_core::{ActuatorCommand, FlatReference, FlatState, RigidBodyState, VehicleParams};

use super::{CycleRecord, TrajectoryRow};
use crate::validate::Scenario;

/// Why a run stopped before its end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Divergence {
    #[error("controller: {0}")]
    Controller(#[from] ControlError),
    #[error("observer: {0}")]
    Observer(#[from] ObserverError),
    #[error("the vehicle state is no longer finite")]
    NonFiniteState,
    #[error("position error {error_m:.3} m exceeds evaluation.divergence_m = {limit_m} m")]
    TrackingError { error_m: f64, limit_m: f64 },
}

/// What an observer of the loop sees of one cycle: the truth at the sample, the
/// estimate and the command answering it. The in-process loop fills it directly, the
/// supervisor from the frames; both turn it into a record the same way.
#[derive(Debug, Clone, Copy)]
pub struct ObservedCycle {
    pub t_ns: u64,
    pub truth: RigidBodyState,
    /// The yaw hold's torque at the sample, N m.
    pub tau4: f64,
    pub estimate: FlatState,
    pub command: ActuatorCommand,
    /// `[theta, phi, theta_dot, phi_dot]` the controller read from the estimate.
    pub attitude_hat: [f64; 4],
    pub saturated: bool,
}

/// What turning an observed cycle into a record needs from the scenario.
pub struct RecordContext<'a> {
    scenario: &'a Scenario,
    true_params: VehicleParams,
    feasible: FeasibleSet,
}

impl<'a> RecordContext<'a> {
    pub fn new(scenario: &'a Scenario, true_params: &VehicleParams) -> Self {
        let c = &scenario.config;
        Self {
            scenario,
            true_params: *true_params,
            feasible: c.controller.limits.feasible_set(c.vehicle.gravity_mps2),
        }
    }
}

impl ObservedCycle {
    /// The record of this cycle, or why the run diverged at it.
    pub fn record(&self, ctx: &RecordContext<'_>) -> Result<CycleRecord, Divergence> {
        let t = ns_to_s(self.t_ns);
        let truth = &self.truth;
        let reference = ctx.scenario.trajectory.sample(t);
        let truth_chain = plant::model::flat_truth(
            &truth.to_array(),
            self.command.tau1,
            self.command.tau1_dot,
            &ctx.true_params,
        );
        let gravity = ctx.scenario.config.vehicle.gravity_mps2;
        let (attitude_ref, attitude_rate_ref) =
            reference_attitude(&reference, gravity, &ctx.feasible);
        let row = TrajectoryRow {
            t,
            position: truth.position,
            velocity: truth.velocity,
            attitude: truth.attitude,
            attitude_rate: truth.attitude_rate,
            position_ref: reference.derivative(0),
            velocity_ref: reference.derivative(1),
            attitude_ref,
            attitude_rate_ref,
            position_hat: self.estimate.derivative(0),
            velocity_hat: self.estimate.derivative(1),
            attitude_hat: [self.attitude_hat[0], self.attitude_hat[1]],
            attitude_rate_hat: [self.attitude_hat[2], self.attitude_hat[3]],
            inputs: [
                self.command.tau1,
                self.command.tau2,
                self.command.tau3,
                self.tau4,
            ],
        };
        if !truth.is_finite() {
            return Err(Divergence::NonFiniteState);
        }
        let error_m = (0..3)
            .map(|i| (truth.position[i] - reference.axes[i][0]).powi(2))
            .sum::<f64>()
            .sqrt();
        let limit_m = ctx.scenario.config.evaluation.divergence_m;
        if !(error_m <= limit_m) {
            return Err(Divergence::TrackingError { error_m, limit_m });
        }
        Ok(CycleRecord {
            row,
            truth_chain,
            estimate: self.estimate,
            saturated: self.saturated,
        })
    }
}

/// Pitch and roll with their rates from the reference's acceleration and jerk; NaN
/// where the reference leaves the feasible set (only a forced run gets there).
fn reference_attitude(
    reference: &FlatReference,
    gravity: f64,
    feasible: &FeasibleSet,
) -> ([f64; 2], [f64; 2]) {
    match controller::flatness::attitude_from_flat(
        reference.derivative(2),
        reference.derivative(3),
        gravity,
        feasible,
    ) {
        Ok(a) => ([a.theta, a.phi], [a.theta_dot, a.phi_dot]),
        Err(_) => ([f64::NAN; 2], [f64::NAN; 2]),
    }
}
