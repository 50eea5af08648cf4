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

/// `x' = f(t, x)` integrated from `t0` over `span` in the fewest equal RK4 steps no
/// longer than `max_step` (at least one); `x` unchanged for a span that is not above 0.
pub fn rk4_span<const N: usize>(
    x: &[f64; N],
    t0: f64,
    span: f64,
    max_step: f64,
    mut f: impl FnMut(f64, &[f64; N]) -> [f64; N],
) -> [f64; N] {
    if !(span > 0.0) {
        return *x;
    }
    // The small tolerance keeps a whole number of steps from rounding up.
    let n = ((span / max_step) * (1.0 - 1e-12)).ceil().max(1.0) as u32;
    let h = span / f64::from(n);
    let mut x = *x;
    for i in 0..n {
        x = rk4_step(&x, t0 + f64::from(i) * h, h, &mut f);
    }
    x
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

    #[test]
    fn a_span_takes_the_fewest_equal_steps_within_the_limit() {
        let mut steps = Vec::new();
        let x = rk4_span(&[0.0], 1.0, 1.0, 0.25, |t, _| {
            steps.push(t);
            [1.0]
        });
        // Four steps of 0.25 (not five: 1.0 / 0.25 is exact), four calls each.
        assert_eq!(steps.len(), 16);
        assert_eq!((steps[0], steps[15]), (1.0, 2.0));
        assert!((x[0] - 1.0).abs() < 1e-15);
        assert_eq!(rk4_span(&[3.0], 0.0, 0.0, 0.25, |_, _| [1.0]), [3.0]);
    }
}
