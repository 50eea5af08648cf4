//! Closed forms for the sampled 4-integrator chain and the discrete-time high-gain
//! observer's gain (docs/paper.md, Sampling the observer).
//!
//! Every matrix here is an upper-triangular Toeplitz matrix (a polynomial in the
//! chain's nilpotent shift), so it is held as its first row of four numbers and
//! multiplied by truncated convolution: a few flops per sample interval, no
//! allocation, no matrix exponential.

use nalgebra::Complex;

/// Upper-triangular Toeplitz 4x4 matrix `sum_k t[k] N^k`, `N` the unit shift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Toeplitz4(pub [f64; 4]);

impl Toeplitz4 {
    pub const IDENTITY: Self = Self([1.0, 0.0, 0.0, 0.0]);

    /// `Ad(h) = exp(A0 h)`: rows `[1, h, h^2/2, h^3/6]`, ...
    pub fn chain_transition(h: f64) -> Self {
        Self([1.0, h, h * h / 2.0, h * h * h / 6.0])
    }

    pub fn mul(&self, other: &Self) -> Self {
        let (a, b) = (self.0, other.0);
        Self([
            a[0] * b[0],
            a[0] * b[1] + a[1] * b[0],
            a[0] * b[2] + a[1] * b[1] + a[2] * b[0],
            a[0] * b[3] + a[1] * b[2] + a[2] * b[1] + a[3] * b[0],
        ])
    }

    /// Matrix-vector product.
    pub fn apply(&self, x: &[f64; 4]) -> [f64; 4] {
        let t = self.0;
        [
            t[0] * x[0] + t[1] * x[1] + t[2] * x[2] + t[3] * x[3],
            t[0] * x[1] + t[1] * x[2] + t[2] * x[3],
            t[0] * x[2] + t[1] * x[3],
            t[0] * x[3],
        ]
    }

    /// Dense form, row-major.
    pub fn to_rows(self) -> [[f64; 4]; 4] {
        let t = self.0;
        [
            [t[0], t[1], t[2], t[3]],
            [0.0, t[0], t[1], t[2]],
            [0.0, 0.0, t[0], t[1]],
            [0.0, 0.0, 0.0, t[0]],
        ]
    }
}

/// `Bd(h) = integral_0^h exp(A0 s) B0 ds = [h^4/24, h^3/6, h^2/2, h]`.
pub fn chain_input(h: f64) -> [f64; 4] {
    let h2 = h * h;
    [h2 * h2 / 24.0, h2 * h / 6.0, h2 / 2.0, h]
}

/// The roots of a Hurwitz gain polynomial, grouped so that the discrete gain can be
/// formed in real arithmetic: real roots alone, complex ones as conjugate pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoleSet {
    real: [f64; 4],
    real_count: usize,
    /// `(re, im)` with `im > 0`, standing for `re +- i im`.
    pairs: [(f64, f64); 2],
    pair_count: usize,
}

impl PoleSet {
    /// Groups four roots; imaginary parts below `1e-9 |r|` count as real.
    pub fn from_roots(roots: &[Complex<f64>; 4]) -> Self {
        let mut set = Self {
            real: [0.0; 4],
            real_count: 0,
            pairs: [(0.0, 0.0); 2],
            pair_count: 0,
        };
        for r in roots {
            if r.im.abs() <= 1e-9 * r.norm().max(1.0) {
                set.real[set.real_count] = r.re;
                set.real_count += 1;
            } else if r.im > 0.0 && set.pair_count < 2 {
                set.pairs[set.pair_count] = (r.re, r.im);
                set.pair_count += 1;
            }
        }
        set
    }

    /// `prod_i (Ad(h) - z_i I)` with `z_i = exp(h r_i / eps)`, as a Toeplitz matrix.
    ///
    /// Each factor is `(1 - z_i) I + (Ad(h) - I)`; `1 - z_i` comes from `expm1`, so the
    /// product keeps its precision as `h / eps -> 0` (high rates), where the expanded
    /// polynomial would cancel catastrophically.
    fn characteristic_at_transition(&self, h: f64, eps: f64) -> Toeplitz4 {
        let n = Toeplitz4([0.0, h, h * h / 2.0, h * h * h / 6.0]);
        let n2 = n.mul(&n);
        let mut product = Toeplitz4::IDENTITY;
        for &r in &self.real[..self.real_count] {
            let b = -(h * r / eps).exp_m1(); // 1 - z
            product = product.mul(&Toeplitz4([b, n.0[1], n.0[2], n.0[3]]));
        }
        for &(re, im) in &self.pairs[..self.pair_count] {
            // 1 - z for z = exp(h (re + i im) / eps), accurately for small arguments.
            let (a, w) = (h * re / eps, h * im / eps);
            let half = (0.5 * w).sin();
            let one_minus_z_re = -(a.exp_m1() * w.cos() - 2.0 * half * half);
            let one_minus_z_im = -(a.exp() * w.sin());
            // ((1-z) I + N)((1-conj z) I + N) = |1-z|^2 I + 2 Re(1-z) N + N^2
            let modulus2 = one_minus_z_re * one_minus_z_re + one_minus_z_im * one_minus_z_im;
            let twice_re = 2.0 * one_minus_z_re;
            let factor = Toeplitz4([
                modulus2,
                twice_re * n.0[1],
                twice_re * n.0[2] + n2.0[2],
                twice_re * n.0[3] + n2.0[3],
            ]);
            product = product.mul(&factor);
        }
        product
    }

