//! The JSON `supervisor bench` writes: its options, the comparison of the median
//! round, every round, the realtime run, the stage at rate and cyclictest. `--pool`
//! reads these reports back (`pool::read_run`), so a field renamed here is a field it
//! no longer finds.

use serde::Serialize;

use super::cyclictest::{Cyclictest, CyclictestNumbers, INSTALL_HINT};
use super::loop_run::LoopNumbers;
use super::phase::Phase;
use super::rates::{AtRate, RateComparison};
use super::ring::RingNumbers;
use super::rounds::{Measured, Round};
use super::stats::{MedianInterval, Ratios, RoundRatios};
use super::{Plan, GOAL_RATIO, RATE_HZ, RING_WARMUP_ROUND_TRIPS};
use timing::histogram::Percentiles;

/// What `supervisor bench` writes in its reports' `bench` field.
pub(super) const REPORT_KIND: &str = "bare iceoryx2 ring vs the real loop";

/// What `--out` receives.
#[derive(Serialize)]
pub(super) struct BenchReport<'a> {
    bench: &'static str,
    started: String,
    cores: usize,
    options: BenchOptions,
    comparison: Comparison,
    rounds: Vec<RoundReport<'a>>,
    realtime: Stage<'a, LoopNumbers>,
    rates: RatesReport<'a>,
    cyclictest: CyclictestReport<'a>,
}

impl<'a> BenchReport<'a> {
    pub(super) fn new(plan: &Plan, measured: &'a Measured, ratios: &Ratios) -> Self {
        Self {
            bench: REPORT_KIND,
            started: humantime::format_rfc3339_seconds(measured.started).to_string(),
            cores: plan.cores,
            options: BenchOptions::of(plan),
            comparison: Comparison::of(measured, ratios),
            rounds: measured
                .rounds
                .iter()
                .zip(&ratios.rounds)
                .map(|(round, r)| RoundReport::of(round, r))
                .collect(),
            realtime: measured
                .realtime
                .as_ref()
                .map_or(Stage::Skipped { skipped: true }, Stage::of),
            rates: RatesReport::of(plan, measured.rates.as_deref()),
            cyclictest: CyclictestReport::of(&measured.cyclictest),
        }
    }
}

/// The stage at rate in the JSON.
#[derive(Serialize)]
#[serde(untagged)]
enum RatesReport<'a> {
    Ran {
        /// Each phase's length, s.
        seconds: f64,
        rates: Vec<RateReport<'a>>,
    },
    Skipped {
        skipped: bool,
    },
}

impl<'a> RatesReport<'a> {
    fn of(plan: &Plan, rates: Option<&'a [AtRate]>) -> Self {
        match rates {
            Some(rates) => RatesReport::Ran {
                seconds: plan.args.rate_seconds,
                rates: rates.iter().map(RateReport::of).collect(),
            },
            None => RatesReport::Skipped { skipped: true },
        }
    }
}

/// One rate: the ring on a clock and the realtime loop, and the loop over the ring.
#[derive(Serialize)]
struct RateReport<'a> {
    rate_hz: f64,
    /// Whether the ring ran before the loop at this rate.
    ring_first: bool,
    ring: Stage<'a, RingNumbers>,
    #[serde(rename = "loop")]
    realtime: Stage<'a, LoopNumbers>,
    ring_steal_fraction: Option<f64>,
    loop_steal_fraction: Option<f64>,
    /// Null where either phase failed.
    loop_over_ring: Option<RateComparison>,
}

impl<'a> RateReport<'a> {
    fn of(at: &'a AtRate) -> Self {
        Self {
            rate_hz: at.rate_hz,
            ring_first: at.ring_first,
            ring: Stage::of(&at.ring),
            realtime: Stage::of(&at.realtime),
            ring_steal_fraction: at.ring.steal_fraction,
            loop_steal_fraction: at.realtime.steal_fraction,
            loop_over_ring: at.comparison(),
        }
    }
}

/// cyclictest in the JSON.
#[derive(Serialize)]
#[serde(untagged)]
enum CyclictestReport<'a> {
    Ran {
        available: bool,
        #[serde(flatten)]
        numbers: &'a CyclictestNumbers,
    },
    Failed {
        available: bool,
        error: String,
    },
    Missing {
        available: bool,
        reason: &'a str,
        install: &'static str,
    },
    Skipped {
        skipped: bool,
    },
}

