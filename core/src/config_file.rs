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
//!
//! [`read_text`] is the one way a configuration file's text is read (the supervisor's
//! `--config` too): a regular file of at most [`MAX_BYTES`].

use std::io::Read;
use std::path::Path;

use serde::de::DeserializeOwned;

/// The largest configuration file read: the presets are about 2 KiB, so this leaves
/// room for any hand-written scenario and still bounds what `/dev/zero` would give.
pub const MAX_BYTES: u64 = 1 << 20;

/// Why a configuration file's text could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// A FIFO, a device, a directory or a socket: reading one may block forever or
    /// never end.
    #[error("it is {kind}, not a regular file")]
    NotAFile { kind: &'static str },
    #[error("it is larger than {limit} bytes, the most a configuration file may have")]
    TooLarge { limit: u64 },
    #[error("it is not UTF-8 text")]
    NotText,
}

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

fn file_kind(file_type: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if file_type.is_dir() {
        "a directory"
    } else if file_type.is_fifo() {
        "a FIFO"
    } else if file_type.is_char_device() {
        "a character device"
    } else if file_type.is_block_device() {
        "a block device"
    } else if file_type.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// The text of the configuration file at `path`: refused unless it is a regular file
/// (following symlinks) of at most [`MAX_BYTES`].
pub fn read_text(path: &Path) -> Result<String, ReadError> {
    // Checked before opening: opening a FIFO for reading blocks until a writer comes.
    let kind = std::fs::metadata(path)?.file_type();
    if !kind.is_file() {
        return Err(ReadError::NotAFile {
            kind: file_kind(kind),
        });
    }
    let file = std::fs::File::open(path)?;
    // Checked again on what was opened, in case the path changed in between.
    let kind = file.metadata()?.file_type();
    if !kind.is_file() {
        return Err(ReadError::NotAFile {
            kind: file_kind(kind),
        });
    }
    // One byte more than the limit tells a file at the limit from a larger one, also
    // when the file grows while it is read.
    let mut bytes = Vec::new();
    file.take(MAX_BYTES + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_BYTES {
        return Err(ReadError::TooLarge { limit: MAX_BYTES });
    }
    String::from_utf8(bytes).map_err(|_| ReadError::NotText)
}

/// Parses `text` into `T`; `origin` names the text in errors.
pub fn parse<T: DeserializeOwned>(text: &str, origin: &str) -> Result<T, ScenarioFileError> {
    let invalid = |message: String| ScenarioFileError::Invalid {
        origin: origin.to_owned(),
        message: message.trim_end().to_owned(),
    };
    // The parser's own errors show the line; but it reads a fixed-length array from its
    // first elements and ignores the rest, which the table's deserializer refuses
    // (naming the field): both read the text, so a too-long array is never truncated.
    let value: T = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
    let table: toml::Table = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
    table.try_into::<T>().map_err(|e| invalid(e.to_string()))?;
    Ok(value)
}

/// Every array of `given` (the text as written) must have the length it has in
/// `read_back` (what was read from it, serialized again): the TOML parser reads a
/// fixed-length array from its first elements and drops the rest. Each array that
/// differs is named with its length and the length its field takes.
pub fn check_array_lengths(
    given: &toml::Table,
    read_back: &toml::Table,
    prefix: &str,
    errors: &mut crate::field::FieldErrors,
) {
    for (key, value) in given {
        let field = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        if let Some(back) = read_back.get(key) {
            check_value(value, back, &field, errors);
        }
    }
}

fn check_value(
    given: &toml::Value,
    back: &toml::Value,
    field: &str,
    errors: &mut crate::field::FieldErrors,
) {
    match (given, back) {
        (toml::Value::Table(given), toml::Value::Table(back)) => {
            check_array_lengths(given, back, field, errors);
        }
        (toml::Value::Array(given), toml::Value::Array(back)) => {
            if given.len() != back.len() {
                errors.push(crate::FieldError {
                    field: field.to_owned(),
                    value: toml::Value::Array(given.clone()).to_string(),
                    expected: format!(
                        "must have exactly {} elements, not {}",
                        back.len(),
                        given.len()
                    ),
                });
            } else {
                for (i, (g, b)) in given.iter().zip(back).enumerate() {
                    check_value(g, b, &format!("{field}[{i}]"), errors);
                }
            }
        }
        _ => {}
    }
}

/// Reads the scenario file at `path` into `T` (what each process starts with).
pub fn read<T: DeserializeOwned>(path: &Path) -> Result<T, ScenarioFileError> {
    let origin = path.display().to_string();
    let text = read_text(path).map_err(|e| ScenarioFileError::Unreadable {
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
    fn a_too_long_array_is_refused_naming_the_field() {
        let text = format!(
            "{VEHICLE}{}",
            RESOLVED.replace("[0.0, 0.0, 1.0]", "[0.0, 0.0, 1.0, \"junk\", true]")
        );
        let err = message(&text);
        assert!(err.starts_with("scenario test.toml: "), "{err}");
        assert!(err.contains("resolved.initial_position_m"), "{err}");
        let err = message(&format!(
            "{VEHICLE}{}",
            RESOLVED.replace("[0.0, 0.0, 1.0]", "[0.0, 0.0]")
        ));
        assert!(err.contains("initial_position_m"), "{err}");
    }

    #[test]
    fn array_lengths_are_compared_with_what_was_read_back() {
        let given: toml::Table =
            toml::from_str("a = [1, 2, 3, \"junk\"]\n[s]\nb = [[1, 2], [3, 4, 5]]\nc = [1]\n")
                .expect("toml");
        let back: toml::Table =
            toml::from_str("a = [1, 2, 3]\n[s]\nb = [[1, 2], [3, 4]]\nc = [1]\n").expect("toml");
        let mut errors = crate::field::FieldErrors::default();
        check_array_lengths(&given, &back, "", &mut errors);
        let text = errors.to_string();
        assert_eq!(errors.0.len(), 2, "{text}");
        assert!(
            text.contains("`a` = [1, 2, 3, \"junk\"]: must have exactly 3 elements, not 4"),
            "{text}"
        );
        assert!(
            text.contains("`s.b[1]`") && text.contains("exactly 2 elements, not 3"),
            "{text}"
        );
    }

    #[test]
    fn only_a_regular_file_of_bounded_size_is_read() {
        let err = read_text(Path::new("/dev/zero")).expect_err("a device");
        assert!(err.to_string().contains("a character device"), "{err}");
        let err = read_text(Path::new("/tmp")).expect_err("a directory");
        assert!(err.to_string().contains("a directory"), "{err}");
        let dir = std::env::temp_dir().join(format!("quadloop-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let fifo = dir.join("fifo");
        let _ = std::fs::remove_file(&fifo);
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .expect("mkfifo runs");
        assert!(made.success());
        // A FIFO with no writer: refused at once rather than blocking.
        let err = read_text(&fifo).expect_err("a FIFO");
        assert!(err.to_string().contains("a FIFO"), "{err}");
        let big = dir.join("big.toml");
        std::fs::write(&big, vec![b'#'; MAX_BYTES as usize + 1]).expect("write");
        let err = read_text(&big).expect_err("too large");
        assert!(
            err.to_string().contains("larger than 1048576 bytes"),
            "{err}"
        );
        std::fs::write(&big, vec![b'#'; MAX_BYTES as usize]).expect("write");
        assert_eq!(
            read_text(&big).expect("at the limit").len(),
            MAX_BYTES as usize
        );
        std::fs::remove_dir_all(&dir).expect("clean up");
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
