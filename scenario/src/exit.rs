//! The supervisor's exit codes (also in `--help` and the README).

/// The run completed.
pub const COMPLETED: u8 = 0;
/// Something inside the supervisor failed (I/O, an internal error): a run folder or a
/// summary that cannot be written. A large file that cannot be is not: the summary
/// lists it and the run keeps the code of its ending.
pub const INTERNAL_ERROR: u8 = 1;
/// The configuration or the command line was refused (an `--out` that holds a run
/// among them).
pub const BAD_CONFIGURATION: u8 = 2;
/// The loop diverged (controller infeasible, state non-finite, tracking lost).
pub const DIVERGED: u8 = 3;
/// The failsafe ended the run.
pub const FAILSAFE: u8 = 4;
/// A signal stopped the run (SIGINT, SIGTERM, SIGHUP, ...: `signals::NOTED`); its
/// report is still written.
pub const INTERRUPTED: u8 = 5;
/// A process did not connect within the handshake's time (`run --handshake-timeout`).
pub const NOT_CONNECTED: u8 = 6;

/// The exit code of a run that ended so.
pub fn of(end: &crate::record::RunEnd) -> u8 {
    use crate::record::RunEnd;
    match end {
        RunEnd::Completed => COMPLETED,
        RunEnd::Diverged { .. } => DIVERGED,
        RunEnd::Failed { .. } => INTERNAL_ERROR,
        RunEnd::Failsafe { .. } => FAILSAFE,
        RunEnd::Interrupted { .. } => INTERRUPTED,
    }
}

/// The text `--help` shows.
pub const HELP: &str =
    "Exit codes: 0 completed, 1 internal error, 2 bad configuration, 3 diverged, 4 failsafe, 5 interrupted, 6 not connected.";
