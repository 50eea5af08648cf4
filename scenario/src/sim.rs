//! The whole closed loop in one process, through exactly the library calls the
//! plant, estimator and controller processes make, in the same order:
//!
//! 1. the plant measures position at `t_k`;
//! 2. the observer takes measurement k with the interval since k-1 and the snap command
//!    `v_{k-1}` that was applied over it, and estimates the chains at `t_k`;
//! 3. the controller turns the estimate and the reference at `t_k` into a command;
//! 4. the plant applies the command over `[t_k, t_{k+1}]`.
//!
//! [`simulate`] times the cycles on the nominal period, as lockstep does (the two give
//! the same trajectory, byte for byte). [`simulate_replayed`] times them on a real
//! run's recorded timing ([`crate::replay`]): each sample at its recorded time, each
//! command taking effect when it reached the plant, the one in effect until then held,
//! as the realtime plant does. A command that came after the next tick takes effect
//! at that tick, just after its measurement (the recording says only that it was
//! late), and that measurement names the command before it as the one applied.

use std::collections::VecDeque;
use std::time::Instant;

use controller::{ControlOutput, FlatnessController};
use estimator::HighGainObserver;
use plant::Plant;
use quadloop_core::clock::ns_to_s;
use quadloop_core::field::FieldErrors;
use quadloop_core::ActuatorCommand;
use quadloop_core::RigidBodyState;

use crate::record::{
    CycleRecord, Divergence, ObservedCycle, RecordContext, RunEnd, RunOutcome, RunStatistics,
};
use crate::replay::{CommandArrival, GrowthRate, RecordedTiming, ScheduledSample};
use crate::validate::Scenario;

/// Plant, observer and controller of one scenario, stepped together.
pub struct InProcessLoop<'a> {
    scenario: &'a Scenario,
    plant: Plant,
    observer: HighGainObserver,
    controller: FlatnessController,
    context: RecordContext<'a>,
    v_prev: [f64; 3],
    held: HeldCommands,
}

/// Commands in flight a replay holds without allocating.
const IN_FLIGHT: usize = 16;

/// A command at the plant: what it applies, from when its thrust profile runs.
#[derive(Debug, Clone, Copy)]
struct AppliedCommand {
    command: ActuatorCommand,
    snap: [f64; 3],
    origin_ns: u64,
}

/// The plant's side of a replayed cycle: the command in effect, and those sent but
/// not yet arrived.
#[derive(Debug, Clone)]
struct HeldCommands {
    current: AppliedCommand,
    /// The commands sent, in the order they take effect, and when, ns. A replay with
    /// the recorded delays holds one at most; a bit-for-bit one as many as the real
    /// plant had in flight (room for [`IN_FLIGHT`] before any allocation).
    pending: VecDeque<(AppliedCommand, u64)>,
    /// How far the plant has been integrated, ns.
    integrated_ns: u64,
    /// The previous sample's time, ns.
    previous_sample_ns: Option<u64>,
}

impl<'a> InProcessLoop<'a> {
    pub fn new(scenario: &'a Scenario) -> Result<Self, FieldErrors> {
        let c = &scenario.config;
        let start = scenario.trajectory.sample(0.0).derivative(0);
        let plant = Plant::new(&c.plant, &c.vehicle, RigidBodyState::at_rest(start))?;
        // Until the first command arrives the vehicle hovers, as the realtime plant.
        let hover_thrust_n = plant.params().hover_thrust_n();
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
            held: HeldCommands {
                current: AppliedCommand {
                    command: ActuatorCommand::hover(hover_thrust_n),
                    snap: [0.0; 3],
                    origin_ns: 0,
                },
                pending: VecDeque::with_capacity(IN_FLIGHT),
                integrated_ns: 0,
                previous_sample_ns: None,
            },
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
        observed(t_ns, truth, tau4, estimate, &out).record(&self.context)
    }

