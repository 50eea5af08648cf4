//! The bare ring on a clock (`ring-node --rate`): A starts each round trip on
//! an absolute-clock tick, as the realtime plant does (`bus::sleep_until_ns`), waits for
//! the answer until the next tick, and every cycle is judged by the loop's own rule, as
//! [`timing::periodic::PeriodicAccount`] does from the same stamps the supervisor reads
//! off the loop's frames (every late wake-up beyond the stall threshold is a host stall,
//! as the plant's are: the ring has no supervisor whose own wake-ups would see the
//! others). C carries the estimate's publication stamp to A in the command
//! (`carry_estimate_stamp`).

use std::time::Duration;

use bus::{now_ns, Input, LoopEnd, Output};
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, MeasurementFrame, FLAG_FINAL, NO_SEQUENCE,
};

use super::trips::{stop_requested, PeriodicTrips, RoundTrips, ANSWER_TIMEOUT};
use super::BenchError;
use timing::periodic::{Answer, PeriodicAccount, PeriodicResult};

/// C's command answering estimate `e`, carrying `e`'s publication stamp (ns) in
/// `tau1_dot`, a field the bare ring leaves unused; an f64 holds it to the nanosecond
/// for the first 104 days of the monotonic clock (2^53 ns), and to a few ns after.
pub(super) fn carry_estimate_stamp(mut command: CommandFrame, e: &EstimateFrame) -> CommandFrame {
    command.tau1_dot = e.header.publish_time_ns as f64;
    command
}

/// The estimate's publication stamp a command carries ([`carry_estimate_stamp`]).
fn carried_estimate_stamp(c: &CommandFrame) -> Option<u64> {
    (c.tau1_dot.is_finite() && c.tau1_dot > 0.0).then_some(c.tau1_dot as u64)
}

/// The ticks of a periodic ring: period, how many, how many not judged.
#[derive(Debug, Clone, Copy)]
pub(super) struct Clock {
    pub(super) rate_hz: f64,
    pub(super) period_ns: u64,
    pub(super) ticks: u64,
    pub(super) warmup_cycles: u64,
}

/// The account's answer for command `c` (the estimate's stamp it carries).
fn answer_of(c: &CommandFrame) -> Answer {
    Answer {
        cycle: c.estimate_sequence,
        estimate_published: carried_estimate_stamp(c),
        command_published: c.header.publish_time_ns,
    }
}

/// A's numbers from its account.
fn trips_of(result: PeriodicResult, clock: &Clock) -> (RoundTrips, PeriodicTrips) {
    let misses = result.misses;
    let trips = RoundTrips {
        warmup_round_trips: clock.warmup_cycles.min(clock.ticks),
        round_trips: misses.cycles_checked,
        measured_s: result.measured_s,
        round_trips_per_s: if result.measured_s > 0.0 {
            misses.cycles_checked as f64 / result.measured_s
        } else {
            0.0
        },
        rtt: result.latency.percentiles_us(),
        cycle_stalls: None,
        periodic: None,
    };
    let periodic = PeriodicTrips {
        rate_hz: clock.rate_hz,
        period_ns: clock.period_ns,
        ticks: result.ticks,
        warmup_cycles: clock.warmup_cycles,
        misses,
        tick_jitter_us: result.tick_jitter.percentiles_us(),
    };
    (trips, periodic)
}

/// A's ports, as the periodic loop uses them.
pub(super) struct Ports<'a> {
    pub(super) measurements: &'a Output<MeasurementFrame>,
    pub(super) commands: &'a mut Input<CommandFrame>,
    pub(super) control: &'a mut Input<ControlFrame>,
}

/// How A's wait for an answer ended.
enum Waited {
    /// The next tick is due.
    Tick,
    /// The run control said stop.
    Stopped,
}

/// A on a clock: `clock.ticks` ticks, the last measurement final; how it ended, the
/// measurements published and what they measured.
pub(super) fn originate_on_clock(
    ports: Ports,
    clock: &Clock,
) -> Result<(LoopEnd, u64, RoundTrips), BenchError> {
    let Ports {
        measurements,
        commands,
        control,
    } = ports;
    let mut account = PeriodicAccount::new(clock.period_ns, clock.warmup_cycles);
    let mut applied = NO_SEQUENCE;
    let start = now_ns();
    for k in 0..clock.ticks {
        let tick = start + k * clock.period_ns;
        let woke = if k == 0 {
            start
        } else {
            bus::sleep_until_ns(tick);
            now_ns()
        };
        account.ticked(k, tick, woke);
        let flags = if k + 1 == clock.ticks { FLAG_FINAL } else { 0 };
        let mut m = MeasurementFrame::new(k, woke - start, [0.0; 3], applied, flags);
        measurements.publish(&mut m)?;
        account.published(k, m.header.publish_time_ns, woke.saturating_sub(tick));
        let next_tick = tick + clock.period_ns;
        let waited =
            await_answer_until(commands, control, &mut account, k, next_tick, &mut applied)?;
        if let Waited::Stopped = waited {
            return Ok((
                LoopEnd::Stopped,
                k + 1,
                with_periodic(trips_of(account.finish(), clock)),
            ));
        }
    }
    drain_until_final(commands, &mut account, clock.ticks.saturating_sub(1))?;
    Ok((
        LoopEnd::Completed,
        clock.ticks,
        with_periodic(trips_of(account.finish(), clock)),
    ))
}

