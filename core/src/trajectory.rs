//! Reference trajectories with analytic time derivatives up to 4th order (snap), which
//! the 4th-order outer loop needs.
//!
//! [`TrajectorySpec`] is the configuration form (serde); [`Trajectory`] is the built,
//! validated form whose [`Trajectory::sample`] neither allocates nor fails.

use serde::{Deserialize, Serialize};

use crate::chain::FlatReference;
use crate::field::{FieldError, FieldErrors};

/// A trajectory as written in the configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrajectorySpec {
    /// The paper's degree-8 Bezier rest-to-rest move (docs/paper.md, The reference trajectory).
    RestToRest {
        from: [f64; 3],
        to: [f64; 3],
        duration_s: f64,
    },
    /// A chain of rest-to-rest moves through `points`, segment i lasting `durations_s[i]`.
    Waypoints {
        points: Vec<[f64; 3]>,
        durations_s: Vec<f64>,
    },
    /// A horizontal circle started from rest at `center + (radius, 0)` at `altitude_m`,
    /// whose angular rate ramps smoothly from 0 to `2 pi frequency_hz` over `spin_up_s`.
    Circle {
        center: [f64; 2],
        radius_m: f64,
        frequency_hz: f64,
        altitude_m: f64,
        spin_up_s: f64,
        duration_s: f64,
    },
    /// Hold `point`.
    Hover { point: [f64; 3], duration_s: f64 },
}

/// The largest coordinate of a reference, m: a thousand kilometres, where a double
/// still resolves 1e-10 m. Far beyond it the tracking error is lost to rounding, and at
/// 1e300 m the controller's numbers leave the floats in the first cycle (found by
/// fuzzing, supervisor/tests/config_fuzz.rs).
pub const MAX_COORDINATE_M: f64 = 1e6;

/// Every coordinate of `values` finite and at most [`MAX_COORDINATE_M`] from the origin.
fn coordinates(errors: &mut FieldErrors, field: &str, values: &[f64]) {
    for (i, v) in values.iter().enumerate() {
        errors.within(
            &format!("{field}[{i}]"),
            *v,
            -MAX_COORDINATE_M,
            MAX_COORDINATE_M,
            "m",
        );
    }
}

impl TrajectorySpec {
    /// The paper's scenario: (0, 0, 0) to (6, 5, 0) in 10 s.
    pub fn paper() -> Self {
        Self::RestToRest {
            from: [0.0; 3],
            to: [6.0, 5.0, 0.0],
            duration_s: 10.0,
        }
    }

