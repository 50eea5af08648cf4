//! The supervisor's latency histograms and loop-cycle counts, and their files: the
//! `.hgrm` percentile distribution and the `.hlog` interval log, in HdrHistogram's own
//! formats.

use std::path::Path;
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// A latency histogram in nanoseconds (1 ns to 60 s, 3 significant digits), allocated
/// once: recording never allocates.
#[derive(Debug, Clone)]
pub struct LatencyHistogram(hdrhistogram::Histogram<u64>);

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    pub fn new() -> Self {
        Self(
            hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3)
                .expect("constant histogram bounds are valid"),
        )
    }

    pub fn record_ns(&mut self, ns: u64) {
        self.0.saturating_record(ns.max(1));
    }

    /// Adds every value `other` recorded (both have the same bounds).
    pub fn add(&mut self, other: &LatencyHistogram) {
        // Same bounds: an add that cannot fail.
        let _ = self.0.add(&other.0);
    }

    pub fn inner(&self) -> &hdrhistogram::Histogram<u64> {
        &self.0
    }

    /// Count and percentiles in microseconds.
    pub fn percentiles_us(&self) -> Percentiles {
        let h = &self.0;
        let us = |v: u64| v as f64 / 1e3;
        Percentiles {
            count: h.len(),
            min_us: if h.is_empty() { 0.0 } else { us(h.min()) },
            p50_us: us(h.value_at_quantile(0.5)),
            p90_us: us(h.value_at_quantile(0.9)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            p9999_us: us(h.value_at_quantile(0.9999)),
            max_us: us(h.max()),
        }
    }
}

/// A histogram's summary.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub min_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub p9999_us: f64,
    pub max_us: f64,
}

/// A cycle longer than this is a stall: the host or the kernel took the core away
/// (vCPU steal, the kernel's real-time throttling of 50 ms a second), not the loop's
/// own work, which takes 10-20 us a cycle here.
pub const STALL_NS: u64 = 1_000_000;

/// The cycles of a loop that never sleeps (lockstep, the bench's ring), from the time
/// each one starts, and which of them were stalls: so that a rate can also be given
/// over the time the core was really the loop's, which is what compares two loops
/// measured at different moments of a shared host.
#[derive(Debug, Default, Clone, Copy)]
pub struct StallCount {
    first_ns: Option<u64>,
    last_ns: u64,
    cycles: u64,
    stalls: u64,
    stalled_ns: u64,
}

impl StallCount {
    /// A cycle starts at `now_ns` (so the one before it ended).
    pub fn mark(&mut self, now_ns: u64) {
        if self.first_ns.is_some() {
            let took = now_ns.saturating_sub(self.last_ns);
            self.cycles += 1;
            if took > STALL_NS {
                self.stalls += 1;
                self.stalled_ns += took;
            }
        } else {
            self.first_ns = Some(now_ns);
        }
        self.last_ns = now_ns;
    }

    pub fn report(&self) -> StallReport {
        let window_ns = self
            .last_ns
            .saturating_sub(self.first_ns.unwrap_or(self.last_ns));
        let free_ns = window_ns.saturating_sub(self.stalled_ns);
        StallReport {
            cycles: self.cycles,
            window_s: window_ns as f64 / 1e9,
            stalls_over_1ms: self.stalls,
            stalled_s: self.stalled_ns as f64 / 1e9,
            unstalled_per_s: (free_ns > 0)
                .then(|| (self.cycles - self.stalls) as f64 / (free_ns as f64 / 1e9)),
        }
    }
}

/// What a [`StallCount`] saw.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct StallReport {
    /// Whole cycles between the first and the last mark.
    pub cycles: u64,
    pub window_s: f64,
    /// Cycles longer than [`STALL_NS`], and the time they took together.
    pub stalls_over_1ms: u64,
    pub stalled_s: f64,
    /// The other cycles per second of the time they took (`None` without any).
    pub unstalled_per_s: Option<f64>,
}

