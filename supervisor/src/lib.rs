//! The quadloop supervisor's library: configuration and presets, validation, the run's
//! record, the in-process simulation, the multi-process run, and the run's outputs
//! (summary, CSV, figures); docs/architecture.md maps the modules.
//!
//! The command line ([`cli`]) is a thin layer over these modules.

// First, so that its console macros (`stdout_line!`, `stderr_line!`) reach every module.
#[macro_use]
pub mod progress;

pub mod bench;
pub mod children;
pub mod cli;
pub mod config;
pub mod deadline;
pub mod exit;
pub mod files;
pub mod histogram;
pub mod live;
pub mod mcap_log;
pub mod multiprocess;
pub mod output;
pub mod record;
pub mod replay;
pub mod signals;
pub mod sim;
pub mod steal;
pub mod summary;
pub mod sweep;
pub mod validate;
pub mod viewer;
