//! A run's files: `summary.json`, `trajectory.csv` and the figures (docs/outputs.md);
//! the folder they go into, taken so that no run ever overwrites another; and their
//! size, said before the run.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::summary::Summary;
use quadloop_console::files::{create_stamped_dir, NotWritten, WriteError};
use quadloop_core::outcome::RunStatus;
use scenario::record::{RunOutcome, TrajectoryRow};

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error(transparent)]
    Io(#[from] WriteError),
    #[error(transparent)]
    Plot(#[from] figures::PlotError),
    #[error("--out {}: this folder already holds a run ({found} is there), and a run never overwrites another: pass another --out, or remove that folder first", path.display())]
    RunExists { path: PathBuf, found: String },
    #[error("this run would write about {expected}, more than the {limit_gb} GB a run writes without `--allow-large-output`: shorten it (--duration), lower its rate, or pass --allow-large-output", limit_gb = LARGE_OUTPUT_LIMIT_BYTES / 1_000_000_000)]
    TooLarge { expected: ExpectedSize },
}

impl OutputError {
    /// The supervisor's exit code for it: a folder that holds a run and an output too
    /// large are refused command lines, the rest failed writes.
    pub fn exit_code(&self) -> u8 {
        match self {
            OutputError::RunExists { .. } | OutputError::TooLarge { .. } => {
                scenario::exit::BAD_CONFIGURATION
            }
            OutputError::Io(_) | OutputError::Plot(_) => scenario::exit::INTERNAL_ERROR,
        }
    }
}

/// The file every run folder holds from the moment a supervisor takes it, created
/// exclusively (`O_EXCL`): of two supervisors given one `--out`, one creates it and
/// runs, the other finds it and is refused.
pub const RUN_MARKER: &str = ".quadloop-run";

/// Files that only a run writes: a folder with one of them (and no marker: a run of
/// an older supervisor) holds a run too.
const RUN_FILES: [&str; 4] = [
    "summary.json",
    "scenario.toml",
    "trajectory.csv",
    "run.mcap",
];

/// Takes the folder a run writes into: `out`, or a new one under `root` named for
/// the time and `label` (`runs/<UTC time>-<name>`, `-2`, `-3`, ... when taken). An
/// `out` that already holds a run is refused ([`OutputError::RunExists`]); one that
/// cannot be written fails here, before anything runs.
pub fn claim_run_dir(out: Option<&Path>, root: &Path, label: &str) -> Result<PathBuf, OutputError> {
    let dir = match out {
        None => new_run_dir(root, label)?,
        Some(dir) => {
            fs::create_dir_all(dir).map_err(WriteError::at(dir))?;
            if let Some(found) = RUN_FILES.iter().find(|f| dir.join(f).exists()) {
                return Err(OutputError::RunExists {
                    path: dir.to_path_buf(),
                    found: (*found).to_owned(),
                });
            }
            dir.to_path_buf()
        }
    };
    let marker = dir.join(RUN_MARKER);
    let mut file = match File::options().write(true).create_new(true).open(&marker) {
        Ok(file) => file,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            return Err(OutputError::RunExists {
                path: dir,
                found: RUN_MARKER.to_owned(),
            })
        }
        Err(e) => return Err(WriteError::at(&marker)(e).into()),
    };
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now());
    writeln!(
        file,
        "taken by supervisor pid {} at {stamp}",
        std::process::id()
    )
    .map_err(WriteError::at(&marker))?;
    Ok(dir)
}

/// What a run is expected to write, from its cycles: said before the run, and refused
/// above [`LARGE_OUTPUT_LIMIT_BYTES`] unless asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExpectedSize {
    pub cycles: u64,
    pub csv_bytes: u64,
    pub mcap_bytes: u64,
    /// `sample_times.csv` and the plant's `command_effects.csv` (`supervisor run`
    /// only).
    pub sample_times_bytes: u64,
    /// The record the run keeps in memory until it ends.
    pub record_bytes: u64,
}

/// Bytes per cycle of each file: the most measured on the presets' runs, rounded up
/// (trajectory.csv 667-682, run.mcap 925-973, sample_times.csv 27-29 and
/// command_effects.csv 15-17, whose numbers grow a digit or two on long runs).
const CSV_BYTES_PER_CYCLE: u64 = 700;
const MCAP_BYTES_PER_CYCLE: u64 = 1000;
const SAMPLE_TIMES_BYTES_PER_CYCLE: u64 = 50;

