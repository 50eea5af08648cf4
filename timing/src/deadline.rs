//! Deadline accounting for the multi-process loop (pure: timestamps in, verdicts out).
//!
//! Cycle k's deadline runs from the publication of measurement k (the plant's sample)
//! to the arrival at the plant of the command answering it. Each stage has a budget:
//! plant -> estimator (measurement published -> estimate published), estimator ->
//! controller (estimate -> command published), controller -> plant (command published
//! -> received by the plant). A late cycle is classified:
//!
//! - **host stall**: the whole machine stopped (this shared VM stalls for 5-45 ms about
//!   once a second): the supervisor's own periodic wake-up, or the plant's tick, was
//!   late by more than the stall threshold inside the cycle's window, so the processes
//!   were late together. Consecutive stalled cycles form one *episode*.
//!   Or the hypervisor took the loop's own core away while the supervisor's kept
//!   running: the loop cores' vCPU steal time ([`crate::steal`]) grew around the cycle.
//! - **stage late**: otherwise, the stage furthest over its budget is blamed.
//! - **lost**: the command did not reach the plant in time and no stage is known to
//!   be over its budget (a frame dropped on the way).
//!
//! The failsafe is due once the vehicle has gone `failsafe_stale_ms` without a fresh,
//! on-time command (a run of misses that are not host stalls, measured in time, less
//! the host's stalls inside it), or when a stage has been silent for longer than
//! `failsafe_silence_ms`. Both are times, not counts of cycles, so a fast loop
//! tolerates the same host trouble as a slow one.

use bus::Role;
use serde::{Deserialize, Serialize};

/// The three stages of one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    PlantToEstimator,
    EstimatorToController,
    ControllerToPlant,
}

impl Stage {
    pub const ALL: [Stage; 3] = [
        Stage::PlantToEstimator,
        Stage::EstimatorToController,
        Stage::ControllerToPlant,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::PlantToEstimator => "plant-to-estimator",
            Stage::EstimatorToController => "estimator-to-controller",
            Stage::ControllerToPlant => "controller-to-plant",
        }
    }
}

/// The `[deadlines]` section of the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeadlineConfig {
    /// Measurement published -> command at the plant, in control periods.
    pub deadline_periods: f64,
    /// Budgets of the three stages, in periods (plant->estimator, estimator->controller,
    /// controller->plant); a late cycle is blamed on the stage furthest over its budget.
    pub stage_budget_periods: [f64; 3],
    /// A wake-up later than this is a host stall, ms.
    pub stall_threshold_ms: f64,
    /// How long the vehicle may go without a fresh, on-time command before the
    /// failsafe, ms: from the sample of the first cycle of a run of misses (host stalls
    /// and tick-late cycles neither count towards it nor break it) to the deadline of
    /// its latest, less the host's stalls and the loop cores' steal inside.
    pub failsafe_stale_ms: f64,
    /// A stage silent for longer than this triggers the failsafe, ms.
    pub failsafe_silence_ms: f64,
    /// Cycles sampled in the run's first `warmup_ms` are not judged: they pay
    /// first-touch costs (page faults, cold caches), ms.
    pub warmup_ms: f64,
}

impl Default for DeadlineConfig {
    /// One period end to end, a third of it per stage; a wake-up 2 ms late marks a
    /// stall (the host's stalls here are 5-45 ms; docs/stability.md); the failsafe after
    /// 50 ms without a fresh command or 50 ms of silence, at any rate: ten times inside
    /// the autopilots' own limits (Crazyflie levels after 500 ms, PX4 drops a stale
    /// attitude setpoint after 1 s), and longer than the host stalls that escape
    /// detection. The first 10 ms are not judged.
    fn default() -> Self {
        Self {
            deadline_periods: 1.0,
            stage_budget_periods: [1.0 / 3.0; 3],
            stall_threshold_ms: 2.0,
            failsafe_stale_ms: 50.0,
            failsafe_silence_ms: 50.0,
            warmup_ms: 10.0,
        }
    }
}

impl DeadlineConfig {
    pub fn validate(&self, errors: &mut quadloop_core::field::FieldErrors) {
        errors.positive("deadlines.deadline_periods", self.deadline_periods);
        for (i, b) in self.stage_budget_periods.iter().enumerate() {
            errors.positive(&format!("deadlines.stage_budget_periods[{i}]"), *b);
        }
        errors.positive("deadlines.stall_threshold_ms", self.stall_threshold_ms);
        errors.positive("deadlines.failsafe_stale_ms", self.failsafe_stale_ms);
        errors.positive("deadlines.failsafe_silence_ms", self.failsafe_silence_ms);
        if !(self.warmup_ms >= 0.0 && self.warmup_ms.is_finite()) {
            errors.push(quadloop_core::FieldError::new(
                "deadlines.warmup_ms",
                self.warmup_ms,
                "must be a finite number of ms >= 0",
            ));
        }
    }

