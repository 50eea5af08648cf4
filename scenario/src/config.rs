//! The scenario configuration: one TOML schema (unknown keys rejected) and the
//! built-in presets. `supervisor config show PRESET` prints a preset in exactly the form
//! `--config FILE` reads back.

use controller::{ControllerConfig, FlightLimits, InitialThrust, PeakingGuard};
use estimator::adaptive::AdaptiveEps;
use estimator::ObserverConfig;
use plant::{NoiseConfig, PlantConfig};
use quadloop_core::config_file;
use quadloop_core::field::FieldErrors;
use quadloop_core::{GainPolynomial, TrajectorySpec, VehicleParams};
use serde::{Deserialize, Serialize};

/// A whole scenario: vehicle, plant, observer, controller, reference and loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// A label for the run's records (the preset's name for presets).
    pub name: String,
    /// The controller's nominal model of the vehicle.
    pub vehicle: VehicleParams,
    pub plant: PlantConfig,
    pub observer: ObserverConfig,
    pub controller: ControllerConfig,
    pub trajectory: TrajectorySpec,
    #[serde(rename = "loop")]
    pub run: LoopConfig,
    pub evaluation: EvaluationConfig,
    /// Deadlines and the failsafe policy of the multi-process loop.
    #[serde(default)]
    pub deadlines: timing::deadline::DeadlineConfig,
    /// Faults to inject into a multi-process run (`supervisor run`), besides any given
    /// with `--fault`.
    #[serde(default, skip_serializing_if = "FaultConfig::is_empty")]
    pub faults: FaultConfig,
    /// The `[resolved]` section a run appends to `<out>/scenario.toml`, so that a run's
    /// scenario file reads back as a configuration. A run derives it again from the
    /// sections above: the command line warns that it is ignored, and it is never
    /// written back from here.
    #[serde(default, skip_serializing)]
    pub resolved: Option<quadloop_core::ResolvedRun>,
}

/// The `[faults]` section: fault specs exactly as `--fault` takes them, e.g.
/// `inject = ["delay:estimator:3:every=100", "kill:plant:t=2.5"]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultConfig {
    #[serde(default)]
    pub inject: Vec<String>,
}

impl FaultConfig {
    pub fn is_empty(&self) -> bool {
        self.inject.is_empty()
    }

    /// Each spec must parse: the error names `faults.inject[i]`, the spec and the
    /// forms accepted.
    pub fn validate(&self, errors: &mut quadloop_core::field::FieldErrors) {
        for (i, spec) in self.inject.iter().enumerate() {
            if let Err(e) = bus::fault::Fault::parse(spec) {
                errors.push(quadloop_core::field::FieldError::new(
                    format!("faults.inject[{i}]"),
                    spec,
                    e.to_string(),
                ));
            }
        }
    }
}

/// The `[loop]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Run length, s; the trajectory's own duration when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
}

/// The `[evaluation]` section: how a run is judged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationConfig {
    /// Estimation errors are reported from this time on, s (the observer's transient
    /// and the start of the move are excluded).
    pub settle_s: f64,
    /// A run whose position error exceeds this has diverged, m.
    pub divergence_m: f64,
}

/// Names of the built-in presets, with one line each on what they are for.
pub const PRESETS: &[(&str, &str)] = &[
    ("paper", "the paper's scenario, corrected: G = (12, 54, 108, 81), eps = 0.005, +30% m and l, noise-free"),
    ("paper-as-printed", "the paper's printed observer gains G = (12, 27, 36, 81): refused by validation"),
    ("paper-minus-30", "the paper's scenario with -30% m and l"),
    ("nominal", "no parameter mismatch, no noise"),
    ("noisy", "the paper's scenario with 1 mm position noise and eps chosen from that noise level"),
    ("noisy-adaptive", "the paper's scenario with 1 mm position noise and eps chosen online from the noise it measures"),
];

/// The preset named `name`, or `None`.
pub fn preset(name: &str) -> Option<ScenarioConfig> {
    let mut c = paper();
    match name {
        "paper" => {}
        "paper-as-printed" => {
            c.observer.gains_g = GainPolynomial([12.0, 27.0, 36.0, 81.0]);
        }
        "paper-minus-30" => {
            c.plant.mass_scale = 0.7;
            c.plant.arm_scale = 0.7;
        }
        "nominal" => {
            c.plant.mass_scale = 1.0;
            c.plant.arm_scale = 1.0;
        }
        "noisy" => {
            let std_m = 1e-3;
            c.plant.noise.std_m = std_m;
            c.observer.eps = ObserverConfig::eps_for_noise(std_m);
        }
        "noisy-adaptive" => {
            c.plant.noise.std_m = 1e-3;
            c.observer.adaptive_eps = Some(AdaptiveEps::recommended());
        }
        _ => return None,
    }
    c.name = name.to_owned();
    Some(c)
}

/// The presets that fly: all but `paper-as-printed`, which exists to be refused.
pub fn flyable_presets() -> impl Iterator<Item = &'static str> {
    PRESETS
        .iter()
        .map(|(name, _)| *name)
        .filter(|name| *name != "paper-as-printed")
}

