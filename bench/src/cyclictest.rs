//! cyclictest (rt-tests) on the loop's core: the machine's own timer latency, without
//! the project's code, at the lowest rate of the stage at rate (its interval, rounded to
//! whole microseconds) for `--rate-seconds`, at the loop's priority (none with
//! `--no-rt`) and `--default-system` (it leaves the power management alone, as the loop
//! does). Its latency is what the ring's tick jitter is: actual minus intended wake-up
//! on an absolute clock. Where cyclictest is not on PATH the bench says so and how to
//! install it; that is no failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::{BenchError, Plan};
use launcher::children::Children;
use quadloop_console::files::WriteError;
use timing::histogram::Percentiles;

/// How to install cyclictest where it is missing.
pub const INSTALL_HINT: &str = "apt-get install rt-tests";
/// The histogram's upper end, us: a latency beyond it counts as an overflow.
pub(super) const HISTOGRAM_US: u64 = 20_000;

/// What became of cyclictest in one bench.
pub(super) enum Cyclictest {
    /// `--skip-cyclictest`.
    Skipped,
    /// Not on PATH: why, as the bench says it.
    Missing(String),
    Ran(Result<CyclictestNumbers, BenchError>),
}

impl Cyclictest {
    /// Not failed: skipped, missing, or run.
    pub(super) fn completed(&self) -> bool {
        !matches!(self, Cyclictest::Ran(Err(_)))
    }
}

/// cyclictest's latency, us, from its histogram (1 us buckets).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CyclictestLatency {
    /// Wake-ups measured (in the histogram and beyond it).
    pub cycles: u64,
    pub min_us: f64,
    pub avg_us: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Wake-ups later than the histogram's end; a percentile among them is given as
    /// the max.
    pub overflows: u64,
}

/// One run of cyclictest, as the JSON shows it.
#[derive(Debug, Clone, Serialize)]
pub struct CyclictestNumbers {
    pub path: PathBuf,
    /// Its arguments, as run.
    pub args: Vec<String>,
    pub core: Option<usize>,
    pub rt_priority: Option<i32>,
    pub rate_hz: f64,
    pub interval_us: u64,
    pub loops: u64,
    pub latency: CyclictestLatency,
    /// The bare periodic ring's tick jitter at the same rate, where it ran.
    pub ring_tick_jitter_us: Option<Percentiles>,
}

