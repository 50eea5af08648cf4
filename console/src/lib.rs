//! What every program of the supervisor shares at the bottom: the console it prints
//! on ([`progress`]: `stdout_line!`, `stderr_line!`, the progress bar), the one write
//! error of the files it writes ([`files`]), and the signals it stops on
//! ([`signals`]). Above nothing of the project but `bus`'s docs.

// First, so that its console macros reach every module.
#[macro_use]
pub mod progress;

pub mod files;
pub mod signals;
