//! The stage at rate: at each of `--rates`, the bare ring on a clock ([`Pace::Clock`])
//! and the realtime loop, `--rate-seconds` each, back to back (the ring first at the
//! first, third, ... rate, last at the others, so that a host that drifts through the
//! stage favours neither), and what the loop costs over the ring at that rate: its
//! misses by class, latency and tick jitter, each as the ratio loop / ring.

use scenario::record::RunEnd;
use std::path::Path;

use bus::Mode;
use serde::Serialize;

use super::loop_run::{run_loop, LoopNumbers};
use super::phase::{phase, Phase};
use super::ring::{run_ring, Pace, RingNumbers};
use super::Plan;
use timing::deadline::MissCounts;
use timing::histogram::Percentiles;
use timing::steal::StealClock;

/// One rate's two phases.
pub(super) struct AtRate {
    pub(super) rate_hz: f64,
    pub(super) ring_first: bool,
    pub(super) ring: Phase<RingNumbers>,
    pub(super) realtime: Phase<LoopNumbers>,
}

impl AtRate {
    /// The ring ran and the loop completed, or was stopped by the failsafe: at a rate
    /// the host cannot hold, that is what the stage measures.
    pub(super) fn completed(&self) -> bool {
        let loop_done = self
            .realtime
            .numbers()
            .is_some_and(|l| matches!(l.end, RunEnd::Completed | RunEnd::Failsafe { .. }));
        self.ring.outcome.is_ok() && loop_done
    }

    /// The loop over the ring, where both ran.
    pub(super) fn comparison(&self) -> Option<RateComparison> {
        let ring = self.ring.numbers()?;
        let realtime = self.realtime.numbers()?;
        Some(RateComparison::of(ring, realtime))
    }
}

/// The bare ring's tick jitter at `rate_hz`, if it ran there.
pub(super) fn ring_tick_jitter_us(rates: &[AtRate], rate_hz: f64) -> Option<Percentiles> {
    rates
        .iter()
        .find(|r| r.rate_hz == rate_hz)
        .and_then(|r| r.ring.numbers())
        .and_then(|n| n.periodic.as_ref())
        .map(|p| p.tick_jitter_us)
}

/// Runs the stage at rate of `plan`, in `scratch`.
pub(super) fn measure(plan: &Plan, scratch: &Path, steal: &mut Option<StealClock>) -> Vec<AtRate> {
    let seconds = plan.args.rate_seconds;
    let count = plan.rates.len();
    plan.rates
        .iter()
        .enumerate()
        .map(|(i, (rate_hz, scenario))| {
            let rate_hz = *rate_hz;
            let ring_phase = |steal: &mut Option<StealClock>| {
                stderr_line!(
                    "bench: rate {} of {count}: bare ring at {rate_hz} Hz, {seconds} s ...",
                    i + 1
                );
                let pace = Pace::Clock { rate_hz };
                let ring_scratch = scratch.join("ring");
                phase(steal, || {
                    run_ring(&plan.options, pace, seconds, &ring_scratch)
                })
            };
            let ring_first = i % 2 == 0;
            let early_ring = ring_first.then(|| ring_phase(steal));
            stderr_line!(
                "bench: rate {} of {count}: realtime loop at {rate_hz} Hz, {seconds} s ...",
                i + 1
            );
            let options = plan.options_for(Mode::Realtime);
            let realtime = phase(steal, || run_loop(scenario, &options, scratch));
            let ring = early_ring.unwrap_or_else(|| ring_phase(steal));
            AtRate {
                rate_hz,
                ring_first,
                ring,
                realtime,
            }
        })
        .collect()
}

/// One number of the loop, the ring's, and the first over the second (null where the
/// ring's is 0 or either is missing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopOverRing {
    #[serde(rename = "loop")]
    pub loop_value: Option<f64>,
    pub ring: Option<f64>,
    pub loop_over_ring: Option<f64>,
}

impl LoopOverRing {
    pub fn of(loop_value: Option<f64>, ring: Option<f64>) -> Self {
        let loop_over_ring = loop_value
            .zip(ring)
            .and_then(|(l, r)| (r > 0.0).then(|| l / r));
        Self {
            loop_value,
            ring,
            loop_over_ring,
        }
    }
}

/// The share of judged cycles missed, by class (a late answer: stage late or lost, the
/// chain's own lateness; tick late: the tick's; host stall: the host's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MissShares {
    pub all: LoopOverRing,
    pub late_answer: LoopOverRing,
    pub tick_late: LoopOverRing,
    pub host_stall: LoopOverRing,
}