/// Above this, the run's expected size is said before it starts (a warning).
pub const LARGE_OUTPUT_WARNING_BYTES: u64 = 100_000_000;

/// Above this, a run is refused unless `--allow-large-output` is given: 2 GB is about
/// 20 minutes at 1 kHz.
pub const LARGE_OUTPUT_LIMIT_BYTES: u64 = 2_000_000_000;

impl ExpectedSize {
    /// Of a run of `cycles`; `multiprocess`: a `supervisor run`, which also writes its
    /// sample times.
    pub fn of(cycles: u64, multiprocess: bool) -> Self {
        Self {
            cycles,
            csv_bytes: cycles.saturating_mul(CSV_BYTES_PER_CYCLE),
            mcap_bytes: cycles.saturating_mul(MCAP_BYTES_PER_CYCLE),
            sample_times_bytes: if multiprocess {
                cycles.saturating_mul(SAMPLE_TIMES_BYTES_PER_CYCLE)
            } else {
                0
            },
            record_bytes: cycles.saturating_mul(std::mem::size_of::<TrajectoryRow>() as u64),
        }
    }

    /// The files' bytes in all.
    pub fn total_bytes(&self) -> u64 {
        self.csv_bytes
            .saturating_add(self.mcap_bytes)
            .saturating_add(self.sample_times_bytes)
    }

    /// Refuses a run above the limit (unless `allow_large`); otherwise the warning to
    /// print before it, if it is above the warning threshold.
    pub fn check(&self, allow_large: bool) -> Result<Option<String>, OutputError> {
        let total = self.total_bytes();
        if total > LARGE_OUTPUT_LIMIT_BYTES && !allow_large {
            return Err(OutputError::TooLarge { expected: *self });
        }
        Ok((total > LARGE_OUTPUT_WARNING_BYTES)
            .then(|| format!("this run will write about {self}")))
    }
}

impl std::fmt::Display for ExpectedSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let size = |b: u64| match b {
            b if b >= 1_000_000_000 => format!("{:.1} GB", b as f64 / 1e9),
            b => format!("{:.0} MB", b as f64 / 1e6),
        };
        write!(
            f,
            "{} for {} cycles (trajectory.csv {}, run.mcap {}",
            size(self.total_bytes()),
            self.cycles,
            size(self.csv_bytes),
            size(self.mcap_bytes)
        )?;
        if self.sample_times_bytes > 0 {
            write!(
                f,
                ", sample_times.csv and command_effects.csv {}",
                size(self.sample_times_bytes)
            )?;
        }
        write!(
            f,
            ") and hold a {} record in memory",
            size(self.record_bytes)
        )
    }
}

/// Writes the record as CSV. Numbers use Rust's shortest round-trip form, so the file
/// is identical for identical runs and parses back to the same bits.
pub fn write_csv(path: &Path, rows: &[TrajectoryRow]) -> Result<(), OutputError> {
    let file = File::create(path).map_err(WriteError::at(path))?;
    let mut w = BufWriter::new(file);
    writeln!(w, "{}", TrajectoryRow::csv_header()).map_err(WriteError::at(path))?;
    for r in rows {
        for (i, v) in r.csv_values().enumerate() {
            if i > 0 {
                w.write_all(b",").map_err(WriteError::at(path))?;
            }
            write!(w, "{v}").map_err(WriteError::at(path))?;
        }
        w.write_all(b"\n").map_err(WriteError::at(path))?;
    }
    w.flush().map_err(WriteError::at(path))?;
    Ok(())
}

/// Writes the summary whole or not at all: into a file beside it, renamed over it
/// once complete, so that a full disk leaves the summary written before, or none, and
/// never one cut short.
pub fn write_summary(path: &Path, summary: &Summary) -> Result<(), OutputError> {
    let text = serde_json::to_string_pretty(summary)
        .map_err(|e| WriteError::at(path)(std::io::Error::other(e)))?;
    let partial = path.with_extension("json.partial");
    let written = fs::write(&partial, text + "\n").and_then(|()| fs::rename(&partial, path));
    if let Err(e) = written {
        let _ = fs::remove_file(&partial);
        return Err(WriteError::at(path)(e).into());
    }
    Ok(())
}

