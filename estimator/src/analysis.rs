//! The sampled linear closed loop: one chain, the observer and the outer law together,
//! at a given sample interval. Its spectral radius below 1 is the stability check that
//! catches forward Euler at low rates and the held-measurement exponential at any rate.

use nalgebra::{Complex, Matrix3, Matrix4, SMatrix, Vector3, Vector4};

use crate::discrete::{chain_input, Toeplitz4};
use crate::{Discretization, HighGainObserver, IntervalPolicy, ObserverUpdate};

/// The 8x8 map of `[s; s_hat]` over one sample for one axis, with the outer law
/// `v = -(K1 s_hat1 + K2 s_hat2 + K3 s_hat3 + K4 s_hat4)` (zero reference) held over the
/// sample and the measurement `y = s1` noise-free.
pub fn closed_loop_matrix(
    update: &ObserverUpdate,
    gains_k: [f64; 4],
    h: f64,
) -> SMatrix<f64, 8, 8> {
    let rows = Toeplitz4::chain_transition(h).to_rows();
    let ad = Matrix4::from_fn(|i, j| rows[i][j]);
    let bd = Vector4::from(chain_input(h));
    let k = nalgebra::RowVector4::from(gains_k);
    let c = nalgebra::RowVector4::new(1.0, 0.0, 0.0, 0.0);
    // s+ = Ad s - Bd K s_hat
    // s_hat+ = F s_hat - g_v K s_hat + g_new C s+ + g_prev C s
    let plant_from_s = ad;
    let plant_from_hat = -bd * k;
    let hat_from_s = update.g_new * (c * ad) + update.g_prev * c;
    let hat_from_hat = update.f - update.g_v * k - update.g_new * (c * bd) * k;
    let mut m = SMatrix::<f64, 8, 8>::zeros();
    m.fixed_view_mut::<4, 4>(0, 0).copy_from(&plant_from_s);
    m.fixed_view_mut::<4, 4>(0, 4).copy_from(&plant_from_hat);
    m.fixed_view_mut::<4, 4>(4, 0).copy_from(&hat_from_s);
    m.fixed_view_mut::<4, 4>(4, 4).copy_from(&hat_from_hat);
    m
}