    /// Runs cycle `k` at `sample`'s time, the next sample at `next_ns` (`None`: the
    /// last cycle).
    pub fn replayed_cycle(
        &mut self,
        sample: ScheduledSample,
        next_ns: Option<u64>,
    ) -> Result<CycleRecord, Divergence> {
        let t_ns = sample.t_ns;
        // What arrived before this sample drives the plant from its arrival (at the
        // same nanosecond too: the real plant applies it before it samples).
        let exact = matches!(sample.command, CommandArrival::At(_));
        while let Some(&(arrived, at_ns)) = self.held.pending.front() {
            if at_ns > t_ns || (!exact && at_ns == t_ns) {
                break;
            }
            self.advance_to(at_ns);
            self.held.current = arrived;
            self.held.pending.pop_front();
        }
        self.advance_to(t_ns);
        let truth = self.plant.truth();
        let tau4 = self.plant.yaw_hold_torque();
        let y = self.plant.measure();
        let applied_snap = self.held.current.snap;
        // With the recorded delays, a late command takes effect now, after the
        // measurement that names the one before it.
        if !exact {
            if let Some((late, _)) = self.held.pending.pop_front() {
                self.held.current = late;
            }
        }
        let interval = self
            .held
            .previous_sample_ns
            .map_or(0.0, |p| ns_to_s(t_ns - p));
        self.held.previous_sample_ns = Some(t_ns);
        let estimate = self.observer.step(y, interval, applied_snap)?;
        let reference = self.scenario.trajectory.sample(ns_to_s(t_ns));
        let out = self.controller.step(&reference, &estimate, interval)?;
        let arrives_ns = match (sample.command, next_ns) {
            (CommandArrival::At(at), _) => at,
            (CommandArrival::AfterDelay(Some(d)), Some(next)) if t_ns + d < next => Some(t_ns + d),
            (CommandArrival::AfterDelay(Some(d)), None) => Some(t_ns + d),
            (CommandArrival::AfterDelay(_), next) => Some(next.unwrap_or(u64::MAX)),
        };
        let sent = AppliedCommand {
            command: out.command,
            snap: out.snap_command,
            origin_ns: t_ns,
        };
        if let Some(at_ns) = arrives_ns {
            // Kept in the order they take effect: the real plant applied its commands
            // in the order they arrived.
            let k = self.held.pending.partition_point(|&(_, at)| at <= at_ns);
            self.held.pending.insert(k, (sent, at_ns));
        }
        observed(t_ns, truth, tau4, estimate, &out).record(&self.context)
    }

    /// Integrates the plant up to `t_ns` with the command in effect.
    fn advance_to(&mut self, t_ns: u64) {
        let h = &mut self.held;
        if t_ns <= h.integrated_ns {
            return;
        }
        // As the realtime plant's vehicle computes it, to the bit.
        let max_substep = ns_to_s(self.scenario.period_ns) / f64::from(self.plant.substeps());
        let offset = ns_to_s(h.integrated_ns.saturating_sub(h.current.origin_ns));
        self.plant.advance(
            &h.current.command,
            offset,
            ns_to_s(t_ns - h.integrated_ns),
            max_substep,
        );
        h.integrated_ns = t_ns;
    }
}

/// What one cycle of the in-process loop observed.
fn observed(
    t_ns: u64,
    truth: RigidBodyState,
    tau4: f64,
    estimate: quadloop_core::FlatState,
    out: &ControlOutput,
) -> ObservedCycle {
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
}

/// Runs the scenario to its end or to divergence, on the nominal period.
pub fn simulate(scenario: &Scenario) -> Result<RunOutcome, FieldErrors> {
    let mut sim = InProcessLoop::new(scenario)?;
    let cycles = scenario.cycles;
    let mut outcome = run_cycles(scenario, cycles, |k| (k * scenario.period_ns, sim.cycle(k)));
    outcome.adaptive_eps = sim.observer.adaptive_eps();
    Ok(outcome)
}

/// Runs the scenario on `schedule`'s sample times (a real run's timing replayed,
/// [`crate::replay::RecordedTiming::schedule`]), for as many cycles as it has.
pub fn simulate_replayed(
    scenario: &Scenario,
    schedule: &[ScheduledSample],
) -> Result<RunOutcome, FieldErrors> {
    let mut sim = InProcessLoop::new(scenario)?;
    let cycles = (schedule.len() as u64).min(scenario.cycles);
    let mut outcome = run_cycles(scenario, cycles, |k| {
        let i = k as usize;
        let next = schedule.get(i + 1).map(|s| s.t_ns);
        (schedule[i].t_ns, sim.replayed_cycle(schedule[i], next))
    });
    outcome.adaptive_eps = sim.observer.adaptive_eps();
    Ok(outcome)
}

/// A run replayed on a real run's timing.
pub struct Replay {
    pub outcome: RunOutcome,
    pub timing: ReplayedTiming,
}

/// What a replay ran on, for its summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplayedTiming {
    /// Where the timing was read (`None`: given in memory, as the sweep does).
    pub source: Option<String>,
    /// Samples in the recording, and the time they span, s.
    pub recorded_samples: usize,
    pub recorded_span_s: f64,
    /// Whether the replay was longer than the recording, which then repeats.
    pub repeated: bool,
    /// The sampled closed loop's growth rate over the replayed intervals, per second.
    pub growth_rate: Option<GrowthRate>,
    /// Whether the replay reproduces its run bit for bit: the run's own sample times
    /// and each command at the moment its plant applied it.
    pub bit_for_bit: bool,
    /// Why not, when not: then the sample times are the run's only where the rate and
    /// length are, and every other column of `trajectory.csv` can differ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_bit_for_bit: Option<String>,
}

