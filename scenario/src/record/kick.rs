//! The observer's convergence measured on a run: after a kick (`kick:estimator:t=..:m=..`,
//! a known error added to the estimate at one cycle), how fast the estimation error
//! dies out, fitted over the cycles until it reaches the noise floor, next to what the
//! observer's error maps predict (docs/stability.md, The observer's convergence on the
//! real loop).
//!
//! The error is taken in the observer's own scales, the k-th component times
//! `eps^(k-1)`, over every axis: there each component's noise is of the order of the
//! position noise, and a kick on the slowest mode has every component decaying at the
//! one rate.

use serde::Serialize;

use estimator::{HighGainObserver, IntervalPolicy};
use nalgebra::Vector4;
use quadloop_core::FlatState;

use super::CycleRecord;

/// The error's noise floor is its largest value over this long before the kick, s.
pub const FLOOR_WINDOW_S: f64 = 0.05;

/// The error is followed for at most this long after the kick, s.
pub const FOLLOWED_S: f64 = 1.0;

/// The fit ends at the first cycle whose error is below this many times the floor:
/// near its floor the error is the decay's plus the floor's, whose log bends away from
/// the decay's line well before the floor itself (two decades above it, the floor's
/// share is a percent).
pub const FLOOR_MARGIN: f64 = 100.0;

/// Cycles a fit needs at least.
pub const MIN_FIT_CYCLES: usize = 3;

/// The estimation error around a kick, as the run records it.
#[derive(Debug, Clone)]
pub struct KickWatch {
    /// The cycle the kick is planned for (the estimator applies it there, or at the
    /// first measurement after it that it sees).
    planned_cycle: u64,
    /// The kick's position error, m.
    metres: f64,
    floor_cycles: u64,
    /// The observer's scales of the chain's components.
    scale: [f64; 4],
    /// The largest error over the floor window.
    floor: f64,
    /// From the planned cycle on: cycle, sample time s, error.
    after: Vec<(u64, f64, f64)>,
}

impl KickWatch {
    /// For a kick at `planned_cycle` of a run of period `period_s` whose observer has
    /// `eps`; allocates what it follows here, before the run.
    pub fn new(planned_cycle: u64, metres: f64, period_s: f64, eps: f64) -> Self {
        let cycles_in = |s: f64| (s / period_s).ceil().max(10.0) as u64;
        Self {
            planned_cycle,
            metres,
            floor_cycles: cycles_in(FLOOR_WINDOW_S),
            scale: estimator::analysis::observer_scales(eps),
            floor: 0.0,
            after: Vec::with_capacity(cycles_in(FOLLOWED_S) as usize),
        }
    }

    /// The kick's planned position error, m.
    pub fn metres(&self) -> f64 {
        self.metres
    }

    /// The error of an estimate against the truth, in the observer's scales.
    fn error(&self, estimate: &FlatState, truth: &FlatState) -> f64 {
        let mut sum = 0.0;
        for (e, t) in estimate.axes.iter().zip(&truth.axes) {
            for i in 0..4 {
                let d = (e[i] - t[i]) * self.scale[i];
                sum += d * d;
            }
        }
        sum.sqrt()
    }

    /// Takes cycle `k`'s record.
    pub fn add(&mut self, k: u64, record: &CycleRecord) {
        let error = self.error(&record.estimate, &record.truth_chain);
        if k < self.planned_cycle {
            if k + self.floor_cycles >= self.planned_cycle {
                self.floor = self.floor.max(error);
            }
        } else if self.after.len() < self.after.capacity() {
            self.after.push((k, record.row.t, error));
        }
    }

