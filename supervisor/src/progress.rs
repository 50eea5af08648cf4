//! Progress during a run: a bar on a terminal (elapsed, remaining, cycles, misses so
//! far, current p99), plain periodic lines otherwise (CI logs, pipes). Written to
//! stderr so that stdout keeps only the run's summary.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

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
                    eprintln!(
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
