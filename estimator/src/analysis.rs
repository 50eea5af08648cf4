//! The sampled linear closed loop: one chain, the observer and the outer law together,
//! at a given sample interval. Its spectral radius below 1 is the stability check that
//! catches forward Euler at low rates and the held-measurement exponential at any rate.

use nalgebra::{Matrix4, SMatrix, Vector4};

use crate::discrete::{chain_input, Toeplitz4};
use crate::{HighGainObserver, IntervalPolicy, ObserverUpdate};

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

/// The sampled closed loop's growth rate over a real sequence of sample intervals: the
/// largest Lyapunov exponent of the product of the per-sample maps, per second.
/// Negative: any error, of the observer or of the tracking, dies out under exactly
/// that timing; positive: it grows.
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
    if intervals_s.is_empty() || !intervals_s.iter().all(|h| *h > 0.0 && h.is_finite()) {
        return None;
    }
    // Power iteration with renormalisation: the log of each step's growth of a generic
    // vector adds up to the largest exponent times the time.
    let mut v = nalgebra::SVector::<f64, 8>::from_fn(|i, _| 1.0 / (1.0 + i as f64));
    v /= v.norm();
    let (mut log_growth, mut time) = (0.0, 0.0);
    // Consecutive equal intervals (every nominal sample) share one map.
    let mut cached: Option<(f64, SMatrix<f64, 8, 8>)> = None;
    for &h in intervals_s {
        let m = match cached {
            Some((ch, m)) if ch == h => m,
            _ => {
                let observed = match policy {
                    IntervalPolicy::Measured => h,
                    IntervalPolicy::Nominal => nominal_s,
                };
                let m = closed_loop_matrix(&observer.update_for(observed), gains_k, h);
                cached = Some((h, m));
                m
            }
        };
        v = m * v;
        let n = v.norm();
        if !(n > 0.0 && n.is_finite()) {
            return Some(f64::INFINITY);
        }
        log_growth += n.ln();
        v /= n;
        time += h;
    }
    Some(log_growth / time)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Discretization, ObserverConfig};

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
                &vec![h; 200_000],
                IntervalPolicy::Measured,
                h,
            )
            .expect("rate");
            let expected = radius.ln() / h;
            // Within 2%: a defective eigenvalue (the observer's repeated poles) adds a
            // polynomial factor whose log fades only as ln(n) / n.
            assert!(
                (rate - expected).abs() <= 0.02 * expected.abs() + 1e-3,
                "{discretization:?} at h = {h}: {rate} against ln({radius}) / h = {expected}"
            );
        }
    }

    #[test]
    fn jittered_intervals_keep_the_discrete_loop_stable() {
        // Intervals from 0.2 to 1.8 ms around a 1 ms period, in a fixed pseudo-random
        // order, as a shared host's timer gives them.
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        let intervals: Vec<f64> = (0..20_000)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                2e-4 + 1.6e-3 * ((x >> 11) as f64 / (1u64 << 53) as f64)
            })
            .collect();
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
