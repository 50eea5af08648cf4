//! The `[resolved]` section of a run's scenario file: every value the supervisor
//! derived from the scenario when it validated it, written once so that no process
//! derives it again.
//!
//! `supervisor run` writes the validated scenario to `<out>/scenario.toml` and appends
//! this section to it. A loop process (or a bridge taking one's place, in any language)
//! reads its periods, cycle count and initial conditions from here and nothing else:
//! the `[loop]` section and the trajectory's own duration are the supervisor's inputs,
//! not the processes'.

use serde::{Deserialize, Serialize};

use crate::clock::ns_to_s;
use crate::field::FieldErrors;

/// The run as the supervisor resolved it. Every field is in SI units or whole
/// nanoseconds; TOML keys are the field names.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResolvedRun {
    /// The control rate, Hz (`loop.rate_hz` of the scenario).
    pub rate_hz: f64,
    /// The control period in whole nanoseconds: `1e9 / rate_hz` rounded to the nearest
    /// integer. Every process counts time in these: cycle `k` samples at
    /// `k * period_ns`, and the period in seconds is `period_ns / 1e9` (see
    /// [`ResolvedRun::period_s`]).
    pub period_ns: u64,
    /// The run's length, s: `loop.duration_s` if the scenario gives one, else the
    /// trajectory's own duration.
    pub duration_s: f64,
    /// Control cycles in the run: `duration_s * rate_hz` rounded to the nearest
    /// integer, at least 1. The plant publishes measurements `0..cycles` and flags the
    /// last one final.
    pub cycles: u64,
    /// The thrust the controller's dynamic compensator starts from, N (the nominal or
    /// the true vehicle's hover thrust, as `controller.initial_thrust` chooses). It is
    /// also the thrust of the command the controller holds if its first estimate is
    /// already infeasible.
    pub initial_thrust_n: f64,
    /// Where the vehicle starts, at rest and level: the reference position at t = 0,
    /// `[x, y, z]` in m.
    pub initial_position_m: [f64; 3],
}

impl ResolvedRun {
    /// The control period in seconds, converted as every process converts time.
    pub fn period_s(&self) -> f64 {
        ns_to_s(self.period_ns)
    }

    /// The section as TOML, under its `[resolved]` header, to append to a scenario
    /// file (it holds no sub-tables, so it may follow any other section).
    pub fn to_toml_section(&self) -> String {
        #[derive(Serialize)]
        struct Section<'a> {
            resolved: &'a ResolvedRun,
        }
        // Numbers and an array of numbers cannot fail to serialize.
        toml::to_string(&Section { resolved: self })
            .unwrap_or_else(|e| format!("# cannot serialize [resolved]: {e}\n"))
    }

    /// Deserializes the section and checks it ([`ResolvedRun::validate`]), so that a
    /// bad value is reported as the file's: a process's view of the scenario file
    /// reads `[resolved]` with `#[serde(deserialize_with = "ResolvedRun::deserialize_checked")]`.
    pub fn deserialize_checked<'de, D: serde::Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Self, D::Error> {
        let run = Self::deserialize(deserializer)?;
        run.validate().map_err(serde::de::Error::custom)?;
        Ok(run)
    }

    /// Checks what a process relies on (the supervisor writes only values that pass;
    /// a hand-written file may not): every problem, each named `resolved.<field>`.
    pub fn validate(&self) -> Result<(), FieldErrors> {
        let mut errors = FieldErrors::default();
        errors.positive("resolved.rate_hz", self.rate_hz);
        if self.period_ns == 0 {
            errors.push(crate::FieldError::new(
                "resolved.period_ns",
                self.period_ns,
                "must be a whole number of nanoseconds >= 1",
            ));
        }
        errors.positive("resolved.duration_s", self.duration_s);
        if self.cycles == 0 {
            errors.push(crate::FieldError::new(
                "resolved.cycles",
                self.cycles,
                "must be a whole number of cycles >= 1",
            ));
        }
        errors.positive("resolved.initial_thrust_n", self.initial_thrust_n);
        errors.finite_all("resolved.initial_position_m", &self.initial_position_m);
        errors.into_result()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RUN: ResolvedRun = ResolvedRun {
        rate_hz: 3000.0,
        period_ns: 333_333,
        duration_s: 10.0,
        cycles: 30_000,
        initial_thrust_n: 0.1 + 0.2,
        initial_position_m: [0.0, -1.0 / 3.0, 1e-300],
    };

    #[derive(Deserialize)]
    struct Reader {
        resolved: ResolvedRun,
    }

    #[test]
    fn the_section_reads_back_to_the_bit() {
        let text = RUN.to_toml_section();
        assert!(text.starts_with("[resolved]\n"), "{text}");
        let back: Reader = toml::from_str(&text).expect("reads back");
        assert_eq!(back.resolved, RUN);
        assert_eq!(
            back.resolved.initial_thrust_n.to_bits(),
            RUN.initial_thrust_n.to_bits()
        );
        assert_eq!(RUN.period_s(), 333_333e-9);
    }

    #[test]
    fn validation_names_every_bad_field() {
        assert!(RUN.validate().is_ok());
        let bad = ResolvedRun {
            period_ns: 0,
            cycles: 0,
            initial_thrust_n: f64::NAN,
            initial_position_m: [0.0, f64::INFINITY, 0.0],
            ..RUN
        };
        let text = bad.validate().expect_err("refused").to_string();
        for field in [
            "resolved.period_ns",
            "resolved.cycles",
            "resolved.initial_thrust_n",
            "resolved.initial_position_m[1]",
        ] {
            assert!(text.contains(field), "{field}: {text}");
        }
    }
}