/// Largest eigenvalue magnitude of a square matrix.
///
/// Used by validation only, so the dynamic (allocating) eigen solver is fine here.
pub fn spectral_radius<const D: usize>(m: &SMatrix<f64, D, D>) -> f64 {
    nalgebra::DMatrix::from_column_slice(D, D, m.as_slice())
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// Spectral radius of the sampled closed loop of `observer` with outer gains
/// `K1..K4` at interval `h`.
pub fn closed_loop_spectral_radius(observer: &HighGainObserver, gains_k: [f64; 4], h: f64) -> f64 {
    spectral_radius(&closed_loop_matrix(&observer.update_for(h), gains_k, h))
}

/// Spectral radius of the observer's own error map over interval `h` (the plant taken
/// to be the observer's model): the classical observer-only stability test.
pub fn observer_spectral_radius(observer: &HighGainObserver, h: f64) -> f64 {
    spectral_radius(&observer.update_for(h).f)
}

/// The sampled closed loop's growth rate over a real sequence of sample intervals, per
/// second: the largest Lyapunov exponent of the per-sample maps with the sequence
/// repeated end to end ([`repeated_growth_rate`]). Negative: any error, of the observer
/// or of the tracking, dies out under exactly that timing; positive: it grows.
///
/// Sample `k` advances the chain by `intervals_s[k]`; the observer computes its matrices
/// for the interval its policy gives (the measured one, or always `nominal_s`). With a
/// constant interval `h` the rate is `ln(spectral radius) / h`. `None` for an empty or
/// non-positive sequence.
pub fn closed_loop_growth_rate(
    observer: &HighGainObserver,
    gains_k: [f64; 4],
    intervals_s: &[f64],
    policy: IntervalPolicy,
    nominal_s: f64,
) -> Option<f64> {
    repeated_growth_rate(intervals_s, |h| {
        closed_loop_matrix(
            &observer.update_for(observed(policy, h, nominal_s)),
            gains_k,
            h,
        )
    })
}

/// The observer's own growth rate over a sequence of sample intervals, per second: that
/// of its estimation error as the observer propagates it (its error map `F` for the
/// interval its policy gives, the plant taken to be its model), the sequence repeated
/// end to end. The closed loop's rate ([`closed_loop_growth_rate`]) is its slowest
/// mode's, the outer law's; this one is the observer's margin, hundreds per second at
/// the paper's eps. With a constant interval `h` it is `ln(observer spectral radius) /
/// h`: for the discrete observer, the continuous poles' rate, `max Re(p) / eps`.
pub fn observer_growth_rate(
    observer: &HighGainObserver,
    intervals_s: &[f64],
    policy: IntervalPolicy,
    nominal_s: f64,
) -> Option<f64> {
    // In the observer's own scales of the chain's components, `eps^(i-1)`, its map has
    // entries of order one, where in the chain's the jerk's are `eps^-3` times the
    // position's: the rate is the same, the rounding (which a fourfold pole amplifies
    // to its fourth root) far smaller.
    let scale = observer_scales(observer.config().eps);
    repeated_growth_rate(intervals_s, |h| {
        let f = observer.update_for(observed(policy, h, nominal_s)).f;
        Matrix4::from_fn(|i, j| f[(i, j)] * scale[i] / scale[j])
    })
}

/// The observer's slowest error mode at a constant interval `h`: the direction of the
/// estimation error (per axis, the chain's `[position, velocity, acceleration, jerk]`)
/// that its error map `F(h)` shrinks least, scaled to a position of 1, and the rate it
/// decays at, `ln|mu| / h` per second for its eigenvalue `mu`.
///
/// An error on this direction dies out at that one rate from its first sample on, where
/// any other shows the transient of the faster modes, and with the paper's fourfold pole
/// (a defective eigenvalue) a polynomial factor that takes tens of percent off the
/// rate a fit over a few decades measures. The eigenvalue is the slowest root `r` of
/// the gain polynomial mapped as the discretization maps it (`exp(h r / eps)`, or
/// `1 + h r / eps` for Euler); the direction solves `(F - mu I) v = 0` with `v1 = 1` in
/// the observer's own scales (`eps^(i-1)`, as [`observer_growth_rate`]). For a complex
/// root, the real part of its direction (an error that decays at `Re r / eps` while it
/// turns). `None` if the direction cannot be solved for.
pub fn slowest_error_mode(observer: &HighGainObserver, h: f64) -> Option<([f64; 4], f64)> {
    let config = observer.config();
    let eps = config.eps;
    let mapped = |r: Complex<f64>| -> Complex<f64> {
        let z = r * (h / eps);
        match config.discretization {
            Discretization::Euler => Complex::new(1.0, 0.0) + z,
            Discretization::Discrete | Discretization::HeldExp => z.exp(),
        }
    };
    let mu = config
        .gains_g
        .roots()
        .into_iter()
        .map(mapped)
        .max_by(|a, b| a.norm().total_cmp(&b.norm()))?;
    let scale = observer_scales(eps);
    let f = observer.update_for(h).f;
    let shifted = |i: usize, j: usize| -> Complex<f64> {
        let fs = Complex::new(f[(i, j)] * scale[i] / scale[j], 0.0);
        if i == j {
            fs - mu
        } else {
            fs
        }
    };
    // Rows 1-3 of (F - mu I) v = 0 with v1 = 1: the fourth holds once mu is an
    // eigenvalue.
    let minor = Matrix3::from_fn(|i, j| shifted(i, j + 1));
    let rhs = Vector3::from_fn(|i, _| -shifted(i, 0));
    let w = minor.lu().solve(&rhs)?;
    let v = [
        1.0,
        w[0].re / eps,
        w[1].re / (eps * eps),
        w[2].re / (eps * eps * eps),
    ];
    let rate = mu.norm().ln() / h;
    (v.iter().all(|x| x.is_finite()) && rate.is_finite()).then_some((v, rate))
}

/// The observer's own scales of the chain's components, `eps^(k-1)` for the k-th:
/// there its error map has entries of order one and every component's noise is of the
/// order of the position noise.
pub fn observer_scales(eps: f64) -> [f64; 4] {
    [1.0, eps, eps * eps, eps * eps * eps]
}

/// The interval the observer computes its matrices for under `policy`.
fn observed(policy: IntervalPolicy, h: f64, nominal_s: f64) -> f64 {
    match policy {
        IntervalPolicy::Measured => h,
        IntervalPolicy::Nominal => nominal_s,
    }
}

/// The repeated sequence's total length over which the rate is taken, s: the power
/// iteration converges to the product's dominant direction over the repetitions, and
/// the rate is taken over the last one only, so that no transient of a short window
/// (the growth a product of non-normal maps shows before it decays, which can have
/// either sign) remains in it, and of a defective eigenvalue's polynomial factor (`m`
/// its multiplicity) only about `(m - 1) / REPEATED_S` per second.
const REPEATED_S: f64 = 200.0;

/// The intervals a rate is taken over at most: a run's last ones (its maps are kept
/// for the repetitions, up to 51 MB for the closed loop's).
pub const MAX_RATE_INTERVALS: usize = 100_000;

/// The largest Lyapunov exponent, per second, of the maps `map(h)` over `intervals_s`
/// (the last [`MAX_RATE_INTERVALS`] of them) with the sequence repeated end to end
/// forever: `ln(spectral radius of the whole product) / its duration`, which a run of
/// that timing, however long, converges to. A power iteration applies the maps one by
/// one (each map's rounding stays far below its slowest mode, as a product of many
/// would not), over as many repetitions as [`REPEATED_S`] takes (at least 3, at most
/// 10 million maps applied in all), and the
/// rate is the growth over the last repetition. `None` for an empty or non-positive
/// sequence; `+inf` where the maps overflow.
pub fn repeated_growth_rate<const D: usize>(
    intervals_s: &[f64],
    mut map: impl FnMut(f64) -> SMatrix<f64, D, D>,
) -> Option<f64> {
    if intervals_s.is_empty() || !intervals_s.iter().all(|h| *h > 0.0 && h.is_finite()) {
        return None;
    }
    let intervals = &intervals_s[intervals_s.len().saturating_sub(MAX_RATE_INTERVALS)..];
    let time: f64 = intervals.iter().sum();
    // Consecutive equal intervals (every nominal sample) share one map.
    let mut maps: Vec<SMatrix<f64, D, D>> = Vec::new();
    let mut order: Vec<u32> = Vec::with_capacity(intervals.len());
    let mut last_h = f64::NAN;
    for &h in intervals {
        if h != last_h {
            maps.push(map(h));
            last_h = h;
        }
        order.push((maps.len() - 1) as u32);
    }
    // At least 3 repetitions, at most 10 million maps applied in all.
    let repetitions = ((REPEATED_S / time).ceil() as usize)
        .min(10_000_000 / order.len())
        .max(3);
    let mut v = nalgebra::SVector::<f64, D>::from_fn(|i, _| 1.0 / (1.0 + i as f64));
    v /= v.norm();
    let mut last = 0.0;
    for _ in 0..repetitions {
        last = 0.0;
        for &k in &order {
            v = maps[k as usize] * v;
            let n = v.norm();
            if n == 0.0 {
                // Every direction died out: faster than any number can say.
                return Some(f64::NEG_INFINITY);
            }
            if !n.is_finite() {
                return Some(f64::INFINITY);
            }
            last += n.ln();
            v /= n;
        }
    }
    Some(last / time)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Discretization, ObserverConfig};
    use quadloop_core::GainPolynomial;

    const PAPER_K: [f64; 4] = [625.0, 500.0, 150.0, 20.0];

    fn observer(discretization: Discretization) -> HighGainObserver {
        let config = ObserverConfig {
            discretization,
            ..ObserverConfig::paper_corrected()
        };
        HighGainObserver::new(&config, 1e-3).expect("observer")
    }

    #[test]
    fn a_constant_interval_grows_at_the_log_of_the_spectral_radius_over_the_period() {
        for (discretization, h) in [
            (Discretization::Discrete, 1e-3),
            (Discretization::Euler, 1e-3),
            (Discretization::Euler, 4e-3),
            (Discretization::HeldExp, 2e-4),
        ] {
            let obs = observer(discretization);
            let radius = closed_loop_spectral_radius(&obs, PAPER_K, h);
            let rate = closed_loop_growth_rate(
                &obs,
                PAPER_K,
                &vec![h; 2_000],
                IntervalPolicy::Measured,
                h,
            )
            .expect("rate");
            let expected = radius.ln() / h;
            // Within 2%: a defective eigenvalue (the repeated poles) is placed, by the
            // eigenvalue solver and by the iteration, only to about the fourth root of
            // the rounding.
            assert!(
                (rate - expected).abs() <= 0.02 * expected.abs() + 1e-3,
                "{discretization:?} at h = {h}: {rate} against ln({radius}) / h = {expected}"
            );
        }
    }

    /// The discrete observer's error decays at its continuous poles' rate,
    /// `max Re(root of G) / eps`, at any constant period: the exact discretization maps
    /// each pole `p` to `exp(p h)`.
    #[test]
    fn the_discrete_observers_own_rate_at_a_constant_period_is_its_continuous_poles() {
        // (s + 3)^4, the paper's (defective: one pole four times), and four distinct
        // real roots, (s + 2)(s + 3)(s + 4)(s + 5).
        // The slowest roots given, not computed: a root finder places a fourfold root
        // only to about the fourth root of the rounding.
        for (gains, slowest) in [
            (GainPolynomial::repeated_pole(3.0), -3.0),
            (GainPolynomial([14.0, 71.0, 154.0, 120.0]), -2.0),
        ] {
            for eps in [0.005, 0.01, 0.02] {
                let config = ObserverConfig {
                    gains_g: gains,
                    eps,
                    ..ObserverConfig::paper_corrected()
                };
                for h in [1e-3, 5e-4, 2e-4, 1e-4] {
                    let obs = HighGainObserver::new(&config, h).expect("observer");
                    let rate = observer_growth_rate(&obs, &[h; 400], IntervalPolicy::Measured, h)
                        .expect("rate");
                    let poles = slowest / eps;
                    // To 0.5%: a fourfold pole is placed only to about the fourth root
                    // of the rounding.
                    assert!(
                        (rate - poles).abs() <= 5e-3 * poles.abs(),
                        "{gains:?}, eps {eps}, h {h}: {rate} /s against the poles' {poles} /s"
                    );
                }
            }
        }
    }

    /// Forward Euler's observer keeps `ln|1 + p h / eps| / h` of its poles' rate, which
    /// reaches zero where `p h / eps = -2`: at eps = 0.005, 300 Hz for the paper's poles.
    #[test]
    fn eulers_own_margin_goes_to_zero_at_its_boundary() {
        let obs = observer(Discretization::Euler);
        let rate_at = |h: f64| {
            observer_growth_rate(&obs, &[h; 400], IntervalPolicy::Measured, h).expect("rate")
        };
        for h in [1e-4_f64, 1e-3, 2e-3, 3e-3, 1.0 / 310.0, 1.0 / 290.0, 4e-3] {
            let expected = (1.0 - 600.0 * h).abs().ln() / h;
            let rate = rate_at(h);
            assert!(
                (rate - expected).abs() <= 5e-3 * expected.abs() + 0.05,
                "h {h}: {rate} against {expected}"
            );
        }
        assert!(rate_at(1.0 / 310.0) < 0.0 && rate_at(1.0 / 290.0) > 0.0);
    }

    /// The rate is that of the timing repeated, so a window of it tells the sign a
    /// longer window of the same timing does: a constant period gives the same number
    /// over 50 samples as over 20,000, and a jittered sequence over its first tenth
    /// nearly the whole one's (a finite product's own growth, which a short window's
    /// power iteration measured, can have either sign).
    #[test]
    fn a_short_window_tells_the_rate_a_long_one_does() {
        let obs = observer(Discretization::Discrete);
        let rate = |intervals: &[f64]| {
            closed_loop_growth_rate(&obs, PAPER_K, intervals, IntervalPolicy::Measured, 1e-3)
                .expect("rate")
        };
        let (short, long) = (rate(&[1e-3; 50]), rate(&[1e-3; 20_000]));
        assert!(
            (short - long).abs() <= 1e-3 * long.abs(),
            "{short} against {long}"
        );
        assert!(long < 0.0);
        let jittered = jittered_intervals(20_000);
        let (tenth, whole) = (rate(&jittered[..2_000]), rate(&jittered));
        assert!(tenth < 0.0 && whole < 0.0, "{tenth}, {whole}");
        assert!(
            (tenth - whole).abs() <= 0.05 * whole.abs(),
            "{tenth} against {whole}"
        );
    }

    /// Intervals from 0.2 to 1.8 ms around a 1 ms period, in a fixed pseudo-random
    /// order, as a shared host's timer gives them.
    fn jittered_intervals(n: usize) -> Vec<f64> {
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                2e-4 + 1.6e-3 * ((x >> 11) as f64 / (1u64 << 53) as f64)
            })
            .collect()
    }

    /// The slowest mode is the error map's eigenvector, at every discretization, eps and
    /// rate: an error on it keeps its direction and shrinks by the same factor every
    /// sample, `exp(rate h)`, where an error on the position alone (the fourfold pole's
    /// polynomial transient) decays far slower over the first decades.
    #[test]
    fn an_error_on_the_slowest_mode_decays_at_its_rate_from_the_first_sample() {
        let mut checked = 0;
        for discretization in [
            Discretization::Discrete,
            Discretization::Euler,
            Discretization::HeldExp,
        ] {
            for gains in [
                GainPolynomial::repeated_pole(3.0),
                GainPolynomial([14.0, 71.0, 154.0, 120.0]),
            ] {
                for eps in [0.005, 0.01, 0.02] {
                    for h in [1e-3, 5e-4, 2e-4, 1e-4] {
                        let config = ObserverConfig {
                            gains_g: gains,
                            eps,
                            discretization,
                            ..ObserverConfig::paper_corrected()
                        };
                        let obs = HighGainObserver::new(&config, h).expect("observer");
                        let (v, rate) = slowest_error_mode(&obs, h).expect("mode");
                        assert_eq!(v[0], 1.0);
                        let scale = [1.0, eps, eps * eps, eps * eps * eps];
                        let scaled = |e: &Vector4<f64>| {
                            (0..4)
                                .map(|i| (e[i] * scale[i]).powi(2))
                                .sum::<f64>()
                                .sqrt()
                        };
                        let f = obs.update_for(h).f;
                        let mut e = Vector4::from(v);
                        let start = scaled(&e);
                        for _ in 0..20 {
                            e = f * e;
                        }
                        let measured = (scaled(&e) / start).ln() / (20.0 * h);
                        assert!(
                            (measured - rate).abs() <= 1e-3 * rate.abs(),
                            "{discretization:?} {gains:?} eps {eps} h {h}: {measured} against {rate}"
                        );
                        // To 1e-4 in the observer's scales: a fourfold pole's four
                        // eigenvectors lie that close together.
                        let along = e / e[0];
                        for i in 0..4 {
                            assert!(
                                ((along[i] - v[i]) * scale[i]).abs() <= 1e-4,
                                "{discretization:?} eps {eps} h {h}: component {i} off by {}",
                                ((along[i] - v[i]) * scale[i]).abs()
                            );
                        }
                        checked += 1;
                    }
                }
            }
        }
        assert_eq!(checked, 72);
        // The position alone: the discrete observer's error over the same 20 samples
        // decays at less than 80% of the rate (t^3 exp(-600 t) at eps = 0.005, 1 kHz).
        let obs = observer(Discretization::Discrete);
        let f = obs.update_for(1e-3).f;
        let mut e = Vector4::new(1.0, 0.0, 0.0, 0.0);
        let eps: f64 = 0.005;
        let norm = |e: &Vector4<f64>| {
            (0..4)
                .map(|i| (e[i] * eps.powi(i as i32)).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        for _ in 0..20 {
            e = f * e;
        }
        let position_only = norm(&e).ln() / 20e-3;
        assert!(position_only > 0.8 * -600.0, "{position_only}");
    }

    #[test]
    fn jittered_intervals_keep_the_discrete_loop_stable() {
        let intervals = jittered_intervals(20_000);
        let obs = observer(Discretization::Discrete);
        let measured =
            closed_loop_growth_rate(&obs, PAPER_K, &intervals, IntervalPolicy::Measured, 1e-3)
                .expect("rate");
        assert!(measured < 0.0, "{measured}");
        assert_eq!(
            closed_loop_growth_rate(&obs, PAPER_K, &[], IntervalPolicy::Measured, 1e-3),
            None
        );
        assert_eq!(
            closed_loop_growth_rate(&obs, PAPER_K, &[1e-3, 0.0], IntervalPolicy::Measured, 1e-3),
            None
        );
    }
}
