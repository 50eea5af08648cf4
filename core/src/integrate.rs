//! Fixed-step explicit Runge-Kutta 4, allocation-free on stack arrays.

/// One classical RK4 step of `x' = f(t, x)` from `t` over `h`.
pub fn rk4_step<const N: usize>(
    x: &[f64; N],
    t: f64,
    h: f64,
    mut f: impl FnMut(f64, &[f64; N]) -> [f64; N],
) -> [f64; N] {
    let axpy = |a: f64, k: &[f64; N]| -> [f64; N] {
        let mut out = *x;
        for (o, ki) in out.iter_mut().zip(k) {
            *o += a * ki;
        }
        out
    };
    let k1 = f(t, x);
    let k2 = f(t + 0.5 * h, &axpy(0.5 * h, &k1));
    let k3 = f(t + 0.5 * h, &axpy(0.5 * h, &k2));
    let k4 = f(t + h, &axpy(h, &k3));
    let mut out = *x;
    for i in 0..N {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourth_order_convergence_on_a_harmonic_oscillator() {
        let error = |steps: usize| {
            let h = 1.0 / steps as f64;
            let mut x = [1.0, 0.0];
            for i in 0..steps {
                x = rk4_step(&x, i as f64 * h, h, |_, s| [s[1], -s[0]]);
            }
            (x[0] - 1f64.cos()).abs()
        };
        let ratio = error(20) / error(40);
        assert!(
            (ratio - 16.0).abs() < 1.0,
            "RK4 error ratio {ratio}, expected 16"
        );
    }
}