impl<'a> CyclictestReport<'a> {
    fn of(c: &'a Cyclictest) -> Self {
        match c {
            Cyclictest::Ran(Ok(numbers)) => CyclictestReport::Ran {
                available: true,
                numbers,
            },
            Cyclictest::Ran(Err(e)) => CyclictestReport::Failed {
                available: true,
                error: e.to_string(),
            },
            Cyclictest::Missing(reason) => CyclictestReport::Missing {
                available: false,
                reason,
                install: INSTALL_HINT,
            },
            Cyclictest::Skipped => CyclictestReport::Skipped { skipped: true },
        }
    }
}

/// One stage in the JSON: its numbers or its error, with the load it started under.
#[derive(Serialize)]
#[serde(untagged)]
enum Stage<'a, T: Serialize> {
    Done {
        load_average_before: Option<[f64; 3]>,
        #[serde(flatten)]
        numbers: &'a T,
    },
    Failed {
        load_average_before: Option<[f64; 3]>,
        error: String,
    },
    Skipped {
        skipped: bool,
    },
}

impl<'a, T: Serialize> Stage<'a, T> {
    fn of(phase: &'a Phase<T>) -> Self {
        match &phase.outcome {
            Ok(numbers) => Stage::Done {
                load_average_before: phase.load,
                numbers,
            },
            Err(e) => Stage::Failed {
                load_average_before: phase.load,
                error: e.to_string(),
            },
        }
    }
}

/// The options a bench ran with, for the JSON.
#[derive(Serialize)]
struct BenchOptions {
    ring_seconds: f64,
    ring_warmup_round_trips: u64,
    lockstep_duration_s: f64,
    realtime_duration_s: f64,
    rounds: u32,
    skip_realtime: bool,
    rates_hz: Vec<f64>,
    rate_seconds: f64,
    skip_rates: bool,
    skip_cyclictest: bool,
    preset: &'static str,
    rate_hz: f64,
    rt_priority: Option<i32>,
    /// plant (ring A), estimator (B), controller (C), supervisor (the bench).
    cores: [Option<usize>; 4],
}

impl BenchOptions {
    fn of(plan: &Plan) -> Self {
        let args = plan.args;
        let p = plan.options.placement;
        Self {
            ring_seconds: args.ring_seconds,
            ring_warmup_round_trips: RING_WARMUP_ROUND_TRIPS,
            lockstep_duration_s: args.lockstep_duration,
            realtime_duration_s: args.realtime_duration,
            rounds: args.rounds,
            skip_realtime: args.skip_realtime,
            rates_hz: args.rates.clone(),
            rate_seconds: args.rate_seconds,
            skip_rates: args.skip_rates,
            skip_cyclictest: args.skip_cyclictest,
            preset: "paper",
            rate_hz: RATE_HZ,
            rt_priority: plan.options.rt_priority,
            cores: [p.roles[0], p.roles[1], p.roles[2], p.supervisor],
        }
    }
}

/// The side-by-side numbers, from the median round.
#[derive(Serialize)]
struct Comparison {
    /// Which round (0-based) is the median one by `lockstep_over_ring_unstalled`.
    median_round: Option<usize>,
    ring_round_trips_per_s: Option<f64>,
    lockstep_cycles_per_s: Option<f64>,
    /// The median over the rounds of `lockstep cycles_per_s / ring round_trips_per_s`.
    lockstep_over_ring: Option<f64>,
    /// The median over the rounds of the ratio with each rate counted per second the
    /// loop's core really had (the hypervisor's steal time taken out of each phase's
    /// wall time).
    lockstep_over_ring_unstolen: Option<f64>,
    /// The goal's ratio, of the median round: each phase's cycles of 1 ms or less per
    /// second of the time they took (steal and the kernel's real-time throttling of
    /// 50 ms a second both make stalls, which land in one phase's window and not the
    /// other's).
    lockstep_over_ring_unstalled: Option<f64>,
    /// Where the true median of the unstalled ratio lies, with the coverage it states:
    /// the rounds scatter widely on this shared host, so a median near the goal says
    /// little by itself.
    lockstep_over_ring_unstalled_interval: Option<MedianInterval>,
    goal: &'static str,
    goal_met: Option<bool>,
    /// "met" or "not met" when the whole interval is on one side of the goal,
    /// "undecided" when it straddles it (null with too few rounds for an interval).
    goal_verdict_of_interval: Option<&'static str>,
    ring_rtt_us: Option<Percentiles>,
    lockstep_loop_latency_us: Option<Percentiles>,
    realtime_loop_latency_us: Option<Percentiles>,
    realtime_tick_jitter_us: Option<Percentiles>,
    realtime_commands_late: Option<u64>,
}

