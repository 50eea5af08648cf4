//! Reading one section of a scenario file.
//!
//! The supervisor validates the whole scenario; each process then reads only the
//! sections it needs, each into the type that owns it (`[plant]` into `PlantConfig`,
//! ...), so a section's schema is defined once, next to the code that uses it.

use serde::de::DeserializeOwned;

/// Why a section could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SectionError {
    #[error("cannot read scenario {origin}: {message}")]
    Unreadable { origin: String, message: String },
    #[error("{origin}: not valid TOML: {message}")]
    Syntax { origin: String, message: String },
    #[error("{origin}: has no [{section}] section")]
    Missing { origin: String, section: String },
    #[error("{origin}: section [{section}]: {message}")]
    Invalid {
        origin: String,
        section: String,
        message: String,
    },
}

/// A parsed scenario file.
pub struct ScenarioFile {
    origin: String,
    table: toml::Table,
}

impl ScenarioFile {
    pub fn parse(text: &str, origin: &str) -> Result<Self, SectionError> {
        let table = text
            .parse::<toml::Table>()
            .map_err(|e| SectionError::Syntax {
                origin: origin.to_owned(),
                message: e.to_string(),
            })?;
        Ok(Self {
            origin: origin.to_owned(),
            table,
        })
    }

    /// Reads and parses the scenario file at `path` (what each process starts with).
    pub fn read(path: &std::path::Path) -> Result<Self, SectionError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SectionError::Unreadable {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &origin)
    }

    /// Deserializes `[name]` (a dotted path such as `loop` or `plant.noise`).
    pub fn section<T: DeserializeOwned>(&self, name: &str) -> Result<T, SectionError> {
        let mut value: Option<&toml::Value> = None;
        for (i, part) in name.split('.').enumerate() {
            value = if i == 0 {
                self.table.get(part)
            } else {
                value.and_then(|v| v.get(part))
            };
        }
        let value = value.ok_or_else(|| SectionError::Missing {
            origin: self.origin.clone(),
            section: name.to_owned(),
        })?;
        value
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| SectionError::Invalid {
                origin: self.origin.clone(),
                section: name.to_owned(),
                message: e.to_string(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::VehicleParams;

    #[test]
    fn sections_are_read_into_their_own_types() {
        let text = "[vehicle]\nmass_kg = 0.4\narm_m = 0.3\nix_kgm2 = 0.003\niy_kgm2 = 0.003\niz_kgm2 = 0.006\ngravity_mps2 = 9.81\n[loop]\nrate_hz = 500.0\n";
        let file = ScenarioFile::parse(text, "test").expect("toml");
        let v: VehicleParams = file.section("vehicle").expect("vehicle");
        assert_eq!(v, VehicleParams::AR_DRONE);
        let rate: f64 = file.section("loop.rate_hz").expect("rate");
        assert_eq!(rate, 500.0);
        let err = file
            .section::<VehicleParams>("plant")
            .err()
            .map(|e| e.to_string());
        assert_eq!(err.as_deref(), Some("test: has no [plant] section"));
        let bad = ScenarioFile::parse(&text.replace("mass_kg", "mass"), "t").expect("toml");
        let err = bad
            .section::<VehicleParams>("vehicle")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("mass"), "{err}");
    }
}
