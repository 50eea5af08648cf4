//! Renders the run figures from synthetic data for a visual check: the four flight
//! figures of a 10,000-row record, the latency figures of a 200,000-cycle run, and
//! in `wide/` and `empty/` those of a run whose latencies span decades (log axis)
//! and of a run with nothing to draw.
//!
//! ```sh
//! cargo run -p figures --example render_figures -- DIR
//! ```
//!
//! `DIR` defaults to `target/figures`; it is created if needed. Each file written
//! is printed with its size in bytes.

use std::error::Error;
use std::path::{Path, PathBuf};

use figures::{
    synthetic, write_flight_figures, write_latency_figures, LatencySeries, NamedHistogram,
    RunEnding,
};

fn main() -> Result<(), Box<dyn Error>> {
    let dir = std::env::args_os()
        .nth(1)
        .map_or_else(|| PathBuf::from("target/figures"), PathBuf::from);
    let mut written = write_flight_figures(
        &dir,
        &synthetic::flight(10_000, 0.001),
        "preset paper, 1000 Hz",
        RunEnding::default(),
    )?;
    written.extend(write_latency_runs(&dir)?);
    for path in written {
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        println!("{} {size}", path.display());
    }
    Ok(())
}

/// Writes the latency figures of the three synthetic runs into `dir`, `dir/wide`
/// and `dir/empty`; returns the paths.
fn write_latency_runs(dir: &Path) -> Result<Vec<PathBuf>, Box<dyn Error>> {
    let a = synthetic::lognormal_histogram(1, 200_000, 180.0, 0.25)?;
    let b = synthetic::lognormal_histogram(2, 200_000, 40.0, 0.6)?;
    let c = synthetic::lognormal_histogram(3, 200_000, 12.0, 0.4)?;
    let histograms = [
        NamedHistogram {
            label: "end-to-end",
            histogram: &a,
        },
        NamedHistogram {
            label: "controller",
            histogram: &b,
        },
        NamedHistogram {
            label: "bus hop",
            histogram: &c,
        },
    ];
    let (end_to_end, misses) = synthetic::latency_series(200_000, 180.0);
    let series = LatencySeries {
        end_to_end: &end_to_end,
        misses: &misses,
        deadline_us: 1000.0,
        ending: figures::RunEnding::default(),
    };
    let mut written = write_latency_figures(dir, &histograms, &series, "preset paper, 1000 Hz")?;

    // Every 997th cycle 300 times slower: the latencies span decades.
    let (mut wide, misses) = synthetic::latency_series(20_000, 20.0);
    for (k, p) in wide.iter_mut().enumerate() {
        if k % 997 == 0 {
            p.1 *= 300.0;
        }
    }
    let wide_series = LatencySeries {
        end_to_end: &wide,
        misses: &misses,
        deadline_us: 1000.0,
        ending: figures::RunEnding::default(),
    };
    written.extend(write_latency_figures(
        &dir.join("wide"),
        &histograms[2..],
        &wide_series,
        "wide",
    )?);

    let nothing = LatencySeries {
        end_to_end: &[],
        misses: &[],
        deadline_us: 1000.0,
        ending: figures::RunEnding::default(),
    };
    written.extend(write_latency_figures(
        &dir.join("empty"),
        &[],
        &nothing,
        "empty",
    )?);
    Ok(written)
}
