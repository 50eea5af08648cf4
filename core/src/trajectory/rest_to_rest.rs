//! The paper's rest-to-rest move ([`super::TrajectorySpec::RestToRest`]).

use super::smooth_step::SmoothStep;
use super::{FlatTrajectory, SpecCheck};
use crate::chain::FlatReference;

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

    /// The move of a spec, starting at 0; its fields' errors go to `check`.
    pub(super) fn from_spec(
        check: &mut SpecCheck,
        from: &[f64; 3],
        to: &[f64; 3],
        duration_s: &f64,
    ) -> Self {
        check.coordinates("from", from);
        check.coordinates("to", to);
        check.positive("duration_s", *duration_s);
        Self::new(*from, *to, 0.0, *duration_s)
    }

    /// When the move ends, s: the time its successor in a chain of moves starts.
    pub(super) fn end(&self) -> f64 {
        self.start + self.duration
    }
}

impl FlatTrajectory for RestToRest {
    fn sample(&self, t: f64) -> FlatReference {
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

    /// The move's own duration: a move that starts later (a segment of
    /// [`super::Waypoints`]) still reports only how long it lasts.
    fn duration_s(&self) -> f64 {
        self.duration
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::assert_derivatives_match_central_differences;
    use super::super::TrajectorySpec;

    #[test]
    fn derivatives_match_central_differences() {
        assert_derivatives_match_central_differences(&TrajectorySpec::paper());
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
}
