//! What `supervisor bench` prints: the setting, a line a round, the median round's
//! rates and latencies beside the realtime run's, then the verdict on the goal and
//! what the median round and the realtime run saw, then the stage at rate and
//! cyclictest ([`super::rates_table`]). The verdict's wording is shared with `--pool`.

use scenario::record::RunEnd;
use timing::histogram::{Percentiles, StallReport};

use super::rounds::{Measured, Round};
use super::stats::{MedianInterval, Ratios, RoundRatios};
use super::{BenchError, Plan, GOAL_RATIO, MEDIAN_CONFIDENCE};

/// Prints the goal's table (the rates' follows it: `rates_table`).
pub(super) fn print(plan: &Plan, measured: &Measured, ratios: &Ratios) {
    print_setting(plan);
    print_rounds(measured, ratios);
    print_latencies(plan, measured, ratios);
    print_verdict(ratios);
    print_median_round(measured, ratios);
    print_realtime(measured);
    print_incomplete(measured);
}

/// Groups digits by thousands: 62813 -> "62,813".
pub(super) fn thousands(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    let digits = format!("{:.0}", v.abs());
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    if v < 0.0 {
        format!("-{out}")
    } else {
        out
    }
}

/// A ratio to three places, "-" for none.
pub(super) fn ratio_text(r: Option<f64>) -> String {
    r.map_or_else(|| "-".to_owned(), |r| format!("{r:.3}"))
}

/// A share in percent to one place, "?" where unknown.
fn percent(f: Option<f64>) -> String {
    f.map_or_else(|| "?".to_owned(), |f| format!("{:.1}%", f * 1e2))
}

/// Whether a median `ratio` meets the goal, as the verdict line says it.
pub(super) fn met_text(ratio: f64) -> &'static str {
    if ratio >= GOAL_RATIO {
        "met"
    } else {
        "NOT met"
    }
}

/// The line that gives `interval` of the median over `values` ("rounds", "runs") and
/// the goal's verdict on it, followed by `if_undecided` when it straddles the goal.
pub(super) fn interval_line(
    interval: Option<MedianInterval>,
    values: &str,
    if_undecided: &str,
) -> String {
    let Some(i) = interval else {
        return format!(
            "  too few {values} for a {:.0}% interval of the median (6 at least)",
            MEDIAN_CONFIDENCE * 1e2
        );
    };
    let verdict = i.verdict(GOAL_RATIO);
    let hint = if verdict == "undecided" {
        if_undecided
    } else {
        ""
    };
    format!(
        "  the median's {:.1}% interval over the {values}: {:.3} to {:.3}; judged on it, the goal is {verdict}{hint}",
        i.coverage * 1e2,
        i.low,
        i.high,
    )
}

/// The machine's cores, where the loop and the supervisor run, and the scheduling
/// asked for.
fn print_setting(plan: &Plan) {
    let rt_text = match plan.options.rt_priority {
        Some(p) => format!("SCHED_FIFO {p} asked"),
        None => "default scheduling (--no-rt)".to_owned(),
    };
    let core_text = |c: Option<usize>| c.map_or_else(|| "any".to_owned(), |c| c.to_string());
    stdout_line!(
        "quadloop bench: {} cores; loop on core {}, supervisor on core {}; {rt_text}",
        plan.cores,
        core_text(plan.options.placement.roles[0]),
        core_text(plan.options.placement.supervisor),
    );
}

/// One line of the rounds' table, its cells in the header's order.
fn round_line(cells: [&str; 10]) -> String {
    let [round, ring, lockstep, ratio, ring_steal, lockstep_steal, unstolen, stalls, unstalled, load] =
        cells;
    format!(
        "  {round:<6} {ring:>12} {lockstep:>12} {ratio:>7} {ring_steal:>11} {lockstep_steal:>15} {unstolen:>15} {stalls:>13} {unstalled:>16} {load:>6}"
    )
}

