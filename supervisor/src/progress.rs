//! The supervisor's console: every line it prints (`stdout_line!`, `stderr_line!`,
//! which every module uses instead of `println!` and `eprintln!`) and the progress
//! during a run: a bar on a terminal (elapsed, remaining, cycles, misses so far,
//! current p99), plain periodic lines otherwise (CI logs, pipes). Progress goes to
//! stderr so that stdout keeps only the run's summary.

/// `println!` that never panics: a line stdout cannot take is dropped ([`out`]).
macro_rules! stdout_line {
    ($($arg:tt)*) => {
        $crate::progress::out(format_args!($($arg)*))
    };
}

/// `eprintln!` that never panics: a line stderr cannot take is dropped ([`err`]).
macro_rules! stderr_line {
    ($($arg:tt)*) => {
        $crate::progress::err(format_args!($($arg)*))
    };
}

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Prints one line on stdout.
pub fn out(line: std::fmt::Arguments<'_>) {
    write_line(&mut std::io::stdout().lock(), line);
}

/// Prints one line on stderr.
pub fn err(line: std::fmt::Arguments<'_>) {
    write_line(&mut std::io::stderr().lock(), line);
}

/// A console line is a report to whoever watches, not part of the run: `println!`
/// panics when the reader has gone (`supervisor sim | head -1`: EPIPE, since Rust
/// ignores SIGPIPE), which would end a run whose files are still to be written or
/// whose children are still flying. So a line that cannot be written is dropped; the
/// run's outcome is in its files and its exit code.
fn write_line(to: &mut impl Write, line: std::fmt::Arguments<'_>) {
    let _ = writeln!(to, "{line}").and_then(|()| to.flush());
}

pub struct Progress {
    bar: Option<ProgressBar>,
    total: u64,
    last_line: Instant,
    started: Instant,
}

/// How often the plain lines come.
const LINE_EVERY: Duration = Duration::from_secs(2);

impl Progress {
    pub fn new(total_cycles: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total_cycles);
            if let Ok(style) = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} cycles, {msg} (eta {eta})",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Self {
            bar,
            total: total_cycles,
            last_line: Instant::now(),
            started: Instant::now(),
        }
    }

    /// `cycles` recorded so far, `misses` so far, `p99_us` of the end-to-end latency.
    pub fn update(&mut self, cycles: u64, misses: u64, p99_us: f64) {
        match &self.bar {
            Some(bar) => {
                bar.set_position(cycles);
                bar.set_message(format!("{misses} misses, p99 {p99_us:.0} us"));
            }
            None => {
                if self.last_line.elapsed() >= LINE_EVERY {
                    self.last_line = Instant::now();
                    stderr_line!(
                        "run: {:.1} s, {cycles}/{} cycles, {misses} misses, p99 {p99_us:.0} us",
                        self.started.elapsed().as_secs_f64(),
                        self.total
                    );
                }
            }
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reader that has gone, as a closed pipe is.
    struct Closed;

    impl Write for Closed {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            Err(std::io::ErrorKind::BrokenPipe.into())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Err(std::io::ErrorKind::BrokenPipe.into())
        }
    }

    #[test]
    fn a_line_to_a_closed_console_is_dropped_and_an_open_one_gets_it() {
        write_line(&mut Closed, format_args!("lost {}", 1));
        let mut open = Vec::new();
        write_line(&mut open, format_args!("kept {}", 2));
        assert_eq!(open, b"kept 2\n");
    }
}