    /// The predictor gain `Ld(h)` placing `eig(Ad(h) - Ld C)` at `exp(h r_i / eps)`.
    ///
    /// Ackermann: `Ld = p(Ad) O^-1 e4`. For the chain, `O^-1 e4 = [0, 1/(3h), -1/h^2, 1/h^3]`
    /// (the last column of the inverse Vandermonde matrix on nodes 0..3, scaled by
    /// `diag(n!/h^n)`).
    pub fn discrete_gain(&self, h: f64, eps: f64) -> [f64; 4] {
        let w = [0.0, 1.0 / (3.0 * h), -1.0 / (h * h), 1.0 / (h * h * h)];
        self.characteristic_at_transition(h, eps).apply(&w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix4;
    use quadloop_core::GainPolynomial;

    #[test]
    fn gain_matches_the_closed_form_for_repeated_poles() {
        // docs/paper.md, Sampling the observer: for G = (s + 3)^4 and a = exp(-3 h / eps).
        let poles = PoleSet::from_roots(&GainPolynomial::repeated_pole(3.0).roots());
        for (h, eps) in [
            (1e-3f64, 0.005f64),
            (1e-4, 0.005),
            (1e-2, 0.005),
            (1e-5, 0.1),
        ] {
            let b: f64 = -(-3.0 * h / eps).exp_m1();
            let a = 1.0 - b;
            let expected = [
                4.0 * b,
                b * b * (a * a + 4.0 * a + 13.0) / (3.0 * h),
                b.powi(3) * (a + 3.0) / (h * h),
                b.powi(4) / h.powi(3),
            ];
            let got = poles.discrete_gain(h, eps);
            for i in 0..4 {
                // Numerically found quadruple roots carry ~1e-4 relative perturbations
                // whose symmetric functions cancel to rounding.
                assert!(
                    (got[i] / expected[i] - 1.0).abs() < 1e-7,
                    "h={h} component {i}: {} vs {}",
                    got[i],
                    expected[i]
                );
            }
        }
    }

    #[test]
    fn gain_places_the_poles_for_random_hurwitz_polynomials() {
        let mut x: u64 = 12345;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut checked = 0;
        while checked < 300 {
            // Random roots: real or conjugate pairs with negative real parts.
            let roots: [Complex<f64>; 4] = if next() < 0.5 {
                std::array::from_fn(|_| Complex::new(-0.5 - 5.0 * next(), 0.0))
            } else {
                let (a, b) = (-0.5 - 5.0 * next(), 0.2 + 4.0 * next());
                let c = -0.5 - 5.0 * next();
                let d = -0.5 - 5.0 * next();
                [
                    Complex::new(a, b),
                    Complex::new(a, -b),
                    Complex::new(c, 0.0),
                    Complex::new(d, 0.0),
                ]
            };
            let h = 1e-4 + 2e-3 * next();
            let eps = 0.002 + 0.1 * next();
            let poles = PoleSet::from_roots(&roots);
            let ld = poles.discrete_gain(h, eps);
            let ad = Matrix4::from_fn(|i, j| Toeplitz4::chain_transition(h).to_rows()[i][j]);
            let mut closed = ad;
            for i in 0..4 {
                closed[(i, 0)] -= ld[i];
            }
            // The characteristic polynomial of Ad - Ld C must vanish at every exp(h r / eps).
            for r in roots {
                let z = (r * (h / eps)).exp();
                let m =
                    closed.map(|v| Complex::new(v, 0.0)) - Matrix4::<Complex<f64>>::identity() * z;
                let det = m.determinant();
                assert!(det.norm() < 1e-8, "det {det} at root {r}, h={h} eps={eps}");
            }
            checked += 1;
        }
    }

    #[test]
    fn gain_tends_to_euler_gains_as_h_vanishes() {
        let g = GainPolynomial([14.0, 71.0, 154.0, 120.0]); // (s+2)(s+3)(s+4)(s+5)
        let poles = PoleSet::from_roots(&g.roots());
        let (h, eps): (f64, f64) = (1e-7, 0.01);
        let ld = poles.discrete_gain(h, eps);
        for i in 0..4 {
            let euler = h * g.0[i] / eps.powi(i as i32 + 1);
            assert!(
                (ld[i] / euler - 1.0).abs() < 1e-3,
                "component {i}: {} vs {euler}",
                ld[i]
            );
        }
    }

    #[test]
    fn transition_and_input_are_the_chain_exponential() {
        // Ad(h1) Ad(h2) = Ad(h1 + h2), and Bd is the integral of Ad B0.
        let (h1, h2) = (0.3, 0.45);
        let prod = Toeplitz4::chain_transition(h1).mul(&Toeplitz4::chain_transition(h2));
        let sum = Toeplitz4::chain_transition(h1 + h2);
        for i in 0..4 {
            assert!((prod.0[i] - sum.0[i]).abs() < 1e-15);
        }
        let bd = chain_input(h1);
        let n = 10_000;
        let mut integral = [0.0; 4];
        for k in 0..n {
            let s = (k as f64 + 0.5) * h1 / n as f64;
            let col = Toeplitz4::chain_transition(s).apply(&[0.0, 0.0, 0.0, 1.0]);
            for i in 0..4 {
                integral[i] += col[i] * h1 / n as f64;
            }
        }
        for i in 0..4 {
            assert!((integral[i] - bd[i]).abs() < 1e-9, "{i}");
        }
    }
}
