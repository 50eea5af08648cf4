//! A periodic loop's accounting, pure: the stamps of each tick, measurement and answer
//! in, each cycle's verdict by the deadline rule ([`DeadlineMonitor`]) and the latency
//! and tick-jitter histograms out. The bench's ring on a clock and the peer runtimes'
//! loops (`peers/`) are judged by it, from the same stamps the supervisor reads off the
//! loop's frames:
//!
//! - measurement k's publication, and how late its tick woke;
//! - the estimate's publication (when the answer carries it) and the command's;
//! - the command's receipt at the plant, when it came before the next tick (else the
//!   cycle is "lost" for the rule, as the plant flags it).
//!
//! A cycle is judged once the next tick has woken and its command has come (or a later
//! one has: it was dropped), and at the end with what it has; the last cycle is not
//! judged and the first `warmup_cycles` neither, as the supervisor does. The round trip
//! of a cycle whose answer came after the next tick counts up to the command's
//! publication, a lower bound, as the loop's end-to-end latency does.

use std::collections::VecDeque;

use crate::deadline::{CycleTiming, DeadlineConfig, DeadlineMonitor, MissCounts};
use crate::histogram::LatencyHistogram;

/// A cycle waiting for its verdict.
#[derive(Debug, Clone, Copy)]
struct Pending {
    timing: CycleTiming,
    /// Its command came while the plant waited for it (as the plant's
    /// `FLAG_COMMAND_LATE` is clear): the deadline rule's "not lost".
    answered_in_time: bool,
}

/// An answer (a command) as the account takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// The measurement it answers.
    pub cycle: u64,
    /// When the estimate it was computed from was published, if it carries that.
    pub estimate_published: Option<u64>,
    /// When it was published.
    pub command_published: u64,
}

/// What a periodic loop measured.
#[derive(Debug, Clone)]
pub struct PeriodicResult {
    /// Every judged cycle's verdict.
    pub misses: MissCounts,
    /// Measurement published -> command received, judged cycles.
    pub latency: LatencyHistogram,
    /// Actual minus intended wake-up of every tick after the first.
    pub tick_jitter: LatencyHistogram,
    /// Ticks that woke (one measurement each).
    pub ticks: u64,
    /// Every judged cycle's round trip, ns, in order, when kept
    /// ([`PeriodicAccount::keeping_round_trips`]).
    pub round_trips_ns: Vec<u64>,
    /// From the first judged measurement's publication to the latest one's, s.
    pub measured_s: f64,
}

/// The accounting of one periodic loop.
pub struct PeriodicAccount {
    monitor: DeadlineMonitor,
    warmup_cycles: u64,
    pending: VecDeque<Pending>,
    /// The latest tick that has woken.
    latest_tick: Option<u64>,
    /// The latest cycle whose command came.
    latest_answered: Option<u64>,
    latency: LatencyHistogram,
    jitter: LatencyHistogram,
    /// The first judged measurement's publication and the latest measurement's.
    first_judged_ns: Option<u64>,
    latest_published_ns: u64,
    round_trips_ns: Option<Vec<u64>>,
}

impl PeriodicAccount {
    /// For a loop of period `period_ns` whose first `warmup_cycles` are not judged, by
    /// the `[deadlines]` every preset uses.
    pub fn new(period_ns: u64, warmup_cycles: u64) -> Self {
        Self {
            monitor: DeadlineMonitor::new(&DeadlineConfig::default(), period_ns),
            warmup_cycles,
            pending: VecDeque::with_capacity(4096),
            latest_tick: None,
            latest_answered: None,
            latency: LatencyHistogram::new(),
            jitter: LatencyHistogram::new(),
            first_judged_ns: None,
            latest_published_ns: 0,
            round_trips_ns: None,
        }
    }

    /// Also keeps every judged cycle's round trip (room for `cycles` allocated here,
    /// none while judging), for a distribution to be drawn elsewhere.
    pub fn keeping_round_trips(mut self, cycles: usize) -> Self {
        self.round_trips_ns = Some(Vec::with_capacity(cycles));
        self
    }