/// The list of preset names, for error messages.
pub fn preset_names() -> String {
    PRESETS
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

fn paper() -> ScenarioConfig {
    let trajectory = TrajectorySpec::paper();
    // Peaking-guard bounds: five times the reference's own maxima, never below a small
    // quadrotor's envelope (the floor decides for the gentle paper move).
    let saturation = trajectory
        .build("trajectory")
        .map(|t| PeakingGuard::for_trajectory(&t))
        .unwrap_or_else(|_| {
            PeakingGuard::from_trajectory([0.0; 5], 5.0, PeakingGuard::ENVELOPE_FLOOR)
        });
    ScenarioConfig {
        name: "paper".to_owned(),
        vehicle: VehicleParams::AR_DRONE,
        plant: PlantConfig {
            mass_scale: 1.3,
            arm_scale: 1.3,
            noise: NoiseConfig {
                std_m: 0.0,
                seed: 1,
            },
            ..PlantConfig::default()
        },
        observer: ObserverConfig::paper_corrected(),
        controller: ControllerConfig {
            gains_k: [625.0, 500.0, 150.0, 20.0],
            initial_thrust: InitialThrust::PlantHover,
            limits: FlightLimits::default(),
            saturation,
        },
        trajectory,
        run: LoopConfig {
            rate_hz: 1000.0,
            duration_s: None,
        },
        evaluation: EvaluationConfig {
            settle_s: 1.0,
            divergence_m: 5.0,
        },
        deadlines: timing::deadline::DeadlineConfig::default(),
        faults: FaultConfig::default(),
        resolved: None,
    }
}

/// Errors reading a configuration file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    #[error("cannot read configuration file {path}: {source}")]
    Read {
        path: String,
        source: config_file::ReadError,
    },
    #[error("configuration file {path} is not valid: {message}")]
    Parse { path: String, message: String },
    #[error("unknown preset `{name}`; the presets are: {known}")]
    UnknownPreset { name: String, known: String },
}

/// Parses a scenario from TOML text; `origin` names it in errors.
pub fn from_toml(text: &str, origin: &str) -> Result<ScenarioConfig, ConfigFileError> {
    let parse_error = |message: String| ConfigFileError::Parse {
        path: origin.to_owned(),
        message,
    };
    let table: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
    if let Some(deadlines) = table.get("deadlines").and_then(toml::Value::as_table) {
        for (old, new) in timing::deadline::REPLACED_KEYS {
            if let Some(value) = deadlines.get(old) {
                return Err(parse_error(format!(
                    "`deadlines.{old}` = {value} counts cycles and is no longer read; the failsafe counts time: use {new}"
                )));
            }
        }
    }
    if let Ok(read) = toml::from_str::<ScenarioConfig>(text) {
        let errors = arrays_read_short(&table, &read);
        if !errors.is_empty() {
            return Err(parse_error(errors.to_string()));
        }
    }
    table.try_into().map_err(|e| parse_error(e.to_string()))
}

/// The arrays of `table` longer or shorter than what `read` (the text as the parser
/// read it) holds: each named with the length its field takes.
fn arrays_read_short(table: &toml::Table, read: &ScenarioConfig) -> FieldErrors {
    let mut errors = FieldErrors::default();
    if let Ok(toml::Value::Table(back)) = toml::Value::try_from(read) {
        config_file::check_array_lengths(table, &back, "", &mut errors);
    }
    // `[resolved]` is read but never written back, so it is compared on its own.
    let given = table.get("resolved").and_then(toml::Value::as_table);
    let back = read.resolved.as_ref().map(toml::Value::try_from);
    if let (Some(given), Some(Ok(toml::Value::Table(back)))) = (given, back) {
        config_file::check_array_lengths(given, &back, "resolved", &mut errors);
    }
    errors
}

/// Reads a scenario file (a regular file of at most `config_file::MAX_BYTES`).
pub fn load(path: &std::path::Path) -> Result<ScenarioConfig, ConfigFileError> {
    let text = config_file::read_text(path).map_err(|source| ConfigFileError::Read {
        path: path.display().to_string(),
        source,
    })?;
    from_toml(&text, &path.display().to_string())
}

/// Looks a preset up by name.
pub fn load_preset(name: &str) -> Result<ScenarioConfig, ConfigFileError> {
    preset(name).ok_or_else(|| ConfigFileError::UnknownPreset {
        name: name.to_owned(),
        known: preset_names(),
    })
}

