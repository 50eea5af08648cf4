//! The whole closed loop in one process, through exactly the library calls the
//! plant, estimator and controller processes make, in the same order:
//!
//! 1. the plant measures position at `t_k`;
//! 2. the observer takes measurement k with the interval since k-1 and the snap command
//!    `v_{k-1}` that was applied over it, and estimates the chains at `t_k`;
//! 3. the controller turns the estimate and the reference at `t_k` into a command;
//! 4. the plant applies the command over `[t_k, t_{k+1}]`.

use std::time::Instant;

use controller::FlatnessController;
use estimator::HighGainObserver;
use plant::Plant;
use quadloop_core::clock::ns_to_s;
use quadloop_core::field::FieldErrors;
use quadloop_core::RigidBodyState;

use crate::record::{
    CycleRecord, Divergence, ObservedCycle, RecordContext, RunEnd, RunOutcome, RunStatistics,
};
use crate::validate::Scenario;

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

/// Runs the scenario to its end or to divergence.
pub fn simulate(scenario: &Scenario) -> Result<RunOutcome, FieldErrors> {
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
    Ok(RunOutcome {
        end,
        rows,
        statistics,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}