    /// Checks the fields and builds the sampled form.
    pub fn build(&self, prefix: &str) -> Result<Trajectory, FieldErrors> {
        let mut errors = FieldErrors::default();
        let field = |name: &str| format!("{prefix}.{name}");
        let built = match self {
            Self::RestToRest {
                from,
                to,
                duration_s,
            } => {
                coordinates(&mut errors, &field("from"), from);
                coordinates(&mut errors, &field("to"), to);
                errors.positive(&field("duration_s"), *duration_s);
                Trajectory::RestToRest(RestToRest::new(*from, *to, 0.0, *duration_s))
            }
            Self::Waypoints {
                points,
                durations_s,
            } => {
                if points.len() < 2 {
                    errors.push(FieldError::new(
                        field("points"),
                        points,
                        "needs at least two points",
                    ));
                }
                if durations_s.len() + 1 != points.len() {
                    errors.push(FieldError::new(
                        field("durations_s"),
                        durations_s,
                        format!(
                            "needs one duration per segment: {} for {} points",
                            points.len().saturating_sub(1),
                            points.len()
                        ),
                    ));
                }
                for (i, p) in points.iter().enumerate() {
                    coordinates(&mut errors, &format!("{prefix}.points[{i}]"), p);
                }
                for (i, d) in durations_s.iter().enumerate() {
                    errors.positive(&format!("{prefix}.durations_s[{i}]"), *d);
                }
                let mut start = 0.0;
                let segments = points
                    .windows(2)
                    .zip(durations_s)
                    .map(|(pair, &d)| {
                        let s = RestToRest::new(pair[0], pair[1], start, d);
                        start += d;
                        s
                    })
                    .collect();
                Trajectory::Waypoints(segments)
            }
            Self::Circle {
                center,
                radius_m,
                frequency_hz,
                altitude_m,
                spin_up_s,
                duration_s,
            } => {
                coordinates(&mut errors, &field("center"), center);
                errors.within(
                    &field("radius_m"),
                    *radius_m,
                    f64::MIN_POSITIVE,
                    MAX_COORDINATE_M,
                    "m",
                );
                errors.positive(&field("frequency_hz"), *frequency_hz);
                errors.within(
                    &field("altitude_m"),
                    *altitude_m,
                    -MAX_COORDINATE_M,
                    MAX_COORDINATE_M,
                    "m",
                );
                errors.positive(&field("spin_up_s"), *spin_up_s);
                errors.positive(&field("duration_s"), *duration_s);
                Trajectory::Circle(Circle {
                    center: [center[0], center[1], *altitude_m],
                    radius: *radius_m,
                    omega: 2.0 * std::f64::consts::PI * frequency_hz,
                    spin_up: *spin_up_s,
                    duration: *duration_s,
                    step: SmoothStep::new(),
                })
            }
            Self::Hover { point, duration_s } => {
                coordinates(&mut errors, &field("point"), point);
                errors.positive(&field("duration_s"), *duration_s);
                Trajectory::Hover {
                    point: *point,
                    duration: *duration_s,
                }
            }
        };
        errors.into_result().map(|()| built)
    }
}

/// A built trajectory, ready to sample.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    RestToRest(RestToRest),
    Waypoints(Vec<RestToRest>),
    Circle(Circle),
    Hover { point: [f64; 3], duration: f64 },
}

impl Trajectory {
    /// Position and derivatives to snap at time `t` (s). Before the start the
    /// trajectory rests at its first point; after its end, at its last.
    pub fn sample(&self, t: f64) -> FlatReference {
        match self {
            Self::RestToRest(s) => s.sample(t),
            Self::Waypoints(segments) => {
                let index = segments
                    .iter()
                    .position(|s| t < s.start + s.duration)
                    .unwrap_or(segments.len().saturating_sub(1));
                segments.get(index).map(|s| s.sample(t)).unwrap_or_default()
            }
            Self::Circle(c) => c.sample(t),
            Self::Hover { point, .. } => FlatReference::resting_at(*point),
        }
    }

    /// How long the trajectory lasts, s.
    pub fn duration_s(&self) -> f64 {
        match self {
            Self::RestToRest(s) => s.duration,
            Self::Waypoints(segments) => segments.last().map_or(0.0, |s| s.start + s.duration),
            Self::Circle(c) => c.duration,
            Self::Hover { duration, .. } => *duration,
        }
    }

    /// Largest magnitude of each derivative order (0..=4), over all axes, sampled every
    /// `step_s` over `[0, duration]`.
    pub fn max_abs_derivatives(&self, duration_s: f64, step_s: f64) -> [f64; 5] {
        let mut max = [0.0f64; 5];
        let n = (duration_s / step_s).ceil() as usize;
        for i in 0..=n {
            let r = self.sample((i as f64 * step_s).min(duration_s));
            for axis in &r.axes {
                for (m, v) in max.iter_mut().zip(axis) {
                    *m = m.max(v.abs());
                }
            }
        }
        max
    }
}

impl FlatReference {
    /// A reference resting at `point`.
    pub fn resting_at(point: [f64; 3]) -> Self {
        let mut r = Self::default();
        for (axis, p) in r.axes.iter_mut().zip(point) {
            axis[0] = p;
        }
        r
    }
}

