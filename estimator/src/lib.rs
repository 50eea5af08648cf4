//! The high-gain observer (HGO) of the paper's section IV, made to survive sampling.
//!
//! Per axis the observer estimates the chain `[position, velocity, acceleration, jerk]`
//! from position alone, with gains `L = [G1/eps, G2/eps^2, G3/eps^3, G4/eps^4]`. How it is
//! discretized decides whether it survives the sampled loop (docs/paper.md, Sampling the
//! observer):
//!
//! - [`Discretization::Discrete`] (default): the discrete-time HGO designed for the
//!   sampled chain, its poles at `exp(h r_i / eps)`, in filtered (current-estimator) form
//!   so that the estimate answering measurement k already uses measurement k;
//! - [`Discretization::Euler`]: forward Euler of the continuous observer, stable only
//!   for `h < ~2 eps / 3` with the default gains;
//! - [`Discretization::HeldExp`]: the continuous observer's exact matrix exponential with
//!   the measurement held over the sample, kept only to show that it fails.
//!
//! Every variant recomputes its matrices for the real interval of each sample;
//! [`IntervalPolicy::Nominal`] assumes the nominal period instead, only to show why that
//! fails under jitter.
//!
//! With `[observer.adaptive_eps]`, eps is chosen online from the measured noise
//! ([`adaptive`]), between `eps` and the section's `eps_max`.
//!
//! All three reduce to one affine update, [`ObserverUpdate`]:
//! `s+ = F s + g_v v + g_new y_new + g_prev y_prev`, which is also what the sampled
//! closed-loop analysis ([`analysis`]) is built from.

pub mod adaptive;
pub mod analysis;
pub mod discrete;
pub mod process;

// Defined in core so that the figures can name a sweep's cells without this crate;
// re-exported so that the observer's users keep naming them from here.
pub use quadloop_core::observer_sampling::{Discretization, IntervalPolicy};

use nalgebra::{Matrix4, SMatrix, Vector4};
use quadloop_core::field::FieldErrors;
use quadloop_core::{FieldError, FlatState, GainPolynomial};
use serde::{Deserialize, Serialize};

use adaptive::{AdaptiveEps, AdaptiveEpsTrace, EpsAdaptation};
use discrete::{chain_input, PoleSet, Toeplitz4};

/// Where the estimate starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialEstimate {
    /// Position from the first measurement, derivatives zero (a vehicle at rest).
    FirstMeasurement,
    /// Everything zero: shows the observer's peaking.
    Zero,
}

/// The `[observer]` section of the configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverConfig {
    /// `G1..G4`: the observer's error polynomial is `s^4 + G1 s^3 + G2 s^2 + G3 s + G4`
    /// scaled by `1 / eps`.
    pub gains_g: GainPolynomial,
    /// The high-gain parameter, s; with `adaptive_eps`, the smallest eps it may choose.
    pub eps: f64,
    pub discretization: Discretization,
    pub interval: IntervalPolicy,
    pub initial: InitialEstimate,
    /// eps chosen online from the measured noise (absent: eps is fixed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_eps: Option<AdaptiveEps>,
}

impl ObserverConfig {
    /// The corrected paper observer: `G = (s + 3)^4 = (12, 54, 108, 81)`, `eps = 0.005`.
    pub fn paper_corrected() -> Self {
        Self {
            gains_g: GainPolynomial::repeated_pole(3.0),
            eps: 0.005,
            discretization: Discretization::Discrete,
            interval: IntervalPolicy::Measured,
            initial: InitialEstimate::FirstMeasurement,
            adaptive_eps: None,
        }
    }

    /// The jerk-estimate noise level the `eps` rule aims at, m/s^3: about three times the
    /// paper trajectory's largest jerk (0.31 m/s^3).
    pub const JERK_NOISE_TARGET_MPS3: f64 = 1.0;

    /// The smallest `eps` ever chosen: the paper's value, which only noise-free
    /// measurements tolerate.
    pub const EPS_NOISE_FREE: f64 = 0.005;

    /// `eps` for position noise of standard deviation `std_m`.
    ///
    /// The k-th estimate amplifies measurement noise like `1 / eps^(k-1)`; the jerk
    /// estimate (k = 4) is the first to ruin the loop. The rule keeps its noise near
    /// [`Self::JERK_NOISE_TARGET_MPS3`]: `eps = cbrt(std_m / target)`, never below
    /// [`Self::EPS_NOISE_FREE`]. It gives 0.1 for 1 mm and 0.046 for 0.1 mm, the values
    /// found necessary in simulation (docs/paper.md, Measurement noise and eps).
    pub fn eps_for_noise(std_m: f64) -> f64 {
        adaptive::eps_rule(std_m, Self::JERK_NOISE_TARGET_MPS3, Self::EPS_NOISE_FREE)
    }