    /// The first cycle judged at `period_ns`: the first sampled at or after
    /// `warmup_ms`.
    pub fn first_judged_cycle(&self, period_ns: u64) -> u64 {
        let warmup_ns = (self.warmup_ms * 1e6).round() as u64;
        warmup_ns.div_ceil(period_ns.max(1))
    }
}

/// The keys of `[deadlines]` that counted cycles, and the time that replaced each:
/// a configuration that still gives one is refused, naming its replacement.
pub const REPLACED_KEYS: [(&str, &str); 2] = [
    (
        "failsafe_consecutive_misses",
        "`deadlines.failsafe_stale_ms`: how long the vehicle may go without a fresh, on-time command, ms (10 misses at 1 kHz were 10 ms)",
    ),
    (
        "judge_from_cycle",
        "`deadlines.warmup_ms`: how long after the start cycles are not judged, ms (10 cycles at 1 kHz were 10 ms)",
    ),
];

/// The timestamps of one cycle (CLOCK_MONOTONIC ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleTiming {
    pub cycle: u64,
    pub measurement_published: u64,
    pub estimate_published: Option<u64>,
    pub command_published: Option<u64>,
    /// When the plant received the command answering this measurement.
    pub command_received: Option<u64>,
    /// How late the plant's tick that took this measurement woke up, ns.
    pub tick_lateness: u64,
}

impl CycleTiming {
    /// Latency of each stage, where both ends are known.
    pub fn stage_latencies(&self) -> [Option<u64>; 3] {
        let m = Some(self.measurement_published);
        let span = |a: Option<u64>, b: Option<u64>| Some(b?.saturating_sub(a?));
        [
            span(m, self.estimate_published),
            span(self.estimate_published, self.command_published),
            span(self.command_published, self.command_received),
        ]
    }

    pub fn end_to_end(&self) -> Option<u64> {
        Some(
            self.command_received?
                .saturating_sub(self.measurement_published),
        )
    }

    /// The window in which this cycle's work happened.
    fn window_end(&self, deadline_ns: u64) -> u64 {
        self.command_received
            .unwrap_or(self.measurement_published + deadline_ns)
    }
}

/// How a cycle went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    OnTime,
    /// Late, blamed on `stage`, `late_by_ns` past the deadline.
    StageLate {
        stage: Stage,
        late_by_ns: u64,
    },
    /// Late while the whole host was stalled.
    HostStall {
        late_by_ns: u64,
    },
    /// The chain answered within the deadline, but the plant's tick had woken up
    /// `lateness_ns` late (timer latency below the stall threshold), so its next tick
    /// came first and it held the previous command for that tick.
    TickLate {
        lateness_ns: u64,
    },
    /// The command did not reach the plant in time, and no stage is over budget.
    Lost,
}

/// Why the failsafe is due.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FailsafeReason {
    /// The vehicle went `stale_ms` without a fresh, on-time command, over `misses`
    /// missed cycles in a row.
    Stale {
        stale_ms: u64,
        misses: u32,
    },
    Silence {
        stage: Role,
        silent_ms: u64,
    },
}

impl std::fmt::Display for FailsafeReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Stale { stale_ms, misses } => write!(
                f,
                "no fresh command for {stale_ms} ms ({misses} deadline misses in a row)"
            ),
            Self::Silence { stage, silent_ms } => write!(f, "{stage} silent for {silent_ms} ms"),
        }
    }
}

/// Counts of misses, for the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MissCounts {
    pub cycles_checked: u64,
    pub on_time: u64,
    pub stage_late: [u64; 3],
    pub host_stall: u64,
    /// Answered within the deadline, but after a late tick's successor (see
    /// [`Verdict::TickLate`]).
    pub tick_late: u64,
    pub lost: u64,
    /// Runs of consecutive host-stalled cycles.
    pub stall_episodes: u64,
    /// Host stalls seen (supervisor or plant wake-ups late beyond the threshold),
    /// whether or not a cycle missed during them.
    pub stalls_detected: u64,
    /// Samples in which the loop's cores had lost time to the hypervisor (vCPU steal),
    /// and the time stolen in all, whether or not a cycle missed meanwhile.
    pub steal_events: u64,
    pub stolen_ns: u64,
    /// The longest the vehicle went without a fresh, on-time command (the failsafe's
    /// measure, `failsafe_stale_ms`), us.
    pub longest_stale_us: u64,
}

