//! A run's files: `summary.json`, `trajectory.csv` and the figures (docs/outputs.md).

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::files::{unused_stamped_path, WriteError};
use crate::record::{RunOutcome, TrajectoryRow};
use crate::summary::Summary;

/// The CSV header; the first 29 columns are the documented interface, the rest extras.
pub const CSV_HEADER: &str = "t,x,y,z,vx,vy,vz,theta,phi,psi,theta_dot,phi_dot,psi_dot,\
x_ref,y_ref,z_ref,vx_ref,vy_ref,vz_ref,x_hat,y_hat,z_hat,vx_hat,vy_hat,vz_hat,\
tau1,tau2,tau3,tau4,theta_ref,phi_ref,theta_dot_ref,phi_dot_ref,\
theta_hat,phi_hat,theta_dot_hat,phi_dot_hat";

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error(transparent)]
    Io(#[from] WriteError),
    #[error(transparent)]
    Plot(#[from] crate::plots::PlotError),
}

/// Writes the record as CSV. Numbers use Rust's shortest round-trip form, so the file
/// is identical for identical runs and parses back to the same bits.
pub fn write_csv(path: &Path, rows: &[TrajectoryRow]) -> Result<(), OutputError> {
    let file = File::create(path).map_err(WriteError::at(path))?;
    let mut w = BufWriter::new(file);
    writeln!(w, "{CSV_HEADER}").map_err(WriteError::at(path))?;
    for r in rows {
        let mut fields: Vec<f64> = Vec::with_capacity(37);
        fields.push(r.t);
        fields.extend(r.position);
        fields.extend(r.velocity);
        fields.extend(r.attitude);
        fields.extend(r.attitude_rate);
        fields.extend(r.position_ref);
        fields.extend(r.velocity_ref);
        fields.extend(r.position_hat);
        fields.extend(r.velocity_hat);
        fields.extend(r.inputs);
        fields.extend(r.attitude_ref);
        fields.extend(r.attitude_rate_ref);
        fields.extend(r.attitude_hat);
        fields.extend(r.attitude_rate_hat);
        for (i, v) in fields.into_iter().enumerate() {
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

pub fn write_summary(path: &Path, summary: &Summary) -> Result<(), OutputError> {
    let text = serde_json::to_string_pretty(summary)
        .map_err(|e| WriteError::at(path)(std::io::Error::other(e)))?;
    fs::write(path, text + "\n").map_err(WriteError::at(path))?;
    Ok(())
}

/// A fresh directory under `runs/` named for the time and the scenario.
pub fn new_run_dir(root: &Path, label: &str) -> Result<PathBuf, OutputError> {
    let dir = unused_stamped_path(|stamp, n| root.join(format!("{stamp}-{label}{n}")));
    fs::create_dir_all(&dir).map_err(WriteError::at(&dir))?;
    Ok(dir)
}

/// Writes every file of a run into `dir`: the summary first, then the record as CSV
/// and as MCAP (`run.mcap`, [`crate::mcap_log`]), then, with `plots`, the flight
/// figures and the error figure, so that a failure to write a large file loses no
/// verdict and a failure to draw loses no numbers. A figure that cannot be drawn is
/// a warning on stderr, not a failed run: the numbers are already written.
pub fn write_run(
    dir: &Path,
    summary: &Summary,
    outcome: &RunOutcome,
    plots: bool,
) -> Result<Vec<PathBuf>, OutputError> {
    fs::create_dir_all(dir).map_err(WriteError::at(dir))?;
    let json = dir.join("summary.json");
    write_summary(&json, summary)?;
    let rows = &outcome.rows;
    let csv = dir.join("trajectory.csv");
    write_csv(&csv, rows)?;
    let mcap = dir.join("run.mcap");
    let record = crate::mcap_log::McapRecord {
        rows,
        misses: &outcome.deadline_misses,
        summary,
    };
    crate::mcap_log::write(&mcap, &record)?;
    let mut written = vec![json, csv, mcap];
    if plots && !rows.is_empty() {
        let title = format!(
            "{} - {} Hz, {} ({})",
            summary.preset, summary.rate_hz, summary.mode, summary.status
        );
        let ending = run_ending(summary);
        let flight = crate::plots::write_flight_figures(dir, rows, &title, ending);
        let errors = crate::plots::write_error_figures(dir, rows, &title, ending);
        for figures in [flight, errors] {
            match figures {
                Ok(paths) => written.extend(paths),
                Err(e) => stderr_line!("warning: figures: {e}"),
            }
        }
    }
    Ok(written)
}

/// How the run ended, for its figures' time axes: a run that stopped early
/// (diverged, failsafe: the summary has its time) at that time, marked; a completed
/// one at its planned duration (its last sample is one period earlier); any other
/// (interrupted, failed: no time known) where its record ends.
fn run_ending(summary: &Summary) -> crate::plots::RunEnding<'_> {
    match summary.t_s {
        Some(t_s) if summary.status != "completed" => crate::plots::RunEnding {
            end_s: Some(t_s),
            early: Some(summary.status),
        },
        _ if summary.status == "completed" => crate::plots::RunEnding {
            end_s: Some(summary.duration_s),
            early: None,
        },
        _ => crate::plots::RunEnding::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plots::test_support::TempDir;
    use crate::record::{RunEnd, RunStatistics};

    fn synthetic_outcome(end: RunEnd) -> RunOutcome {
        RunOutcome {
            end,
            rows: crate::plots::synthetic::flight(2000, 0.001),
            statistics: RunStatistics::new(1.0),
            wall_time_s: 0.0,
            adaptive_eps: None,
            deadline_misses: Vec::new(),
        }
    }

    fn summary_of(outcome: &RunOutcome) -> Summary {
        let preset = crate::config::preset("paper").expect("preset");
        let scenario = crate::validate::validate(preset, false).expect("valid");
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
        let written = write_run(&tmp.0, &summary, &outcome, true).expect("written");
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
        let written = write_run(&tmp.0, &summary, &outcome, false).expect("written");
        assert!(!tmp.0.join("errors.png").exists());
        assert_eq!(written.len(), 3, "{written:?}");
    }

    #[test]
    fn the_figures_end_where_the_run_ended() {
        let completed = summary_of(&synthetic_outcome(RunEnd::Completed));
        assert_eq!(
            run_ending(&completed),
            crate::plots::RunEnding {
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
            crate::plots::RunEnding {
                end_s: Some(0.75),
                early: Some("diverged")
            }
        );
        let interrupted = summary_of(&synthetic_outcome(RunEnd::Interrupted { signal: 2 }));
        assert_eq!(run_ending(&interrupted), crate::plots::RunEnding::default());
    }
}
