//! The supervisor's exit codes (also in `--help` and the README).

/// The run completed.
pub const COMPLETED: u8 = 0;
/// Something inside the supervisor failed (I/O, an internal error).
pub const INTERNAL_ERROR: u8 = 1;
/// The configuration or the command line was refused.
pub const BAD_CONFIGURATION: u8 = 2;
/// The loop diverged (controller infeasible, state non-finite, tracking lost).
pub const DIVERGED: u8 = 3;
/// The failsafe ended the run.
pub const FAILSAFE: u8 = 4;

/// The text `--help` shows.
pub const HELP: &str =
    "Exit codes: 0 completed, 1 internal error, 2 bad configuration, 3 diverged, 4 failsafe.";