/// Runs the scenario on `timing`, a real run's, at the scenario's own rate and
/// length; the summary's record of the timing says where it came from (`source`).
pub fn replay(
    scenario: &Scenario,
    timing: &RecordedTiming,
    source: Option<String>,
) -> Result<Replay, FieldErrors> {
    let (schedule, exact) = timing.replay_schedule(scenario.period_ns, scenario.cycles);
    let outcome = simulate_replayed(scenario, &schedule)?;
    let times: Vec<u64> = schedule.iter().map(|s| s.t_ns).collect();
    let span_ns = timing.span_ns();
    Ok(Replay {
        timing: ReplayedTiming {
            bit_for_bit: exact.is_ok(),
            not_bit_for_bit: exact.err(),
            source,
            recorded_samples: timing.samples().len(),
            recorded_span_s: ns_to_s(span_ns),
            repeated: times.last().is_some_and(|&t| t > span_ns),
            growth_rate: GrowthRate::of_sample_times(scenario, &times),
        },
        outcome,
    })
}

/// Runs `cycles` cycles of `step` (which gives each cycle's sample time with its
/// record), to the end, to the first divergence, or to a signal
/// ([`quadloop_console::signals::received`], once its handler is installed): then the run ends
/// interrupted with the cycles so far, whose report is written as any other's.
fn run_cycles(
    scenario: &Scenario,
    cycles: u64,
    mut step: impl FnMut(u64) -> (u64, Result<CycleRecord, Divergence>),
) -> RunOutcome {
    // The whole record is allocated before the loop: no cycle allocates.
    let mut rows = Vec::with_capacity(cycles as usize);
    let mut statistics = RunStatistics::new(scenario.config.evaluation.settle_s);
    let started = Instant::now();
    let mut end = RunEnd::Completed;
    for k in 0..cycles {
        // One atomic load per cycle.
        if let Some(signal) = quadloop_console::signals::received() {
            end = RunEnd::Interrupted { signal };
            break;
        }
        match step(k) {
            (_, Ok(record)) => {
                statistics.add(&record);
                rows.push(record.row);
            }
            (t_ns, Err(divergence)) => {
                end = RunEnd::Diverged {
                    reason: divergence.to_string(),
                    t_s: ns_to_s(t_ns),
                };
                break;
            }
        }
    }
    RunOutcome {
        end,
        rows,
        statistics,
        wall_time_s: started.elapsed().as_secs_f64(),
        adaptive_eps: None,
        deadline_misses: Vec::new(),
        kick: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::CommandArrival;

    fn paper(duration_s: f64) -> Scenario {
        let mut c = crate::config::preset("paper").expect("preset");
        c.run.duration_s = Some(duration_s);
        crate::validate::validate(c, false).expect("valid")
    }

    /// Each command in effect from its own sample on, at the nominal ticks: what the
    /// lockstep loop does, and so what `simulate` computes, to the bit.
    #[test]
    fn commands_taking_effect_at_their_samples_replay_the_in_process_loop_bit_for_bit() {
        let scenario = paper(0.5);
        let schedule: Vec<ScheduledSample> = (0..scenario.cycles)
            .map(|k| ScheduledSample {
                t_ns: k * scenario.period_ns,
                command: CommandArrival::At(Some(k * scenario.period_ns)),
            })
            .collect();
        let replayed = simulate_replayed(&scenario, &schedule).expect("replays");
        let simulated = simulate(&scenario).expect("simulates");
        assert_eq!(replayed.end, RunEnd::Completed);
        assert_eq!(replayed.rows.len(), simulated.rows.len());
        for (k, (a, b)) in replayed.rows.iter().zip(&simulated.rows).enumerate() {
            let (a, b): (Vec<f64>, Vec<f64>) = (a.csv_values().collect(), b.csv_values().collect());
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "cycle {k}");
        }
    }

    /// A command the real plant applied only after later samples (a stall) drives
    /// the plant from then, after the commands before it; one it never applied never
    /// drives it. Either way the replay differs from the prompt one from that cycle on,
    /// and not before.
    #[test]
    fn a_late_or_missing_command_changes_the_flight_from_its_cycle_on() {
        let scenario = paper(0.3);
        let period = scenario.period_ns;
        let prompt: Vec<ScheduledSample> = (0..scenario.cycles)
            .map(|k| ScheduledSample {
                t_ns: k * period,
                command: CommandArrival::At(Some(k * period + period / 2)),
            })
            .collect();
        let base = simulate_replayed(&scenario, &prompt).expect("replays");
        for (k, arrival) in [(100, Some(103 * period + 7)), (150, None)] {
            let mut changed = prompt.clone();
            changed[k].command = CommandArrival::At(arrival);
            let other = simulate_replayed(&scenario, &changed).expect("replays");
            assert_eq!(other.rows[..=k], base.rows[..=k], "cycle {k}: before it");
            assert_ne!(other.rows[k + 1], base.rows[k + 1], "cycle {k}: after it");
        }
    }
}
