//! `summary.json`: what a run did, in numbers (documented in docs/outputs.md).

use serde::Serialize;

use launcher::report::LoopReport;
use quadloop_core::outcome::RunStatus;
use scenario::record::RunOutcome;
use scenario::validate::Scenario;

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub status: RunStatus,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// When the run diverged (the failing cycle's sample time) or the failsafe ended
    /// it (the run's time: in lockstep the sample time of the furthest cycle seen), s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    /// Whether the run was good, in one word and one sentence with its counts.
    pub verdict: RunVerdict,
    pub preset: String,
    /// "in-process" for `supervisor sim`, "lockstep" or "realtime" for `supervisor run`.
    pub mode: &'static str,
    pub rate_hz: f64,
    pub duration_s: f64,
    /// Cycles completed.
    pub cycles: u64,
    /// Cycles planned.
    pub cycles_planned: u64,
    /// The cycles the loop never saw a measurement for (`supervisor run` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unmeasured: Option<UnmeasuredCycles>,
    pub seed: u64,
    pub noise_std_m: f64,
    pub observer: ObserverSummary,
    /// True when `--allow-unstable` overrode failed stability checks.
    pub forced: bool,
    pub forced_checks: Vec<String>,
    pub tracking: Tracking,
    pub estimation: Estimation,
    /// How the estimate came back after a kick (`--fault kick:estimator:...` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kick: Option<scenario::record::kick::KickResponse>,
    pub inputs: Inputs,
    pub saturation: Saturation,
    pub performance: Performance,
    /// The multi-process loop: processes, frames, scheduling (`supervisor run` only).
    #[serde(rename = "loop", skip_serializing_if = "Option::is_none")]
    pub loop_report: Option<serde_json::Value>,
    /// The real run's timing the cycles were replayed on (`supervisor sim
    /// --replay-timing` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replayed_timing: Option<scenario::sim::ReplayedTiming>,
    /// The run's files that could not be written (a full disk, ...), each removed
    /// rather than left cut short; absent when every file was written.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub files_not_written: Vec<quadloop_console::files::NotWritten>,
    /// What the live view served (`run --live` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<viewer::live::LiveReport>,
}

/// The cycles of a multi-process run that the loop never saw a measurement for: the
/// plant sampled them, but no measurement reached the estimator (dropped, or never
/// published). They have no estimate, no command and no row in trajectory.csv, and
/// they are not deadline misses: nothing was late, there was nothing to answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct UnmeasuredCycles {
    /// Measurements the estimator never received: its report's
    /// `measurement_input.missing` (where it left no report, the supervisor's count).
    pub cycles: u64,
    /// Measurements the plant dropped because a `drop:plant` fault said so (its
    /// report's `faults_applied`).
    pub dropped_by_fault: u64,
    /// Measurements missing from the supervisor's own subscription
    /// (`loop.observed.measurement.missing`): more than `cycles` if the supervisor
    /// missed frames the estimator got.
    pub missing_for_supervisor: u64,
}

impl UnmeasuredCycles {
    /// From the loop's report: what the estimator, the plant and the supervisor each
    /// counted.
    pub fn of(report: &LoopReport) -> Self {
        let missing_for_supervisor = report.observed.get("measurement").map_or(0, |m| m.missing);
        let cycles = report
            .processes
            .estimator
            .as_ref()
            .map_or(missing_for_supervisor, |e| {
                e.stage.measurement_input.missing
            });
        // The report's text of a fault is its debug form: `Drop { role: "plant", .. }`.
        let dropped_by_fault = report.processes.plant.as_ref().map_or(0, |p| {
            p.faults_applied
                .iter()
                .filter(|(fault, _)| fault.starts_with("Drop "))
                .map(|(_, n)| n)
                .sum()
        });
        Self {
            cycles,
            dropped_by_fault,
            missing_for_supervisor,
        }
    }

    /// Measurements the loop had but the supervisor never saw: its own record, and so
    /// every figure of the run, leaves those cycles out (it fell behind and its
    /// subscriptions overflowed, as when its console blocked it).
    pub fn unseen_by_supervisor(&self) -> u64 {
        self.missing_for_supervisor.saturating_sub(self.cycles)
    }

