//! The bench's measurements: its rounds of bare ring and lockstep loop back to back,
//! then the realtime run, then the stage at rate ([`super::rates`]) and cyclictest
//! ([`super::cyclictest`]), each phase with the load average it started under and the
//! share of its wall time the host stole from the loop's core.

use scenario::record::RunEnd;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use bus::Mode;

use super::cyclictest::{self, Cyclictest};
use super::loop_run::{run_loop, LoopNumbers};
use super::phase::{phase, Phase};
use super::rates::{self, AtRate};
use super::ring::{run_ring, Pace, RingNumbers};
use super::Plan;
use launcher::spawn;
use timing::steal::StealClock;

/// One round: the bare ring and the lockstep loop, back to back.
pub(super) struct Round {
    /// Whether the ring ran before the lockstep loop ([`ring_first`]).
    pub(super) ring_first: bool,
    pub(super) ring: Phase<RingNumbers>,
    pub(super) lockstep: Phase<LoopNumbers>,
}

/// Everything a bench measured.
pub(super) struct Measured {
    /// When the first round began.
    pub(super) started: SystemTime,
    pub(super) rounds: Vec<Round>,
    /// `None` when skipped.
    pub(super) realtime: Option<Phase<LoopNumbers>>,
    /// The ring and the realtime loop at each rate; `None` with `--skip-rates`.
    pub(super) rates: Option<Vec<AtRate>>,
    pub(super) cyclictest: Cyclictest,
}

impl Measured {
    /// Round `index`'s ring and lockstep numbers (the median round's, as the ratios
    /// name it), each where that phase succeeded.
    pub(super) fn round_numbers(
        &self,
        index: Option<usize>,
    ) -> (Option<&RingNumbers>, Option<&LoopNumbers>) {
        let round = index.and_then(|i| self.rounds.get(i));
        (
            round.and_then(|r| r.ring.numbers()),
            round.and_then(|r| r.lockstep.numbers()),
        )
    }

    /// The realtime run's numbers, if it ran and succeeded.
    pub(super) fn realtime_numbers(&self) -> Option<&LoopNumbers> {
        self.realtime.as_ref().and_then(Phase::numbers)
    }

    /// Whether every ring ran and every loop completed (the bench's exit code): at a
    /// rate, a loop the failsafe stopped is a result, not a failure; cyclictest missing
    /// is said, not failed.
    pub(super) fn all_completed(&self) -> bool {
        let completed =
            |l: &Phase<LoopNumbers>| l.numbers().is_some_and(|l| l.end == RunEnd::Completed);
        self.rounds
            .iter()
            .all(|r| r.ring.outcome.is_ok() && completed(&r.lockstep))
            && self.realtime.as_ref().is_none_or(completed)
            && self.rates.iter().flatten().all(AtRate::completed)
            && self.cyclictest.completed()
    }
}

/// A scratch directory removed when dropped.
pub(super) struct Scratch(pub(super) PathBuf);

impl Scratch {
    /// A fresh one under the temporary directory, named after a new run id.
    pub(super) fn new() -> Self {
        Scratch(std::env::temp_dir().join(format!("quadloop-{}", spawn::new_run_id("bench"))))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs `plan`'s rounds, its realtime run, its stage at rate and cyclictest, in a
/// scratch directory removed after.
pub(super) fn measure(plan: &Plan) -> Measured {
    let scratch = Scratch::new();
    let mut steal = StealClock::new(plan.options.placement.loop_cores());
    let started = SystemTime::now();
    let rounds = (1..=plan.args.rounds)
        .map(|round| one_round(plan, round, &scratch.0, &mut steal))
        .collect();
    let realtime = plan.realtime.as_ref().map(|s| {
        stderr_line!(
            "bench: realtime loop, {} s ...",
            plan.args.realtime_duration
        );
        phase(&mut steal, || {
            run_loop(s, &plan.options_for(Mode::Realtime), &scratch.0)
        })
    });
    let rates = (!plan.args.skip_rates).then(|| rates::measure(plan, &scratch.0, &mut steal));
    let ring_tick_jitter_us = rates
        .as_deref()
        .and_then(|r| rates::ring_tick_jitter_us(r, cyclictest::rate_hz(plan)));
    let cyclictest = cyclictest::measure(plan, ring_tick_jitter_us, &scratch.0);
    Measured {
        started,
        rounds,
        realtime,
        rates,
        cyclictest,
    }
}

/// Whether round `round` (from 1) runs the ring before the lockstep loop: odd rounds
/// do, even rounds run it after, so that a host that slows down or speeds up through
/// the bench favours neither.
fn ring_first(round: u32) -> bool {
    round % 2 == 1
}

/// Round `round` (from 1): the ring and the lockstep loop in [`ring_first`]'s order.
fn one_round(plan: &Plan, round: u32, scratch: &Path, steal: &mut Option<StealClock>) -> Round {
    let rounds = plan.args.rounds;
    let ring_phase = |steal: &mut Option<StealClock>| {
        stderr_line!(
            "bench: round {round} of {rounds}: bare ring, {} s ...",
            plan.args.ring_seconds
        );
        phase(steal, || {
            let ring_scratch = scratch.join("ring");
            run_ring(
                &plan.options,
                Pace::BackToBack,
                plan.args.ring_seconds,
                &ring_scratch,
            )
        })
    };
    let ring_first = ring_first(round);
    let early_ring = ring_first.then(|| ring_phase(steal));
    stderr_line!(
        "bench: round {round} of {rounds}: lockstep loop, {} s simulated ...",
        plan.args.lockstep_duration
    );
    let lockstep = phase(steal, || {
        run_loop(&plan.lockstep, &plan.options_for(Mode::Lockstep), scratch)
    });
    let ring = match early_ring {
        Some(ring) => ring,
        None => ring_phase(steal),
    };
    Round {
        ring_first,
        ring,
        lockstep,
    }
}