impl Comparison {
    fn of(measured: &Measured, ratios: &Ratios) -> Self {
        let (ring, lockstep) = measured.round_numbers(ratios.median_round);
        let realtime = measured.realtime_numbers();
        Self {
            median_round: ratios.median_round,
            ring_round_trips_per_s: ring.map(|r| r.round_trips_per_s),
            lockstep_cycles_per_s: lockstep.map(|l| l.cycles_per_s),
            lockstep_over_ring: ratios.raw,
            lockstep_over_ring_unstolen: ratios.unstolen,
            lockstep_over_ring_unstalled: ratios.unstalled,
            goal: "lockstep cycles/s within 10% of the bare ring's round trips/s, each over its unstalled cycles (median round's ratio >= 0.9)",
            lockstep_over_ring_unstalled_interval: ratios.interval,
            goal_met: ratios.unstalled.map(|r| r >= GOAL_RATIO),
            goal_verdict_of_interval: ratios.interval.map(|i| i.verdict(GOAL_RATIO)),
            ring_rtt_us: ring.map(|r| r.rtt_us),
            lockstep_loop_latency_us: lockstep.map(|l| l.loop_latency_us),
            realtime_loop_latency_us: realtime.map(|l| l.loop_latency_us),
            realtime_tick_jitter_us: realtime.and_then(|l| l.tick_jitter_us),
            realtime_commands_late: realtime.and_then(|l| l.commands_late),
        }
    }
}

/// One round: the bare ring, then the lockstep loop, back to back.
#[derive(Serialize)]
struct RoundReport<'a> {
    /// Whether the ring ran before the lockstep loop in this round (odd rounds).
    ring_first: bool,
    ring: Stage<'a, RingNumbers>,
    lockstep: Stage<'a, LoopNumbers>,
    /// Share of each phase's wall time the hypervisor took from the loop's core
    /// (`/proc/stat` steal; null where it cannot be read).
    ring_steal_fraction: Option<f64>,
    lockstep_steal_fraction: Option<f64>,
    lockstep_over_ring: Option<f64>,
    lockstep_over_ring_unstolen: Option<f64>,
    lockstep_over_ring_unstalled: Option<f64>,
}

impl<'a> RoundReport<'a> {
    fn of(round: &'a Round, ratios: &RoundRatios) -> Self {
        Self {
            ring_first: round.ring_first,
            ring: Stage::of(&round.ring),
            lockstep: Stage::of(&round.lockstep),
            ring_steal_fraction: round.ring.steal_fraction,
            lockstep_steal_fraction: round.lockstep.steal_fraction,
            lockstep_over_ring: ratios.raw,
            lockstep_over_ring_unstolen: ratios.unstolen,
            lockstep_over_ring_unstalled: ratios.unstalled,
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A report as the bench writes it, with no rounds: for the readers of reports.
    pub(crate) fn report_json(ratio: Option<f64>, interval: Option<MedianInterval>) -> String {
        let report = BenchReport {
            bench: REPORT_KIND,
            started: "2026-12-15T09:29:18Z".to_owned(),
            cores: 2,
            options: BenchOptions {
                ring_seconds: 2.0,
                ring_warmup_round_trips: RING_WARMUP_ROUND_TRIPS,
                lockstep_duration_s: 100.0,
                realtime_duration_s: 10.0,
                rounds: 21,
                skip_realtime: true,
                rates_hz: Vec::new(),
                rate_seconds: 3.0,
                skip_rates: true,
                skip_cyclictest: true,
                preset: "paper",
                rate_hz: RATE_HZ,
                rt_priority: Some(80),
                cores: [Some(1), Some(1), Some(1), Some(0)],
            },
            comparison: Comparison {
                median_round: Some(0),
                ring_round_trips_per_s: None,
                lockstep_cycles_per_s: None,
                lockstep_over_ring: None,
                lockstep_over_ring_unstolen: None,
                lockstep_over_ring_unstalled: ratio,
                lockstep_over_ring_unstalled_interval: interval,
                goal: "",
                goal_met: None,
                goal_verdict_of_interval: None,
                ring_rtt_us: None,
                lockstep_loop_latency_us: None,
                realtime_loop_latency_us: None,
                realtime_tick_jitter_us: None,
                realtime_commands_late: None,
            },
            rounds: Vec::new(),
            realtime: Stage::Skipped { skipped: true },
            rates: RatesReport::Skipped { skipped: true },
            cyclictest: CyclictestReport::Skipped { skipped: true },
        };
        serde_json::to_string_pretty(&report).unwrap_or_default()
    }
}