impl MissCounts {
    pub fn misses(&self) -> u64 {
        self.stage_late.iter().sum::<u64>() + self.host_stall + self.tick_late + self.lost
    }
}

/// The silence that ends a lockstep run: a hung stage, not a slow host. Twice the
/// plant's command wait ([`bus::LOCKSTEP_COMMAND_WAIT_NS`]), so that the plant's
/// recovery from a dropped frame always comes first, whatever the supervisor's tick
/// and a host stall of up to a second (a limit equal to the wait made identical runs
/// end either way); a hung stage stays silent past it.
pub const LOCKSTEP_SILENCE_NS: u64 = 2 * bus::LOCKSTEP_COMMAND_WAIT_NS;

/// Tracks deadlines cycle by cycle. Allocation-free after construction.
#[derive(Debug, Clone)]
pub struct DeadlineMonitor {
    deadline_ns: u64,
    budgets_ns: [u64; 3],
    stall_threshold_ns: u64,
    /// How long a stage may go without a frame before the failsafe.
    silence_limit_ns: u64,
    counts: MissCounts,
    /// Recent host stalls as `[start, end]` ns (a ring).
    stalls: [(u64, u64); 64],
    stall_next: usize,
    /// Steal readings that grew, as `(when, stolen so far)` ns (a ring).
    steal: [(u64, u64); 64],
    steal_next: usize,
    period_ns: u64,
    /// How long the vehicle may go without a fresh command.
    stale_limit_ns: u64,
    /// The current run of counted misses, if one is going on.
    stale: Option<StaleRun>,
    in_episode: bool,
}

/// A run of missed cycles in a row (host stalls and tick-late cycles neither count
/// towards it nor break it): how long the vehicle has gone without a fresh command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct StaleRun {
    /// When its first cycle was sampled (that measurement's publication), ns.
    since_ns: u64,
    misses: u32,
    /// The late wake-ups of the tick-late cycles inside it, as the time they cover
    /// (successive ticks often report one and the same late wake-up): the host's
    /// timer, excused.
    excused_ns: u64,
    /// Where the excused wake-ups end so far.
    excused_until_ns: u64,
    /// From `since_ns` to the latest missed cycle's deadline, less what is excused, ns.
    stale_ns: u64,
}

impl StaleRun {
    /// Excuses a tick that woke `lateness_ns` late and sampled at `woke_ns`: the part of
    /// that late wake-up inside the run and not excused yet.
    fn excuse_wakeup(&mut self, woke_ns: u64, lateness_ns: u64) {
        let start = woke_ns
            .saturating_sub(lateness_ns)
            .max(self.since_ns)
            .max(self.excused_until_ns);
        self.excused_ns += woke_ns.saturating_sub(start);
        self.excused_until_ns = self.excused_until_ns.max(woke_ns);
    }
}

impl DeadlineMonitor {
    pub fn new(config: &DeadlineConfig, period_ns: u64) -> Self {
        let periods = |p: f64| (p * period_ns as f64).round() as u64;
        Self {
            deadline_ns: periods(config.deadline_periods),
            budgets_ns: config.stage_budget_periods.map(periods),
            stall_threshold_ns: (config.stall_threshold_ms * 1e6) as u64,
            silence_limit_ns: (config.failsafe_silence_ms * 1e6) as u64,
            counts: MissCounts::default(),
            stalls: [(0, 0); 64],
            stall_next: 0,
            steal: [(0, 0); 64],
            steal_next: 0,
            period_ns,
            stale_limit_ns: (config.failsafe_stale_ms * 1e6) as u64,
            stale: None,
            in_episode: false,
        }
    }

    /// For a lockstep run: nothing there runs against the clock, so a stage is silent
    /// only after [`LOCKSTEP_SILENCE_NS`] (or the configured silence, if longer). The
    /// busy loop core stops for the kernel's RT throttling alone (50 ms of every second
    /// here), which the 50 ms real-time limit took for a silent stage.
    pub fn for_lockstep(mut self) -> Self {
        self.silence_limit_ns = self.silence_limit_ns.max(LOCKSTEP_SILENCE_NS);
        self
    }

