//! The bench's statistics: each round's lockstep-over-ring ratios, the median round,
//! and the distribution-free interval of the median that `--pool` applies to runs.

use serde::{Deserialize, Serialize};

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

/// A distribution-free confidence interval for the median of some values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MedianInterval {
    pub low: f64,
    pub high: f64,
    /// The chance that an interval so chosen holds the true median (at least the
    /// confidence asked; exact for continuous values).
    pub coverage: f64,
}

impl MedianInterval {
    /// "met" or "not met" when the whole interval is on one side of `goal`, else
    /// "undecided".
    pub fn verdict(&self, goal: f64) -> &'static str {
        if self.low >= goal {
            "met"
        } else if self.high < goal {
            "not met"
        } else {
            "undecided"
        }
    }
}

/// The interval from the k-th smallest to the k-th largest of `values`, k the largest
/// for which fewer than k of them fall below the true median with a chance of at most
/// `(1 - confidence) / 2` (a binomial with p = 1/2; no assumption about how the values
/// are distributed). `None` for too few values (under 6 for 95%), a NaN among them, or
/// a confidence outside (0, 1).
pub fn median_interval(values: &[f64], confidence: f64) -> Option<MedianInterval> {
    if !(confidence > 0.0 && confidence < 1.0) || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let n = values.len();
    let tail = (1.0 - confidence) / 2.0;
    // P(X <= j) for X ~ Binomial(n, 1/2), j = 0, 1, ...: the chance that at most j
    // values fall below the median. k - 1 is the largest j with P <= tail. The terms
    // in logarithms: 2^-n underflows beyond n = 1074.
    let mut ln_pmf = n as f64 * 0.5f64.ln();
    let mut cdf = 0.0;
    let mut k = 0;
    let mut outside = 0.0;
    for j in 0..n / 2 {
        cdf += ln_pmf.exp();
        if cdf > tail {
            break;
        }
        k = j + 1;
        outside = cdf;
        ln_pmf += ((n - j) as f64 / (j + 1) as f64).ln();
    }
    if k == 0 {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    Some(MedianInterval {
        low: sorted[k - 1],
        high: sorted[n - k],
        coverage: 1.0 - 2.0 * outside,
    })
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

    #[test]
    fn the_median_interval_is_the_binomial_order_statistics() {
        // 21 values: P(at most 5 of 21 below the median) = 27,896 / 2^21 = 0.0133, and
        // at most 6: 0.0392 > 0.025, so the 6th smallest to the 6th largest.
        let values: Vec<f64> = (1..=21).rev().map(f64::from).collect();
        let i = median_interval(&values, 0.95).expect("21 values");
        assert_eq!((i.low, i.high), (6.0, 16.0));
        assert!((i.coverage - (1.0 - 2.0 * 27_896.0 / 2_097_152.0)).abs() < 1e-12);
        // Six values: only the extremes, 1 - 2/64; five cannot give 95%.
        let six = median_interval(&[3.0, 1.0, 2.0, 6.0, 5.0, 4.0], 0.95).expect("6 values");
        assert_eq!(
            (six.low, six.high, six.coverage),
            (1.0, 6.0, 1.0 - 2.0 / 64.0)
        );
        assert_eq!(median_interval(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.95), None);
        assert_eq!(median_interval(&[], 0.95), None);
        let mut nan = values.clone();
        nan[3] = f64::NAN;
        assert_eq!(median_interval(&nan, 0.95), None);
        for confidence in [0.0, 1.0, f64::NAN] {
            assert_eq!(median_interval(&values, confidence), None, "{confidence}");
        }
        // Many values (where 2^-n underflows): 2,001 values 0..=2000 give the normal
        // approximation's 1000 -+ 1.96 sqrt(2001) / 2, about 956 to 1044.
        let many: Vec<f64> = (0..=2000).map(f64::from).collect();
        let wide = median_interval(&many, 0.95).expect("2,001 values");
        assert!((954.0..=958.0).contains(&wide.low), "{wide:?}");
        assert_eq!(wide.low + wide.high, 2000.0);
        // The verdict: only an interval wholly on one side decides.
        let at = |low, high| MedianInterval {
            low,
            high,
            coverage: 0.97,
        };
        assert_eq!(at(0.90, 0.95).verdict(0.9), "met");
        assert_eq!(at(0.85, 0.899).verdict(0.9), "not met");
        assert_eq!(at(0.885, 0.915).verdict(0.9), "undecided");
    }

    #[test]
    fn the_median_interval_holds_the_true_median_as_often_as_it_says() {
        use rand_core::{RngCore, SeedableRng};
        // Rounds from a skewed distribution whose median is known: exponential with
        // mean 1 has median ln 2.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut uniform = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let trials = 4000;
        let mut held = 0;
        let mut coverage = 0.0;
        for _ in 0..trials {
            let values: Vec<f64> = (0..21).map(|_| -(1.0 - uniform()).ln()).collect();
            let i = median_interval(&values, 0.95).expect("21 values");
            coverage = i.coverage;
            held += usize::from(i.low <= 2f64.ln() && 2f64.ln() <= i.high);
        }
        let seen = held as f64 / trials as f64;
        // 0.9734 stated; 4000 trials give a standard error of 0.0025.
        assert!(
            (seen - coverage).abs() < 0.01,
            "held {seen}, stated {coverage}"
        );
    }

    proptest::proptest! {
        #[test]
        fn the_median_interval_brackets_the_median_and_narrows_with_less_confidence(
            values in proptest::collection::vec(0.5f64..1.2, 6..100),
        ) {
            let wide = median_interval(&values, 0.95).expect("6 or more values");
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[(sorted.len() - 1) / 2];
            proptest::prop_assert!(wide.low <= median && median <= wide.high);
            proptest::prop_assert!(wide.coverage >= 0.95);
            if let Some(narrow) = median_interval(&values, 0.8) {
                proptest::prop_assert!(wide.low <= narrow.low && narrow.high <= wide.high);
                proptest::prop_assert!(narrow.coverage >= 0.8);
            }
        }
    }
}
