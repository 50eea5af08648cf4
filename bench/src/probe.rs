//! The bare ring on a clock, alone, for a refusal: how a rate fares on the machine at
//! hand before a loop is asked to run at it (`supervisor run --rate 20000`).

use std::path::Path;

use bus::Mode;
use serde::Serialize;

use super::ring::{ring_node_executable, run_ring_of, Pace};
use super::rounds::Scratch;
use super::{BenchError, MAX_RING_SECONDS};
use launcher::RunOptions;
use timing::deadline::{DeadlineConfig, MissCounts};

/// The highest rate a probe takes, Hz (a 1 us period).
pub const MAX_PROBE_RATE_HZ: f64 = 1_000_000.0;

/// What the bare periodic ring did at one rate, measured here and now.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeriodicRingProbe {
    pub rate_hz: f64,
    /// The probe's length, s.
    pub seconds: f64,
    /// Cycles judged (all but the warm-up's and the last).
    pub cycles: u64,
    /// The share of them that missed their deadline (one period), by any class.
    pub missed_fraction: f64,
    /// Every judged cycle's verdict, by the loop's rule.
    pub misses: MissCounts,
    /// How late A's ticks woke, p99, us.
    pub tick_jitter_p99_us: f64,
    /// Measurement published -> command received, us (an answer after the next tick
    /// counts up to its publication).
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
}

impl std::fmt::Display for PeriodicRingProbe {
    /// "the bare ring of three processes ticking at 20000 Hz for 1 s missed 12.3% of
    /// its 19989 cycles (round trip p50 31.0 us, p99 88.2 us; tick jitter p99 45.1 us)"
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the bare ring of three processes ticking at {} Hz for {} s missed {:.1}% of its {} cycles (round trip p50 {:.1} us, p99 {:.1} us; tick jitter p99 {:.1} us)",
            self.rate_hz,
            self.seconds,
            self.missed_fraction * 1e2,
            self.cycles,
            self.round_trip_p50_us,
            self.round_trip_p99_us,
            self.tick_jitter_p99_us,
        )
    }
}

/// Runs the bare ring on a clock at `rate_hz` for `seconds` (about 1 s is enough),
/// placed and prioritised as `supervisor run` places a realtime loop
/// ([`RunOptions::defaults`]), and says how it fared: so that a rate can be refused
/// with the reason measured on the machine at hand. The ring's nodes are the
/// `ring-node` executable beside this one (elsewhere use [`probe_periodic_ring_of`]). Like the bench, it pins the calling thread to the
/// supervisor's core while the ring runs (and gives it back its cores after, so that a
/// run placed after it still sees them all), and removes the ring's iceoryx2 resources
/// and scratch files however it ends.
pub fn probe_periodic_ring(rate_hz: f64, seconds: f64) -> Result<PeriodicRingProbe, BenchError> {
    probe_periodic_ring_of(&ring_node_executable()?, rate_hz, seconds)
}

/// Why a realtime rate above the limit (`max_hz`) is refused, measured now: the bare periodic
/// ring (the transport alone, no mathematics) run for a second at that rate.
pub fn rate_refusal(rate_hz: f64, max_hz: f64) -> String {
    stderr_line!(
        "measuring the bare ring at {rate_hz} Hz for 1 s, to say why this rate is refused ..."
    );
    let measured = match probe_periodic_ring(rate_hz, 1.0) {
        // The ring is the floor: a loop can only do worse than its transport alone.
        Ok(probe) if probe.missed_fraction > 0.01 => format!(
            "measured now on this machine, {probe}: the transport alone cannot keep this period here"
        ),
        Ok(probe) => format!(
            "measured now on this machine, {probe}: the transport alone keeps up, but the loop adds three \
             stages' computation and wake-ups to every round trip, and {max_hz} Hz is the \
             highest rate it is measured and tested at (docs/stability.md; compare the two at rate with \
             `supervisor bench`)"
        ),
        Err(e) => format!("the bare ring could not be measured at this rate ({e})"),
    };
    format!(
        "`loop.rate_hz` = {rate_hz}: realtime mode runs at most {max_hz} Hz; {measured}. \
         Lockstep (`--mode lockstep`) runs any rate"
    )
}

