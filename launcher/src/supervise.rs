//! The supervisor's watch of a flying run: on its own tick it drains the frames into
//! the [`Watch`], applies the faults it injects itself, and ends the run when it is
//! complete, diverged, failsafe (a death, a silence, too many misses), interrupted or
//! broken. It never sits in the data path.

use std::collections::BTreeMap;

use bus::fault::Fault;
use bus::{Bus, Role, RunId, Topic};
use frames::{CommandFrame, EstimateFrame, MeasurementFrame, TruthFrame};
use quadloop_core::clock::ns_to_s;

use super::report::{DeathReport, InjectedFault};
use super::silence::RunSilence;
use super::watch::Watch;
use crate::children::{ChildExit, Children};
use scenario::record::RunEnd;
use timing::deadline::{FailsafeReason, LOCKSTEP_SILENCE_NS};

/// A run with no frame for this long is broken, whatever the failsafe says.
const NO_FRAMES_NS: u64 = 5_000_000_000;

/// How often the progress line is redrawn.
const PROGRESS_NS: u64 = 200_000_000;

/// The four topics the supervisor watches, each through its tap (lockstep: batches,
/// one sample per 128 frames to read from the other core) or by subscribing to it
/// (real time).
pub(super) struct WatchedTopics {
    measurements: bus::Observer<MeasurementFrame>,
    truth: bus::Observer<TruthFrame>,
    estimates: bus::Observer<EstimateFrame>,
    commands: bus::Observer<CommandFrame>,
}

impl WatchedTopics {
    pub(super) fn open(bus: &Bus, tapped: bool) -> Result<Self, bus::BusError> {
        Ok(Self {
            measurements: bus.observer(Topic::Measurement, tapped)?,
            truth: bus.observer(Topic::Truth, tapped)?,
            estimates: bus.observer(Topic::Estimate, tapped)?,
            commands: bus.observer(Topic::Command, tapped)?,
        })
    }

    /// Hands `watch` every frame received since the last call.
    pub(super) fn drain_into(&mut self, watch: &mut Watch<'_>) -> Result<(), bus::BusError> {
        self.measurements.drain(|f| watch.put_measurement(f))?;
        self.truth.drain(|f| watch.put_truth(f))?;
        self.estimates.drain(|f| watch.put_estimate(f))?;
        self.commands.drain(|f| watch.put_command(f))
    }

    /// Why `role` looks silent when it is not: its latest frames were all rejected
    /// (on the topic it publishes; the plant's truth too), as a failsafe reason.
    pub(super) fn rejections_of(&self, role: Role) -> Option<String> {
        let streak = match role {
            Role::Plant => self
                .measurements
                .rejection_streak()
                .or(self.truth.rejection_streak()),
            Role::Estimator => self.estimates.rejection_streak(),
            Role::Controller => self.commands.rejection_streak(),
        }?;
        Some(format!("{role}'s frames rejected: {streak}"))
    }

    /// The frame counts per topic, as the report's `observed` shows them.
    pub(super) fn report(&self) -> BTreeMap<String, bus::InputReport> {
        [
            ("measurement", self.measurements.counters()),
            ("truth", self.truth.counters()),
            ("estimate", self.estimates.counters()),
            ("command", self.commands.counters()),
        ]
        .into_iter()
        .map(|(k, c)| (k.to_owned(), bus::InputReport::from(c)))
        .collect()
    }
}

/// The supervisor's side of a flying run: its clock, the faults it has still to
/// apply, and what it has seen die.
pub(super) struct Supervision<'a> {
    pub watch: Watch<'a>,
    run: &'a RunId,
    period_ns: u64,
    go_ns: u64,
    tick_ns: u64,
    next_tick: u64,
    steal: Option<timing::steal::StealClock>,
    progress: quadloop_console::progress::Progress,
    last_progress_ns: u64,
    /// Real time: the kills and freezes the supervisor has still to send.
    pending_faults: Vec<Fault>,
    /// Lockstep: the kills and freezes the roles raise on themselves at their cycle,
    /// recorded as injected once one of them is what ended the run.
    raised_by_roles: Vec<Fault>,
    pub injected: Vec<InjectedFault>,
    pub deaths: Vec<DeathReport>,
}