/// The scenario as TOML.
pub fn to_toml(config: &ScenarioConfig) -> String {
    // Serializing plain structs of numbers, strings and arrays cannot fail.
    toml::to_string(config).unwrap_or_else(|e| format!("# cannot serialize: {e}\n"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_round_trips_through_toml_unchanged() {
        for (name, _) in PRESETS {
            let config = preset(name).expect("preset exists");
            let text = to_toml(&config);
            let back = from_toml(&text, name).expect("reads back");
            assert_eq!(back, config, "{name}");
            assert_eq!(to_toml(&back), text, "{name}: second serialization differs");
        }
    }

    #[test]
    fn a_runs_scenario_file_reads_back_as_its_configuration() {
        let config = preset("paper").expect("preset exists");
        let scenario = crate::validate::validate(config.clone(), false).expect("valid");
        let text = format!(
            "{}\n{}",
            to_toml(&config),
            scenario.resolved().to_toml_section()
        );
        let back = from_toml(&text, "scenario.toml").expect("a run's file reads back");
        assert_eq!(back.resolved, Some(scenario.resolved()));
        assert_eq!(
            ScenarioConfig {
                resolved: None,
                ..back
            },
            config
        );
    }

    #[test]
    fn the_keys_that_counted_cycles_are_refused_naming_their_replacement() {
        let text = to_toml(&preset("paper").expect("preset"));
        for (old, value, new) in [
            ("failsafe_consecutive_misses", "10", "failsafe_stale_ms"),
            ("judge_from_cycle", "10", "warmup_ms"),
        ] {
            let text = text.replace("[deadlines]\n", &format!("[deadlines]\n{old} = {value}\n"));
            let err = from_toml(&text, "old.toml")
                .expect_err("refused")
                .to_string();
            assert!(
                err.contains("old.toml") && err.contains(old) && err.contains(new),
                "{err}"
            );
        }
    }

    #[test]
    fn an_array_too_long_is_refused_like_one_too_short_naming_the_length() {
        let text = to_toml(&preset("paper").expect("preset"));
        for (given, field, expected) in [
            (
                "gains_g = [12, 54, 108, 81, \"junk\", true]",
                "observer.gains_g",
                "must have exactly 4 elements, not 6",
            ),
            (
                "inertia_scale = [1.0, 1.0, 1.0, 1.0]",
                "plant.inertia_scale",
                "must have exactly 3 elements, not 4",
            ),
            (
                "stage_budget_periods = [0.3, 0.3, 0.3, 0.1]",
                "deadlines.stage_budget_periods",
                "must have exactly 3 elements, not 4",
            ),
            // The tagged trajectory is read through serde's buffer, which refuses it.
            (
                "to = [6.0, 5.0, 0.0, 1.0]",
                "trajectory",
                "invalid length 4, expected 3 elements",
            ),
        ] {
            let key = given.split(" = ").next().expect("key");
            let line = text
                .lines()
                .find(|l| l.starts_with(&format!("{key} = ")))
                .expect("the preset has the key");
            let err = from_toml(&text.replace(line, given), "long.toml")
                .expect_err("refused")
                .to_string();
            assert!(
                err.contains("long.toml")
                    && err.contains(&format!("`{field}`"))
                    && err.contains(expected),
                "{err}"
            );
        }
        let short = text.replace(
            "gains_g = [12.0, 54.0, 108.0, 81.0]",
            "gains_g = [12.0, 54.0, 108.0]",
        );
        let err = from_toml(&short, "short.toml")
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("observer.gains_g") && err.contains("length 4"),
            "{err}"
        );
        let resolved = format!(
            "{text}\n[resolved]\nrate_hz = 1000.0\nperiod_ns = 1000000\nduration_s = 10.0\ncycles = 10000\ninitial_thrust_n = 5.1\ninitial_position_m = [0.0, 0.0, 0.0, 9.0]\n"
        );
        let err = from_toml(&resolved, "run.toml")
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("`resolved.initial_position_m`")
                && err.contains("exactly 3 elements, not 4"),
            "{err}"
        );
    }

    #[test]
    fn a_configuration_file_must_be_a_regular_file_of_bounded_size() {
        let err = load(std::path::Path::new("/dev/zero"))
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("/dev/zero") && err.contains("not a regular file"),
            "{err}"
        );
    }

    #[test]
    fn unknown_keys_are_rejected_with_their_name() {
        let mut text = to_toml(&preset("paper").expect("preset"));
        text = text.replace("[observer]\n", "[observer]\nepsilon = 0.1\n");
        let err = from_toml(&text, "test.toml")
            .expect_err("unknown key")
            .to_string();
        assert!(err.contains("epsilon"), "{err}");
        let text = to_toml(&preset("paper").expect("preset")).replace(
            "kind = \"rest-to-rest\"",
            "kind = \"rest-to-rest\"\nspeed = 3",
        );
        let err = from_toml(&text, "test.toml")
            .expect_err("unknown key")
            .to_string();
        assert!(err.contains("speed"), "{err}");
    }

    #[test]
    fn noisy_preset_takes_eps_from_its_noise() {
        let c = preset("noisy").expect("preset");
        assert_eq!(c.plant.noise.std_m, 1e-3);
        assert!((c.observer.eps - 0.1).abs() < 1e-12);
        let paper = preset("paper").expect("preset");
        assert_eq!(paper.plant.noise.std_m, 0.0);
        assert_eq!(paper.observer.eps, 0.005);
        assert_eq!(paper.observer.gains_g.0, [12.0, 54.0, 108.0, 81.0]);
    }

    #[test]
    fn unknown_preset_lists_the_known_ones() {
        let err = load_preset("papr").expect_err("unknown").to_string();
        assert!(
            err.contains("papr") && err.contains("paper-as-printed"),
            "{err}"
        );
    }
}