/// HdrHistogram's percentile-distribution text format (the `.hgrm` files
/// HdrHistogram's `outputPercentileDistribution` writes and its plotter reads), which
/// the Rust crate does not produce. Values are divided by `unit_ratio` (1000: ns
/// recorded, us written); 5 percentile ticks per half distance, as HdrHistogram's
/// default.
pub fn hgrm_text(h: &hdrhistogram::Histogram<u64>, unit_ratio: f64) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = write!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    let mut total = 0u64;
    if !h.is_empty() {
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / unit_ratio;
            let q = v.quantile_iterated_to();
            if q < 1.0 {
                let _ = writeln!(
                    out,
                    "{value:12.3} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(out, "{value:12.3} {q:2.12} {total:10}");
            }
        }
    }
    let sub_buckets = 2u64.pow((2.0 * 10f64.powi(i32::from(h.sigfig()))).log2().ceil() as u32);
    let (mean, stdev, max) = if h.is_empty() {
        (0.0, 0.0, 0.0)
    } else {
        (
            h.mean() / unit_ratio,
            h.stdev() / unit_ratio,
            h.max() as f64 / unit_ratio,
        )
    };
    let _ = writeln!(
        out,
        "#[Mean    = {mean:12.3}, StdDeviation   = {stdev:12.3}]"
    );
    let _ = writeln!(
        out,
        "#[Max     = {max:12.3}, Total count    = {:12}]",
        h.len()
    );
    let _ = writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {sub_buckets:12}]",
        h.buckets()
    );
    out
}

/// One interval of an interval log.
pub struct LogInterval<'a> {
    /// Start, seconds since the log's start time.
    pub start_s: f64,
    pub duration_s: f64,
    pub histogram: &'a hdrhistogram::Histogram<u64>,
}

