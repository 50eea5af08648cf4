//! A replayed sweep of 540 cells (6 rates x 5 eps x 3 discretizations x 2 interval
//! policies x 3 noise levels, 2 s each) on a recorded timing, timed whole: on every
//! core, then on one, in the same run, so that the speed-up is a ratio of two numbers
//! measured side by side on the same machine.
//!
//! Run: `cargo bench -p sweep --bench replay_sweep` (the timing: a synthetic 1 kHz
//! recording with 0-200 us of jitter and a 20 ms stall a second; set
//! `QUADLOOP_TIMING=RUN_DIR` to replay a real run's instead).

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use scenario::replay::RecordedTiming;
use sweep::{self, SweepArgs};

#[derive(Parser)]
struct Grid {
    #[command(flatten)]
    sweep: SweepArgs,
}

/// Ten seconds at 1 kHz, as a run on a stormy day records them.
fn synthetic_timing() -> RecordedTiming {
    RecordedTiming::synthetic(
        1_000_000,
        10_000,
        20_000,
        |k| {
            if k % 1000 == 500 {
                20_000_000
            } else {
                (k * 7919 % 200) * 1000
            }
        },
        |k| Some(60_000 + (k * 104_729 % 50) * 1000),
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scratch = std::env::temp_dir().join(format!("quadloop-bench-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&scratch)?;
    let timing = match std::env::var_os("QUADLOOP_TIMING") {
        Some(dir) => PathBuf::from(dir),
        None => {
            let path = scratch.join("sample_times.csv");
            std::fs::write(&path, synthetic_timing().to_csv())?;
            path
        }
    };
    let base = scenario::config::preset("paper").ok_or("the paper preset is missing")?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut seconds = Vec::new();
    for jobs in [cores, 1] {
        let args = Grid::parse_from([
            "sweep",
            "--mode",
            "replay",
            "--timing",
            &timing.display().to_string(),
            "--eps",
            "0.002,0.005,0.01,0.02,0.05",
            "--intervals",
            "measured,nominal",
            "--noise",
            "0,0.0001,0.001",
            "--jobs",
            &jobs.to_string(),
        ])
        .sweep;
        let out = scratch.join(format!("jobs-{jobs}"));
        let started = Instant::now();
        let results = sweep::run(&base, &args, &out)?;
        let s = started.elapsed().as_secs_f64();
        println!(
            "replayed sweep, {} cells, {jobs} worker(s): {s:.2} s ({:.1} cells/s)",
            results.len(),
            results.len() as f64 / s
        );
        seconds.push(s);
    }
    println!(
        "speed-up of {cores} workers over one, same run: {:.2}x",
        seconds[1] / seconds[0]
    );
    std::fs::remove_dir_all(&scratch)?;
    Ok(())
}
