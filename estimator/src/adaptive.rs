//! An eps chosen online from the measurement noise (docs/stability.md, An eps that
//! adapts to the noise).
//!
//! The k-th estimate of the observer amplifies position noise like `1 / eps^(k-1)`, so
//! the right eps depends on a noise level that a real vehicle seldom states. The
//! adaptive eps measures the noise from the measurements themselves and applies the
//! eps rule ([`eps_rule`]) to what it measured, online.
//!
//! The noise is measured from the second difference of three successive measurements,
//! with the chain's own acceleration estimate taken out: with `r = h_k / h_{k-1}`,
//!
//! `d_k = (y_k - y_{k-1}) - r (y_{k-1} - y_{k-2}) - a_{k-1} h_k (h_k + h_{k-1}) / 2`
//!
//! has no smooth part up to the jerk term (`O(h^3)`), and its noise part has variance
//! `sigma^2 (1 + (1 + r)^2 + r^2)` for any intervals, jittered or stalled. Each sample
//! weighs the same in the mean, however long its interval: it carries one sample's
//! worth of noise, and a stall's long interval is no more evidence than a tick. It hardly
//! depends on eps (only through the acceleration estimate's error times `h^2`), so a slow
//! observer cannot inflate its own noise estimate, as the innovations would with the lag a
//! slow observer adds, and push eps larger still.
//!
//! eps is chosen for the noise the estimate cannot rule out: its value raised by three
//! of its own standard deviations, which are large over the first samples and about 4%
//! after a 0.25 s window at 1 kHz. So the observer leaves `eps_max` after a handful of
//! samples (a slow observer lags any model mismatch at the start) without risking a
//! small eps on a noisy vehicle.

use serde::{Deserialize, Serialize};

use quadloop_core::field::FieldErrors;

/// The eps that keeps the jerk estimate's noise near `jerk_noise_mps3` for position
/// noise of standard deviation `std_m`, never below `eps_min`: the k-th estimate's noise
/// is about `std_m / eps^(k-1)`, so for the jerk (k = 4) `eps = cbrt(std_m / target)`.
pub fn eps_rule(std_m: f64, jerk_noise_mps3: f64, eps_min: f64) -> f64 {
    (std_m / jerk_noise_mps3).cbrt().max(eps_min)
}

/// The `[observer.adaptive_eps]` section: eps chosen online from the measured noise,
/// between `observer.eps` (the fastest observer it may become) and `eps_max`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveEps {
    /// The largest eps, s: where the observer starts (the least noise amplification)
    /// until the noise has been measured over [`AdaptiveEps::WARM_UP_RESIDUALS`]
    /// samples.
    pub eps_max: f64,
    /// The noise estimate's time constant, s (at the nominal period: the mean weighs
    /// samples, not time).
    pub window_s: f64,
    /// The jerk-estimate noise the eps aims at, m/s^3.
    pub jerk_noise_target_mps3: f64,
}

impl AdaptiveEps {
    /// A change of eps smaller than this fraction is not made: the noise estimate moves a
    /// little with every sample, and each new eps costs a new gain.
    pub const HYSTERESIS: f64 = 0.05;

    /// Second differences measured before the first estimate is used (with the three
    /// standard deviations it is raised by, module docs). A longer wait costs tracking:
    /// at `eps_max` the observer lags any model mismatch.
    pub const WARM_UP_RESIDUALS: u64 = 4;

    /// The values measured best on the replayed noise-by-eps map (docs/stability.md).
    pub fn recommended() -> Self {
        Self {
            eps_max: 0.3,
            window_s: 0.25,
            jerk_noise_target_mps3: 0.08,
        }
    }

    /// Field checks, `eps_min` being `observer.eps`.
    pub fn validate_fields(&self, eps_min: f64, errors: &mut FieldErrors) {
        errors.positive("observer.adaptive_eps.window_s", self.window_s);
        errors.positive(
            "observer.adaptive_eps.jerk_noise_target_mps3",
            self.jerk_noise_target_mps3,
        );
        if !(self.eps_max.is_finite() && self.eps_max >= eps_min) {
            errors.push(quadloop_core::FieldError::new(
                "observer.adaptive_eps.eps_max",
                self.eps_max,
                format!("must be a finite number >= observer.eps ({eps_min}): the adaptive eps moves between the two"),
            ));
        }
    }

    /// The eps for measured noise `std_m`, within `[eps_min, eps_max]`.
    pub fn eps_for(&self, std_m: f64, eps_min: f64) -> f64 {
        eps_rule(std_m, self.jerk_noise_target_mps3, eps_min).min(self.eps_max)
    }
}