    /// The response to the kick the estimator applied at `applied_cycle`, adding
    /// `error` to each axis; `observer` (the run's, at its nominal period `period_s`)
    /// predicts it over the same intervals, and `run_rate_per_s` is the observer's own
    /// growth rate over the whole run's intervals, when known.
    pub fn response(
        &self,
        applied: &AppliedKickAt,
        observer: &HighGainObserver,
        policy: IntervalPolicy,
        run_rate_per_s: Option<f64>,
    ) -> KickResponse {
        let period_s = applied.period_s;
        let samples: Vec<(f64, f64)> = self
            .after
            .iter()
            .filter(|(k, _, _)| *k >= applied.cycle)
            .map(|&(_, t, e)| (t, e))
            .collect();
        let predicted = predicted_errors(&samples, applied.error, observer, policy, period_s);
        let constant_period_per_s =
            estimator::analysis::slowest_error_mode(observer, period_s).map(|(_, rate)| rate);
        let fit = fit_decay(&samples, self.floor);
        let (measured, not_fitted) = match fit {
            Ok(f) => (Some(f), None),
            Err(reason) => (None, Some(reason.to_string())),
        };
        let predicted_same = measured.as_ref().and_then(|f| {
            let window: Vec<(f64, f64)> = predicted.iter().take(f.cycles).copied().collect();
            least_squares_slope(&window)
        });
        KickResponse {
            cycle: applied.cycle,
            t_s: samples.first().map(|s| s.0),
            metres: applied.error[0],
            error_at_kick: samples.first().map(|s| s.1),
            noise_floor: self.floor,
            measured_per_s: measured.as_ref().map(|f| f.rate_per_s),
            measured_over_predicted: measured
                .as_ref()
                .zip(predicted_same)
                .map(|(f, p)| f.rate_per_s / p),
            fit: measured,
            not_fitted,
            predicted_same_intervals_per_s: predicted_same,
            predicted_run_per_s: run_rate_per_s,
            predicted_constant_period_per_s: constant_period_per_s,
            series: samples
                .iter()
                .zip(&predicted)
                .map(|(&(t, e), &(_, p))| (t, e, p))
                .collect(),
        }
    }
}

/// A kick as the estimator reported it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppliedKickAt {
    pub cycle: u64,
    /// Added to each axis's `[position, velocity, acceleration, jerk]`.
    pub error: [f64; 4],
    /// The run's nominal period, s.
    pub period_s: f64,
}

/// The error the observer's maps predict at each of `samples`' times for a kick of
/// `error` on every axis at the first: the plant taken to be its model, the intervals
/// the recorded ones (with the interval policy in force).
fn predicted_errors(
    samples: &[(f64, f64)],
    error: [f64; 4],
    observer: &HighGainObserver,
    policy: IntervalPolicy,
    period_s: f64,
) -> Vec<(f64, f64)> {
    let scale = Vector4::from(estimator::analysis::observer_scales(observer.config().eps));
    let mut e = Vector4::from(error);
    let size = |e: &Vector4<f64>| e.component_mul(&scale).norm() * 3f64.sqrt();
    let mut out = Vec::with_capacity(samples.len());
    let mut previous_t = None;
    for &(t, _) in samples {
        if let Some(t0) = previous_t {
            let h: f64 = t - t0;
            if h > 0.0 {
                let observed = match policy {
                    IntervalPolicy::Measured => h,
                    IntervalPolicy::Nominal => period_s,
                };
                e = observer.update_for(observed).f * e;
            }
        }
        previous_t = Some(t);
        out.push((t, size(&e)));
    }
    out
}

/// A decay rate fitted to an error's samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DecayFit {
    /// The least-squares slope of `ln(error)` against time, per second.
    pub rate_per_s: f64,
    /// Cycles fitted, from the kick's on.
    pub cycles: usize,
    /// Their time span, s.
    pub span_s: f64,
    /// The error at the first and the last cycle fitted.
    pub from: f64,
    pub to: f64,
    /// Whether the error reached the floor (false: the samples ended first).
    pub reached_floor: bool,
    /// The floor (its level before the kick, or the one it levelled off at).
    pub floor: f64,
}

/// Why no rate was fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecayUnfitted {
    #[error("no cycle recorded from the kick on")]
    NoSamples,
    #[error(
        "the kick's error ({at_kick:.3e}) is within {FLOOR_MARGIN} times the noise floor \
         ({floor:.3e}): kick harder"
    )]
    AtTheFloor { at_kick: f64, floor: f64 },
    #[error(
        "only {cycles} cycles above {FLOOR_MARGIN} times the noise floor ({floor:.3e}); a \
         fit needs {MIN_FIT_CYCLES}: kick harder, or the error dies out within fewer \
         cycles than that"
    )]
    TooFewCycles { cycles: usize, floor: f64 },
}