    /// Field checks that no flag can override (the Hurwitz check is separate).
    pub fn validate_fields(&self, errors: &mut FieldErrors) {
        errors.positive("observer.eps", self.eps);
        for (i, g) in self.gains_g.0.iter().enumerate() {
            errors.finite(&format!("observer.gains_g[{i}]"), *g);
        }
        if let Some(adaptive) = &self.adaptive_eps {
            adaptive.validate_fields(self.eps, errors);
        }
    }

    /// Continuous gains `L = [G1/eps, G2/eps^2, G3/eps^3, G4/eps^4]` at `eps`.
    pub fn continuous_gain(&self, eps: f64) -> [f64; 4] {
        let g = self.gains_g.0;
        let e = eps;
        [
            g[0] / e,
            g[1] / (e * e),
            g[2] / (e * e * e),
            g[3] / (e * e * e * e),
        ]
    }
}

/// The sampled observer over one interval, as an affine map:
/// `s+ = f s + g_v v + g_new y_new + g_prev y_prev` per axis, `y_prev` the measurement at
/// the start of the interval, `y_new` the one at its end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverUpdate {
    pub f: Matrix4<f64>,
    pub g_v: Vector4<f64>,
    pub g_new: Vector4<f64>,
    pub g_prev: Vector4<f64>,
}

/// Errors of one observer step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObserverError {
    #[error("sample interval {interval_s} s is not a finite positive number (sample times must increase)")]
    BadInterval { interval_s: f64 },
    #[error("measurement {measurement:?} is not finite")]
    BadMeasurement { measurement: [f64; 3] },
}

/// The high-gain observer of all three chains.
#[derive(Debug, Clone)]
pub struct HighGainObserver {
    config: ObserverConfig,
    poles: PoleSet,
    nominal_period_s: f64,
    estimate: FlatState,
    last_measurement: [f64; 3],
    started: bool,
    /// The adaptive eps, when configured.
    adaptation: Option<EpsAdaptation>,
    /// The update of the last interval, by the bits of the interval and the eps: at a
    /// steady rate (every lockstep cycle, the in-process simulation) the same interval
    /// comes again and its matrix exponentials and gain need not be recomputed. It is a
    /// pure function of the two, so reuse changes no bit of the estimate.
    last_update: Option<((u64, u64), ObserverUpdate)>,
}

impl HighGainObserver {
    pub fn new(config: &ObserverConfig, nominal_period_s: f64) -> Result<Self, FieldErrors> {
        let mut errors = FieldErrors::default();
        config.validate_fields(&mut errors);
        errors.positive("loop.rate_hz (as period)", nominal_period_s);
        errors.into_result()?;
        Ok(Self {
            config: config.clone(),
            poles: PoleSet::from_roots(&config.gains_g.roots()),
            nominal_period_s,
            estimate: FlatState::default(),
            last_measurement: [0.0; 3],
            started: false,
            adaptation: config
                .adaptive_eps
                .map(|a| EpsAdaptation::new(a, config.eps, nominal_period_s)),
            last_update: None,
        })
    }

    /// The observer's update over an interval of `h` seconds at the configured eps
    /// (with an adaptive eps, the smallest it may choose: the fastest observer, which
    /// the stability analysis is made for).
    pub fn update_for(&self, h: f64) -> ObserverUpdate {
        update_for(&self.config, &self.poles, h, self.config.eps)
    }

    /// Takes measurement `y` taken `interval_s` after the previous one, with `v_prev`
    /// the snap command that was applied over that interval, and returns the estimate
    /// at the time of `y`. The first call only initializes.
    pub fn step(
        &mut self,
        y: [f64; 3],
        interval_s: f64,
        v_prev: [f64; 3],
    ) -> Result<FlatState, ObserverError> {
        if !y.iter().all(|v| v.is_finite()) {
            return Err(ObserverError::BadMeasurement { measurement: y });
        }
        if !self.started {
            self.estimate = match self.config.initial {
                InitialEstimate::FirstMeasurement => FlatState::at_rest(y),
                InitialEstimate::Zero => FlatState::default(),
            };
            self.last_measurement = y;
            self.started = true;
            if let Some(a) = &mut self.adaptation {
                a.eps_after(y, 0.0, [0.0; 3]);
            }
            return Ok(self.estimate);
        }
        if !(interval_s.is_finite() && interval_s > 0.0) {
            return Err(ObserverError::BadInterval { interval_s });
        }
        let eps = match &mut self.adaptation {
            // With the acceleration estimate at the previous measurement.
            Some(a) => a.eps_after(y, interval_s, self.estimate.axes.map(|c| c[2])),
            None => self.config.eps,
        };
        let h = match self.config.interval {
            IntervalPolicy::Measured => interval_s,
            IntervalPolicy::Nominal => self.nominal_period_s,
        };
        let key = (h.to_bits(), eps.to_bits());
        let u = match self.last_update {
            Some((bits, u)) if bits == key => u,
            _ => {
                let u = update_for(&self.config, &self.poles, h, eps);
                self.last_update = Some((key, u));
                u
            }
        };
        for axis in 0..3 {
            let s = Vector4::from(self.estimate.axes[axis]);
            let next = u.f * s
                + u.g_v * v_prev[axis]
                + u.g_new * y[axis]
                + u.g_prev * self.last_measurement[axis];
            self.estimate.axes[axis] = next.into();
        }
        self.last_measurement = y;
        Ok(self.estimate)
    }

