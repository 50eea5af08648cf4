//! Reading a scenario file into one process's view of it.
//!
//! The supervisor validates the whole scenario and writes it, with the values it
//! derived in its `[resolved]` section ([`crate::resolved::ResolvedRun`]), to the run's
//! `scenario.toml`. Each process reads that file once, into one struct of the sections
//! it uses (the plant's `PlantScenario { vehicle, plant, resolved }`, ...), each section
//! into the type that owns it, so a section's schema is defined once, next to the code
//! that uses it. Sections the struct does not name are ignored; `[resolved]` is read
//! with [`ResolvedRun::deserialize_checked`](crate::resolved::ResolvedRun::deserialize_checked),
//! so that a bad value there is reported like any other of the file.

use std::path::Path;

use serde::de::DeserializeOwned;

/// Why a scenario file could not be read into a process's view of it.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioFileError {
    #[error("cannot read scenario {origin}: {message}")]
    Unreadable { origin: String, message: String },
    /// Not TOML, or a section or field missing or of the wrong form: the message is
    /// the TOML parser's, which names the field and shows its line.
    #[error("scenario {origin}: {message}")]
    Invalid { origin: String, message: String },
}

/// Parses `text` into `T`; `origin` names the text in errors.
pub fn parse<T: DeserializeOwned>(text: &str, origin: &str) -> Result<T, ScenarioFileError> {
    toml::from_str(text).map_err(|e| ScenarioFileError::Invalid {
        origin: origin.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })
}

/// Reads the scenario file at `path` into `T` (what each process starts with).
pub fn read<T: DeserializeOwned>(path: &Path) -> Result<T, ScenarioFileError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ScenarioFileError::Unreadable {
        origin: origin.clone(),
        message: e.to_string(),
    })?;
    parse(&text, &origin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resolved::ResolvedRun;
    use crate::VehicleParams;

    /// A process's view: two sections of a file that has more.
    #[derive(Debug, serde::Deserialize)]
    struct View {
        vehicle: VehicleParams,
        #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
        resolved: ResolvedRun,
    }

    const VEHICLE: &str = "[vehicle]\nmass_kg = 0.4\narm_m = 0.3\nix_kgm2 = 0.003\niy_kgm2 = 0.003\niz_kgm2 = 0.006\ngravity_mps2 = 9.81\n";
    const RESOLVED: &str = "[resolved]\nrate_hz = 500.0\nperiod_ns = 2000000\nduration_s = 1.0\ncycles = 500\ninitial_thrust_n = 4.0\ninitial_position_m = [0.0, 0.0, 1.0]\n";

    fn message(text: &str) -> String {
        parse::<View>(text, "test.toml")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    }

    #[test]
    fn a_view_reads_its_sections_into_their_own_types() {
        let text = format!("name = \"x\"\n{VEHICLE}[loop]\nrate_hz = 500.0\n{RESOLVED}");
        let view: View = parse(&text, "test.toml").expect("reads");
        assert_eq!(view.vehicle, VehicleParams::AR_DRONE);
        assert_eq!(view.resolved.period_ns, 2_000_000);
        assert_eq!(view.resolved.cycles, 500);
    }

    #[test]
    fn a_missing_section_or_bad_field_is_named_with_the_file() {
        let err = message(VEHICLE);
        assert!(err.starts_with("scenario test.toml: "), "{err}");
        assert!(err.contains("resolved"), "{err}");
        let err = message(&format!("{}{RESOLVED}", VEHICLE.replace("mass_kg", "mass")));
        assert!(err.contains("mass"), "{err}");
        let err = message(&format!("{VEHICLE}{}", RESOLVED.replace("500\n", "-5\n")));
        assert!(err.contains("cycles"), "{err}");
        let err = message(&format!("{VEHICLE}{}", RESOLVED.replace("500\n", "0\n")));
        assert!(err.contains("`resolved.cycles` = 0"), "{err}");
        let err = message("[vehicle");
        assert!(err.starts_with("scenario test.toml: "), "{err}");
    }

    #[test]
    fn an_unreadable_file_is_named() {
        let err = read::<View>(Path::new("/nonexistent/scenario.toml"))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            err.starts_with("cannot read scenario /nonexistent/scenario.toml"),
            "{err}"
        );
    }
}