    /// Tick `k`, meant for `intended_ns`, woke at `woke_ns` (tick 0 is the start: no
    /// wake-up).
    pub fn ticked(&mut self, k: u64, intended_ns: u64, woke_ns: u64) {
        if k > 0 {
            self.jitter.record_ns(woke_ns.saturating_sub(intended_ns));
            if woke_ns > intended_ns {
                self.monitor.observe_wakeup(intended_ns, woke_ns);
            }
        }
        self.latest_tick = Some(k);
        self.judge_ready();
    }

    /// Measurement `k` was published at `published_ns`, its tick `lateness_ns` late.
    pub fn published(&mut self, k: u64, published_ns: u64, lateness_ns: u64) {
        self.latest_published_ns = published_ns;
        if k < self.warmup_cycles {
            return;
        }
        self.first_judged_ns.get_or_insert(published_ns);
        self.pending.push_back(Pending {
            timing: CycleTiming {
                cycle: k,
                measurement_published: published_ns,
                tick_lateness: lateness_ns,
                ..CycleTiming::default()
            },
            answered_in_time: false,
        });
    }

    /// `answer` came at `received_ns` while the plant waited for the answer to
    /// measurement `current` (none: `None`); whether it is that answer.
    pub fn answer(&mut self, answer: Answer, received_ns: u64, current: Option<u64>) -> bool {
        let cycle = answer.cycle;
        let in_time = current == Some(cycle);
        self.latest_answered = self.latest_answered.max(Some(cycle));
        let front = self.pending.front().map(|p| p.timing.cycle);
        let slot = front
            .and_then(|f| cycle.checked_sub(f))
            .and_then(|i| self.pending.get_mut(i as usize));
        if let Some(p) = slot.filter(|p| p.timing.cycle == cycle) {
            p.timing.estimate_published = answer.estimate_published;
            p.timing.command_published = Some(answer.command_published);
            if in_time {
                p.timing.command_received = Some(received_ns);
                p.answered_in_time = true;
            }
        }
        self.judge_ready();
        in_time
    }

    /// Whether the command answering `cycle`, or a later one, has come.
    pub fn answered_up_to(&self, cycle: u64) -> bool {
        self.latest_answered.is_some_and(|a| a >= cycle)
    }

    /// Judges, in order, every cycle whose next tick has woken and whose command has
    /// come (or a later one has).
    fn judge_ready(&mut self) {
        while let Some(p) = self.pending.front().copied() {
            let next_tick_woke = self.latest_tick.is_some_and(|t| t > p.timing.cycle);
            let answer_known = p.timing.command_published.is_some()
                || self.latest_answered.is_some_and(|a| a > p.timing.cycle);
            if !(next_tick_woke && answer_known) {
                return;
            }
            self.pending.pop_front();
            self.judge(&p);
        }
    }

    fn judge(&mut self, p: &Pending) {
        self.monitor.observe(&p.timing, !p.answered_in_time);
        let t = &p.timing;
        let round_trip = t.end_to_end().or_else(|| {
            t.command_published
                .map(|c| c.saturating_sub(t.measurement_published))
        });
        if let Some(ns) = round_trip {
            self.latency.record_ns(ns);
            if let Some(kept) = &mut self.round_trips_ns {
                kept.push(ns);
            }
        }
    }

    /// Judges every cycle left but the last tick's, with what it has, and gives what
    /// the loop measured.
    pub fn finish(mut self) -> PeriodicResult {
        while let Some(p) = self.pending.pop_front() {
            if self.latest_tick.is_some_and(|t| t > p.timing.cycle) {
                self.judge(&p);
            }
        }
        // From the first judged measurement to the last one published: one period per
        // judged cycle.
        let measured_s = self.first_judged_ns.map_or(0.0, |f| {
            self.latest_published_ns.saturating_sub(f) as f64 / 1e9
        });
        PeriodicResult {
            misses: *self.monitor.counts(),
            latency: self.latency,
            tick_jitter: self.jitter,
            ticks: self.latest_tick.map_or(0, |t| t + 1),
            measured_s,
            round_trips_ns: self.round_trips_ns.unwrap_or_default(),
        }
    }
}
