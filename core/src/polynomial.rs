//! Monic quartic gain polynomials `s^4 + c1 s^3 + c2 s^2 + c3 s + c4`, the form both the
//! outer-loop gains `K` (coefficients `K4, K3, K2, K1`) and the observer gains `G`
//! (coefficients `G1, G2, G3, G4`) take.

use nalgebra::{Complex, Matrix4};
use serde::{Deserialize, Serialize};

/// `s^4 + c[0] s^3 + c[1] s^2 + c[2] s + c[3]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct GainPolynomial(pub [f64; 4]);

/// The Routh-Hurwitz condition a polynomial failed, with both sides of it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("not Hurwitz: condition `{condition}` fails ({lhs} vs {rhs})")]
pub struct HurwitzFailure {
    /// The condition in terms of `c1..c4`, e.g. `c1 c2 c3 > c3^2 + c1^2 c4`.
    pub condition: &'static str,
    pub lhs: f64,
    pub rhs: f64,
}

impl GainPolynomial {
    /// `(s + p)^4`: four real poles at `-p`.
    pub fn repeated_pole(p: f64) -> Self {
        Self([4.0 * p, 6.0 * p * p, 4.0 * p.powi(3), p.powi(4)])
    }

    /// Routh-Hurwitz for a quartic: every coefficient positive, `c1 c2 > c3` and
    /// `c1 c2 c3 > c3^2 + c1^2 c4`. Returns the first condition that fails.
    pub fn hurwitz(&self) -> Result<(), HurwitzFailure> {
        let [c1, c2, c3, c4] = self.0;
        let positive: [(&'static str, f64); 4] = [
            ("c1 > 0", c1),
            ("c2 > 0", c2),
            ("c3 > 0", c3),
            ("c4 > 0", c4),
        ];
        for (condition, c) in positive {
            if !(c.is_finite() && c > 0.0) {
                return Err(HurwitzFailure {
                    condition,
                    lhs: c,
                    rhs: 0.0,
                });
            }
        }
        if c1 * c2 <= c3 {
            return Err(HurwitzFailure {
                condition: "c1 c2 > c3",
                lhs: c1 * c2,
                rhs: c3,
            });
        }
        let lhs = c1 * c2 * c3;
        let rhs = c3 * c3 + c1 * c1 * c4;
        if lhs <= rhs {
            return Err(HurwitzFailure {
                condition: "c1 c2 c3 > c3^2 + c1^2 c4",
                lhs,
                rhs,
            });
        }
        Ok(())
    }

    /// The four roots, from the eigenvalues of the companion matrix. Complex roots come
    /// in exact conjugate pairs (real Schur form).
    pub fn roots(&self) -> [Complex<f64>; 4] {
        let [c1, c2, c3, c4] = self.0;
        #[rustfmt::skip]
        let companion = Matrix4::new(
            -c1, -c2, -c3, -c4,
            1.0, 0.0, 0.0, 0.0,
            0.0, 1.0, 0.0, 0.0,
            0.0, 0.0, 1.0, 0.0,
        );
        let eig = companion.complex_eigenvalues();
        [eig[0], eig[1], eig[2], eig[3]]
    }

    /// Evaluates the polynomial at a complex point.
    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        let [c1, c2, c3, c4] = self.0;
        (((s + c1) * s + c2) * s + c3) * s + c4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printed_observer_gains_fail_the_third_condition() {
        // docs/paper.md, The observer gains: G = (12, 27, 36, 81), 11664 < 12960.
        let err = GainPolynomial([12.0, 27.0, 36.0, 81.0])
            .hurwitz()
            .expect_err("printed gains are not Hurwitz");
        assert_eq!(err.condition, "c1 c2 c3 > c3^2 + c1^2 c4");
        assert_eq!(err.lhs, 11664.0);
        assert_eq!(err.rhs, 12960.0);
        let unstable = GainPolynomial([12.0, 27.0, 36.0, 81.0])
            .roots()
            .iter()
            .filter(|r| r.re > 0.0)
            .count();
        assert_eq!(unstable, 2, "Routh says two right-half-plane roots");
    }

    #[test]
    fn corrected_and_controller_gains_are_hurwitz() {
        assert_eq!(
            GainPolynomial::repeated_pole(3.0).0,
            [12.0, 54.0, 108.0, 81.0]
        );
        assert_eq!(
            GainPolynomial::repeated_pole(5.0).0,
            [20.0, 150.0, 500.0, 625.0]
        );
        assert!(GainPolynomial::repeated_pole(3.0).hurwitz().is_ok());
        assert!(GainPolynomial::repeated_pole(5.0).hurwitz().is_ok());
    }

    #[test]
    fn routh_agrees_with_roots_on_random_polynomials() {
        // Deterministic pseudo-random coefficients: Routh's verdict must match the roots'.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut agreed = 0;
        for _ in 0..2000 {
            let c = [
                next() * 20.0,
                next() * 100.0,
                next() * 200.0,
                next() * 200.0,
            ];
            let p = GainPolynomial(c);
            let max_re = p.roots().iter().map(|r| r.re).fold(f64::MIN, f64::max);
            // Skip near-marginal cases where root finding and Routh legitimately round apart.
            if max_re.abs() < 1e-6 {
                continue;
            }
            assert_eq!(p.hurwitz().is_ok(), max_re < 0.0, "coefficients {c:?}");
            for r in p.roots() {
                assert!(p.eval(r).norm() < 1e-6 * (1.0 + r.norm().powi(4)), "{c:?}");
            }
            agreed += 1;
        }
        assert!(agreed > 1900);
    }
}