/// Writes `summary` over the one `path` may already hold (the run's first, written
/// before its large files): whole, beside it and renamed over it, if there is room for
/// both; else in place, which needs room only for what it adds, with the one before
/// put back if even that does not fit.
fn rewrite_summary(path: &Path, summary: &Summary) -> Result<(), OutputError> {
    let Err(beside) = write_summary(path, summary) else {
        return Ok(());
    };
    let Ok(old) = fs::read(path) else {
        return Err(beside);
    };
    let new = serde_json::to_string_pretty(summary)
        .map(|t| t + "\n")
        .map_err(|e| WriteError::at(path)(std::io::Error::other(e)))?;
    let mut file = File::options()
        .write(true)
        .open(path)
        .map_err(WriteError::at(path))?;
    let in_place = file
        .write_all(new.as_bytes())
        .and_then(|()| file.set_len(new.len() as u64));
    if in_place.is_err() {
        use std::io::Seek;
        let _ = file
            .rewind()
            .and_then(|()| file.write_all(&old))
            .and_then(|()| file.set_len(old.len() as u64));
        return Err(beside);
    }
    Ok(())
}

/// A fresh directory under `root` named for the time and `label`, created by this
/// call alone (two calls in one second get `-2`, ...).
pub fn new_run_dir(root: &Path, label: &str) -> Result<PathBuf, OutputError> {
    fs::create_dir_all(root).map_err(WriteError::at(root))?;
    let dir = create_stamped_dir(|stamp, n| root.join(format!("{stamp}-{label}{n}")))
        .map_err(|(path, e)| WriteError::at(&path)(e))?;
    Ok(dir)
}

/// Writes every file of a run into `dir`: the summary first, then a multi-process
/// run's `timing` files ([`launcher::TimingFiles`]), then the record as CSV and as MCAP (`run.mcap`, [`viewer::mcap_log`]), then, with `plots`, the flight
/// figures and the error figure, so that a failure to write a large file loses no
/// verdict and a failure to draw loses no numbers. Only the summary must be written:
/// a large file that cannot be (a full disk) is removed, warned of on stderr and
/// listed in the summary's `files_not_written` (written again, whole, if it fits),
/// and the run's exit code stays its ending's. A figure that cannot be drawn is the
/// same. Returns the files written.
pub fn write_run(
    dir: &Path,
    summary: &Summary,
    outcome: &RunOutcome,
    timing: Option<&launcher::TimingFiles>,
    plots: bool,
) -> Result<Vec<PathBuf>, OutputError> {
    fs::create_dir_all(dir).map_err(WriteError::at(dir))?;
    let json = dir.join("summary.json");
    rewrite_summary(&json, summary)?;
    let mut written = vec![json.clone()];
    let mut not_written = match timing {
        Some(timing) => timing.write(dir, plots, run_ending(summary)),
        None => Vec::new(),
    };
    let mut keep =
        |path: PathBuf, result: Result<(), OutputError>| match NotWritten::of(&path, result) {
            Some(failed) => not_written.push(failed),
            None => written.push(path),
        };
    let rows = &outcome.rows;
    let csv = dir.join("trajectory.csv");
    let result = write_csv(&csv, rows);
    keep(csv, result);
    if let Some(kick) = outcome.kick.as_ref().filter(|k| !k.series.is_empty()) {
        let path = dir.join("kick_response.csv");
        let result = fs::write(&path, kick.to_csv())
            .map_err(WriteError::at(&path))
            .map_err(OutputError::from);
        keep(path, result);
    }
    let mcap = dir.join("run.mcap");
    let record = viewer::mcap_log::McapRecord {
        rows,
        misses: &outcome.deadline_misses,
        end: summary.end_note(),
        end_t_s: summary.t_s,
    };
    let result = viewer::mcap_log::write(&mcap, &record).map_err(OutputError::from);
    keep(mcap, result);
    if plots && !rows.is_empty() {
        let title = format!(
            "{} - {} Hz, {} ({})",
            summary.preset, summary.rate_hz, summary.mode, summary.status
        );
        let ending = run_ending(summary);
        let flight = figures::write_flight_figures(dir, rows, &title, ending);
        let errors = figures::write_error_figures(dir, rows, &title, ending);
        let kick = outcome
            .kick
            .as_ref()
            .filter(|k| !k.series.is_empty())
            .map(|k| {
                let curves = figures::KickCurves {
                    series: &k.series,
                    run_rate_per_s: k.predicted_run_per_s,
                    fitted: k.fit.map(|f| (f.rate_per_s, f.cycles)),
                    fit_stop: k
                        .fit
                        .map(|f| f.floor * scenario::record::kick::FLOOR_MARGIN),
                };
                figures::write_kick_figure(dir, &curves, &title)
            });
        for figures in [flight, errors].into_iter().chain(kick) {
            match figures {
                Ok(paths) => written.extend(paths),
                Err(e) => {
                    stderr_line!("warning: figures: {e}");
                    not_written.push(NotWritten {
                        file: "figures".to_owned(),
                        error: e.to_string(),
                    });
                }
            }
        }
    }
    if !not_written.is_empty() {
        let mut listed = summary.clone();
        listed.files_not_written.extend(not_written);
        if let Err(e) = rewrite_summary(&json, &listed) {
            stderr_line!("warning: summary.json could not list the files not written ({e}); it stands as first written");
        }
    }
    Ok(written)
}