/// Writes an HdrHistogram V2 interval log (`.hlog`, compressed histograms, one line per
/// interval) with HdrHistogram's own writer; values recorded in ns are shown in us
/// (max value divisor 1000) by tools that read it.
pub fn write_hlog(
    path: &Path,
    start: std::time::SystemTime,
    tag: &str,
    intervals: &[LogInterval<'_>],
) -> std::io::Result<()> {
    use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
    use hdrhistogram::serialization::V2DeflateSerializer;
    let mut out = Vec::new();
    let mut serializer = V2DeflateSerializer::new();
    {
        let mut writer = IntervalLogWriterBuilder::new()
            .add_comment("quadloop latency interval log: values recorded in ns")
            .with_start_time(start)
            .with_base_time(start)
            .with_max_value_divisor(1000.0)
            .begin_log_with(&mut out, &mut serializer)
            .map_err(std::io::Error::other)?;
        let tag = Tag::new(tag);
        for i in intervals {
            writer
                .write_histogram(
                    i.histogram,
                    Duration::from_secs_f64(i.start_s.max(0.0)),
                    Duration::from_secs_f64(i.duration_s.max(0.0)),
                    tag,
                )
                .map_err(|e| std::io::Error::other(format!("{e:?}")))?;
        }
    }
    std::fs::write(path, out)
}

/// Every interval of a `.hlog` [`write_hlog`] wrote, added into one histogram.
pub fn read_hlog(path: &Path) -> std::io::Result<LatencyHistogram> {
    use base64::Engine;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    let text = std::fs::read(path)?;
    let mut total = LatencyHistogram::new();
    let mut deserializer = Deserializer::new();
    for entry in IntervalLogIterator::new(&text) {
        let entry =
            entry.map_err(|e| std::io::Error::other(format!("{}: {e:?}", path.display())))?;
        if let LogEntry::Interval(interval) = entry {
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(interval.encoded_histogram())
                .map_err(|e| std::io::Error::other(format!("{}: {e}", path.display())))?;
            let h: hdrhistogram::Histogram<u64> =
                deserializer
                    .deserialize(&mut bytes.as_slice())
                    .map_err(|e| std::io::Error::other(format!("{}: {e:?}", path.display())))?;
            total
                .0
                .add(&h)
                .map_err(|e| std::io::Error::other(format!("{}: {e:?}", path.display())))?;
        }
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stalls_are_the_cycles_over_1_ms_and_leave_the_rate_of_the_others() {
        let mut count = StallCount::default();
        let mut t = 5_000u64;
        count.mark(t);
        // 1000 cycles of 10 us, two of them taken away for 50 ms and 1.5 ms.
        for k in 0..1000u64 {
            t += match k {
                100 => 50_000_000,
                700 => 1_500_000,
                _ => 10_000,
            };
            count.mark(t);
        }
        let r = count.report();
        assert_eq!(r.cycles, 1000);
        assert_eq!(r.stalls_over_1ms, 2);
        assert!((r.stalled_s - 0.0515).abs() < 1e-12, "{r:?}");
        assert!(
            (r.window_s - (0.0515 + 998.0 * 1e-5)).abs() < 1e-12,
            "{r:?}"
        );
        let rate = r.unstalled_per_s.expect("rate");
        assert!((rate - 100_000.0).abs() < 1e-6, "{rate}");
        // Exactly 1 ms is still the loop's own (a stall is longer).
        let mut edge = StallCount::default();
        edge.mark(0);
        edge.mark(STALL_NS);
        assert_eq!(edge.report().stalls_over_1ms, 0);
        // Nothing marked, or one mark: no cycle, no rate, no panic.
        assert_eq!(StallCount::default().report().unstalled_per_s, None);
        let mut one = StallCount::default();
        one.mark(42);
        assert_eq!(one.report().cycles, 0);
    }

    #[test]
    fn hlog_reads_back_with_hdrhistograms_own_parser() {
        use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
        let (mut a, mut b) = (LatencyHistogram::new(), LatencyHistogram::new());
        for i in 0..1000u64 {
            a.record_ns(10_000 + i);
        }
        b.record_ns(2_000_000);
        let path = std::env::temp_dir().join(format!("quadloop-hlog-{}.hlog", std::process::id()));
        let intervals = [
            LogInterval {
                start_s: 0.0,
                duration_s: 1.0,
                histogram: a.inner(),
            },
            LogInterval {
                start_s: 1.0,
                duration_s: 1.0,
                histogram: b.inner(),
            },
        ];
        write_hlog(
            &path,
            std::time::SystemTime::now(),
            "end-to-end",
            &intervals,
        )
        .expect("written");
        let bytes = std::fs::read(&path).expect("read");
        // Read back whole by read_hlog: every interval's every value.
        let back = read_hlog(&path).expect("read back");
        let _ = std::fs::remove_file(&path);
        assert_eq!(back.inner().len(), 1001);
        assert_eq!(back.inner().max(), b.inner().max());
        assert_eq!(back.inner().min(), a.inner().min());
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("#[StartTime: "), "{text}");
        let mut counts = Vec::new();
        for entry in IntervalLogIterator::new(&bytes) {
            if let Ok(LogEntry::Interval(h)) = entry {
                assert_eq!(h.tag().map(|t| t.as_str()), Some("end-to-end"));
                counts.push(h.start_timestamp().as_secs_f64());
            }
        }
        assert_eq!(counts, vec![0.0, 1.0]);
    }

    #[test]
    fn hgrm_follows_hdrhistograms_layout() {
        let mut h = LatencyHistogram::new();
        for i in 1..=10_000u64 {
            h.record_ns(i * 1000); // 1 us .. 10 ms
        }
        let text = hgrm_text(h.inner(), 1000.0);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "       Value     Percentile TotalCount 1/(1-Percentile)"
        );
        assert_eq!(lines[1], "");
        // Rows: value, percentile, cumulative count, 1/(1-p); percentiles rise to 1.
        let rows: Vec<Vec<&str>> = lines[2..]
            .iter()
            .take_while(|l| !l.starts_with('#'))
            .map(|l| l.split_whitespace().collect())
            .collect();
        assert!(rows.len() > 20);
        let first: f64 = rows[0][0].parse().expect("value");
        assert!((first - 1.0).abs() < 0.01, "first value {first}");
        let last = rows.last().expect("rows");
        assert_eq!(
            last.len(),
            3,
            "the 100% row has no 1/(1-p) column: {last:?}"
        );
        assert_eq!(last[1], "1.000000000000");
        assert_eq!(last[2], "10000");
        let mut previous = -1.0;
        for r in &rows {
            let q: f64 = r[1].parse().expect("percentile");
            assert!(q >= previous);
            previous = q;
        }
        let footer: Vec<&str> = lines
            .iter()
            .filter(|l| l.starts_with("#["))
            .copied()
            .collect();
        assert_eq!(footer.len(), 3);
        assert!(
            footer[1].contains("Total count    =        10000"),
            "{}",
            footer[1]
        );
        assert!(
            footer[2].ends_with("SubBuckets     =         2048]"),
            "{}",
            footer[2]
        );
    }
}
