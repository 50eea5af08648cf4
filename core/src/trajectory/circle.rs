//! A horizontal circle with a smooth spin-up ([`super::TrajectorySpec::Circle`]).

use super::smooth_step::SmoothStep;
use super::{FlatTrajectory, SpecCheck, MAX_COORDINATE_M};
use crate::chain::FlatReference;

/// A circle with a smooth spin-up; see [`super::TrajectorySpec::Circle`].
#[derive(Debug, Clone, PartialEq)]
pub struct Circle {
    center: [f64; 3],
    radius: f64,
    omega: f64,
    spin_up: f64,
    duration: f64,
    step: SmoothStep,
}

impl Circle {
    /// The circle of a spec; its fields' errors go to `check`.
    pub(super) fn from_spec(
        check: &mut SpecCheck,
        center: &[f64; 2],
        radius_m: &f64,
        frequency_hz: &f64,
        altitude_m: &f64,
        spin_up_s: &f64,
        duration_s: &f64,
    ) -> Self {
        check.coordinates("center", center);
        check.within(
            "radius_m",
            *radius_m,
            f64::MIN_POSITIVE,
            MAX_COORDINATE_M,
            "m",
        );
        check.positive("frequency_hz", *frequency_hz);
        check.within(
            "altitude_m",
            *altitude_m,
            -MAX_COORDINATE_M,
            MAX_COORDINATE_M,
            "m",
        );
        check.positive("spin_up_s", *spin_up_s);
        check.positive("duration_s", *duration_s);
        Self {
            center: [center[0], center[1], *altitude_m],
            radius: *radius_m,
            omega: 2.0 * std::f64::consts::PI * frequency_hz,
            spin_up: *spin_up_s,
            duration: *duration_s,
            step: SmoothStep::new(),
        }
    }

    /// Phase and its derivatives to 4th order. The angular rate is
    /// `omega * beta(t / spin_up)` during spin-up, `omega` after.
    fn phase(&self, t: f64) -> [f64; 5] {
        if t <= 0.0 {
            return [0.0; 5];
        }
        let ts = self.spin_up;
        if t < ts {
            let s = t / ts;
            let b = self.step.eval(s);
            let area = self.step.area(s);
            [
                self.omega * ts * area,
                self.omega * b[0],
                self.omega * b[1] / ts,
                self.omega * b[2] / (ts * ts),
                self.omega * b[3] / (ts * ts * ts),
            ]
        } else {
            let area = self.step.area(1.0);
            [self.omega * (ts * area + t - ts), self.omega, 0.0, 0.0, 0.0]
        }
    }
}

impl FlatTrajectory for Circle {
    fn sample(&self, t: f64) -> FlatReference {
        let [p, p1, p2, p3, p4] = self.phase(t);
        // w = R e^{i p}; each derivative is (complex factor) * w (see the tests, which
        // check every order against a central difference).
        let factors: [(f64, f64); 5] = [
            (1.0, 0.0),
            (0.0, p1),
            (-p1 * p1, p2),
            (-3.0 * p1 * p2, p3 - p1.powi(3)),
            (
                p1.powi(4) - 3.0 * p2 * p2 - 4.0 * p1 * p3,
                p4 - 6.0 * p1 * p1 * p2,
            ),
        ];
        let (sin, cos) = p.sin_cos();
        let (wr, wi) = (self.radius * cos, self.radius * sin);
        let mut r = FlatReference::default();
        for (k, (fr, fi)) in factors.iter().enumerate() {
            r.axes[0][k] = fr * wr - fi * wi;
            r.axes[1][k] = fr * wi + fi * wr;
        }
        r.axes[0][0] += self.center[0];
        r.axes[1][0] += self.center[1];
        r.axes[2][0] = self.center[2];
        r
    }

    fn duration_s(&self) -> f64 {
        self.duration
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::assert_derivatives_match_central_differences;
    use super::super::TrajectorySpec;

    fn spun_up_in_three_seconds() -> TrajectorySpec {
        TrajectorySpec::Circle {
            center: [1.0, -1.0],
            radius_m: 2.0,
            frequency_hz: 0.2,
            altitude_m: 1.5,
            spin_up_s: 3.0,
            duration_s: 12.0,
        }
    }

    #[test]
    fn derivatives_match_central_differences() {
        assert_derivatives_match_central_differences(&spun_up_in_three_seconds());
    }

    #[test]
    fn circle_reaches_its_radius_and_rate() {
        let traj = spun_up_in_three_seconds()
            .build("trajectory")
            .expect("valid");
        let start = traj.sample(0.0);
        assert_eq!(start.derivative(0), [3.0, -1.0, 1.5]);
        assert_eq!(start.derivative(1), [0.0; 3]);
        let later = traj.sample(7.0);
        let p = later.derivative(0);
        let v = later.derivative(1);
        let radius = ((p[0] - 1.0).powi(2) + (p[1] + 1.0).powi(2)).sqrt();
        assert!((radius - 2.0).abs() < 1e-12);
        let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
        assert!((speed - 2.0 * 2.0 * std::f64::consts::PI * 0.2).abs() < 1e-9);
    }
}