/// How the run ended, for its figures' time axes: a run that stopped early
/// (diverged, failsafe: the summary has its time) at that time, marked; a completed
/// one at its planned duration (its last sample is one period earlier); any other
/// (interrupted, failed: no time known) where its record ends.
pub(crate) fn run_ending(summary: &Summary) -> figures::RunEnding {
    match summary.t_s {
        Some(t_s) if summary.status != RunStatus::Completed => figures::RunEnding {
            end_s: Some(t_s),
            early: Some(summary.status),
        },
        _ if summary.status == RunStatus::Completed => figures::RunEnding {
            end_s: Some(summary.duration_s),
            early: None,
        },
        _ => figures::RunEnding::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use figures::test_support::TempDir;
    use scenario::record::{RunEnd, RunStatistics};

    fn synthetic_outcome(end: RunEnd) -> RunOutcome {
        RunOutcome {
            end,
            rows: figures::synthetic::flight(2000, 0.001),
            statistics: RunStatistics::new(1.0),
            wall_time_s: 0.0,
            adaptive_eps: None,
            deadline_misses: Vec::new(),
            kick: None,
        }
    }

    fn summary_of(outcome: &RunOutcome) -> Summary {
        let preset = scenario::config::preset("paper").expect("preset");
        let scenario = scenario::validate::validate(preset, false).expect("valid");
        Summary::of(&scenario, outcome, None)
    }

    #[test]
    fn write_run_writes_the_error_figure_beside_the_flight_figures() {
        let outcome = synthetic_outcome(RunEnd::Failsafe {
            reason: "controller silent".to_owned(),
            t_s: 1.5,
        });
        let summary = summary_of(&outcome);
        let tmp = TempDir::new("errors");
        let written = write_run(&tmp.0, &summary, &outcome, None, true).expect("written");
        for name in ["errors.png", "errors.svg", "position.png", "velocity.svg"] {
            let path = tmp.0.join(name);
            assert!(written.contains(&path), "{name} is listed");
            let size = fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            assert!(size > 1000, "{name}: {size} bytes");
        }
        // The failsafe is marked on every time axis: three subplots per figure.
        for name in ["errors.svg", "position.svg"] {
            let svg = fs::read_to_string(tmp.0.join(name)).expect("svg");
            let marks = svg.matches("failsafe at 1.500 s").count();
            assert_eq!(marks, 3, "{name}");
        }

        let tmp = TempDir::new("no-plots");
        let written = write_run(&tmp.0, &summary, &outcome, None, false).expect("written");
        assert!(!tmp.0.join("errors.png").exists());
        assert_eq!(written.len(), 3, "{written:?}");
    }

    #[test]
    fn a_folder_is_taken_once_and_one_that_holds_a_run_never() {
        let tmp = TempDir::new("claim");
        let out = tmp.0.join("a").join("run");
        // Taken, parents and all; a second claim, as by a second supervisor, refused.
        assert_eq!(claim_run_dir(Some(&out), &tmp.0, "x").expect("taken"), out);
        let marker = fs::read_to_string(out.join(RUN_MARKER)).expect("marker");
        assert!(marker.starts_with("taken by supervisor pid "), "{marker}");
        let again = claim_run_dir(Some(&out), &tmp.0, "x").expect_err("taken already");
        assert!(matches!(&again, OutputError::RunExists { found, .. } if found == RUN_MARKER));
        assert_eq!(again.exit_code(), scenario::exit::BAD_CONFIGURATION);
        // A run's own file without the marker: a run too.
        let old = tmp.0.join("old");
        fs::create_dir_all(&old).expect("mkdir");
        fs::write(old.join("scenario.toml"), "").expect("write");
        let e = claim_run_dir(Some(&old), &tmp.0, "x").expect_err("holds a run");
        assert!(e.to_string().contains("scenario.toml is there"), "{e}");
        assert!(!old.join(RUN_MARKER).exists());
        // The default: a new folder every time, marked.
        let root = tmp.0.join("runs");
        let first = claim_run_dir(None, &root, "paper").expect("taken");
        let second = claim_run_dir(None, &root, "paper").expect("taken");
        assert_ne!(first, second);
        assert!(first.join(RUN_MARKER).exists() && second.join(RUN_MARKER).exists());
        // Unwritable: an I/O error naming the path, not a refusal.
        let file = tmp.0.join("file");
        fs::write(&file, "").expect("write");
        let e = claim_run_dir(Some(&file.join("run")), &tmp.0, "x").expect_err("not a dir");
        assert_eq!(e.exit_code(), scenario::exit::INTERNAL_ERROR);
    }

    #[test]
    fn the_expected_size_warns_then_refuses_unless_allowed() {
        let small = ExpectedSize::of(10_000, false);
        assert_eq!(small.total_bytes(), 17_000_000);
        assert_eq!(small.check(false).expect("small"), None);
        let warned = ExpectedSize::of(200_000, true);
        let warning = warned
            .check(false)
            .expect("below the limit")
            .expect("warned");
        assert_eq!(
            warning,
            "this run will write about 350 MB for 200000 cycles (trajectory.csv 140 MB, \
             run.mcap 200 MB, sample_times.csv and command_effects.csv 10 MB) and hold a 59 MB \
             record in memory"
        );
        let huge = ExpectedSize::of(10_000_000, false);
        let e = huge.check(false).expect_err("above the limit");
        assert_eq!(e.exit_code(), scenario::exit::BAD_CONFIGURATION);
        assert!(e.to_string().contains("17.0 GB for 10000000 cycles"), "{e}");
        assert!(huge.check(true).expect("allowed").is_some());
    }

    #[test]
    fn a_large_file_that_cannot_be_written_is_listed_and_the_run_still_written() {
        let outcome = synthetic_outcome(RunEnd::Failsafe {
            reason: "controller silent".to_owned(),
            t_s: 1.5,
        });
        let summary = summary_of(&outcome);
        let tmp = TempDir::new("unwritable");
        // A folder where the CSV should go: it cannot be created.
        fs::create_dir_all(tmp.0.join("trajectory.csv").join("x")).expect("mkdir");
        let written =
            write_run(&tmp.0, &summary, &outcome, None, false).expect("the run is written");
        assert_eq!(
            written,
            vec![tmp.0.join("summary.json"), tmp.0.join("run.mcap")]
        );
        let json: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(tmp.0.join("summary.json")).expect("read"))
                .expect("whole JSON");
        assert_eq!(json["status"], "failsafe");
        let listed = &json["files_not_written"];
        assert_eq!(listed[0]["file"], "trajectory.csv", "{listed}");
        assert!(listed[0]["error"]
            .as_str()
            .expect("error")
            .contains("cannot write"));
        assert_eq!(listed.as_array().map(Vec::len), Some(1));
        assert!(!tmp.0.join("summary.json.partial").exists());
    }

    #[test]
    fn the_figures_end_where_the_run_ended() {
        let completed = summary_of(&synthetic_outcome(RunEnd::Completed));
        assert_eq!(
            run_ending(&completed),
            figures::RunEnding {
                end_s: Some(completed.duration_s),
                early: None
            }
        );
        let diverged = summary_of(&synthetic_outcome(RunEnd::Diverged {
            reason: "estimate".to_owned(),
            t_s: 0.75,
        }));
        assert_eq!(
            run_ending(&diverged),
            figures::RunEnding {
                end_s: Some(0.75),
                early: Some(RunStatus::Diverged)
            }
        );
        let interrupted = summary_of(&synthetic_outcome(RunEnd::Interrupted { signal: 2 }));
        assert_eq!(run_ending(&interrupted), figures::RunEnding::default());
    }
}