impl<'a> Supervision<'a> {
    /// `loop_cores`: the loop's cores (`None` if one of them floats), whose vCPU steal
    /// time tells a host stall the supervisor's own wake-ups cannot see.
    pub(super) fn new(
        watch: Watch<'a>,
        run: &'a RunId,
        faults: &[Fault],
        loop_cores: Option<Vec<usize>>,
        period_ns: u64,
        go_ns: u64,
    ) -> Self {
        let steal = timing::steal::StealClock::new(loop_cores);
        if steal.is_none() {
            stderr_line!("warning: no vCPU steal time in /proc/stat: misses while the host takes only the loop's core away are not told apart");
        }
        let tick_ns = 1_000_000u64.min(period_ns.max(100_000));
        let cycles = watch.slots.len() as u64;
        let mode = if watch.timed() {
            bus::Mode::Realtime
        } else {
            bus::Mode::Lockstep
        };
        let (raised_by_roles, pending_faults) = faults
            .iter()
            .filter(|f| f.signal().is_some())
            .cloned()
            .partition(|f| f.applied_by_process(mode));
        Self {
            watch,
            run,
            period_ns,
            go_ns,
            tick_ns,
            next_tick: go_ns + tick_ns,
            steal,
            progress: quadloop_console::progress::Progress::new(cycles),
            last_progress_ns: go_ns,
            pending_faults,
            raised_by_roles,
            injected: Vec::new(),
            deaths: Vec::new(),
        }
    }

    /// The deadline section of the report (realtime runs).
    pub(super) fn deadline_report(
        &self,
        config: &timing::deadline::DeadlineConfig,
    ) -> Option<super::watch::DeadlineReport> {
        self.watch.deadline_report(config, self.steal.is_some())
    }

    /// Watches the run, one tick at a time, until it ends.
    pub(super) fn until_end(
        &mut self,
        topics: &mut WatchedTopics,
        children: &mut Children,
        silence: &RunSilence,
    ) -> Result<RunEnd, bus::BusError> {
        let end = loop {
            self.wake();
            topics.drain_into(&mut self.watch)?;
            if let Some(end) = self.tick(children, silence, topics) {
                break end;
            }
        };
        self.progress.finish();
        Ok(end)
    }

    /// Sleeps to the next tick. The supervisor's own clock: a late wake-up is a host
    /// stall.
    fn wake(&mut self) {
        bus::sleep_until_ns(self.next_tick);
        let woke = bus::now_ns();
        self.watch.monitor.observe_wakeup(self.next_tick, woke);
        if let Some(steal) = self.steal.as_mut() {
            self.watch.monitor.observe_steal(woke, steal.sample());
        }
        self.next_tick = (self.next_tick + self.tick_ns).max(woke + self.tick_ns / 2);
    }

    /// One tick over the frames drained: how the run ends, if it ends now.
    fn tick(
        &mut self,
        children: &mut Children,
        silence: &RunSilence,
        topics: &WatchedTopics,
    ) -> Option<RunEnd> {
        let now = bus::now_ns();
        if let Some(end) = self.watch.record_ready(now) {
            return Some(end);
        }
        self.watch.account_cycles();
        if self.watch.done() {
            return Some(RunEnd::Completed);
        }
        self.show_progress(now);
        let t_s = self.run_time_s(now);
        self.apply_due_faults(children, t_s, now);
        if let Some(dead) = children.reap().into_iter().find(|e| e.code != Some(0)) {
            return Some(self.death(&dead, now, t_s));
        }
        let reported = if self.watch.timed() {
            silence.reported()
        } else {
            Some(self.lockstep_silent(now))
        };
        if let Some(reason) = self.watch.failsafe_due(now, reported) {
            let mut t_s = t_s;
            // A stage whose frames all are rejected looks silent: name the rejection.
            let reason = match reason {
                FailsafeReason::Silence { stage, .. } => {
                    if children.is_stopped(stage.as_str()) {
                        t_s = t_s.max(self.raised_fault_ended(stage, libc::SIGSTOP));
                    }
                    topics
                        .rejections_of(stage)
                        .unwrap_or_else(|| reason.to_string())
                }
                FailsafeReason::Stale { .. } => reason.to_string(),
            };
            return Some(RunEnd::Failsafe { reason, t_s });
        }
        if let Some(signal) = quadloop_console::signals::received() {
            return Some(RunEnd::Interrupted { signal });
        }
        let last_frame = self.watch.last_seen.into_iter().max().unwrap_or(self.go_ns);
        if now.saturating_sub(last_frame) > NO_FRAMES_NS {
            return Some(RunEnd::Failed {
                reason: format!("no frames for 5 s at cycle {}", self.watch.rows.len()),
            });
        }
        None
    }