    /// A wake-up intended for `intended` that happened at `actual` (the supervisor's
    /// own tick, or the plant's): if it is later than the threshold, the host stalled.
    pub fn observe_wakeup(&mut self, intended: u64, actual: u64) {
        if actual.saturating_sub(intended) > self.stall_threshold_ns {
            self.stalls[self.stall_next] = (intended, actual);
            self.stall_next = (self.stall_next + 1) % self.stalls.len();
            self.counts.stalls_detected += 1;
        }
    }

    /// `stolen_ns` of vCPU steal on the loop's cores read at `now`: time the
    /// hypervisor took the loop's core away while the supervisor's may have kept
    /// running. Its counter has a coarse resolution (10 ms) and steal here comes in
    /// many short pieces, so it cannot tell which cycle was hit: it only excuses as
    /// much of a silence as was stolen during it.
    pub fn observe_steal(&mut self, now: u64, stolen_ns: u64) {
        if stolen_ns == 0 {
            return;
        }
        self.counts.steal_events += 1;
        self.counts.stolen_ns += stolen_ns;
        self.steal[self.steal_next] = (now, self.counts.stolen_ns);
        self.steal_next = (self.steal_next + 1) % self.steal.len();
    }

    /// Steal counted in `(start, end]`, ns.
    fn stolen_within(&self, start: u64, end: u64) -> u64 {
        let readings = || self.steal.iter().filter(|&&(when, _)| when > 0);
        let total_at = |t: u64| {
            readings()
                .filter(|&&(when, _)| when <= t)
                .map(|&(_, total)| total)
                .max()
        };
        let Some(at_end) = total_at(end) else {
            return 0;
        };
        let at_start = match total_at(start) {
            Some(total) => total,
            // Nothing read before `start`: none was stolen then, unless the ring has
            // dropped those readings; then count from the first one kept, which
            // excuses less, never more.
            None if readings().count() < self.steal.len() => 0,
            None => readings()
                .filter(|&&(when, _)| when > start)
                .map(|&(_, total)| total)
                .min()
                .unwrap_or(at_end),
        };
        at_end - at_start
    }

    /// How much of `[start, end]` the recorded host stalls cover, ns.
    fn stalled_time_within(&self, start: u64, end: u64) -> u64 {
        self.stalls
            .iter()
            .filter(|&&(s, e)| e > s)
            .map(|&(s, e)| e.min(end).saturating_sub(s.max(start)))
            .sum()
    }

    fn stalled_within(&self, start: u64, end: u64) -> bool {
        self.stalls
            .iter()
            .any(|&(s, e)| e > s && s < end && e > start)
    }

    /// Judges one cycle. `command_lost`: the plant reports that the command had not
    /// arrived when the next tick came.
    pub fn observe(&mut self, t: &CycleTiming, command_lost: bool) -> Verdict {
        self.counts.cycles_checked += 1;
        let end_to_end = t.end_to_end();
        let verdict = match end_to_end {
            Some(e) if e <= self.deadline_ns && !command_lost => Verdict::OnTime,
            _ => {
                let window = (t.measurement_published, t.window_end(self.deadline_ns));
                // How late, as far as the timestamps known tell.
                let reached = t
                    .command_received
                    .or(t.command_published)
                    .or(t.estimate_published)
                    .unwrap_or(t.measurement_published);
                let chain_ns = reached.saturating_sub(t.measurement_published);
                let late_by_ns = chain_ns.saturating_sub(self.deadline_ns);
                // The stage furthest over its budget, among those whose ends are known.
                let over_budget = Stage::ALL
                    .iter()
                    .zip(t.stage_latencies())
                    .zip(self.budgets_ns)
                    .filter_map(|((s, l), b)| l.filter(|l| *l > b).map(|l| (*s, l - b)))
                    .max_by_key(|(_, excess)| *excess);
                if self.stalled_within(window.0, window.1) {
                    Verdict::HostStall { late_by_ns }
                } else if let Some((stage, _)) = over_budget {
                    Verdict::StageLate { stage, late_by_ns }
                } else if command_lost
                    && late_by_ns == 0
                    && t.tick_lateness > 0
                    && chain_ns + t.tick_lateness >= self.period_ns
                {
                    Verdict::TickLate {
                        lateness_ns: t.tick_lateness,
                    }
                } else {
                    Verdict::Lost
                }
            }
        };
        match verdict {
            Verdict::OnTime => {
                self.counts.on_time += 1;
                self.stale = None;
                self.in_episode = false;
            }
            Verdict::HostStall { .. } => {
                self.counts.host_stall += 1;
                if !self.in_episode {
                    self.counts.stall_episodes += 1;
                }
                self.in_episode = true;
            }
            // The host's timer, not a process: like a stall, it neither counts towards
            // nor breaks a run of misses.
            Verdict::TickLate { lateness_ns } => {
                self.counts.tick_late += 1;
                if let Some(run) = self.stale.as_mut() {
                    run.excuse_wakeup(t.measurement_published, lateness_ns);
                }
            }
            Verdict::StageLate { stage, .. } => {
                self.counts.stage_late[stage as usize] += 1;
                self.count_stale(t);
                self.in_episode = false;
            }
            Verdict::Lost => {
                self.counts.lost += 1;
                self.count_stale(t);
                self.in_episode = false;
            }
        }
        verdict
    }