/// The position noise's standard deviation, measured online from the measurements'
/// second differences (module docs), per axis, as an exponentially weighted mean over
/// samples whose time constant is `window_s` at the nominal period.
#[derive(Debug, Clone)]
pub struct NoiseEstimate {
    /// Each new sample's weight in the mean.
    alpha: f64,
    /// The previous measurement.
    last: Option<[f64; 3]>,
    /// The one before it, and the interval between the two.
    before_last: Option<([f64; 3], f64)>,
    /// Weighted mean of the normalized squared residual, per axis, and the weights'
    /// sum (the mean is divided by it, so that the first samples are not biased to 0).
    mean_square: [f64; 3],
    weight: f64,
    /// The sum of the weights' squares: `weight^2 / weight_squares` is the number of
    /// samples the mean is worth.
    weight_squares: f64,
    /// Residuals taken.
    residuals: u64,
}

impl NoiseEstimate {
    /// The sum over lags of the squared correlation of successive second differences of
    /// white noise (`1 + 2 ((4/6)^2 + (1/6)^2)`): their squares are that much less
    /// independent, so the mean of `n` is worth `n / 1.94` independent ones.
    pub const SECOND_DIFFERENCE_CORRELATION: f64 = 1.0 + 2.0 * (16.0 + 1.0) / 36.0;

    /// By how many of its own standard deviations the estimate is raised for eps.
    pub const CONFIDENCE_SIGMAS: f64 = 3.0;

    /// A mean over `window_s`, for samples `period_s` apart.
    pub fn new(window_s: f64, period_s: f64) -> Self {
        Self {
            alpha: 1.0 - (-period_s / window_s).exp(),
            last: None,
            before_last: None,
            mean_square: [0.0; 3],
            weight: 0.0,
            weight_squares: 0.0,
            residuals: 0,
        }
    }

    /// Takes measurement `y`, `h` seconds after the previous one, with `acceleration`
    /// the chain's acceleration estimate at the previous one. The first measurement, or
    /// an interval that is not a positive number, only starts a new difference.
    pub fn add(&mut self, y: [f64; 3], h: f64, acceleration: [f64; 3]) {
        let usable = h.is_finite() && h > 0.0;
        if let (true, Some(y1), Some((y2, h1))) = (usable, self.last, self.before_last) {
            let r = h / h1;
            let noise_gain = 1.0 + (1.0 + r) * (1.0 + r) + r * r;
            let alpha = self.alpha;
            for axis in 0..3 {
                let d = (y[axis] - y1[axis])
                    - r * (y1[axis] - y2[axis])
                    - acceleration[axis] * h * (h + h1) / 2.0;
                let sample = d * d / noise_gain;
                self.mean_square[axis] += alpha * (sample - self.mean_square[axis]);
            }
            self.weight += alpha * (1.0 - self.weight);
            let keep = 1.0 - alpha;
            self.weight_squares = keep * keep * self.weight_squares + alpha * alpha;
            self.residuals += 1;
        }
        self.before_last = match (usable, self.last) {
            (true, Some(y1)) => Some((y1, h)),
            _ => None,
        };
        self.last = Some(y);
    }

    /// The noisiest axis's standard deviation, m (`None` before the first residual).
    pub fn std_m(&self) -> Option<f64> {
        (self.weight > 0.0).then(|| {
            let worst = self.mean_square.iter().copied().fold(0.0, f64::max);
            (worst / self.weight).sqrt()
        })
    }

    /// The estimate raised by [`Self::CONFIDENCE_SIGMAS`] of its own relative spread,
    /// `sqrt(2 C / n) / 2` for a mean of `n` squares correlated by `C`
    /// ([`Self::SECOND_DIFFERENCE_CORRELATION`]).
    pub fn upper_std_m(&self) -> Option<f64> {
        let samples = self.weight * self.weight / self.weight_squares;
        let spread = (2.0 * Self::SECOND_DIFFERENCE_CORRELATION / samples).sqrt() / 2.0;
        self.std_m()
            .map(|std_m| std_m * (1.0 + Self::CONFIDENCE_SIGMAS * spread))
    }

    /// Second differences taken so far.
    pub fn residuals(&self) -> u64 {
        self.residuals
    }
}

/// What the adaptive eps did over a run, for the reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveEpsTrace {
    /// The eps in use at the end, s.
    pub eps_final: f64,
    /// The smallest and largest eps used.
    pub eps_smallest: f64,
    pub eps_largest: f64,
    /// The measured noise at the end, m (`None`: too few measurements).
    pub noise_std_m: Option<f64>,
    /// How many times eps changed.
    pub changes: u64,
}

