//! The smooth step the rest-to-rest move and the circle's spin-up are made of.

/// The degree-8 Bezier smooth step `beta(s)` on `[0, 1]` with control values
/// `[0, 0, 0, 0, 1/2, 1, 1, 1, 1]`: zero velocity, acceleration and jerk at both ends
/// (docs/paper.md, The reference trajectory). Held in power basis with the coefficients of its first four
/// derivatives and of its antiderivative precomputed, so a sample is five Horner loops.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SmoothStep {
    /// `derivatives[k][i]`: coefficient of `s^i` in the k-th derivative of `beta`.
    derivatives: [[f64; 9]; 5],
    /// Antiderivative of `beta`, zero at 0.
    integral: [f64; 10],
}

impl SmoothStep {
    pub(super) fn new() -> Self {
        const CONTROL: [f64; 9] = [0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 1.0];
        let binomial = |n: usize, k: usize| -> f64 {
            (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
        };
        let mut beta = [0.0; 9];
        // B_{j,8}(s) = C(8,j) s^j (1-s)^(8-j) = C(8,j) sum_i C(8-j,i) (-1)^i s^(i+j)
        for (j, &c) in CONTROL.iter().enumerate() {
            for i in 0..=(8 - j) {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                beta[i + j] += c * binomial(8, j) * binomial(8 - j, i) * sign;
            }
        }
        let mut derivatives = [[0.0; 9]; 5];
        derivatives[0] = beta;
        for k in 1..5 {
            for i in 0..8 {
                derivatives[k][i] = derivatives[k - 1][i + 1] * (i + 1) as f64;
            }
        }
        let mut integral = [0.0; 10];
        for (i, a) in beta.iter().enumerate() {
            integral[i + 1] = a / (i + 1) as f64;
        }
        Self {
            derivatives,
            integral,
        }
    }

    /// `beta` and its first four derivatives at `s`.
    pub(super) fn eval(&self, s: f64) -> [f64; 5] {
        self.derivatives.map(|c| horner(&c, s))
    }

    /// The integral of `beta` from 0 to `s`.
    pub(super) fn area(&self, s: f64) -> f64 {
        horner(&self.integral, s)
    }
}

fn horner<const N: usize>(coefficients: &[f64; N], s: f64) -> f64 {
    coefficients.iter().rev().fold(0.0, |acc, c| acc * s + c)
}