/// `name`'s first executable file on PATH.
fn find_on_path(name: &str) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(name))
        .find(|f| {
            f.metadata()
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
}

/// The sentence the bench says where cyclictest is missing.
fn missing_reason() -> String {
    format!("cyclictest is not installed (not found on PATH); install it with `{INSTALL_HINT}` (Debian package rt-tests)")
}

/// The rate cyclictest wakes at: the lowest of the bench's `--rates`.
pub(super) fn rate_hz(plan: &Plan) -> f64 {
    plan.args
        .rates
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

/// Runs cyclictest as `plan` says, unless skipped or missing, at [`rate_hz`];
/// `ring_tick_jitter_us` is the ring's at that rate, to set beside it.
pub(super) fn measure(
    plan: &Plan,
    ring_tick_jitter_us: Option<Percentiles>,
    scratch: &Path,
) -> Cyclictest {
    if plan.args.skip_cyclictest {
        return Cyclictest::Skipped;
    }
    let Some(path) = find_on_path("cyclictest") else {
        return Cyclictest::Missing(missing_reason());
    };
    let rate_hz = rate_hz(plan);
    let run = CyclictestRun {
        core: plan.options.placement.roles[0],
        rt_priority: plan.options.rt_priority,
        interval_us: ((1e6 / rate_hz).round() as u64).max(1),
        loops: quadloop_core::clock::cycles(plan.args.rate_seconds, rate_hz).max(1.0) as u64,
    };
    stderr_line!(
        "bench: cyclictest on core {}, {} us interval, {} loops ...",
        run.core.map_or_else(|| "any".to_owned(), |c| c.to_string()),
        run.interval_us,
        run.loops
    );
    Cyclictest::Ran(
        run.run(&path, scratch)
            .map(|(args, latency)| CyclictestNumbers {
                path,
                args,
                core: run.core,
                rt_priority: run.rt_priority,
                rate_hz,
                interval_us: run.interval_us,
                loops: run.loops,
                latency,
                ring_tick_jitter_us,
            }),
    )
}

/// What one cyclictest run is asked.
struct CyclictestRun {
    core: Option<usize>,
    rt_priority: Option<i32>,
    interval_us: u64,
    loops: u64,
}

impl CyclictestRun {
    fn args(&self) -> Vec<String> {
        let mut args: Vec<String> = ["-q", "--default-system", "-t", "1"]
            .map(str::to_owned)
            .into();
        if let Some(core) = self.core {
            args.extend(["-a".to_owned(), core.to_string()]);
        }
        if let Some(p) = self.rt_priority {
            args.extend(["-m".to_owned(), "-p".to_owned(), p.to_string()]);
        }
        args.extend([
            "-i".to_owned(),
            self.interval_us.to_string(),
            "-l".to_owned(),
            self.loops.to_string(),
            "-h".to_owned(),
            HISTOGRAM_US.to_string(),
        ]);
        args
    }

    /// Runs `path` with its stdout and stderr in `scratch`, killed if it runs 30 s
    /// past its time; its arguments and latency.
    fn run(
        &self,
        path: &Path,
        scratch: &Path,
    ) -> Result<(Vec<String>, CyclictestLatency), BenchError> {
        std::fs::create_dir_all(scratch).map_err(WriteError::at(scratch))?;
        let (out_path, err_path) = (
            scratch.join("cyclictest.out"),
            scratch.join("cyclictest.err"),
        );
        let file = |p: &Path| std::fs::File::create(p).map_err(WriteError::at(p));
        let args = self.args();
        let child = Command::new(path)
            .args(&args)
            .stdin(Stdio::null())
            .stdout(file(&out_path)?)
            .stderr(file(&err_path)?)
            .spawn()
            .map_err(|e| BenchError::Failed(format!("cannot start {}: {e}", path.display())))?;
        let mut children = Children::default();
        children.push("cyclictest", child);
        let limit = Duration::from_micros(self.interval_us.saturating_mul(self.loops))
            + Duration::from_secs(30);
        let code = await_exit(&mut children, limit)?;
        let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
        if code != Some(0) {
            let code = code.map_or_else(|| "a signal".to_owned(), |c| format!("exit code {c}"));
            return Err(BenchError::Failed(format!(
                "cyclictest ended with {code}: {}",
                stderr.trim()
            )));
        }
        let stdout = std::fs::read_to_string(&out_path)
            .map_err(|e| BenchError::Failed(format!("cannot read {}: {e}", out_path.display())))?;
        let latency = parse_histogram(&stdout)
            .map_err(|e| BenchError::Failed(format!("cyclictest's output: {e}")))?;
        Ok((args, latency))
    }
}

/// Waits for the one child to end, at most `limit` (then it is killed): its exit code.
fn await_exit(children: &mut Children, limit: Duration) -> Result<Option<i32>, BenchError> {
    let started = Instant::now();
    loop {
        if let Some(exit) = children.reap().into_iter().next() {
            return Ok(exit.code);
        }
        if started.elapsed() > limit {
            children.finish(Duration::from_secs(2));
            return Err(BenchError::Failed(format!(
                "cyclictest did not finish within {limit:?} (killed)"
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The value of a `# Name: value` summary line of cyclictest's histogram output.
fn summary_value(text: &str, name: &str) -> Result<f64, String> {
    let prefix = format!("# {name}:");
    text.lines()
        .find_map(|l| l.strip_prefix(&prefix))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse::<f64>().ok())
        .ok_or_else(|| format!("no `{prefix}` line with a number"))
}

/// The buckets of cyclictest's histogram: `(latency us, count)` lines.
fn buckets(text: &str) -> Vec<(u64, u64)> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            let us = it.next()?.parse::<u64>().ok()?;
            let count = it.next()?.parse::<u64>().ok()?;
            Some((us, count))
        })
        .collect()
}

/// The latency in cyclictest's `-q -h` output (one thread): its buckets, min, avg,
/// max and overflows; percentiles by nearest rank over all wake-ups, those beyond the
/// histogram counted as the max.
fn parse_histogram(text: &str) -> Result<CyclictestLatency, String> {
    let buckets = buckets(text);
    let overflows = summary_value(text, "Histogram Overflows")? as u64;
    let max_us = summary_value(text, "Max Latencies")?;
    let in_histogram: u64 = buckets.iter().map(|b| b.1).sum();
    let cycles = in_histogram + overflows;
    if cycles == 0 {
        return Err("no wake-up measured".to_owned());
    }
    let percentile = |q: f64| {
        let rank = ((q * cycles as f64).ceil() as u64).max(1);
        let mut seen = 0;
        buckets
            .iter()
            .find(|(_, count)| {
                seen += count;
                seen >= rank
            })
            .map_or(max_us, |b| b.0 as f64)
    };
    Ok(CyclictestLatency {
        cycles,
        min_us: summary_value(text, "Min Latencies")?,
        avg_us: summary_value(text, "Avg Latencies")?,
        p50_us: percentile(0.5),
        p99_us: percentile(0.99),
        max_us,
        overflows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// cyclictest 2.40's `-q -h 6` output, shortened: 10 wake-ups, 2 beyond 6 us.
    const OUTPUT: &str = "# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000
000001 000000
000002 000003
000003 000004
000004 000000
000005 000001
# Total: 000000008
# Min Latencies: 00002
# Avg Latencies: 00031
# Max Latencies: 00190
# Histogram Overflows: 00002
# Histogram Overflow at cycle number:
# Thread 0: 00004 00009
";

    #[test]
    fn the_latency_comes_from_the_histogram_with_overflows_counted_as_the_max() {
        let l = parse_histogram(OUTPUT).expect("parsed");
        assert_eq!((l.cycles, l.overflows), (10, 2));
        assert_eq!((l.min_us, l.avg_us, l.max_us), (2.0, 31.0, 190.0));
        // Rank 5 of 10 is in the 3 us bucket; rank 10 is an overflow.
        assert_eq!((l.p50_us, l.p99_us), (3.0, 190.0));
        assert!(parse_histogram("# Histogram\n").is_err());
    }

    #[test]
    fn the_arguments_pin_and_prioritise_only_where_asked() {
        let run = CyclictestRun {
            core: Some(1),
            rt_priority: Some(80),
            interval_us: 1000,
            loops: 3000,
        };
        let args = run.args().join(" ");
        assert_eq!(
            args,
            "-q --default-system -t 1 -a 1 -m -p 80 -i 1000 -l 3000 -h 20000"
        );
        let plain = CyclictestRun {
            core: None,
            rt_priority: None,
            ..run
        };
        assert_eq!(
            plain.args().join(" "),
            "-q --default-system -t 1 -i 1000 -l 3000 -h 20000"
        );
        assert!(missing_reason().contains(INSTALL_HINT));
    }
}
