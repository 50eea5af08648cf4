//! Sample times. Every process and the in-process simulation count time in whole
//! nanoseconds and convert with the same correctly rounded division, so the same
//! nanoseconds give the same seconds, to the bit, everywhere.

/// The control period for `rate_hz`, rounded to whole nanoseconds.
pub fn period_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round() as u64
}

/// Nanoseconds to seconds.
pub fn ns_to_s(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// Cycles in a run of `duration_s` at `rate_hz`.
pub fn cycles(duration_s: f64, rate_hz: f64) -> f64 {
    (duration_s * rate_hz).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn common_rates_have_exact_periods() {
        assert_eq!(period_ns(1000.0), 1_000_000);
        assert_eq!(ns_to_s(period_ns(1000.0)), 1e-3);
        assert_eq!(ns_to_s(period_ns(250.0)), 4e-3);
        assert_eq!(period_ns(3000.0), 333_333);
        // k periods: interval from integer differences is the period exactly.
        let p = period_ns(1000.0);
        assert_eq!(ns_to_s(7 * p - 6 * p), ns_to_s(p));
    }
}