    /// Adds a known error to the estimate: `metres` of position on every axis, its
    /// derivatives along the observer's slowest error mode at the nominal period
    /// ([`analysis::slowest_error_mode`]), so that it dies out at that mode's rate from
    /// the next sample on. Returns the error added per axis (`None`: the mode could not
    /// be solved for, nothing is added).
    pub fn kick(&mut self, metres: f64) -> Option<[f64; 4]> {
        let (mode, _) = analysis::slowest_error_mode(self, self.nominal_period_s)?;
        let error = mode.map(|c| c * metres);
        for axis in &mut self.estimate.axes {
            for (s, e) in axis.iter_mut().zip(error) {
                *s += e;
            }
        }
        Some(error)
    }

    pub fn estimate(&self) -> &FlatState {
        &self.estimate
    }

    pub fn config(&self) -> &ObserverConfig {
        &self.config
    }

    /// What the adaptive eps did so far (`None`: eps is fixed).
    pub fn adaptive_eps(&self) -> Option<AdaptiveEpsTrace> {
        self.adaptation.as_ref().map(EpsAdaptation::trace)
    }
}

fn toeplitz_matrix(t: Toeplitz4) -> Matrix4<f64> {
    let rows = t.to_rows();
    Matrix4::from_fn(|i, j| rows[i][j])
}

/// The chain's `A0` (the unit shift), `B0 = e4`.
fn shift() -> Matrix4<f64> {
    toeplitz_matrix(Toeplitz4([0.0, 1.0, 0.0, 0.0]))
}

fn update_for(config: &ObserverConfig, poles: &PoleSet, h: f64, eps: f64) -> ObserverUpdate {
    let zero = Vector4::zeros();
    let e4 = Vector4::new(0.0, 0.0, 0.0, 1.0);
    match config.discretization {
        Discretization::Discrete => {
            let ad = Toeplitz4::chain_transition(h);
            let ld = poles.discrete_gain(h, eps);
            // Filtered form: M = Ad^-1 Ld and Ad^-1 = Ad(-h); then
            // s+ = (I - M C)(Ad s + Bd v) + M y_new, whose error map (I - M C) Ad has the
            // same eigenvalues as Ad - Ld C.
            let m = Vector4::from(Toeplitz4::chain_transition(-h).apply(&ld));
            let mut i_minus_mc = Matrix4::identity();
            for i in 0..4 {
                i_minus_mc[(i, 0)] -= m[i];
            }
            ObserverUpdate {
                f: i_minus_mc * toeplitz_matrix(ad),
                g_v: i_minus_mc * Vector4::from(chain_input(h)),
                g_new: m,
                g_prev: zero,
            }
        }
        Discretization::Euler => {
            let l = Vector4::from(config.continuous_gain(eps));
            let mut a_lc = shift();
            for i in 0..4 {
                a_lc[(i, 0)] -= l[i];
            }
            ObserverUpdate {
                f: Matrix4::identity() + a_lc * h,
                g_v: e4 * h,
                g_new: zero,
                g_prev: l * h,
            }
        }
        Discretization::HeldExp => {
            let l = Vector4::from(config.continuous_gain(eps));
            // exp([[A0 - L C, I], [0, 0]] h) = [[Phi, Gamma], [0, I]].
            let mut augmented = SMatrix::<f64, 8, 8>::zeros();
            for i in 0..4 {
                for j in 0..4 {
                    augmented[(i, j)] = shift()[(i, j)] * h;
                }
                augmented[(i, 0)] -= l[i] * h;
                augmented[(i, i + 4)] = h;
            }
            let e = augmented.exp();
            let phi: Matrix4<f64> = e.fixed_view::<4, 4>(0, 0).into();
            let gamma: Matrix4<f64> = e.fixed_view::<4, 4>(0, 4).into();
            ObserverUpdate {
                f: phi,
                g_v: gamma * e4,
                g_new: zero,
                g_prev: gamma * l,
            }
        }
    }
}

/// A field error for an observer configuration that fails the Hurwitz test, naming
/// the condition and the corrected preset.
pub fn hurwitz_error(config: &ObserverConfig) -> Option<FieldError> {
    config.gains_g.hurwitz().err().map(|failure| {
        FieldError::new(
            "observer.gains_g",
            config.gains_g.0,
            format!(
                "the observer polynomial s^4 + G1 s^3 + G2 s^2 + G3 s + G4 must be Hurwitz, but \
                 Routh-Hurwitz condition `{}` fails with c = G ({} <= {}); the paper's printed \
                 gains are not stable (docs/paper.md, The observer gains): use the corrected \
                 G = (12, 54, 108, 81) = (s + 3)^4, as in preset `paper`",
                failure.condition, failure.lhs, failure.rhs
            ),
        )
    })
}

#[cfg(test)]
mod tests;