    /// Adds a missed cycle to the run of misses: the vehicle has had no fresh command
    /// from the run's first sample to this cycle's deadline (or its late command),
    /// less the host's stalls and the loop cores' steal inside that time.
    fn count_stale(&mut self, t: &CycleTiming) {
        let mut run = self.stale.unwrap_or(StaleRun {
            since_ns: t.measurement_published,
            misses: 0,
            excused_ns: 0,
            excused_until_ns: 0,
            stale_ns: 0,
        });
        let end = t
            .window_end(self.deadline_ns)
            .max(t.measurement_published + self.deadline_ns);
        let host = self
            .stalled_time_within(run.since_ns, end)
            .max(self.stolen_within(run.since_ns, end));
        run.misses += 1;
        run.stale_ns = run.stale_ns.max(
            end.saturating_sub(run.since_ns)
                .saturating_sub(host + run.excused_ns),
        );
        self.counts.longest_stale_us = self.counts.longest_stale_us.max(run.stale_ns / 1_000);
        self.stale = Some(run);
    }

    /// Whether the failsafe is due, given how long the vehicle has gone without a fresh
    /// command and how long
    /// ago (`now - last_seen[role]`) each loop process last produced a frame. A process
    /// counts as silent only if the transport has also reported it (`reported[role]`:
    /// iceoryx2's deadline on its event service was missed and it has not notified
    /// since; all `true` where no transport watch runs and the frames alone decide).
    pub fn failsafe_due(
        &self,
        now: u64,
        last_seen: [u64; 3],
        reported: [bool; 3],
    ) -> Option<FailsafeReason> {
        let limit = self.silence_limit_ns;
        for ((role, seen), _) in Role::ALL
            .into_iter()
            .zip(last_seen)
            .zip(reported)
            .filter(|(_, reported)| *reported)
        {
            // The part of a silence that host stalls explain is not the process's fault;
            // the rest is.
            // A stall of the whole host and steal on the loop's core may be one and
            // the same time: the larger of the two is excused.
            let excused = self
                .stalled_time_within(seen, now)
                .max(self.stolen_within(seen, now));
            let silent = now.saturating_sub(seen).saturating_sub(excused);
            if silent > limit {
                return Some(FailsafeReason::Silence {
                    stage: role,
                    silent_ms: silent / 1_000_000,
                });
            }
        }
        // Silence names the process, so it is checked first.
        self.stale
            .filter(|run| run.stale_ns >= self.stale_limit_ns)
            .map(|run| FailsafeReason::Stale {
                stale_ms: run.stale_ns / 1_000_000,
                misses: run.misses,
            })
    }

    pub fn counts(&self) -> &MissCounts {
        &self.counts
    }

