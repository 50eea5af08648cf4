//! One phase of the bench: what it gave, the load before it and the steal during it.

use std::time::Instant;

use super::BenchError;
use timing::steal::StealClock;

/// One phase's outcome, its load average before and the steal during it.
pub(super) struct Phase<T> {
    pub(super) outcome: Result<T, BenchError>,
    pub(super) load: Option<[f64; 3]>,
    pub(super) steal_fraction: Option<f64>,
}

impl<T> Phase<T> {
    /// The phase's numbers, if it succeeded.
    pub(super) fn numbers(&self) -> Option<&T> {
        self.outcome.as_ref().ok()
    }
}

/// Runs `f` and measures the share of its wall time stolen from the loop's core.
pub(super) fn phase<T>(
    steal: &mut Option<StealClock>,
    f: impl FnOnce() -> Result<T, BenchError>,
) -> Phase<T> {
    let load = load_average();
    if let Some(s) = steal.as_mut() {
        s.sample();
    }
    let started = Instant::now();
    let outcome = f();
    let wall_s = started.elapsed().as_secs_f64();
    let steal_fraction = steal
        .as_mut()
        .map(|s| s.sample() as f64 / 1e9 / wall_s.max(1e-9));
    Phase {
        outcome,
        load,
        steal_fraction,
    }
}

/// /proc/loadavg's first three numbers.
fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|s| s.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}
