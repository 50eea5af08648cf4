//! What `supervisor bench` prints of the stage at rate and of cyclictest: a line for
//! the ring, the loop and their ratio at each rate, then cyclictest beside the ring's
//! tick jitter.

use super::cyclictest::{Cyclictest, CyclictestNumbers, HISTOGRAM_US};
use super::loop_run::LoopNumbers;
use super::rates::{AtRate, LoopOverRing, PercentileRatios};
use super::ring::RingNumbers;
use super::rounds::Measured;
use super::table::{ratio_text, thousands};
use super::{BenchError, Plan};
use scenario::record::RunEnd;
use timing::deadline::MissCounts;
use timing::histogram::Percentiles;

/// Prints the stage at rate (unless skipped) and cyclictest.
pub(super) fn print(plan: &Plan, measured: &Measured) {
    if let Some(rates) = &measured.rates {
        print_rates(plan, rates);
    }
    print_cyclictest(&measured.cyclictest);
}

/// One line of the table, its cells in the header's order.
fn rate_line(cells: [&str; 13]) -> String {
    let [rate, phase, cycles, missed, late, tick, stall, l50, l99, lmax, j50, j99, jmax] = cells;
    format!(
        "  {rate:<10} {phase:<9} {cycles:>7} {missed:>7} {late:>8} {tick:>9} {stall:>10} {l50:>8} {l99:>8} {lmax:>8} {j50:>8} {j99:>8} {jmax:>8}"
    )
}

fn print_rates(plan: &Plan, rates: &[AtRate]) {
    stdout_line!(
        "  at rate: the bare ring on a clock and the realtime loop, {} s each: cycles judged and missed (the ratios: of the shares missed), latency and tick jitter in us",
        plan.args.rate_seconds
    );
    stdout_line!(
        "{}",
        rate_line([
            "rate",
            "",
            "cycles",
            "missed",
            "late ans",
            "tick late",
            "host stall",
            "lat p50",
            "lat p99",
            "lat max",
            "jit p50",
            "jit p99",
            "jit max",
        ])
    );
    for at in rates {
        let rate = format!("{} Hz", thousands(at.rate_hz));
        match &at.ring.outcome {
            Ok(r) => stdout_line!("{}", ring_row(&rate, r)),
            Err(e) => stdout_line!("{}", failed_row(&rate, "ring", e)),
        }
        match &at.realtime.outcome {
            Ok(l) => stdout_line!("{}", loop_row(l)),
            Err(e) => stdout_line!("{}", failed_row("", "loop", e)),
        }
        if let Some(c) = at.comparison() {
            let m = &c.misses;
            let misses = [m.all, m.late_answer, m.tick_late, m.host_stall].map(ratio_of);
            let [l50, l99, lmax] = percentile_ratios(&c.latency_us);
            let [j50, j99, jmax] = percentile_ratios(&c.tick_jitter_us);
            let [all, late, tick, stall] = misses.each_ref().map(String::as_str);
            stdout_line!(
                "{}",
                rate_line([
                    "",
                    "loop/ring",
                    "",
                    all,
                    late,
                    tick,
                    stall,
                    &l50,
                    &l99,
                    &lmax,
                    &j50,
                    &j99,
                    &jmax,
                ])
            );
        }
    }
}

fn ratio_of(r: LoopOverRing) -> String {
    ratio_text(r.loop_over_ring)
}

fn percentile_ratios(p: &PercentileRatios) -> [String; 3] {
    [p.p50, p.p99, p.max].map(ratio_of)
}

fn failed_row(rate: &str, phase: &str, e: &BenchError) -> String {
    format!("  {rate:<10} {phase:<9} FAILED: {e}")
}

/// The cells of a phase: judged cycles, misses by class, latency, tick jitter.
fn phase_cells(
    misses: Option<&MissCounts>,
    latency: &Percentiles,
    jitter: Option<&Percentiles>,
) -> [String; 11] {
    let count = |n: fn(&MissCounts) -> u64| {
        misses.map_or_else(|| "-".to_owned(), |m| thousands(n(m) as f64))
    };
    let us = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.1}"));
    [
        misses.map_or_else(|| "-".to_owned(), |m| thousands(m.cycles_checked as f64)),
        count(MissCounts::misses),
        count(|m| m.stage_late.iter().sum::<u64>() + m.lost),
        count(|m| m.tick_late),
        count(|m| m.host_stall),
        us(Some(latency.p50_us)),
        us(Some(latency.p99_us)),
        us(Some(latency.max_us)),
        us(jitter.map(|j| j.p50_us)),
        us(jitter.map(|j| j.p99_us)),
        us(jitter.map(|j| j.max_us)),
    ]
}

fn row(rate: &str, phase: &str, cells: &[String; 11]) -> String {
    let c = cells.each_ref().map(String::as_str);
    rate_line([
        rate, phase, c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10],
    ])
}

fn ring_row(rate: &str, r: &RingNumbers) -> String {
    let periodic = r.periodic.as_ref();
    let cells = phase_cells(
        periodic.map(|p| &p.misses),
        &r.rtt_us,
        periodic.map(|p| &p.tick_jitter_us),
    );
    row(rate, "ring", &cells)
}

fn loop_row(l: &LoopNumbers) -> String {
    let cells = phase_cells(
        l.misses.as_ref(),
        &l.loop_latency_us,
        l.tick_jitter_us.as_ref(),
    );
    let mut line = row("", "loop", &cells);
    if l.end != RunEnd::Completed {
        line.push_str(&format!("  ({})", l.end));
    }
    line
}

fn print_cyclictest(c: &Cyclictest) {
    match c {
        Cyclictest::Skipped => {}
        Cyclictest::Missing(reason) => stdout_line!("  cyclictest: {reason}"),
        Cyclictest::Ran(Err(e)) => stdout_line!("  cyclictest FAILED: {e}"),
        Cyclictest::Ran(Ok(n)) => print_cyclictest_numbers(n),
    }
}

fn print_cyclictest_numbers(n: &CyclictestNumbers) {
    let l = &n.latency;
    let core = n
        .core
        .map_or_else(|| "any core".to_owned(), |c| format!("core {c}"));
    stdout_line!(
        "  cyclictest on {core} every {} us ({} Hz), {} wake-ups: latency p50 {:.1} us  p99 {:.1} us  max {:.1} us{}",
        n.interval_us,
        thousands(n.rate_hz),
        thousands(l.cycles as f64),
        l.p50_us,
        l.p99_us,
        l.max_us,
        if l.overflows > 0 {
            format!(" ({} beyond {HISTOGRAM_US} us)", l.overflows)
        } else {
            String::new()
        }
    );
    if let Some(j) = &n.ring_tick_jitter_us {
        stdout_line!(
            "  the bare ring's tick jitter at {} Hz:          p50 {:.1} us  p99 {:.1} us  max {:.1} us",
            thousands(n.rate_hz),
            j.p50_us,
            j.p99_us,
            j.max_us
        );
    }
}