/// The degree-8 Bezier smooth step `beta(s)` on `[0, 1]` with control values
/// `[0, 0, 0, 0, 1/2, 1, 1, 1, 1]`: zero velocity, acceleration and jerk at both ends
/// (docs/paper.md, The reference trajectory). Held in power basis with the coefficients of its first four
/// derivatives and of its antiderivative precomputed, so a sample is five Horner loops.
#[derive(Debug, Clone, PartialEq)]
struct SmoothStep {
    /// `derivatives[k][i]`: coefficient of `s^i` in the k-th derivative of `beta`.
    derivatives: [[f64; 9]; 5],
    /// Antiderivative of `beta`, zero at 0.
    integral: [f64; 10],
}

impl SmoothStep {
    fn new() -> Self {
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
    fn eval(&self, s: f64) -> [f64; 5] {
        self.derivatives.map(|c| horner(&c, s))
    }

    /// The integral of `beta` from 0 to `s`.
    fn area(&self, s: f64) -> f64 {
        horner(&self.integral, s)
    }
}

fn horner<const N: usize>(coefficients: &[f64; N], s: f64) -> f64 {
    coefficients.iter().rev().fold(0.0, |acc, c| acc * s + c)
}

/// A rest-to-rest move from `from` to `to`, starting at `start` and lasting `duration`.
#[derive(Debug, Clone, PartialEq)]
pub struct RestToRest {
    from: [f64; 3],
    to: [f64; 3],
    start: f64,
    duration: f64,
    step: SmoothStep,
}

impl RestToRest {
    pub fn new(from: [f64; 3], to: [f64; 3], start: f64, duration: f64) -> Self {
        Self {
            from,
            to,
            start,
            duration,
            step: SmoothStep::new(),
        }
    }

    pub fn sample(&self, t: f64) -> FlatReference {
        let s = ((t - self.start) / self.duration).clamp(0.0, 1.0);
        // Right-continuous: at the start the snap is already the move's (the command
        // held over the first period needs it), at the end it is already zero.
        let inside = t >= self.start && t < self.start + self.duration;
        let beta = self.step.eval(s);
        let mut r = FlatReference::default();
        for axis in 0..3 {
            let delta = self.to[axis] - self.from[axis];
            r.axes[axis][0] = self.from[axis] + delta * beta[0];
            if inside {
                for k in 1..5 {
                    r.axes[axis][k] = delta * beta[k] / self.duration.powi(k as i32);
                }
            }
        }
        r
    }
}

/// A circle with a smooth spin-up; see [`TrajectorySpec::Circle`].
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

