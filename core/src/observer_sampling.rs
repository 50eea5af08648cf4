//! How the high-gain observer is sampled: the two choices a scenario's `[observer]`
//! section names (`discretization`, `interval`). They are here, not in the estimator
//! that acts on them, so that what only labels a run by them (the sweep's figures)
//! needs no more than this crate.

use serde::{Deserialize, Serialize};

/// How the continuous observer is turned into a sampled one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Discretization {
    Discrete,
    Euler,
    HeldExp,
}

/// Which sample interval the observer's matrices are computed for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntervalPolicy {
    /// The interval between the sample times the frames carry (the default).
    Measured,
    /// Always the nominal period, whatever really passed (demonstration only).
    Nominal,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Section {
        discretization: Discretization,
        interval: IntervalPolicy,
    }

    /// The names the scenario files are written with, which the sweep's figures and
    /// tables are also named after.
    #[test]
    fn the_configuration_names_each_choice_in_kebab_case() {
        for (discretization, d) in [
            (Discretization::Discrete, "discrete"),
            (Discretization::Euler, "euler"),
            (Discretization::HeldExp, "held-exp"),
        ] {
            for (interval, i) in [
                (IntervalPolicy::Measured, "measured"),
                (IntervalPolicy::Nominal, "nominal"),
            ] {
                let section = Section {
                    discretization,
                    interval,
                };
                let text = format!("discretization = \"{d}\"\ninterval = \"{i}\"\n");
                assert_eq!(toml::to_string(&section).expect("writes"), text);
                assert_eq!(toml::from_str::<Section>(&text).expect("reads"), section);
            }
        }
        let snake = "discretization = \"held_exp\"\ninterval = \"measured\"\n";
        assert!(toml::from_str::<Section>(snake).is_err());
    }
}