    /// What the verdict adds: the count, and how many an injected fault explains.
    fn phrase(&self) -> String {
        let plural = if self.cycles == 1 { "" } else { "s" };
        let cause = match self.dropped_by_fault {
            0 => String::new(),
            n if n == self.cycles => ", each dropped by an injected fault".to_owned(),
            n => format!(", {n} of them dropped by an injected fault"),
        };
        format!(
            "{} cycle{plural} without a measurement (not judged: nothing to answer{cause})",
            self.cycles
        )
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ObserverSummary {
    pub eps: f64,
    pub gains_g: [f64; 4],
    pub discretization: estimator::Discretization,
    pub interval: estimator::IntervalPolicy,
    /// The adaptive eps's settings and what it did (absent: eps is fixed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive_eps: Option<estimator::adaptive::AdaptiveEps>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive_eps_result: Option<estimator::adaptive::AdaptiveEpsTrace>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    /// RMS of true minus reference position per axis, m.
    pub rms_m: [f64; 3],
    /// Largest absolute position error per axis, m.
    pub max_m: [f64; 3],
}

#[derive(Debug, Clone, Serialize)]
pub struct Estimation {
    pub settle_s: f64,
    /// Cycles from `settle_s` on, over which `max_abs_after_s` is taken (0: the run
    /// ended before, and nothing was measured).
    pub cycles_after_settle: u64,
    /// Per axis, the largest absolute error of the four chain components
    /// `[position m, velocity m/s, acceleration m/s^2, jerk m/s^3]` from `settle_s` on.
    pub max_abs_after_s: AxisChains,
}

#[derive(Debug, Clone, Serialize)]
pub struct AxisChains {
    pub x: [f64; 4],
    pub y: [f64; 4],
    pub z: [f64; 4],
}

#[derive(Debug, Clone, Serialize)]
pub struct Inputs {
    /// Largest `|tau1|, |tau2|, |tau3|, |tau4|` applied.
    pub max_abs: [f64; 4],
}

#[derive(Debug, Clone, Serialize)]
pub struct Saturation {
    /// Cycles in which the peaking guard clamped anything.
    pub cycles: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Performance {
    /// Wall time of the loop alone (no file writing), s.
    pub wall_time_s: f64,
    pub cycles_per_second: f64,
}

/// The run judged in one word (`kind`) and one sentence (`says`, the counts it rests
/// on), from its status and the deadline classification:
///
/// - `good`: completed, every judged cycle on time (or no clock to miss: in process,
///   lockstep);
/// - `degraded-by-host`: completed, and most misses are the host's (host stalls, late
///   ticks: the machine's, which the bare ring on the same machine also shows);
/// - `loop-fault`: completed, and most misses are the loop's own (a stage over its
///   budget with no stall seen, a command lost);
/// - otherwise the status itself: `failsafe`, `diverged`, `interrupted`, `failed`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunVerdict {
    pub kind: &'static str,
    pub says: String,
}

impl RunVerdict {
    /// A completed run's verdict with its cycles that had no measurement: a lost
    /// frame is the loop's, as a lost command is, so they count with the loop's
    /// misses in the kind (a run with nothing else would be good: it is the loop's
    /// fault), and the sentence gives them apart from the misses.
    fn with_unmeasured(
        self,
        counts: Option<&timing::deadline::MissCounts>,
        unmeasured: Option<&UnmeasuredCycles>,
    ) -> Self {
        let Some(u) = unmeasured.filter(|u| u.cycles > 0) else {
            return self;
        };
        let host = counts.map_or(0, |c| c.host_stall + c.tick_late);
        let own = counts.map_or(0, |c| c.stage_late.iter().sum::<u64>() + c.lost);
        let kind = if own + u.cycles > host {
            "loop-fault"
        } else {
            self.kind
        };
        let says = match self.says.split_once(": ") {
            // The lead word follows the kind.
            Some((_, rest)) if kind != self.kind => {
                format!("the loop's fault: {rest}; {}", u.phrase())
            }
            _ => format!("{}; {}", self.says, u.phrase()),
        };
        Self { kind, says }
    }

    /// A completed run whose record misses cycles the loop flew (see
    /// [`UnmeasuredCycles::unseen_by_supervisor`]): whatever the misses say, the record
    /// cannot vouch for the cycles it lacks, so the kind is `incomplete-record` and the
    /// sentence leads with how many of `planned` it never saw.
    fn with_unseen(self, unmeasured: Option<&UnmeasuredCycles>, planned: u64) -> Self {
        let unseen = unmeasured.map_or(0, UnmeasuredCycles::unseen_by_supervisor);
        if unseen == 0 {
            return self;
        }
        Self {
            kind: "incomplete-record",
            says: format!(
                "incomplete record: the supervisor never saw {unseen} of the {planned} cycles \
                 the loop flew (it fell behind and its subscriptions overflowed), so what \
                 follows judges only the cycles it saw: {}",
                self.says
            ),
        }
    }

    /// For a completed run: `counts` of a timed run (`None`: nothing had a deadline, as
    /// in process and in lockstep, which the `untimed` phrase names).
    pub fn of_completed(counts: Option<&timing::deadline::MissCounts>, untimed: &str) -> Self {
        let Some(c) = counts else {
            return Self {
                kind: "good",
                says: format!("good: completed {untimed}, no deadlines to meet"),
            };
        };
        let host = c.host_stall + c.tick_late;
        let stage: u64 = c.stage_late.iter().sum();
        let own = stage + c.lost;
        let missed = host + own;
        let of = format!("{missed} of {} judged cycles missed", c.cycles_checked);
        let split = format!(
            "{host} the host's (host stall {}, tick late {}), {own} the loop's (stage late {stage}, lost {})",
            c.host_stall, c.tick_late, c.lost
        );
        let (kind, lead) = match (missed, host >= own) {
            (0, _) => ("good", "good"),
            (_, true) => ("degraded-by-host", "degraded by the host"),
            (_, false) => ("loop-fault", "the loop's fault"),
        };
        let says = if missed == 0 {
            format!(
                "good: every one of {} judged cycles on time",
                c.cycles_checked
            )
        } else {
            format!("{lead}: {of}: {split}")
        };
        Self { kind, says }
    }

    /// For a run that did not complete: its status and why.
    fn of_end(status: RunStatus, reason: Option<&str>, t_s: Option<f64>) -> Self {
        let says = match (reason, t_s) {
            (Some(r), Some(t)) => format!("{status} at t = {t:.4} s: {r}"),
            (Some(r), None) => format!("{status}: {r}"),
            _ => status.to_string(),
        };
        Self {
            kind: status.as_str(),
            says,
        }
    }
}

impl Summary {
    /// How the run ended, as the viewers' last log message says it.
    pub fn end_note(&self) -> viewer::RunEndNote<'_> {
        viewer::RunEndNote {
            status: self.status,
            reason: self.reason.as_deref(),
            cycles: self.cycles,
            cycles_planned: self.cycles_planned,
        }
    }

    /// The summary of a finished run; `loop_report` of a multi-process run, whose mode
    /// it gives (an in-process run has none).
    pub fn of(scenario: &Scenario, outcome: &RunOutcome, loop_report: Option<&LoopReport>) -> Self {
        let c = &scenario.config;
        let s = &outcome.statistics;
        let (status, reason, t_s) = (
            outcome.end.status(),
            outcome.end.reason(),
            outcome.end.t_s(),
        );
        let [x, y, z] = s.max_estimation();
        let unmeasured = loop_report.map(UnmeasuredCycles::of);
        let verdict = match (status, loop_report) {
            (RunStatus::Completed, None) => RunVerdict::of_completed(None, "in process"),
            (RunStatus::Completed, Some(r)) if r.mode == bus::Mode::Lockstep => {
                RunVerdict::of_completed(None, "in lockstep")
                    .with_unmeasured(None, unmeasured.as_ref())
                    .with_unseen(unmeasured.as_ref(), scenario.cycles)
            }
            (RunStatus::Completed, Some(r)) => {
                let counts = r.deadlines.as_ref().map(|d| &d.counts);
                RunVerdict::of_completed(counts, "without a deadline report")
                    .with_unmeasured(counts, unmeasured.as_ref())
                    .with_unseen(unmeasured.as_ref(), scenario.cycles)
            }
            _ => RunVerdict::of_end(status, reason.as_deref(), t_s),
        };
        Self {
            status,
            reason,
            t_s,
            verdict,
            preset: c.name.clone(),
            mode: loop_report.map_or("in-process", |r| r.mode.as_str()),
            rate_hz: scenario.rate_hz,
            duration_s: scenario.duration_s,
            cycles: s.cycles(),
            cycles_planned: scenario.cycles,
            unmeasured,
            seed: c.plant.noise.seed,
            noise_std_m: c.plant.noise.std_m,
            observer: ObserverSummary {
                eps: c.observer.eps,
                gains_g: c.observer.gains_g.0,
                discretization: c.observer.discretization,
                interval: c.observer.interval,
                adaptive_eps: c.observer.adaptive_eps,
                adaptive_eps_result: outcome.adaptive_eps,
            },
            forced: !scenario.forced.is_empty(),
            forced_checks: scenario.forced.clone(),
            tracking: Tracking {
                rms_m: s.rms_tracking(),
                max_m: s.max_tracking(),
            },
            estimation: Estimation {
                settle_s: s.settle_s(),
                cycles_after_settle: s.cycles_after_settle(),
                max_abs_after_s: AxisChains { x, y, z },
            },
            kick: outcome.kick.clone(),
            inputs: Inputs {
                max_abs: s.max_inputs(),
            },
            saturation: Saturation {
                cycles: s.saturated_cycles(),
            },
            performance: Performance {
                wall_time_s: outcome.wall_time_s,
                cycles_per_second: s.cycles() as f64 / outcome.wall_time_s.max(1e-12),
            },
            loop_report: loop_report.and_then(|r| serde_json::to_value(r).ok()),
            replayed_timing: None,
            files_not_written: Vec::new(),
            live: None,
        }
    }

    /// The summary of a run replayed on a real run's timing.
    pub fn of_replay(scenario: &Scenario, replay: &scenario::sim::Replay) -> Self {
        Self {
            mode: "replay",
            replayed_timing: Some(replay.timing.clone()),
            ..Self::of(scenario, &replay.outcome, None)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use timing::deadline::MissCounts;

    fn counts(stage_late: [u64; 3], host_stall: u64, tick_late: u64, lost: u64) -> MissCounts {
        MissCounts {
            cycles_checked: 9989,
            stage_late,
            host_stall,
            tick_late,
            lost,
            ..MissCounts::default()
        }
    }

    #[test]
    fn the_verdict_names_whose_misses_are_the_most_with_every_count() {
        let good = RunVerdict::of_completed(Some(&counts([0; 3], 0, 0, 0)), "");
        assert_eq!(good.kind, "good");
        assert_eq!(good.says, "good: every one of 9989 judged cycles on time");
        // This machine's 1 kHz run of 2026-12-17: mostly the host's.
        let host = RunVerdict::of_completed(Some(&counts([8, 9, 8], 438, 462, 0)), "");
        assert_eq!(host.kind, "degraded-by-host");
        assert_eq!(
            host.says,
            "degraded by the host: 925 of 9989 judged cycles missed: 900 the host's \
             (host stall 438, tick late 462), 25 the loop's (stage late 25, lost 0)"
        );
        let own = RunVerdict::of_completed(Some(&counts([300, 0, 0], 10, 10, 5)), "");
        assert_eq!(own.kind, "loop-fault");
        assert!(
            own.says.starts_with("the loop's fault: 325 of 9989"),
            "{}",
            own.says
        );
        // A tie is the host's: the loop is not blamed on an even split.
        let tie = RunVerdict::of_completed(Some(&counts([1, 0, 0], 1, 0, 0)), "");
        assert_eq!(tie.kind, "degraded-by-host");
        let untimed = RunVerdict::of_completed(None, "in lockstep");
        assert_eq!(
            untimed.says,
            "good: completed in lockstep, no deadlines to meet"
        );
        let failsafe =
            RunVerdict::of_end(RunStatus::Failsafe, Some("controller silent"), Some(2.5));
        assert_eq!(failsafe.kind, "failsafe");
        assert_eq!(failsafe.says, "failsafe at t = 2.5000 s: controller silent");
    }

    #[test]
    fn cycles_without_a_measurement_are_told_apart_from_misses_and_are_the_loops() {
        let dropped = UnmeasuredCycles {
            cycles: 15,
            dropped_by_fault: 15,
            missing_for_supervisor: 15,
        };
        // Two host misses and 15 lost measurements: the loop's, said apart.
        let c = counts([0; 3], 0, 2, 0);
        let v = RunVerdict::of_completed(Some(&c), "").with_unmeasured(Some(&c), Some(&dropped));
        assert_eq!(v.kind, "loop-fault");
        assert_eq!(
            v.says,
            "the loop's fault: 2 of 9989 judged cycles missed: 2 the host's (host stall 0, \
             tick late 2), 0 the loop's (stage late 0, lost 0); 15 cycles without a \
             measurement (not judged: nothing to answer, each dropped by an injected fault)"
        );
        // With no miss at all the run is not "good".
        let c = counts([0; 3], 0, 0, 0);
        let v = RunVerdict::of_completed(Some(&c), "").with_unmeasured(Some(&c), Some(&dropped));
        assert_eq!(v.kind, "loop-fault");
        assert!(
            v.says.starts_with(
                "the loop's fault: every one of 9989 judged cycles on time; 15 cycles"
            ),
            "{}",
            v.says
        );
        // Lockstep: no deadlines, the count still said.
        let one = UnmeasuredCycles {
            cycles: 1,
            dropped_by_fault: 0,
            missing_for_supervisor: 1,
        };
        let v = RunVerdict::of_completed(None, "in lockstep").with_unmeasured(None, Some(&one));
        assert_eq!(
            v.says,
            "the loop's fault: completed in lockstep, no deadlines to meet; 1 cycle without a \
             measurement (not judged: nothing to answer)"
        );
        // None: the verdict is unchanged.
        let none = UnmeasuredCycles { cycles: 0, ..one };
        let good = RunVerdict::of_completed(None, "in lockstep");
        assert_eq!(good.clone().with_unmeasured(None, Some(&none)), good);
        // Measurements the estimator got and the supervisor did not: its record is
        // incomplete, whatever the misses say.
        let behind = UnmeasuredCycles {
            cycles: 15,
            dropped_by_fault: 15,
            missing_for_supervisor: 1_436_039,
        };
        assert_eq!(behind.unseen_by_supervisor(), 1_436_024);
        let c = counts([0; 3], 0, 2, 0);
        let v = RunVerdict::of_completed(Some(&c), "")
            .with_unmeasured(Some(&c), Some(&behind))
            .with_unseen(Some(&behind), 3_600_000);
        assert_eq!(v.kind, "incomplete-record");
        assert!(
            v.says.starts_with(
                "incomplete record: the supervisor never saw 1436024 of the 3600000 cycles"
            ) && v
                .says
                .contains("the loop's fault: 2 of 9989 judged cycles missed"),
            "{}",
            v.says
        );
        // Those the estimator lacked too are the loop's, not the record's.
        let same = RunVerdict::of_completed(Some(&c), "").with_unmeasured(Some(&c), Some(&dropped));
        assert_eq!(same.clone().with_unseen(Some(&dropped), 3_600_000), same);
        // Host misses outnumbering the lost measurements: still the host's.
        let c = counts([0; 3], 40, 0, 0);
        let v = RunVerdict::of_completed(Some(&c), "").with_unmeasured(Some(&c), Some(&one));
        assert_eq!(v.kind, "degraded-by-host");
        assert!(
            v.says
                .ends_with("; 1 cycle without a measurement (not judged: nothing to answer)"),
            "{}",
            v.says
        );
    }
}