    pub fn sample(&self, t: f64) -> FlatReference {
        let [p, p1, p2, p3, p4] = self.phase(t);
        // w = R e^{i p}; each derivative is (complex factor) * w (see the module tests).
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
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_specs() -> Vec<TrajectorySpec> {
        vec![
            TrajectorySpec::paper(),
            TrajectorySpec::Waypoints {
                points: vec![[0.0, 0.0, 1.0], [2.0, 0.0, 1.5], [2.0, 3.0, 1.0]],
                durations_s: vec![4.0, 5.0],
            },
            TrajectorySpec::Circle {
                center: [1.0, -1.0],
                radius_m: 2.0,
                frequency_hz: 0.2,
                altitude_m: 1.5,
                spin_up_s: 3.0,
                duration_s: 12.0,
            },
            TrajectorySpec::Hover {
                point: [0.5, 0.5, 2.0],
                duration_s: 5.0,
            },
        ]
    }

    /// Found by fuzzing: a hover at x = 1e300 m passed, then the controller's numbers
    /// left the floats in the first cycle.
    #[test]
    fn a_reference_beyond_a_thousand_kilometres_is_refused_naming_the_coordinate() {
        let spec = TrajectorySpec::Hover {
            point: [1e300, 0.0, 1.0],
            duration_s: 2.0,
        };
        let text = spec.build("trajectory").expect_err("refused").to_string();
        assert!(
            text.contains("`trajectory.point[0]` = 1e300")
                && text.contains("must be a finite number in [-1e6, 1e6] m"),
            "{text}"
        );
        let at_the_bound = TrajectorySpec::Hover {
            point: [MAX_COORDINATE_M, -MAX_COORDINATE_M, 1.0],
            duration_s: 2.0,
        };
        assert!(at_the_bound.build("trajectory").is_ok());
    }

    #[test]
    fn derivatives_match_central_differences() {
        let h = 1e-4;
        for spec in all_specs() {
            let traj = spec.build("trajectory").expect("valid spec");
            let duration = traj.duration_s();
            for i in 1..200 {
                let t = duration * i as f64 / 200.0 + 0.0123;
                let (lo, mid, hi) = (traj.sample(t - h), traj.sample(t), traj.sample(t + h));
                for axis in 0..3 {
                    for k in 1..5 {
                        let fd = (hi.axes[axis][k - 1] - lo.axes[axis][k - 1]) / (2.0 * h);
                        let exact = mid.axes[axis][k];
                        let scale = 1.0 + exact.abs();
                        assert!(
                            (fd - exact).abs() < 1e-5 * scale,
                            "{spec:?} t={t} axis {axis} order {k}: fd {fd} exact {exact}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn paper_move_is_rest_to_rest_with_zero_jerk_at_both_ends() {
        let traj = TrajectorySpec::paper().build("trajectory").expect("valid");
        let start = traj.sample(0.0);
        let end = traj.sample(10.0);
        assert_eq!(start.derivative(0), [0.0, 0.0, 0.0]);
        for k in 1..4 {
            assert_eq!(start.derivative(k), [0.0; 3]);
            assert_eq!(end.derivative(k), [0.0; 3]);
        }
        let p = end.derivative(0);
        assert!((p[0] - 6.0).abs() < 1e-12 && (p[1] - 5.0).abs() < 1e-12);
        // Jerk is continuous at the start: it grows linearly from zero (snap jumps, but
        // the chain state the controller starts from is exactly at rest).
        let jerk_x = |t: f64| traj.sample(t).derivative(3)[0];
        assert!(jerk_x(1e-3) > 0.0);
        let ratio = jerk_x(2e-3) / jerk_x(1e-3);
        assert!((ratio - 2.0).abs() < 1e-2, "jerk ratio {ratio}");
        // Midway the move is half done (symmetric control points).
        let mid = traj.sample(5.0).derivative(0);
        assert!((mid[0] - 3.0).abs() < 1e-12 && (mid[1] - 2.5).abs() < 1e-12);
    }

    #[test]
    fn waypoints_pass_through_every_point_at_rest() {
        let spec = &all_specs()[1];
        let traj = spec.build("trajectory").expect("valid");
        for (t, p) in [
            (0.0, [0.0, 0.0, 1.0]),
            (4.0, [2.0, 0.0, 1.5]),
            (9.0, [2.0, 3.0, 1.0]),
        ] {
            let r = traj.sample(t);
            for axis in 0..3 {
                assert!((r.axes[axis][0] - p[axis]).abs() < 1e-12);
                assert!(r.axes[axis][1].abs() < 1e-12);
            }
        }
    }

    #[test]
    fn circle_reaches_its_radius_and_rate() {
        let traj = all_specs()[2].build("trajectory").expect("valid");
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

    #[test]
    fn bad_fields_are_named() {
        let spec = TrajectorySpec::Waypoints {
            points: vec![[0.0, 0.0, 0.0], [1.0, f64::INFINITY, 0.0]],
            durations_s: vec![0.0, 1.0],
        };
        let errors = spec.build("trajectory").expect_err("invalid");
        let text = errors.to_string();
        assert!(text.contains("trajectory.durations_s"), "{text}");
        assert!(text.contains("trajectory.points[1][1]"), "{text}");
        assert!(text.contains("trajectory.durations_s[0]` = 0.0"), "{text}");
    }
}
