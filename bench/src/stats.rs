//! The bench's statistics: each round's lockstep-over-ring ratios, the median round,
//! and the distribution-free interval of the median that `--pool` applies to runs.

pub use timing::stats::{median_interval, MedianInterval};

use super::loop_run::LoopNumbers;
use super::phase::Phase;
use super::ring::RingNumbers;
use super::rounds::Round;
use super::MEDIAN_CONFIDENCE;

/// The index of the median of `values` (the lower one of an even count).
pub(super) fn median_index(values: &[(usize, f64)]) -> Option<usize> {
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| a.1.total_cmp(&b.1));
    sorted.get(sorted.len().saturating_sub(1) / 2).map(|v| v.0)
}

/// A rate counted per second the core really had: `rate / (1 - stolen share)`.
fn unstolen(rate: f64, steal_fraction: Option<f64>) -> Option<f64> {
    steal_fraction
        .filter(|f| *f < 1.0)
        .map(|f| rate / (1.0 - f))
}

/// One round's lockstep-over-ring ratios.
#[derive(Default)]
pub(super) struct RoundRatios {
    /// Cycles per second of wall time over round trips per second.
    pub(super) raw: Option<f64>,
    /// Each rate per second the loop's core really had.
    pub(super) unstolen: Option<f64>,
    /// Each phase's unstalled rate ([`timing::histogram::StallReport::unstalled_per_s`]):
    /// the goal's.
    pub(super) unstalled: Option<f64>,
}

impl RoundRatios {
    fn of(ring: &Phase<RingNumbers>, lockstep: &Phase<LoopNumbers>) -> Self {
        let (Some(r), Some(l)) = (ring.numbers(), lockstep.numbers()) else {
            return Self::default();
        };
        let over = |l: f64, r: f64| (r > 0.0).then(|| l / r);
        Self {
            raw: over(l.cycles_per_s, r.round_trips_per_s),
            unstolen: unstolen(l.cycles_per_s, lockstep.steal_fraction)
                .zip(unstolen(r.round_trips_per_s, ring.steal_fraction))
                .and_then(|(l, r)| over(l, r)),
            unstalled: l
                .cycle_stalls
                .and_then(|s| s.unstalled_per_s)
                .zip(r.cycle_stalls.and_then(|s| s.unstalled_per_s))
                .and_then(|(l, r)| over(l, r)),
        }
    }
}

/// Each round's ratios and what they say together.
pub(super) struct Ratios {
    /// By round, in order.
    pub(super) rounds: Vec<RoundRatios>,
    /// The round (0-based) whose unstalled ratio is the median one.
    pub(super) median_round: Option<usize>,
    /// Rounds with an unstalled ratio: the values the goal is judged on.
    pub(super) judged: usize,
    /// The median round's unstalled ratio: the goal's.
    pub(super) unstalled: Option<f64>,
    /// Where the true median of the unstalled ratio lies.
    pub(super) interval: Option<MedianInterval>,
    /// The median over the rounds of the raw ratio.
    pub(super) raw: Option<f64>,
    /// The median over the rounds of the ratio per unstolen second.
    pub(super) unstolen: Option<f64>,
}

impl Ratios {
    pub(super) fn of(rounds: &[Round]) -> Self {
        let ratios: Vec<RoundRatios> = rounds
            .iter()
            .map(|r| RoundRatios::of(&r.ring, &r.lockstep))
            .collect();
        let column = |pick: fn(&RoundRatios) -> Option<f64>| -> Vec<(usize, f64)> {
            ratios
                .iter()
                .enumerate()
                .filter_map(|(i, r)| pick(r).map(|v| (i, v)))
                .collect()
        };
        let median_of = |pick: fn(&RoundRatios) -> Option<f64>| {
            median_index(&column(pick)).and_then(|i| pick(&ratios[i]))
        };
        // The goal's ratio is the unstalled one: the kernel throttles a core kept busy
        // by SCHED_FIFO for 50 ms once 950 ms of a 1 s period are used, which a 2 s ring
        // phase always pays and a ~1.2 s lockstep phase, starting into a fresh budget,
        // mostly does not; the raw ratio then favours the loop by about 3%.
        let valid = column(|r| r.unstalled);
        let median_round = median_index(&valid);
        let interval = median_interval(
            &valid.iter().map(|v| v.1).collect::<Vec<_>>(),
            MEDIAN_CONFIDENCE,
        );
        let raw = median_of(|r| r.raw);
        let unstolen = median_of(|r| r.unstolen);
        Self {
            median_round,
            judged: valid.len(),
            unstalled: median_round.and_then(|i| ratios[i].unstalled),
            interval,
            raw,
            unstolen,
            rounds: ratios,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_round_is_the_middle_ratio() {
        assert_eq!(median_index(&[(0, 0.9), (1, 0.7), (2, 0.8)]), Some(2));
        assert_eq!(median_index(&[(0, 0.9), (3, 0.7)]), Some(3));
        assert_eq!(median_index(&[]), None);
        // A phase that lost a fifth of its time to the hypervisor ran at 5/4 the rate
        // per second it really had.
        assert_eq!(unstolen(80.0, Some(0.2)), Some(100.0));
        assert_eq!(unstolen(80.0, None), None);
        assert_eq!(unstolen(80.0, Some(1.0)), None);
    }
}