/// The adaptive eps of one observer: the noise estimate and the eps in use.
#[derive(Debug, Clone)]
pub struct EpsAdaptation {
    settings: AdaptiveEps,
    eps_min: f64,
    noise: NoiseEstimate,
    trace: AdaptiveEpsTrace,
}

impl EpsAdaptation {
    /// For an observer sampled every `period_s` (nominally).
    pub fn new(settings: AdaptiveEps, eps_min: f64, period_s: f64) -> Self {
        Self {
            settings,
            eps_min,
            noise: NoiseEstimate::new(settings.window_s, period_s),
            trace: AdaptiveEpsTrace {
                eps_final: settings.eps_max,
                eps_smallest: settings.eps_max,
                eps_largest: settings.eps_max,
                noise_std_m: None,
                changes: 0,
            },
        }
    }

    /// Takes measurement `y` (see [`NoiseEstimate::add`]) and returns the eps for the
    /// interval it ends: `eps_max` until [`AdaptiveEps::WARM_UP_RESIDUALS`] second
    /// differences have been measured, then the rule's eps for the noise the estimate
    /// cannot rule out ([`NoiseEstimate::upper_std_m`]) whenever it differs from the
    /// eps in use by more than [`AdaptiveEps::HYSTERESIS`].
    pub fn eps_after(&mut self, y: [f64; 3], h: f64, acceleration: [f64; 3]) -> f64 {
        self.noise.add(y, h, acceleration);
        self.trace.noise_std_m = self.noise.std_m();
        let warm = self.noise.residuals() >= AdaptiveEps::WARM_UP_RESIDUALS;
        if let (true, Some(std_m)) = (warm, self.noise.upper_std_m()) {
            let wanted = self.settings.eps_for(std_m, self.eps_min);
            let t = &mut self.trace;
            if (wanted / t.eps_final - 1.0).abs() > AdaptiveEps::HYSTERESIS {
                t.eps_final = wanted;
                t.eps_smallest = t.eps_smallest.min(wanted);
                t.eps_largest = t.eps_largest.max(wanted);
                t.changes += 1;
            }
        }
        self.trace.eps_final
    }