/// A class of misses, as the count of it in a [`MissCounts`].
type MissClass = fn(&MissCounts) -> u64;

fn late_answers(m: &MissCounts) -> u64 {
    m.stage_late.iter().sum::<u64>() + m.lost
}

/// The share of `m`'s judged cycles that `class` counts (none without a judged cycle).
fn share(m: Option<&MissCounts>, class: MissClass) -> Option<f64> {
    let m = m?;
    (m.cycles_checked > 0).then(|| class(m) as f64 / m.cycles_checked as f64)
}

impl MissShares {
    fn of(loop_misses: Option<&MissCounts>, ring_misses: Option<&MissCounts>) -> Self {
        let ratio = |class: MissClass| {
            LoopOverRing::of(share(loop_misses, class), share(ring_misses, class))
        };
        Self {
            all: ratio(MissCounts::misses),
            late_answer: ratio(late_answers),
            tick_late: ratio(|m| m.tick_late),
            host_stall: ratio(|m| m.host_stall),
        }
    }
}

/// p50, p99 and max of the loop and the ring, us.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PercentileRatios {
    pub p50: LoopOverRing,
    pub p99: LoopOverRing,
    pub max: LoopOverRing,
}

impl PercentileRatios {
    fn of(loop_p: Option<&Percentiles>, ring_p: Option<&Percentiles>) -> Self {
        let ratio =
            |pick: fn(&Percentiles) -> f64| LoopOverRing::of(loop_p.map(pick), ring_p.map(pick));
        Self {
            p50: ratio(|p| p.p50_us),
            p99: ratio(|p| p.p99_us),
            max: ratio(|p| p.max_us),
        }
    }
}

/// The loop against the ring at one rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RateComparison {
    /// Shares of judged cycles missed.
    pub misses: MissShares,
    /// The loop's end-to-end latency against the ring's round trip (both: up to the
    /// command's publication when it came after the next tick).
    pub latency_us: PercentileRatios,
    /// How late the plant's ticks woke against A's.
    pub tick_jitter_us: PercentileRatios,
}

impl RateComparison {
    fn of(ring: &RingNumbers, realtime: &LoopNumbers) -> Self {
        let periodic = ring.periodic.as_ref();
        Self {
            misses: MissShares::of(realtime.misses.as_ref(), periodic.map(|p| &p.misses)),
            latency_us: PercentileRatios::of(Some(&realtime.loop_latency_us), Some(&ring.rtt_us)),
            tick_jitter_us: PercentileRatios::of(
                realtime.tick_jitter_us.as_ref(),
                periodic.map(|p| &p.tick_jitter_us),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ratio_is_the_loops_number_over_the_rings_where_the_ring_has_one() {
        assert_eq!(
            LoopOverRing::of(Some(3.0), Some(2.0)).loop_over_ring,
            Some(1.5)
        );
        assert_eq!(LoopOverRing::of(Some(3.0), Some(0.0)).loop_over_ring, None);
        assert_eq!(LoopOverRing::of(None, Some(2.0)).loop_over_ring, None);
        let json = serde_json::to_value(LoopOverRing::of(Some(1.0), Some(4.0))).ok();
        assert_eq!(
            json,
            Some(serde_json::json!({"loop": 1.0, "ring": 4.0, "loop_over_ring": 0.25}))
        );
    }

    #[test]
    fn miss_shares_are_of_the_judged_cycles_by_class() {
        let loop_misses = MissCounts {
            cycles_checked: 1000,
            on_time: 980,
            stage_late: [2, 1, 0],
            host_stall: 4,
            tick_late: 10,
            lost: 3,
            ..MissCounts::default()
        };
        let ring_misses = MissCounts {
            cycles_checked: 500,
            on_time: 495,
            tick_late: 5,
            ..MissCounts::default()
        };
        let s = MissShares::of(Some(&loop_misses), Some(&ring_misses));
        assert_eq!(s.all.loop_value, Some(0.02));
        assert_eq!(s.all.ring, Some(0.01));
        assert_eq!(s.late_answer.loop_value, Some(0.006));
        assert_eq!(s.late_answer.loop_over_ring, None);
        assert_eq!(s.tick_late.loop_over_ring, Some(1.0));
        assert_eq!(s.host_stall.ring, Some(0.0));
        let none = MissShares::of(Some(&MissCounts::default()), None);
        assert_eq!((none.all.loop_value, none.all.ring), (None, None));
    }
}