    pub fn deadline_ns(&self) -> u64 {
        self.deadline_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every process's silence reported by the transport: the frames alone decide.
    const ALL_REPORTED: [bool; 3] = [true; 3];

    const MS: u64 = 1_000_000;

    fn timing(k: u64, stages_us: [u64; 3]) -> CycleTiming {
        let m = 1_000 * MS + k * MS;
        let e = m + stages_us[0] * 1000;
        let c = e + stages_us[1] * 1000;
        CycleTiming {
            cycle: k,
            measurement_published: m,
            estimate_published: Some(e),
            command_published: Some(c),
            command_received: Some(c + stages_us[2] * 1000),
            tick_lateness: 0,
        }
    }

    /// Cycle k of a loop at `period_ns` whose command never reached the plant.
    fn lost_cycle(k: u64, period_ns: u64) -> CycleTiming {
        let m = 1_000 * MS + k * period_ns;
        CycleTiming {
            cycle: k,
            measurement_published: m,
            estimate_published: Some(m + period_ns / 10),
            command_published: Some(m + period_ns / 5),
            command_received: None,
            tick_lateness: 0,
        }
    }

    #[test]
    fn the_failsafe_counts_time_not_cycles() {
        // The same 3 ms without a fresh command at 1 kHz and at 10 kHz: 3 and 30 misses.
        for (period_ns, misses) in [(MS, 3u32), (MS / 10, 30)] {
            let config = DeadlineConfig {
                failsafe_stale_ms: 3.0,
                ..DeadlineConfig::default()
            };
            let mut m = DeadlineMonitor::new(&config, period_ns);
            for k in 0..u64::from(misses) {
                assert_eq!(
                    m.failsafe_due(0, [0; 3], ALL_REPORTED),
                    None,
                    "{period_ns} ns, {k}"
                );
                assert_eq!(m.observe(&lost_cycle(k, period_ns), true), Verdict::Lost);
            }
            assert_eq!(
                m.failsafe_due(0, [0; 3], ALL_REPORTED),
                Some(FailsafeReason::Stale {
                    stale_ms: 3,
                    misses
                }),
                "{period_ns} ns"
            );
            // A fresh, on-time command ends the run of misses.
            let k = u64::from(misses);
            let mut on_time = lost_cycle(k, period_ns);
            on_time.command_received = Some(on_time.measurement_published + period_ns / 2);
            assert_eq!(m.observe(&on_time, false), Verdict::OnTime);
            assert_eq!(m.failsafe_due(0, [0; 3], ALL_REPORTED), None);
        }
    }

    #[test]
    fn one_late_wake_up_reported_by_successive_ticks_is_excused_once() {
        let config = DeadlineConfig {
            failsafe_stale_ms: 3.0,
            ..DeadlineConfig::default()
        };
        let mut m = DeadlineMonitor::new(&config, MS);
        m.observe(&lost_cycle(0, MS), true);
        m.observe(&lost_cycle(1, MS), true);
        // The ticks of cycles 2 and 3 both woke 3.9 ms in, 1.9 and 0.9 ms late: one late
        // wake-up of 1.9 ms, which the two tick-late cycles report together.
        for (k, lateness_ms) in [(2, 19), (3, 9)] {
            let woke = 1_000 * MS + 39 * MS / 10;
            let t = CycleTiming {
                measurement_published: woke,
                estimate_published: Some(woke + MS / 10),
                command_published: Some(woke + MS / 5),
                tick_lateness: lateness_ms * MS / 10,
                ..lost_cycle(k, MS)
            };
            let v = m.observe(&t, true);
            assert!(matches!(v, Verdict::TickLate { .. }), "{v:?}");
        }
        // Cycle 4 misses: 5 ms since the run began, 1.9 of them excused, not 2.8.
        m.observe(&lost_cycle(4, MS), true);
        assert_eq!(
            m.failsafe_due(0, [0; 3], ALL_REPORTED),
            Some(FailsafeReason::Stale {
                stale_ms: 3,
                misses: 3
            })
        );
    }

    #[test]
    fn a_host_stall_inside_a_run_of_misses_neither_counts_nor_breaks_it() {
        let config = DeadlineConfig {
            failsafe_stale_ms: 3.0,
            ..DeadlineConfig::default()
        };
        let mut m = DeadlineMonitor::new(&config, MS);
        m.observe(&lost_cycle(0, MS), true);
        m.observe(&lost_cycle(1, MS), true);
        // The host stalls through cycle 2: a host stall, not a miss of the loop's.
        let stalled = lost_cycle(2, MS);
        m.observe_wakeup(
            stalled.measurement_published,
            stalled.measurement_published + 3 * MS,
        );
        assert!(matches!(
            m.observe(&stalled, true),
            Verdict::HostStall { .. }
        ));
        assert_eq!(m.failsafe_due(0, [0; 3], ALL_REPORTED), None);
        // Cycle 5 misses after the stall: 6 ms since the run began, 3 of them the host's.
        m.observe(&lost_cycle(5, MS), true);
        assert_eq!(
            m.failsafe_due(0, [0; 3], ALL_REPORTED),
            Some(FailsafeReason::Stale {
                stale_ms: 3,
                misses: 3
            })
        );
    }

    #[test]
    fn a_slow_stage_is_blamed_and_counted() {
        let mut m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        assert_eq!(m.observe(&timing(0, [10, 5, 5]), false), Verdict::OnTime);
        match m.observe(&timing(1, [3000, 5, 5]), false) {
            Verdict::StageLate { stage, late_by_ns } => {
                assert_eq!(stage, Stage::PlantToEstimator);
                assert_eq!(late_by_ns, 3010 * 1000 - MS);
            }
            v => panic!("{v:?}"),
        }
        match m.observe(&timing(2, [10, 5, 1500]), false) {
            Verdict::StageLate { stage, .. } => assert_eq!(stage, Stage::ControllerToPlant),
            v => panic!("{v:?}"),
        }
        assert_eq!(m.counts().stage_late, [1, 0, 1]);
        assert_eq!(m.counts().misses(), 2);
    }

    #[test]
    fn a_host_stall_is_an_episode_not_a_stage_miss() {
        let mut m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        let t = timing(5, [20_000, 5, 5]);
        // The supervisor's own 1 ms tick came 20 ms late across the cycle's window.
        m.observe_wakeup(t.measurement_published, t.measurement_published + 20 * MS);
        assert!(matches!(m.observe(&t, false), Verdict::HostStall { .. }));
        let t6 = timing(6, [19_000, 5, 5]);
        assert!(matches!(m.observe(&t6, false), Verdict::HostStall { .. }));
        assert_eq!(m.observe(&timing(40, [10, 5, 5]), false), Verdict::OnTime);
        let c = m.counts();
        assert_eq!(
            (c.host_stall, c.stall_episodes, c.stage_late),
            (2, 1, [0, 0, 0])
        );
        // Stalls do not count towards the failsafe.
        assert_eq!(
            m.failsafe_due(
                t6.measurement_published,
                [t6.measurement_published; 3],
                ALL_REPORTED
            ),
            None
        );
    }

    #[test]
    fn time_without_a_fresh_command_and_silence_trigger_the_failsafe() {
        let config = DeadlineConfig {
            failsafe_stale_ms: 3.0,
            ..DeadlineConfig::default()
        };
        let mut m = DeadlineMonitor::new(&config, MS);
        for k in 0..2 {
            m.observe(&timing(k, [10, 1200, 5]), false);
        }
        assert_eq!(m.failsafe_due(0, [0; 3], ALL_REPORTED), None);
        m.observe(&timing(2, [10, 5, 5]), true);
        assert_eq!(
            m.failsafe_due(0, [0; 3], ALL_REPORTED),
            Some(FailsafeReason::Stale {
                stale_ms: 3,
                misses: 3
            })
        );
        assert_eq!(m.counts().longest_stale_us, 3_000);

        let quiet = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        let now = 10_000 * MS;
        assert_eq!(
            quiet.failsafe_due(now, [now - MS, now - 49 * MS, now], ALL_REPORTED),
            None
        );
        assert_eq!(
            quiet.failsafe_due(now, [now, now - 60 * MS, now], ALL_REPORTED),
            Some(FailsafeReason::Silence {
                stage: Role::Estimator,
                silent_ms: 60
            })
        );
        // A 20 ms host stall inside a 60 ms silence excuses 20 ms of it, not all.
        let mut stalled = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        stalled.observe_wakeup(now - 40 * MS, now - 20 * MS);
        assert_eq!(
            stalled.failsafe_due(now, [now, now - 60 * MS, now], ALL_REPORTED),
            None
        );
        assert_eq!(
            stalled.failsafe_due(now + 20 * MS, [now, now - 60 * MS, now], ALL_REPORTED),
            Some(FailsafeReason::Silence {
                stage: Role::Estimator,
                silent_ms: 60
            })
        );
    }

    #[test]
    fn steal_on_the_loop_core_excuses_as_much_of_a_silence_as_was_stolen_in_it() {
        let mut m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        m.observe_steal(1_010 * MS, 10 * MS);
        m.observe_steal(1_030 * MS, 0);
        m.observe_steal(1_040 * MS, 20 * MS);
        let c = m.counts();
        assert_eq!((c.steal_events, c.stolen_ns), (2, 30 * MS));
        let now = 1_070 * MS;
        // Silent since 1005 ms: 65 ms, of which 30 ms stolen -> 35 ms, within 50.
        assert_eq!(
            m.failsafe_due(now, [now, now - 65 * MS, now], ALL_REPORTED),
            None
        );
        // Silent since 1015 ms: 55 ms, only the later 20 ms stolen in it -> 35 ms.
        assert_eq!(
            m.failsafe_due(now, [now, now - 55 * MS, now], ALL_REPORTED),
            None
        );
        // Silent since 985 ms: 85 - 30 = 55 ms > 50.
        assert_eq!(
            m.failsafe_due(now, [now, now - 85 * MS, now], ALL_REPORTED),
            Some(FailsafeReason::Silence {
                stage: Role::Estimator,
                silent_ms: 55
            })
        );
        // Steal never classifies a cycle: it cannot say which one it hit.
        let mut t = timing(30, [10, 5, 5]);
        t.command_received = None;
        assert_eq!(m.observe(&t, true), Verdict::Lost);
    }

    #[test]
    fn lockstep_waits_longer_than_the_plants_command_wait_not_the_real_time_limit() {
        let m = DeadlineMonitor::new(&DeadlineConfig::default(), MS).for_lockstep();
        let now = 10_000 * MS;
        // Longer than the plant's own wait for a command: a plant that gave up on a
        // late command is not taken for a silent one.
        let waited = bus::LOCKSTEP_COMMAND_WAIT_NS + 100 * MS;
        assert_eq!(
            m.failsafe_due(now, [now - waited, now, now], ALL_REPORTED),
            None
        );
        let silent = LOCKSTEP_SILENCE_NS + 100 * MS;
        assert_eq!(
            m.failsafe_due(now, [now, now, now - silent], ALL_REPORTED),
            Some(FailsafeReason::Silence {
                stage: Role::Controller,
                silent_ms: silent / MS
            })
        );
        assert_eq!(
            m.failsafe_due(now, [now - 600 * MS, now, now], ALL_REPORTED),
            None
        );
        // The real-time monitor judges the same 600 ms as silence.
        let m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        assert!(m
            .failsafe_due(now, [now - 600 * MS, now, now], ALL_REPORTED)
            .is_some());
    }

    #[test]
    fn a_silence_the_transport_has_not_reported_is_not_judged() {
        let m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        let now = 10_000 * MS;
        let seen = [now, now - 60 * MS, now];
        assert_eq!(m.failsafe_due(now, seen, [true, false, true]), None);
        assert_eq!(
            m.failsafe_due(now, seen, [false, true, false]),
            Some(FailsafeReason::Silence {
                stage: Role::Estimator,
                silent_ms: 60
            })
        );
    }

    #[test]
    fn steal_readings_dropped_from_the_ring_excuse_less_never_more() {
        let mut m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        for i in 1..=100u64 {
            m.observe_steal(i * 10 * MS, 10 * MS);
        }
        // Readings 37..=100 are kept (64 of them). A silence since 5 ms, at 1000 ms:
        // all 1000 ms were stolen, but only 63 steps of the kept readings are counted.
        assert_eq!(m.stolen_within(5 * MS, 1_000 * MS), 63 * 10 * MS);
        assert_eq!(m.stolen_within(995 * MS, 1_000 * MS), 10 * MS);
        assert_eq!(m.stolen_within(1_000 * MS, 2_000 * MS), 0);
    }

    #[test]
    fn an_answer_in_time_after_a_late_tick_is_the_timers_not_a_process() {
        let mut m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        // The tick woke 950 us late; the chain took 90 us: within the 1 ms deadline,
        // but after the next tick, so the plant held the old command for it.
        let mut t = timing(3, [30, 30, 30]);
        t.command_received = None;
        t.tick_lateness = 950_000;
        assert_eq!(
            m.observe(&t, true),
            Verdict::TickLate {
                lateness_ns: 950_000
            }
        );
        // The same with an on-time tick is a real loss.
        t.tick_lateness = 0;
        assert_eq!(m.observe(&t, true), Verdict::Lost);
        let c = m.counts();
        assert_eq!((c.tick_late, c.lost, c.misses()), (1, 1, 2));
        // Tick-late cycles do not build towards the failsafe; the lost one does.
        let config = DeadlineConfig {
            failsafe_stale_ms: 2.0,
            ..DeadlineConfig::default()
        };
        let mut m = DeadlineMonitor::new(&config, MS);
        t.tick_lateness = 950_000;
        for _ in 0..5 {
            m.observe(&t, true);
        }
        assert_eq!(m.failsafe_due(0, [0; 3], ALL_REPORTED), None);
    }

    #[test]
    fn a_lost_command_is_a_miss_blamed_where_the_timestamps_allow() {
        let mut m = DeadlineMonitor::new(&DeadlineConfig::default(), MS);
        let mut t = timing(0, [10, 5, 5]);
        t.command_received = None;
        assert_eq!(m.observe(&t, true), Verdict::Lost);
        assert_eq!(m.counts().lost, 1);
        // The estimate came 3 ms late and the command never in time: the estimator's stage.
        let mut t = timing(1, [3000, 5, 5]);
        t.command_received = None;
        assert!(matches!(
            m.observe(&t, true),
            Verdict::StageLate {
                stage: Stage::PlantToEstimator,
                ..
            }
        ));
    }
}
