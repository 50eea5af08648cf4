//! Holding a point ([`super::TrajectorySpec::Hover`]).

use super::{FlatTrajectory, SpecCheck};
use crate::chain::FlatReference;

/// `point`, held for `duration` s.
#[derive(Debug, Clone, PartialEq)]
pub struct Hover {
    point: [f64; 3],
    duration: f64,
}

impl Hover {
    /// The hover of a spec; its fields' errors go to `check`.
    pub(super) fn from_spec(check: &mut SpecCheck, point: &[f64; 3], duration_s: &f64) -> Self {
        check.coordinates("point", point);
        check.positive("duration_s", *duration_s);
        Self {
            point: *point,
            duration: *duration_s,
        }
    }
}

impl FlatTrajectory for Hover {
    fn sample(&self, _t: f64) -> FlatReference {
        FlatReference::resting_at(self.point)
    }

    fn duration_s(&self) -> f64 {
        self.duration
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::assert_derivatives_match_central_differences;
    use super::super::{TrajectorySpec, MAX_COORDINATE_M};

    #[test]
    fn derivatives_match_central_differences() {
        assert_derivatives_match_central_differences(&TrajectorySpec::Hover {
            point: [0.5, 0.5, 2.0],
            duration_s: 5.0,
        });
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
}
