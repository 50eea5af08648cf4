//! How a subcommand fails: the message the console prints and the exit code
//! (scenario::exit) it maps to.

use scenario::exit;

/// A failure with the exit code it maps to.
#[derive(Debug)]
pub(crate) struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    pub(crate) fn new(code: u8, e: impl std::fmt::Display) -> Self {
        Self {
            code,
            message: e.to_string(),
        }
    }
    pub(crate) fn config(e: impl std::fmt::Display) -> Self {
        Self::new(exit::BAD_CONFIGURATION, e)
    }
    pub(crate) fn internal(e: impl std::fmt::Display) -> Self {
        Self::new(exit::INTERNAL_ERROR, e)
    }
    pub(crate) fn bench(e: quadloop_bench::BenchError) -> Self {
        Self::new(e.exit_code(), e)
    }
    /// The exit code.
    pub(crate) fn code(&self) -> u8 {
        self.code
    }
    pub(crate) fn message(&self) -> &str {
        &self.message
    }
}