/// A line a round, then each failed phase's error.
fn print_rounds(measured: &Measured, ratios: &Ratios) {
    stdout_line!(
        "{}",
        round_line([
            "round",
            "ring /s",
            "lockstep /s",
            "ratio",
            "ring steal",
            "lockstep steal",
            "ratio unstolen",
            "ring stalls",
            "ratio unstalled",
            "load",
        ])
    );
    for (i, (round, r)) in measured.rounds.iter().zip(&ratios.rounds).enumerate() {
        stdout_line!("{}", round_row(i + 1, round, r));
    }
    for round in &measured.rounds {
        if let Err(e) = &round.ring.outcome {
            stdout_line!("{}", failed_row("bare ring", e));
        }
        if let Err(e) = &round.lockstep.outcome {
            stdout_line!("{}", failed_row("lockstep loop", e));
        }
    }
}

/// Round `number`'s line: rates, ratios, steal, stalls and the load before its ring.
fn round_row(number: usize, round: &Round, r: &RoundRatios) -> String {
    let rate = |o: Option<f64>| o.map_or_else(|| "FAILED".to_owned(), thousands);
    let stalled_ms = |s: Option<StallReport>| {
        s.map_or_else(
            || "?".to_owned(),
            |s| format!("{:.0} ms", s.stalled_s * 1e3),
        )
    };
    let (ring, lockstep) = (round.ring.numbers(), round.lockstep.numbers());
    let stalls = format!(
        "{} / {}",
        stalled_ms(ring.and_then(|r| r.cycle_stalls)),
        stalled_ms(lockstep.and_then(|l| l.cycle_stalls))
    );
    let load = round
        .ring
        .load
        .map_or_else(|| "?".to_owned(), |l| format!("{:.2}", l[0]));
    round_line([
        &number.to_string(),
        &rate(ring.map(|r| r.round_trips_per_s)),
        &rate(lockstep.map(|l| l.cycles_per_s)),
        &ratio_text(r.raw),
        &percent(round.ring.steal_fraction),
        &percent(round.lockstep.steal_fraction),
        &ratio_text(r.unstolen),
        &stalls,
        &ratio_text(r.unstalled),
        &load,
    ])
}

/// One line of the latency table: its label, then its cells in the header's order.
fn latency_line(label: &str, cells: [&str; 6]) -> String {
    let [rate, p50, p99, p999, max, samples] = cells;
    format!("  {label:<28} {rate:>9} {p50:>9} {p99:>9} {p999:>9} {max:>9} {samples:>10}")
}

/// Prints a row of the latency table: `label`, its rate and its latencies.
fn print_latency_row(label: &str, rate: f64, p: &Percentiles) {
    let us = |v: f64| format!("{v:.1}");
    let line = latency_line(
        label,
        [
            &thousands(rate),
            &us(p.p50_us),
            &us(p.p99_us),
            &us(p.p999_us),
            &us(p.max_us),
            &thousands(p.count as f64),
        ],
    );
    stdout_line!("{line}");
}

fn failed_row(label: &str, e: &BenchError) -> String {
    format!("  {label:<28} FAILED: {e}")
}

/// The median round's ring and lockstep loop and the realtime run: rate and latency.
fn print_latencies(plan: &Plan, measured: &Measured, ratios: &Ratios) {
    stdout_line!(
        "  latency: ring = A's measurement published -> A's command received; loops = measurement published -> command at the plant"
    );
    stdout_line!(
        "{}",
        latency_line(
            "",
            ["per s", "p50 us", "p99 us", "p99.9 us", "max us", "samples"]
        )
    );
    if let (Some(r), Some(l)) = measured.round_numbers(ratios.median_round) {
        let ring_label = format!("bare ring, {} s (median)", plan.args.ring_seconds);
        print_latency_row(&ring_label, r.round_trips_per_s, &r.rtt_us);
        let loop_label = format!("lockstep loop, {} s (median)", l.duration_s);
        print_latency_row(&loop_label, l.cycles_per_s, &l.loop_latency_us);
    }
    match measured.realtime.as_ref().map(|r| &r.outcome) {
        Some(Ok(l)) => {
            let label = format!("realtime loop, {} s @ 1 kHz", l.duration_s);
            print_latency_row(&label, l.cycles_per_s, &l.loop_latency_us);
        }
        Some(Err(e)) => stdout_line!("{}", failed_row("realtime loop", e)),
        None => stdout_line!("  {:<28} skipped", "realtime loop"),
    }
}