/// The decay rate of `samples` (time s, error) from the first on, fitted over the
/// cycles before the first that is below [`FLOOR_MARGIN`] times the floor: the larger
/// of `floor_before` (the error's level before the kick) and the level the error
/// stops falling at (its first sample not below the one before), which a kick leaves
/// where it moves the vehicle: the controller acts on the kicked estimate, and the
/// vehicle's excursion, through any mismatch between it and the observer's model,
/// feeds the estimate an error of its own, some decades below the kick's.
pub fn fit_decay(samples: &[(f64, f64)], floor_before: f64) -> Result<DecayFit, DecayUnfitted> {
    let levelled = samples
        .windows(2)
        .find(|w| !(w[1].1 < w[0].1))
        .map_or(0.0, |w| w[0].1);
    let floor = floor_before.max(levelled);
    let threshold = FLOOR_MARGIN * floor;
    let &(_, at_kick) = samples.first().ok_or(DecayUnfitted::NoSamples)?;
    if !(at_kick > threshold) {
        return Err(DecayUnfitted::AtTheFloor { at_kick, floor });
    }
    let above = samples
        .iter()
        .position(|&(_, e)| !(e > threshold))
        .unwrap_or(samples.len());
    let window = &samples[..above];
    if window.len() < MIN_FIT_CYCLES {
        return Err(DecayUnfitted::TooFewCycles {
            cycles: window.len(),
            floor,
        });
    }
    let rate_per_s = least_squares_slope(window).ok_or(DecayUnfitted::TooFewCycles {
        cycles: window.len(),
        floor,
    })?;
    let (first, last) = (window[0], window[window.len() - 1]);
    Ok(DecayFit {
        rate_per_s,
        cycles: window.len(),
        span_s: last.0 - first.0,
        from: first.1,
        to: last.1,
        reached_floor: above < samples.len(),
        floor,
    })
}

/// The least-squares slope of `ln(error)` against time (`None`: fewer than two distinct
/// times, or a non-positive error).
fn least_squares_slope(samples: &[(f64, f64)]) -> Option<f64> {
    if samples.iter().any(|&(_, e)| !(e > 0.0 && e.is_finite())) {
        return None;
    }
    let n = samples.len() as f64;
    let t0 = samples.first()?.0;
    let mean_t = samples.iter().map(|s| s.0 - t0).sum::<f64>() / n;
    let mean_l = samples.iter().map(|s| s.1.ln()).sum::<f64>() / n;
    let (mut stt, mut stl) = (0.0, 0.0);
    for &(t, e) in samples {
        let dt = t - t0 - mean_t;
        stt += dt * dt;
        stl += dt * (e.ln() - mean_l);
    }
    (stt > 0.0).then(|| stl / stt)
}

/// A kick's response, for summary.json and the console.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KickResponse {
    /// The cycle the estimator kicked, and its sample time, s.
    pub cycle: u64,
    pub t_s: Option<f64>,
    /// The kick's position error on every axis, m.
    pub metres: f64,
    /// The error at the kicked cycle and the noise floor before it, in the observer's
    /// scales (m).
    pub error_at_kick: Option<f64>,
    pub noise_floor: f64,
    /// The decay rate measured, per second.
    pub measured_per_s: Option<f64>,
    pub fit: Option<DecayFit>,
    /// Why no rate was measured.
    pub not_fitted: Option<String>,
    /// The rate the observer's error maps give over the same cycles' intervals, fitted
    /// the same way, per second: the theory of this very window.
    pub predicted_same_intervals_per_s: Option<f64>,
    /// The observer's own growth rate over the run's intervals repeated
    /// (`loop.growth_rate.observer_per_s`), per second.
    pub predicted_run_per_s: Option<f64>,
    /// The slowest mode's rate at the nominal period, per second.
    pub predicted_constant_period_per_s: Option<f64>,
    /// `measured_per_s / predicted_same_intervals_per_s`.
    pub measured_over_predicted: Option<f64>,
    /// Per cycle from the kick on: sample time s, measured error, predicted error (for
    /// `kick_response.csv` and its figure).
    #[serde(skip)]
    pub series: Vec<(f64, f64, f64)>,
}

impl KickResponse {
    /// The response of a kick that was not applied, saying why.
    pub fn not_applied(metres: f64, reason: &str) -> Self {
        Self {
            cycle: 0,
            t_s: None,
            metres,
            error_at_kick: None,
            noise_floor: 0.0,
            measured_per_s: None,
            fit: None,
            not_fitted: Some(reason.to_owned()),
            predicted_same_intervals_per_s: None,
            predicted_run_per_s: None,
            predicted_constant_period_per_s: None,
            measured_over_predicted: None,
            series: Vec::new(),
        }
    }

