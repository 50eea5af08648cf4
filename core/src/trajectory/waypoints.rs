//! A chain of rest-to-rest moves ([`super::TrajectorySpec::Waypoints`]).

use super::{FlatTrajectory, RestToRest, SpecCheck};
use crate::chain::FlatReference;
use crate::field::FieldError;

/// Rest-to-rest moves one after the other, each starting where and when the one
/// before ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Waypoints {
    segments: Vec<RestToRest>,
}

impl Waypoints {
    /// The chain of a spec; its fields' errors go to `check`.
    pub(super) fn from_spec(
        check: &mut SpecCheck,
        points: &[[f64; 3]],
        durations_s: &[f64],
    ) -> Self {
        if points.len() < 2 {
            check.push(FieldError::new(
                check.field("points"),
                points,
                "needs at least two points",
            ));
        }
        if durations_s.len() + 1 != points.len() {
            check.push(FieldError::new(
                check.field("durations_s"),
                durations_s,
                format!(
                    "needs one duration per segment: {} for {} points",
                    points.len().saturating_sub(1),
                    points.len()
                ),
            ));
        }
        for (i, p) in points.iter().enumerate() {
            check.coordinates(&format!("points[{i}]"), p);
        }
        for (i, d) in durations_s.iter().enumerate() {
            check.positive(&format!("durations_s[{i}]"), *d);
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
        Self { segments }
    }
}

impl FlatTrajectory for Waypoints {
    fn sample(&self, t: f64) -> FlatReference {
        let segments = &self.segments;
        let index = segments
            .iter()
            .position(|s| t < s.end())
            .unwrap_or(segments.len().saturating_sub(1));
        segments.get(index).map(|s| s.sample(t)).unwrap_or_default()
    }

    fn duration_s(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.end())
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::assert_derivatives_match_central_differences;
    use super::super::TrajectorySpec;

    fn three_points() -> TrajectorySpec {
        TrajectorySpec::Waypoints {
            points: vec![[0.0, 0.0, 1.0], [2.0, 0.0, 1.5], [2.0, 3.0, 1.0]],
            durations_s: vec![4.0, 5.0],
        }
    }

    #[test]
    fn derivatives_match_central_differences() {
        assert_derivatives_match_central_differences(&three_points());
    }

    #[test]
    fn waypoints_pass_through_every_point_at_rest() {
        let spec = &three_points();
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