fn with_periodic((mut trips, periodic): (RoundTrips, PeriodicTrips)) -> RoundTrips {
    trips.periodic = Some(periodic);
    trips
}

/// Waits for the answer to measurement `k` until `next_tick` (ns), as the plant does:
/// sleep first, take every command that came, stop on the run control's stop.
fn await_answer_until(
    commands: &mut Input<CommandFrame>,
    control: &mut Input<ControlFrame>,
    account: &mut PeriodicAccount,
    k: u64,
    next_tick: u64,
    applied: &mut u64,
) -> Result<Waited, BenchError> {
    let mut answered = false;
    loop {
        // A zero timeout after a late wake-up still reports what is pending.
        let wake = commands.wait(Duration::from_nanos(next_tick.saturating_sub(now_ns())))?;
        while let Some(c) = commands.receive()? {
            let received = now_ns();
            *applied = c.header.sequence;
            answered |= account.answer(answer_of(&c), received, Some(k));
        }
        if wake.control && stop_requested(control)? {
            return Ok(Waited::Stopped);
        }
        if answered || now_ns() >= next_tick {
            return Ok(Waited::Tick);
        }
        if commands.producer_gone() {
            return Err(BenchError::Failed(format!(
                "C is gone before answering measurement {k}"
            )));
        }
    }
}

