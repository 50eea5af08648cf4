//! The whole closed loop in one process, through exactly the library calls the
//! plant, estimator and controller processes make, in the same order:
//!
//! 1. the plant measures position at `t_k`;
//! 2. the observer takes measurement k with the interval since k-1 and the snap command
//!    `v_{k-1}` that was applied over it, and estimates the chains at `t_k`;
//! 3. the controller turns the estimate and the reference at `t_k` into a command;
//! 4. the plant applies the command over `[t_k, t_{k+1}]`.

use std::time::Instant;

use controller::flatness::FeasibleSet;
use controller::{ControlError, FlatnessController};
use estimator::{HighGainObserver, ObserverError};
use plant::Plant;
use quadloop_core::clock::ns_to_s;
use quadloop_core::field::FieldErrors;
use quadloop_core::{ActuatorCommand, FlatReference, FlatState, RigidBodyState, VehicleParams};

use crate::record::TrajectoryRow;
use crate::summary::RunStatistics;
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

/// What one cycle produced, for the record and the statistics.
#[derive(Debug, Clone, Copy)]
pub struct CycleRecord {
    pub row: TrajectoryRow,
    /// The true flat chains at the sample time.
    pub truth_chain: FlatState,
    /// The observer's estimate at the sample time.
    pub estimate: FlatState,
    pub saturated: bool,
}

/// Plant, observer and controller of one scenario, stepped together.
pub struct InProcessLoop<'a> {
    scenario: &'a Scenario,
    plant: Plant,
    observer: HighGainObserver,
    controller: FlatnessController,
    context: RecordContext<'a>,
    v_prev: [f64; 3],
}

impl<'a> InProcessLoop<'a> {
    pub fn new(scenario: &'a Scenario) -> Result<Self, FieldErrors> {
        let c = &scenario.config;
        let start = scenario.trajectory.sample(0.0).derivative(0);
        let plant = Plant::new(&c.plant, &c.vehicle, RigidBodyState::at_rest(start))?;
        Ok(Self {
            context: RecordContext::new(scenario, plant.params()),
            plant,
            observer: HighGainObserver::new(&c.observer, scenario.period_s)?,
            controller: FlatnessController::new(
                &c.controller,
                &c.vehicle,
                scenario.initial_thrust_n,
            )?,
            scenario,
            v_prev: [0.0; 3],
        })
    }

    /// Runs cycle `k`: sample time `k` periods, in whole nanoseconds as the processes
    /// count it.
    pub fn cycle(&mut self, k: u64) -> Result<CycleRecord, Divergence> {
        let period = self.scenario.period_s;
        let t_ns = k * self.scenario.period_ns;
        let interval = if k == 0 { 0.0 } else { period };
        let truth = self.plant.truth();
        let tau4 = self.plant.yaw_hold_torque();
        let y = self.plant.measure();
        let estimate = self.observer.step(y, interval, self.v_prev)?;
        let reference = self.scenario.trajectory.sample(ns_to_s(t_ns));
        let out = self.controller.step(&reference, &estimate, interval)?;
        self.plant.step(&out.command, period);
        self.v_prev = out.snap_command;
        ObservedCycle {
            t_ns,
            truth,
            tau4,
            estimate,
            command: out.command,
            attitude_hat: [
                out.attitude.theta,
                out.attitude.phi,
                out.attitude.theta_dot,
                out.attitude.phi_dot,
            ],
            saturated: out.saturated.any(),
        }
        .record(&self.context)
    }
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

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEnd {
    Completed,
    Diverged {
        reason: String,
        t_s: f64,
    },
    /// The loop broke in a way the failsafe does not cover: multi-process runs only.
    Failed {
        reason: String,
    },
    /// The supervisor declared failsafe (misses, silence, a dead process).
    Failsafe {
        reason: String,
        t_s: f64,
    },
    /// A signal asked the supervisor to stop.
    Interrupted {
        signal: i32,
    },
}

/// A finished in-process run.
#[derive(Debug, Clone)]
pub struct SimResult {
    pub end: RunEnd,
    pub rows: Vec<TrajectoryRow>,
    pub statistics: RunStatistics,
    pub wall_time_s: f64,
}

/// Runs the scenario to its end or to divergence.
pub fn simulate(scenario: &Scenario) -> Result<SimResult, FieldErrors> {
    let mut sim = InProcessLoop::new(scenario)?;
    // The whole record is allocated before the loop: no cycle allocates.
    let mut rows = Vec::with_capacity(scenario.cycles as usize);
    let mut statistics = RunStatistics::new(scenario.config.evaluation.settle_s);
    let started = Instant::now();
    let mut end = RunEnd::Completed;
    for k in 0..scenario.cycles {
        match sim.cycle(k) {
            Ok(record) => {
                statistics.add(&record);
                rows.push(record.row);
            }
            Err(divergence) => {
                end = RunEnd::Diverged {
                    reason: divergence.to_string(),
                    t_s: ns_to_s(k * scenario.period_ns),
                };
                break;
            }
        }
    }
    Ok(SimResult {
        end,
        rows,
        statistics,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}
