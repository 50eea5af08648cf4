//! The sampled linear closed loop: one chain, the observer and the outer law together,
//! at a given sample interval. Its spectral radius below 1 is the stability check that
//! catches forward Euler at low rates and the held-measurement exponential at any rate.

use nalgebra::{Matrix4, SMatrix, Vector4};

use crate::discrete::{chain_input, Toeplitz4};
use crate::{HighGainObserver, ObserverUpdate};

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