/// The goal's ratio of the median round and its interval over the rounds.
fn print_verdict(ratios: &Ratios) {
    let Some(ratio) = ratios.unstalled else {
        return;
    };
    stdout_line!(
        "  lockstep cycles/s over ring round trips/s, unstalled cycles, median of {} rounds: {ratio:.3} (goal: within 10%, >= {GOAL_RATIO}): {}; medians of the raw ratio {}, per unstolen second {}",
        ratios.judged,
        met_text(ratio),
        ratio_text(ratios.raw),
        ratio_text(ratios.unstolen),
    );
    stdout_line!(
        "{}",
        interval_line(
            ratios.interval,
            "rounds",
            " (one run's rounds share the host's moment: pool several runs with `supervisor bench --pool`)"
        )
    );
}

/// The median round's cycles, and how many of them stalled.
fn print_median_round(measured: &Measured, ratios: &Ratios) {
    let (ring, lockstep) = measured.round_numbers(ratios.median_round);
    if let Some(r) = ring {
        stdout_line!(
            "  median ring: {} round trips in {:.3} s, {} of them over 1 ms ({:.1} ms together)",
            thousands(r.round_trips as f64),
            r.measured_s,
            r.cycle_stalls.map_or(0, |s| s.stalls_over_1ms),
            r.cycle_stalls.map_or(0.0, |s| s.stalled_s) * 1e3
        );
    }
    if let Some(l) = lockstep {
        stdout_line!(
            "  median lockstep: {} cycles, {:.3} s from the first measurement to the last ({:.3} s of wall time), {} of them over 1 ms ({:.1} ms together)",
            thousands(l.cycles_completed as f64),
            l.cycle_stalls.map_or(0.0, |s| s.window_s),
            l.wall_time_s,
            l.cycle_stalls.map_or(0, |s| s.stalls_over_1ms),
            l.cycle_stalls.map_or(0.0, |s| s.stalled_s) * 1e3
        );
    }
}

/// The realtime run's tick jitter, late commands and steal.
fn print_realtime(measured: &Measured) {
    let Some(l) = measured.realtime_numbers() else {
        return;
    };
    let Some(j) = &l.tick_jitter_us else {
        return;
    };
    stdout_line!(
        "  realtime tick jitter: p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us; commands late: {} of {} cycles; steal {}",
        j.p50_us,
        j.p99_us,
        j.p999_us,
        j.max_us,
        l.commands_late.map_or_else(|| "?".to_owned(), |n| n.to_string()),
        l.cycles_completed,
        percent(measured.realtime.as_ref().and_then(|r| r.steal_fraction)),
    );
}

/// Each loop run that ran but did not complete, and how it ended.
fn print_incomplete(measured: &Measured) {
    let incomplete = measured
        .rounds
        .iter()
        .filter_map(|r| r.lockstep.numbers())
        .chain(measured.realtime_numbers())
        .filter(|l| l.end != RunEnd::Completed);
    for l in incomplete {
        stdout_line!("  {} loop did not complete: {}", l.mode.as_str(), l.end);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thousands_groups_digits() {
        assert_eq!(thousands(0.0), "0");
        assert_eq!(thousands(999.4), "999");
        assert_eq!(thousands(62813.0), "62,813");
        assert_eq!(thousands(1234567.0), "1,234,567");
    }
}
