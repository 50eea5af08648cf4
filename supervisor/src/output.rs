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
/// and as MCAP (`run.mcap`, [`crate::mcap_log`]), then the figures, so that a failure
/// to write a large file loses no verdict and a failure to draw loses no numbers.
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
        written.extend(crate::plots::write_flight_figures(dir, rows, &title)?);
    }
    Ok(written)
}