    /// The run's time, s: in real time the wall clock's since the go (the plant's clock
    /// too); in lockstep, which runs faster or slower than real time, the sample time
    /// of the furthest cycle seen (cycle k at k periods), so that a fault's `t=` and
    /// the summary's `t_s` name the same cycle on any machine.
    fn run_time_s(&self, now: u64) -> f64 {
        if self.watch.timed() {
            return ns_to_s(now.saturating_sub(self.go_ns));
        }
        let furthest = self.watch.last_cycle.into_iter().flatten().max();
        furthest.map_or(0.0, |k| ns_to_s(k.saturating_mul(self.period_ns)))
    }

    /// Lockstep: the stages to count as silent, for the deadline monitor's silence rule
    /// (which still excuses the host's stalls and applies `failsafe_silence_ms` if that
    /// is longer). A stage is silent after [`LOCKSTEP_SILENCE_NS`] without a frame. A
    /// hang stops the whole chain, so that every stage is soon silent: of those, the
    /// one the chain waits on is the one blamed ([`awaited_stage`]), not the first in
    /// role order.
    fn lockstep_silent(&self, now: u64) -> [bool; 3] {
        let silent = Role::ALL
            .map(|r| now.saturating_sub(self.watch.last_seen[r.index()]) > LOCKSTEP_SILENCE_NS);
        let awaited = awaited_stage(self.watch.last_cycle).index();
        if silent[awaited] {
            let mut only = [false; 3];
            only[awaited] = true;
            only
        } else {
            silent
        }
    }

    fn show_progress(&mut self, now: u64) {
        if now.saturating_sub(self.last_progress_ns) <= PROGRESS_NS {
            return;
        }
        self.last_progress_ns = now;
        let w = &self.watch;
        let p99_us = w.histograms.end_to_end.inner().value_at_quantile(0.99) as f64 / 1e3;
        self.progress
            .update(w.rows.len() as u64, w.monitor.counts().misses(), p99_us);
    }

    /// Applies the faults the supervisor injects itself (kill, freeze; real time only)
    /// whose time `t=` the run's time `t_s` has passed.
    fn apply_due_faults(&mut self, children: &Children, t_s: f64, now: u64) {
        let mut i = 0;
        while i < self.pending_faults.len() {
            let Some((at_s, signal)) = self.pending_faults[i].signal() else {
                i += 1;
                continue;
            };
            if t_s < at_s {
                i += 1;
                continue;
            }
            let fault = self.pending_faults.remove(i);
            if let Some(pid) = children.pid_of(fault.role().as_str()) {
                // SAFETY: signalling our own child by pid.
                unsafe { libc::kill(pid as i32, signal) };
            }
            self.injected.push(InjectedFault {
                spec: format!("{fault:?}"),
                role: fault.role(),
                at_s: t_s,
                at_ns: now,
            });
        }
    }

