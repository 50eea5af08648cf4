//! A run's files: `summary.json` ([`summary`]), and `trajectory.csv`, `run.mcap` and
//! the figures ([`output`]); docs/outputs.md lists them. [`output::write_run`] is the
//! one place the summary is written: first, so that a full disk loses the large files,
//! not the verdict, and once more only to list the files that could not be written.

#[macro_use]
extern crate quadloop_console;

pub mod output;
pub mod summary;