    /// `kick_response.csv`: the error after the kick, measured and predicted.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("t_since_kick_s,error_measured,error_predicted\n");
        let t0 = self.series.first().map_or(0.0, |s| s.0);
        for (t, e, p) in &self.series {
            out.push_str(&format!("{:e},{e:e},{p:e}\n", t - t0));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `error = a exp(rate t)` above a floor of noise, at `n` samples of `h`.
    fn decaying(a: f64, rate: f64, floor: f64, h: f64, n: usize) -> Vec<(f64, f64)> {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        (0..n)
            .map(|k| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let noise = floor * ((x >> 11) as f64 / (1u64 << 53) as f64);
                let t = 2.0 + k as f64 * h;
                (t, a * (rate * (t - 2.0)).exp() + noise)
            })
            .collect()
    }

    #[test]
    fn a_pure_exponential_above_its_floor_is_fitted_to_its_rate() {
        for (rate, h) in [
            (-600.0, 1e-3),
            (-600.0, 1e-4),
            (-150.0, 5e-4),
            (-916.0, 1e-3),
        ] {
            let samples = decaying(1e-3, rate, 1e-12, h, 2_000);
            let fit = fit_decay(&samples, 1e-12).expect("fitted");
            assert!(
                (fit.rate_per_s - rate).abs() <= 1e-3 * rate.abs(),
                "{rate} at {h}: {fit:?}"
            );
            assert!(fit.reached_floor);
            // The level where a sample's fall drowns in the noise.
            assert!(fit.floor >= 1e-12 && fit.floor < 3e-11, "{fit:?}");
            assert!(fit.to >= FLOOR_MARGIN * fit.floor && fit.from > 1e-4);
            // It stops two decades above the floor.
            let expected_cycles =
                ((1e-3 / (FLOOR_MARGIN * fit.floor)).ln() / rate.abs() / h).ceil() as usize;
            assert!(fit.cycles.abs_diff(expected_cycles) <= 2, "{fit:?}");
        }
    }

    #[test]
    fn an_error_that_does_not_rise_above_the_floor_or_dies_too_fast_is_not_fitted() {
        let samples = decaying(1e-3, -600.0, 1e-12, 1e-3, 100);
        assert!(matches!(
            fit_decay(&samples, 1e-3),
            Err(DecayUnfitted::AtTheFloor { .. })
        ));
        // 1e-3 to 3e-12 at -600 /s with 20 ms samples: the second is below already.
        let sparse = decaying(1e-3, -600.0, 1e-12, 2e-2, 10);
        let e = fit_decay(&sparse, 1e-12).expect_err("too fast");
        assert!(e.to_string().contains("only 2 cycles"), "{e}");
        assert_eq!(fit_decay(&[], 1.0), Err(DecayUnfitted::NoSamples));
        // A NaN error is not above the floor.
        assert!(fit_decay(&[(0.0, f64::NAN), (1.0, 1.0)], 0.0).is_err());
    }

    /// A kick that moves the vehicle leaves an error of its own, rising from nothing
    /// and levelling off some decades down (the paper scenario's model mismatch): the
    /// fit stops two decades above that level, and measures the decay, not the bend.
    #[test]
    fn an_error_that_levels_off_above_the_floor_is_fitted_above_that_level() {
        let samples: Vec<(f64, f64)> = (0..200)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let disturbance = 5e-8 * (1.0 - (-30.0 * t).exp()) * (-3.0 * t).exp();
                (t, 1.6e-2 * (-600.0 * t).exp() + disturbance)
            })
            .collect();
        let fit = fit_decay(&samples, 1e-12).expect("fitted");
        assert!(fit.floor > 1e-8 && fit.floor < 5e-8, "{fit:?}");
        assert!(fit.reached_floor);
        assert!((fit.rate_per_s + 600.0).abs() <= 0.01 * 600.0, "{fit:?}");
        // Down to the level itself, the bend takes more off.
        let bent = least_squares_slope(
            &samples
                .iter()
                .copied()
                .take_while(|s| s.1 > 3.0 * fit.floor)
                .collect::<Vec<_>>(),
        )
        .expect("slope");
        assert!(
            (bent + 600.0).abs() > 2.0 * (fit.rate_per_s + 600.0).abs(),
            "{bent} against {fit:?}"
        );
    }

    #[test]
    fn an_error_that_never_reaches_the_floor_is_fitted_over_what_there_is() {
        let samples = decaying(1.0, -5.0, 1e-12, 1e-3, 500);
        let fit = fit_decay(&samples, 1e-12).expect("fitted");
        assert!(!fit.reached_floor && fit.cycles == 500);
        assert!((fit.rate_per_s + 5.0).abs() < 1e-6, "{fit:?}");
    }
}
