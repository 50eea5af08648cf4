//! Reference trajectories with analytic time derivatives up to 4th order (snap), which
//! the 4th-order outer loop needs.
//!
//! [`TrajectorySpec`] is the configuration form (serde); [`Trajectory`] is the built,
//! validated form whose [`Trajectory::sample`] neither allocates nor fails.
//!
//! Each kind lives in its own file: its built form (a struct implementing
//! [`FlatTrajectory`]), the check of its fields (`from_spec`) and its tests. This file
//! holds what the kinds share and their registration, the `trajectory_kinds!` list,
//! from which the spec's variants, [`Trajectory`]'s variants and the dispatch between
//! them are generated. Adding a kind `Spiral` takes a file `spiral.rs` with
//!
//! - `pub struct Spiral`, implementing [`FlatTrajectory`];
//! - `impl Spiral { pub(super) fn from_spec(check: &mut SpecCheck, ...) -> Self }`, taking
//!   a reference to each of its fields in the order the list declares them, and building
//!   the kind whatever the check found (the errors, not the value, reach the caller);
//!
//! and, here, `mod spiral;` with `pub use spiral::Spiral;` and one entry in the
//! list: `Spiral { ...its fields... }`, which is also its TOML form
//! (`kind = "spiral"`).
//!
//! The fields are listed here rather than in the kind's file because they are the
//! fields of a [`TrajectorySpec`] variant (other crates write
//! `TrajectorySpec::RestToRest { .. }`), and an enum's variants are declared in one
//! place. The `mod` lines stay outside the macro so that rustfmt, which does not
//! follow modules declared inside one, still formats the kinds' files.

use serde::{Deserialize, Serialize};

use crate::chain::FlatReference;
use crate::field::{FieldError, FieldErrors};

mod circle;
mod hover;
mod rest_to_rest;
mod smooth_step;
mod waypoints;

pub use circle::Circle;
pub use hover::Hover;
pub use rest_to_rest::RestToRest;
pub use waypoints::Waypoints;

/// What every kind of trajectory gives once built.
pub trait FlatTrajectory {
    /// Position and derivatives to snap at time `t` (s). Before the start the
    /// trajectory rests at its first point; after its end, at its last.
    fn sample(&self, t: f64) -> FlatReference;

    /// How long the trajectory lasts, s.
    fn duration_s(&self) -> f64;
}

/// Declares the trajectory kinds: each entry is a spec variant with its fields, named
/// as the struct of the same name in this module that it builds. One list, so that a
/// kind cannot be in the configuration without being in the dispatch, or the reverse.
macro_rules! trajectory_kinds {
    ($(
        $(#[$attr:meta])*
        $kind:ident { $($(#[$field_attr:meta])* $field:ident: $type:ty),* $(,)? }
    ),* $(,)?) => {
        /// A trajectory as written in the configuration file.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
        pub enum TrajectorySpec {
            $($(#[$attr])* $kind { $($(#[$field_attr])* $field: $type),* },)*
        }

        /// A built trajectory, ready to sample.
        #[derive(Debug, Clone, PartialEq)]
        pub enum Trajectory {
            $($kind($kind),)*
        }

        impl TrajectorySpec {
            /// Checks the fields and builds the sampled form.
            pub fn build(&self, prefix: &str) -> Result<Trajectory, FieldErrors> {
                let mut check = SpecCheck::new(prefix);
                let built = match self {
                    $(Self::$kind { $($field),* } => {
                        Trajectory::$kind($kind::from_spec(&mut check, $($field),*))
                    })*
                };
                check.errors.into_result().map(|()| built)
            }
        }

        impl Trajectory {
            /// Position and derivatives to snap at time `t` (s). Before the start the
            /// trajectory rests at its first point; after its end, at its last.
            pub fn sample(&self, t: f64) -> FlatReference {
                match self {
                    $(Self::$kind(k) => k.sample(t),)*
                }
            }

            /// How long the trajectory lasts, s.
            pub fn duration_s(&self) -> f64 {
                match self {
                    $(Self::$kind(k) => k.duration_s(),)*
                }
            }
        }
    };
}

trajectory_kinds! {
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
/// fuzzing, scenario/tests/config_fuzz.rs).
pub const MAX_COORDINATE_M: f64 = 1e6;

/// The check of one spec's fields: every error found, each field named under the
/// spec's prefix, so that one pass reports every problem at once.
struct SpecCheck<'a> {
    prefix: &'a str,
    errors: FieldErrors,
}

impl<'a> SpecCheck<'a> {
    fn new(prefix: &'a str) -> Self {
        Self {
            prefix,
            errors: FieldErrors::default(),
        }
    }

    /// The full name of the spec's field `name` (`points[1]` under `trajectory`:
    /// `trajectory.points[1]`).
    fn field(&self, name: &str) -> String {
        format!("{}.{name}", self.prefix)
    }

    fn push(&mut self, error: FieldError) {
        self.errors.push(error);
    }

    /// See [`FieldErrors::positive`].
    fn positive(&mut self, name: &str, value: f64) {
        let field = self.field(name);
        self.errors.positive(&field, value);
    }

    /// See [`FieldErrors::within`].
    fn within(&mut self, name: &str, value: f64, low: f64, high: f64, unit: &str) {
        let field = self.field(name);
        self.errors.within(&field, value, low, high, unit);
    }

    /// Every coordinate of `values` finite and at most [`MAX_COORDINATE_M`] from the
    /// origin.
    fn coordinates(&mut self, name: &str, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            self.within(
                &format!("{name}[{i}]"),
                *v,
                -MAX_COORDINATE_M,
                MAX_COORDINATE_M,
                "m",
            );
        }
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
}

impl Trajectory {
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

impl FlatTrajectory for Trajectory {
    fn sample(&self, t: f64) -> FlatReference {
        Trajectory::sample(self, t)
    }

    fn duration_s(&self) -> f64 {
        Trajectory::duration_s(self)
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

/// What the kinds' tests share.
#[cfg(test)]
mod testing {
    use super::TrajectorySpec;

    /// Every derivative `spec`'s trajectory gives (orders 1 to 4, every axis) matches
    /// the central difference of the order below it, at 199 times across its duration.
    pub(super) fn assert_derivatives_match_central_differences(spec: &TrajectorySpec) {
        let h = 1e-4;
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
