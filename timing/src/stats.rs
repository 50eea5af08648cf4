//! The statistics the benches' comparisons rest on: a distribution-free interval for
//! the median of per-round ratios (`supervisor bench` and its `--pool`, and the peer
//! runtimes' bench in `peers/`).

use serde::{Deserialize, Serialize};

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

#[cfg(test)]
mod tests {
    use super::*;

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