/// After the last tick: takes the commands still on their way, up to the one answering
/// the final measurement `last` (B and C end on it), so that every cycle is judged with
/// its stamps.
fn drain_until_final(
    commands: &mut Input<CommandFrame>,
    account: &mut PeriodicAccount,
    last: u64,
) -> Result<(), BenchError> {
    let since = now_ns();
    loop {
        while let Some(c) = commands.receive()? {
            account.answer(answer_of(&c), now_ns(), None);
        }
        if account.answered_up_to(last) {
            return Ok(());
        }
        if now_ns().saturating_sub(since) > ANSWER_TIMEOUT.as_nanos() as u64 {
            return Err(BenchError::Failed(format!(
                "no command answering the final measurement {last} within {ANSWER_TIMEOUT:?}"
            )));
        }
        if commands.producer_gone() {
            return Err(BenchError::Failed(format!(
                "C is gone before answering the final measurement {last}"
            )));
        }
        commands.wait(Duration::from_millis(20))?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frames::{FrameHeader, FrameKind};
    use std::collections::VecDeque;
    use timing::deadline::MissCounts;

    const US: u64 = 1_000;
    const PERIOD: u64 = 100 * US;
    const START: u64 = 1_000_000_000;
    const CLOCK: Clock = Clock {
        rate_hz: 10_000.0,
        period_ns: PERIOD,
        ticks: 0,
        warmup_cycles: 2,
    };

    /// How one cycle goes: how late its tick wakes (beyond any catching up), and when
    /// B and C publish after the measurement.
    #[derive(Clone, Copy)]
    struct Cycle {
        lateness: u64,
        estimate_after: u64,
        command_after: u64,
    }

    const ON_TIME: Cycle = Cycle {
        lateness: 0,
        estimate_after: 10 * US,
        command_after: 30 * US,
    };

    /// Command k, its estimate published at `e` and itself at `c` (ns).
    fn command(k: u64, e: u64, c: u64) -> CommandFrame {
        let mut estimate = EstimateFrame {
            header: FrameHeader::new(FrameKind::Estimate, k, 0, 0),
            chains: [[0.0; 4]; 3],
            measurement_sequence: k,
            interval_s: 0.0,
        };
        estimate.header.publish_time_ns = e;
        let mut header = FrameHeader::new(FrameKind::Command, k, 0, 0);
        header.publish_time_ns = c;
        carry_estimate_stamp(CommandFrame::thrust_only(header, 0.0, k), &estimate)
    }

    /// A's `n` ticks as its loop sees them: a tick wakes no earlier than the previous
    /// wait ended; a measurement is published 1 us after waking; the chain answers in
    /// order (a command after the one before), 1 us from publication to arrival; A
    /// takes what arrived before its wait ends (the next tick, or at once when that is
    /// past). Cycles not in `special` go as [`ON_TIME`].
    fn run(n: u64, special: &[(u64, Cycle)]) -> (RoundTrips, PeriodicTrips) {
        let mut a = PeriodicAccount::new(PERIOD, CLOCK.warmup_cycles);
        let mut on_the_way: VecDeque<(u64, CommandFrame)> = VecDeque::new();
        let (mut wait_end, mut last_command) = (START, 0);
        for k in 0..n {
            let cycle = special.iter().find(|s| s.0 == k).map_or(ON_TIME, |s| s.1);
            let tick = START + k * PERIOD;
            let woke = if k == 0 {
                START
            } else {
                (tick + cycle.lateness).max(wait_end)
            };
            a.ticked(k, tick, woke);
            let m = woke + US;
            a.published(k, m, woke - tick);
            last_command = (m + cycle.command_after).max(last_command + US);
            let c = command(k, m + cycle.estimate_after, last_command);
            on_the_way.push_back((last_command + US, c));
            wait_end = (tick + PERIOD).max(m + US);
            while let Some((at, c)) = on_the_way.front().copied().filter(|f| f.0 < wait_end) {
                on_the_way.pop_front();
                a.answer(answer_of(&c), at, Some(k));
            }
        }
        for (at, c) in on_the_way {
            a.answer(answer_of(&c), at, None);
        }
        trips_of(a.finish(), &Clock { ticks: n, ..CLOCK })
    }

    fn add_up(m: &MissCounts) -> u64 {
        m.on_time + m.stage_late.iter().sum::<u64>() + m.host_stall + m.tick_late + m.lost
    }

    #[test]
    fn every_cycle_but_the_warmup_and_the_last_is_judged_and_every_tick_timed() {
        let (trips, p) = run(20, &[]);
        assert_eq!(p.misses.cycles_checked, 20 - 2 - 1);
        assert_eq!(p.misses.on_time, 17);
        assert_eq!(trips.round_trips, 17);
        assert_eq!(p.tick_jitter_us.count, 19);
        assert_eq!(trips.rtt.count, 17);
        assert!((trips.rtt.p50_us - 31.0).abs() < 0.1, "{:?}", trips.rtt);
        // One period a judged cycle.
        assert!((trips.measured_s - 17.0 * PERIOD as f64 / 1e9).abs() < 1e-12);
        assert_eq!(p.ticks, 20);
    }

    #[test]
    fn a_slow_chain_is_blamed_on_the_stage_furthest_over_its_budget() {
        // Estimate 100 us after the measurement (budget 33 us), command 50 us after
        // that: past the 100 us deadline and the next tick.
        let slow = Cycle {
            lateness: 0,
            estimate_after: 100 * US,
            command_after: 150 * US,
        };
        let (trips, p) = run(10, &[(5, slow)]);
        let m = p.misses;
        assert_eq!(add_up(&m), m.cycles_checked);
        assert_eq!(
            (m.cycles_checked, m.on_time, m.stage_late),
            (7, 6, [1, 0, 0])
        );
        // Its round trip counts up to the command's publication.
        assert!((trips.rtt.max_us - 150.0).abs() < 0.5, "{:?}", trips.rtt);
    }

    #[test]
    fn a_late_tick_whose_answer_comes_within_a_period_is_tick_late() {
        // 60 us late, answered 50 us later: within a period of the measurement, after
        // the next tick.
        let late_tick = Cycle {
            lateness: 60 * US,
            estimate_after: 25 * US,
            command_after: 50 * US,
        };
        let (_, p) = run(20, &[(10, late_tick)]);
        let m = p.misses;
        assert_eq!(
            (m.cycles_checked, m.on_time, m.tick_late),
            (17, 16, 1),
            "{m:?}"
        );
        assert_eq!(add_up(&m), m.cycles_checked);
    }

    #[test]
    fn a_tick_late_beyond_the_stall_threshold_is_a_host_stall_until_caught_up() {
        // 3 ms late: the ticks after it come at once, each still over 2 ms late, and
        // no answer comes in time until the end of this short run.
        let stall = Cycle {
            lateness: 3_000 * US,
            ..ON_TIME
        };
        let (_, p) = run(10, &[(5, stall)]);
        let m = p.misses;
        assert_eq!(
            (m.cycles_checked, m.on_time, m.host_stall),
            (7, 3, 4),
            "{m:?}"
        );
        assert_eq!(add_up(&m), m.cycles_checked);
        assert!(p.tick_jitter_us.max_us >= 3_000.0, "{:?}", p.tick_jitter_us);
    }

    #[test]
    fn a_dropped_command_is_lost_once_a_later_one_comes() {
        let mut a = PeriodicAccount::new(PERIOD, 0);
        for k in 0..4 {
            let tick = START + k * PERIOD;
            a.ticked(k, tick, tick);
            a.published(k, tick, 0);
            if k != 1 {
                let c = command(k, tick + 10 * US, tick + 20 * US);
                a.answer(answer_of(&c), tick + 30 * US, Some(k));
            }
        }
        let (trips, p) = trips_of(
            a.finish(),
            &Clock {
                ticks: 4,
                warmup_cycles: 0,
                ..CLOCK
            },
        );
        let m = p.misses;
        assert_eq!((m.cycles_checked, m.on_time, m.lost), (3, 2, 1));
        // The dropped one has no round trip.
        assert_eq!(trips.rtt.count, 2);
    }
}