    pub fn trace(&self) -> AdaptiveEpsTrace {
        self.trace
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::PositionNoise;
    use proptest::prelude::*;

    /// A smooth path: a cubic per axis (the residual's model is exact to second order,
    /// so the cubic's jerk is what is left of the path).
    fn path(t: f64, c: [[f64; 4]; 3]) -> [f64; 3] {
        c.map(|k| k[0] + k[1] * t + k[2] * t * t + k[3] * t * t * t)
    }

    fn acceleration(t: f64, c: [[f64; 4]; 3]) -> [f64; 3] {
        c.map(|k| 2.0 * k[2] + 6.0 * k[3] * t)
    }

    /// Feeds `n` noisy measurements of the cubic at intervals `h(k)` to an estimate of
    /// time constant `window_s`; returns the estimate.
    fn measure(
        std_m: f64,
        seed: u64,
        c: [[f64; 4]; 3],
        (n, window_s): (usize, f64),
        h: impl Fn(usize) -> f64,
    ) -> NoiseEstimate {
        let mut noise = PositionNoise::new(std_m, seed);
        let mut estimate = NoiseEstimate::new(window_s, 1e-3);
        let (mut t, mut t_prev) = (0.0, 0.0);
        for k in 0..n {
            if k > 0 {
                t += h(k);
            }
            estimate.add(
                noise.corrupt(path(t, c)),
                t - t_prev,
                acceleration(t_prev, c),
            );
            t_prev = t;
        }
        estimate
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// Over random noise levels, paths and jittered intervals (with a stall and a
        /// burst of catch-up samples 1 us apart), the estimate is the true noise to
        /// within 12%. With a 1 s time constant at 1 kHz the estimate's own spread is
        /// about 2.2% (the squared second differences of white noise are correlated:
        /// their variance over ~2,000 effective samples is 2 x 1.94 / 2,000), so 12% is
        /// five of those: a failure is a bias, not bad luck.
        #[test]
        fn the_estimate_finds_the_noise_whatever_the_path_and_the_intervals(
            log_std in -5.0f64..-2.0,
            seed in 0u64..1000,
            c in prop::array::uniform3(prop::array::uniform4(-2.0f64..2.0)),
            jitter in 0.0f64..0.5,
        ) {
            let std_m = 10f64.powf(log_std);
            let h = |k: usize| match k % 500 {
                0 => 0.02,
                1..=19 => 1e-6,
                _ => 1e-3 * (1.0 + jitter * ((k as f64 * 0.7).sin())),
            };
            let e = measure(std_m, seed, c, (20_000, 1.0), h).std_m().expect("measured");
            prop_assert!((e / std_m - 1.0).abs() < 0.12, "{} against {}", e, std_m);
        }
    }

    #[test]
    fn a_noise_free_cubic_leaves_only_its_jerk_term_at_unequal_intervals() {
        let cubic = [
            [1.0, -2.0, 0.7, 1.0],
            [0.0, 0.3, -1.1, 1.0],
            [5.0, 0.0, 0.2, 1.0],
        ];
        let equal = measure(0.0, 1, cubic, (1000, 0.25), |_| 1e-3);
        assert!(equal.std_m().expect("measured") < 1e-12);
        // At intervals h after h1 the residual is j h (h^2 - h1^2) / 6 (j = 6): 6e-9 m
        // over a noise gain of 14 for (2 ms after 1 ms), -3e-9 m over 3.5 for (1 ms after
        // 2 ms): the same normalized square, 36e-18 / 14.
        let alternating = measure(0.0, 1, cubic, (1000, 0.25), |k| 1e-3 * (1 + k % 2) as f64);
        let expected = (36e-18f64 / 14.0).sqrt();
        let e = alternating.std_m().expect("measured");
        assert!((e / expected - 1.0).abs() < 1e-6, "{e} against {expected}");
    }

    #[test]
    fn the_noisiest_axis_decides() {
        let mut estimate = NoiseEstimate::new(1.0, 1e-3);
        let mut x = PositionNoise::new(1e-3, 3);
        let mut yz = PositionNoise::new(1e-5, 4);
        for _ in 0..20_000 {
            let [a, _, _] = x.corrupt([0.0; 3]);
            let [_, b, c] = yz.corrupt([0.0; 3]);
            estimate.add([a, b, c], 1e-3, [0.0; 3]);
        }
        let e = estimate.std_m().expect("measured");
        assert!((e / 1e-3 - 1.0).abs() < 0.12, "{e}");
    }

    #[test]
    fn eps_starts_at_its_largest_then_follows_the_rule_within_its_bounds() {
        let settings = AdaptiveEps::recommended();
        let eps_min = 0.005;
        for (std_m, expected) in [
            (
                1e-4,
                eps_rule(1e-4, settings.jerk_noise_target_mps3, eps_min),
            ),
            (1e-2, settings.eps_max),
            (0.0, eps_min),
        ] {
            let mut adaptation = EpsAdaptation::new(settings, eps_min, 1e-3);
            let mut noise = PositionNoise::new(std_m, 9);
            let mut eps = Vec::new();
            for k in 0..2000 {
                let h = if k == 0 { 0.0 } else { 1e-3 };
                eps.push(adaptation.eps_after(noise.corrupt([0.0; 3]), h, [0.0; 3]));
            }
            // The first measurement starts, the second gives the first difference.
            let warm_up = AdaptiveEps::WARM_UP_RESIDUALS as usize + 1;
            assert!(
                eps[..warm_up].iter().all(|&e| e == settings.eps_max),
                "{std_m}"
            );
            assert!(eps[warm_up] < settings.eps_max || std_m > 1e-3, "{std_m}");
            let last = *eps.last().expect("stepped");
            assert!(
                (last / expected - 1.0).abs() < 0.1,
                "{std_m}: {last} against {expected}"
            );
            assert!(eps
                .iter()
                .all(|&e| (eps_min..=settings.eps_max).contains(&e)));
            let trace = adaptation.trace();
            assert_eq!(trace.eps_final, last);
            let changes = |e: &[f64]| e.windows(2).filter(|w| w[0] != w[1]).count() as u64;
            assert_eq!(trace.changes, changes(&eps));
            // The hysteresis holds eps once the estimate has settled: over the last
            // 1.5 s (six windows) the eps it wants moves by about 1.5% (a third of the
            // estimate's 4%), well inside the 5%.
            assert!(changes(&eps[500..]) <= 2, "{std_m}: {:?}", &eps[500..]);
        }
    }

    #[test]
    fn bad_settings_are_refused_naming_the_field() {
        let mut errors = FieldErrors::default();
        let bad = AdaptiveEps {
            eps_max: 0.001,
            window_s: 0.0,
            jerk_noise_target_mps3: f64::NAN,
        };
        bad.validate_fields(0.005, &mut errors);
        let text = errors.to_string();
        for field in ["eps_max", "window_s", "jerk_noise_target_mps3"] {
            assert!(
                text.contains(&format!("observer.adaptive_eps.{field}")),
                "{text}"
            );
        }
        assert!(text.contains(">= observer.eps (0.005)"), "{text}");
        let mut ok = FieldErrors::default();
        AdaptiveEps::recommended().validate_fields(0.005, &mut ok);
        assert!(ok.is_empty());
    }
}