    /// A child died (waitpid said so): iceoryx2's dead-node scan cleans up after it,
    /// and the run ends in failsafe.
    fn death(&mut self, dead: &ChildExit, now: u64, t_s: f64) -> RunEnd {
        let role: Option<Role> = dead.role.parse().ok();
        let t_s = match (role, dead.signal) {
            (Some(role), Some(libc::SIGKILL)) => {
                t_s.max(self.raised_fault_ended(role, libc::SIGKILL))
            }
            _ => t_s,
        };
        let dead_nodes = bus::cleanup_dead_nodes(self.run).unwrap_or_default();
        let since = self
            .injected
            .iter()
            .rev()
            .find(|f| Some(f.role) == role)
            .map(|f| f.at_ns)
            .or(role.map(|r| self.watch.last_seen[r.index()]))
            .unwrap_or(now);
        let last_cycle = role.and_then(|r| self.watch.last_cycle[r.index()]);
        self.deaths.push(DeathReport {
            exit: dead.clone(),
            last_cycle_seen: last_cycle,
            detected_after_ms: now.saturating_sub(since) as f64 / 1e6,
            detected_after_cycles: now.saturating_sub(since) as f64 / self.period_ns as f64,
            iceoryx_dead_nodes: dead_nodes
                .iter()
                .map(|d| format!("{} (pid {})", d.name, d.pid))
                .collect(),
        });
        let how = match (dead.code, dead.signal) {
            (_, Some(sig)) => format!("signal {sig}"),
            (Some(code), None) => format!("exit code {code}"),
            (None, None) => "unknown status".to_owned(),
        };
        RunEnd::Failsafe {
            reason: format!(
                "{} died ({how}) at about cycle {}",
                dead.role,
                last_cycle.map_or(0, |c| c + 1)
            ),
            t_s,
        }
    }
}

impl Supervision<'_> {
    /// Lockstep: `role` died of, or is stopped by, `signal`, which a kill or freeze it
    /// was given raises at its cycle. Records that fault as injected at its cycle's
    /// time and returns that time, the run's time when it ended: the frames of the
    /// cycles before it reach the supervisor in tap batches, which the stopped role
    /// never completes. 0 when no such fault was given (the run's time stands).
    fn raised_fault_ended(&mut self, role: Role, signal: i32) -> f64 {
        let Some(i) = self
            .raised_by_roles
            .iter()
            .position(|f| f.role() == role && f.signal().map(|(_, s)| s) == Some(signal))
        else {
            return 0.0;
        };
        let fault = self.raised_by_roles.remove(i);
        let at_s = fault.signal().map_or(0.0, |(at_s, _)| at_s);
        let cycle = bus::fault::lockstep_cycle(at_s, self.period_ns);
        let cycle_s = ns_to_s(cycle.saturating_mul(self.period_ns));
        self.injected.push(InjectedFault {
            spec: format!("{fault:?}"),
            role,
            at_s: cycle_s,
            // Its own last frame seen: the death's detection time counts from there.
            at_ns: self.watch.last_seen[role.index()],
        });
        cycle_s
    }
}

/// Which stage a stopped lockstep chain waits on, from the last cycle seen of each
/// stage's frames (`[measurement, estimate, command]`): the estimator, if the
/// latest measurement has no estimate yet; else the controller, if the latest
/// estimate has no command; else the plant, whose next measurement is due. A
/// stage's frames reach the supervisor in tap batches, which a frozen stage never
/// sends: its cycle seen only lags further, and the rule still names it.
fn awaited_stage(last_cycle: [Option<u64>; 3]) -> Role {
    let [measurement, estimate, command] = last_cycle;
    if estimate < measurement {
        Role::Estimator
    } else if command < estimate {
        Role::Controller
    } else {
        Role::Plant
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stopped_chain_is_blamed_on_the_stage_it_waits_on() {
        // Nothing yet: the plant's first measurement is due.
        assert_eq!(awaited_stage([None, None, None]), Role::Plant);
        // Measurement 7 without its estimate: the estimator holds the chain (a frozen
        // estimator whose tap batch never came looks the same, further behind).
        assert_eq!(awaited_stage([Some(7), Some(6), Some(6)]), Role::Estimator);
        assert_eq!(
            awaited_stage([Some(300), Some(127), Some(127)]),
            Role::Estimator
        );
        assert_eq!(awaited_stage([Some(0), None, None]), Role::Estimator);
        // Estimate 7 without its command: the controller.
        assert_eq!(awaited_stage([Some(7), Some(7), Some(6)]), Role::Controller);
        assert_eq!(awaited_stage([Some(7), Some(7), None]), Role::Controller);
        // Every frame of cycle 7 in: the plant's measurement 8 is due; so too when the
        // plant's own tap batch lags (a frozen plant never sends its last one).
        assert_eq!(awaited_stage([Some(7), Some(7), Some(7)]), Role::Plant);
        assert_eq!(
            awaited_stage([Some(127), Some(200), Some(200)]),
            Role::Plant
        );
    }
}