/// [`probe_periodic_ring`] with the ring's nodes started from `ring_node`, the path of
/// their executable.
pub fn probe_periodic_ring_of(
    ring_node: &Path,
    rate_hz: f64,
    seconds: f64,
) -> Result<PeriodicRingProbe, BenchError> {
    check_probe(rate_hz, seconds)?;
    let scratch = Scratch::new();
    let options = RunOptions::defaults(Mode::Realtime);
    let pace = Pace::Clock { rate_hz };
    let ring = {
        let _cores = KeepAffinity::now();
        run_ring_of(ring_node, &options, pace, seconds, &scratch.0)?
    };
    let periodic = ring.periodic.ok_or_else(|| {
        BenchError::Failed("the ring's A reported no periodic numbers".to_owned())
    })?;
    let misses = periodic.misses;
    Ok(PeriodicRingProbe {
        rate_hz,
        seconds,
        cycles: misses.cycles_checked,
        missed_fraction: misses.misses() as f64 / misses.cycles_checked.max(1) as f64,
        misses,
        tick_jitter_p99_us: periodic.tick_jitter_us.p99_us,
        round_trip_p50_us: ring.rtt_us.p50_us,
        round_trip_p99_us: ring.rtt_us.p99_us,
    })
}

/// The calling thread's allowed cores, given back when dropped: the ring's parent pins
/// itself to the supervisor's core, and a process placed after a probe (its
/// `available_parallelism`, its children) must not inherit that.
struct KeepAffinity(Option<libc::cpu_set_t>);

impl KeepAffinity {
    fn now() -> Self {
        let size = std::mem::size_of::<libc::cpu_set_t>();
        // SAFETY: cpu_set_t is plain data; sched_getaffinity fills it for this thread (0).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            let ok = libc::sched_getaffinity(0, size, &mut set) == 0;
            Self(ok.then_some(set))
        }
    }
}

impl Drop for KeepAffinity {
    fn drop(&mut self) {
        if let Some(set) = &self.0 {
            let size = std::mem::size_of::<libc::cpu_set_t>();
            // SAFETY: a set sched_getaffinity filled, for this thread (0).
            unsafe { libc::sched_setaffinity(0, size, set) };
        }
    }
}

/// A rate above 0 and at most [`MAX_PROBE_RATE_HZ`], a length above 0 and at most
/// [`MAX_RING_SECONDS`].
fn check_probe(rate_hz: f64, seconds: f64) -> Result<(), BenchError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= MAX_PROBE_RATE_HZ) {
        return Err(BenchError::BadFlag(format!(
            "the periodic ring's probe at {rate_hz} Hz: give a rate greater than 0 and at most {MAX_PROBE_RATE_HZ} Hz"
        )));
    }
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= MAX_RING_SECONDS) {
        return Err(BenchError::BadFlag(format!(
            "the periodic ring's probe for {seconds} s: give a number of seconds greater than 0 and at most {MAX_RING_SECONDS}"
        )));
    }
    // The warm-up's cycles and the last are not judged: at least one more.
    let ticks = quadloop_core::clock::cycles(seconds, rate_hz);
    let deadlines = DeadlineConfig::default();
    let period_ns = quadloop_core::clock::period_ns(rate_hz);
    if ticks <= deadlines.first_judged_cycle(period_ns) as f64 + 1.0 {
        return Err(BenchError::BadFlag(format!(
            "the periodic ring's probe at {rate_hz} Hz for {seconds} s: {ticks} ticks leave no cycle to judge after the {} ms warm-up; give a longer time",
            deadlines.warmup_ms
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_probe_outside_its_range_is_refused_before_anything_runs() {
        for (rate, seconds) in [
            (0.0, 1.0),
            (-5.0, 1.0),
            (f64::NAN, 1.0),
            (2e6, 1.0),
            (1e3, 0.0),
            // 11 ticks: the 10 of the warm-up and the last.
            (1e3, 0.011),
        ] {
            let e = check_probe(rate, seconds).err().map(|e| e.to_string());
            assert!(
                e.as_deref().is_some_and(|e| e.contains("give")),
                "{rate} {seconds}: {e:?}"
            );
        }
        assert!(check_probe(20_000.0, 1.0).is_ok());
        assert!(check_probe(1e3, 0.012).is_ok());
    }

    #[test]
    fn the_probe_says_its_rate_share_and_latencies() {
        let probe = PeriodicRingProbe {
            rate_hz: 20_000.0,
            seconds: 1.0,
            cycles: 19_989,
            missed_fraction: 0.123,
            misses: MissCounts::default(),
            tick_jitter_p99_us: 45.1,
            round_trip_p50_us: 31.0,
            round_trip_p99_us: 88.2,
        };
        assert_eq!(
            probe.to_string(),
            "the bare ring of three processes ticking at 20000 Hz for 1 s missed 12.3% of its 19989 cycles (round trip p50 31.0 us, p99 88.2 us; tick jitter p99 45.1 us)"
        );
    }
}
