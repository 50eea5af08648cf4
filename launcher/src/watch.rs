//! The bookkeeping of a flying multi-process run: collect every cycle's frames into the
//! record, account every cycle's timing and deadline, keep the histograms, and say
//! when the record shows the run must end (diverged, failsafe due). Pure: frames in,
//! record and verdicts out; the I/O and the supervisor's clock stay in
//! `launcher::supervise`.

use serde::Serialize;

use frames::{
    CommandFrame, EstimateFrame, MeasurementFrame, TruthFrame, COMMAND_INFEASIBLE,
    FLAG_COMMAND_LATE,
};
use quadloop_core::clock::ns_to_s;
use quadloop_core::outcome::MissClass;
use quadloop_core::{ActuatorCommand, FlatState, RigidBodyState};
use timing::histogram::{LatencyHistogram, Percentiles, StallCount, StallReport};
use viewer::live::LiveFeed;

use scenario::record::kick::KickWatch;
use scenario::record::{ObservedCycle, RecordContext, RunEnd, RunStatistics, TrajectoryRow};
use scenario::replay::{RecordedSample, RecordedTiming};
use timing::deadline::{
    CycleTiming, DeadlineConfig, DeadlineMonitor, FailsafeReason, MissCounts, Stage, Verdict,
};

/// One cycle's frames as they arrive.
#[derive(Clone, Copy, Default)]
pub struct Slot {
    pub measurement: Option<MeasurementFrame>,
    pub truth: Option<TruthFrame>,
    pub estimate: Option<EstimateFrame>,
    pub command: Option<CommandFrame>,
}

impl Slot {
    fn observed(&self) -> Option<(ObservedCycle, bool)> {
        let (t, e, c) = (self.truth?, self.estimate?, self.command?);
        let observed = ObservedCycle {
            t_ns: t.header.sample_time_ns,
            truth: RigidBodyState::from_array(&t.state),
            tau4: t.tau4,
            estimate: FlatState { axes: e.chains },
            command: ActuatorCommand {
                tau1: c.tau1,
                tau1_dot: c.tau1_dot,
                tau1_ddot: c.tau1_ddot,
                tau2: c.tau2,
                tau3: c.tau3,
            },
            attitude_hat: c.attitude_estimate,
            saturated: c.saturation != 0,
        };
        Some((observed, c.status == COMMAND_INFEASIBLE))
    }
}

/// A deadline miss, for the report and the time series.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MissEvent {
    pub cycle: u64,
    pub t_s: f64,
    pub class: MissClass,
    pub stage: Option<&'static str>,
    /// Past the deadline; for a late tick, how late the plant's tick woke up.
    pub late_by_us: f64,
}

/// The loop's timing, all of it kept here from the frames' stamps (ns), in both
/// modes: the loop processes keep no histogram, so that their cycles do only the
/// loop's work, and a process that takes the place of one of them (a bridge) is
/// measured like the one it replaces.
#[derive(Default)]
pub struct LoopHistograms {
    /// Plant -> estimator, estimator -> controller, controller -> plant: from one
    /// stage's publication to the next one's (the plant's: its receipt of the command).
    pub stages: [LatencyHistogram; 3],
    /// Measurement published -> the command answering it received by the plant.
    pub end_to_end: LatencyHistogram,
    /// Each stage's own computation (plant, estimator, controller): `compute_ns` of
    /// its frames.
    pub compute: [LatencyHistogram; 3],
    /// How late the plant's ticks woke (realtime).
    pub tick_jitter: LatencyHistogram,
    /// The plant's cycles, measurement published to the next one published.
    pub cycles: StallCount,
}

/// The loop's timing as the report shows it (us).
#[derive(Debug, Clone, Serialize)]
pub struct TimingReport {
    /// Measurement published -> command received by the plant; a command that came
    /// after the next tick (realtime) counts up to its publication, a lower bound.
    pub end_to_end: Percentiles,
    pub plant_to_estimator: Percentiles,
    pub estimator_to_controller: Percentiles,
    pub controller_to_plant: Percentiles,
    /// Each stage's computation, from its frames' `compute_ns`.
    pub compute: ComputeReport,
    /// Actual minus intended wake-up of the plant's ticks (realtime only).
    pub tick_jitter: Option<Percentiles>,
    /// Lockstep only: the plant's cycles and which took over 1 ms (the host or the
    /// kernel's throttling took the core away).
    pub cycles: Option<StallReport>,
}

/// Compute-time percentiles per stage.
#[derive(Debug, Clone, Serialize)]
pub struct ComputeReport {
    pub plant: Percentiles,
    pub estimator: Percentiles,
    pub controller: Percentiles,
}

/// The deadline section of the report.
#[derive(Debug, Clone, Serialize)]
pub struct DeadlineReport {
    pub config: DeadlineConfig,
    pub deadline_us: f64,
    pub counts: MissCounts,
    /// Whether the loop cores' vCPU steal time was read (`/proc/stat`); without it a
    /// stall of the loop's core alone counts as a stage miss or lost command.
    pub steal_monitored: bool,
    pub misses_by_stage: std::collections::BTreeMap<&'static str, u64>,
    /// The first misses (at most 1000), in order.
    pub misses: Vec<MissEvent>,
}

/// The run's bookkeeping.
pub struct Watch<'a> {
    pub slots: Vec<Slot>,
    pub rows: Vec<TrajectoryRow>,
    pub statistics: RunStatistics,
    context: RecordContext<'a>,
    /// Whether deadlines are judged (real time only: lockstep has no clock to miss;
    /// its cycles' timing is still accounted).
    timed: bool,
    pub monitor: DeadlineMonitor,
    pub histograms: LoopHistograms,
    misses: Vec<MissEvent>,
    /// The next cycle whose timing is to be accounted.
    next_timed_cycle: usize,
    /// Set once the run is over and every frame drained: a cycle still missing a
    /// frame is then accounted with what it has (or skipped), not waited for.
    all_frames_in: bool,
    /// Last publish time (CLOCK_MONOTONIC) of plant, estimator and controller frames.
    pub last_seen: [u64; 3],
    /// Last cycle each of them published.
    pub last_cycle: [Option<u64>; 3],
    /// The first cycle judged: the first sampled after the warm-up.
    judge_from_cycle: u64,
    next_record: usize,
    /// `(sample time s, end-to-end latency us)` of every accounted cycle.
    pub end_to_end_series: Vec<(f64, f64)>,
    /// Closed intervals of the end-to-end latency log: `(start s, histogram)`.
    pub intervals: Vec<(f64, LatencyHistogram)>,
    pub interval_s: f64,
    current_interval: (f64, LatencyHistogram),
    /// Cycles with a dropped frame: no row.
    pub cycles_without_record: u64,
    /// Measurements that said a rotor was at a limit (`MeasurementFrame::saturation`).
    pub measurements_saturated: u64,
    final_seen_ns: Option<u64>,
    /// The latest cycle whose truth frame came in: how far the loop has got.
    latest_truth: Option<u64>,
    /// The live view, if one is served: handed each row and each miss kept, as they come.
    live: Option<LiveFeed>,
    /// The estimation error around a kick, if the run has one.
    pub kick: Option<KickWatch>,
}

/// Whether a cycle's timing can be accounted yet.
enum CycleAccount {
    /// A frame it needs may still come.
    Pending,
    /// Its measurement was dropped: nothing to account.
    Dropped,
    Ready {
        timing: CycleTiming,
        sample_time_ns: u64,
        /// The plant reports that the command had not come in time.
        lost: bool,
    },
}

/// How many cycles the deadline judgment waits for a late frame before deciding it was
/// dropped.
const JUDGE_LAG: usize = 50;

/// How many cycles the recorder waits for a missing frame before it skips the cycle:
/// in lockstep the frames come in tap batches, and one stage's batch can be up to two
/// batches behind another's (the plant's truth for cycles 128-255 in, the controller's
/// commands only up to 127), which is no drop.
fn record_lag(timed: bool) -> usize {
    if timed {
        JUDGE_LAG
    } else {
        JUDGE_LAG + 2 * frames::TAP_BATCH_CAPACITY
    }
}

impl<'a> Watch<'a> {
    pub fn new(
        context: RecordContext<'a>,
        settle_s: f64,
        cycles: usize,
        deadlines: &DeadlineConfig,
        period_ns: u64,
        timed: bool,
        started_ns: u64,
    ) -> Self {
        Self {
            slots: vec![Slot::default(); cycles],
            rows: Vec::with_capacity(cycles),
            statistics: RunStatistics::new(settle_s),
            context,
            timed,
            monitor: if timed {
                DeadlineMonitor::new(deadlines, period_ns)
            } else {
                DeadlineMonitor::new(deadlines, period_ns).for_lockstep()
            },
            histograms: LoopHistograms {
                stages: [
                    LatencyHistogram::new(),
                    LatencyHistogram::new(),
                    LatencyHistogram::new(),
                ],
                end_to_end: LatencyHistogram::new(),
                compute: [
                    LatencyHistogram::new(),
                    LatencyHistogram::new(),
                    LatencyHistogram::new(),
                ],
                tick_jitter: LatencyHistogram::new(),
                cycles: StallCount::default(),
            },
            misses: Vec::with_capacity(1000),
            next_timed_cycle: 0,
            all_frames_in: false,
            last_seen: [started_ns; 3],
            last_cycle: [None; 3],
            judge_from_cycle: deadlines.first_judged_cycle(period_ns),
            next_record: 0,
            end_to_end_series: Vec::with_capacity(cycles),
            intervals: Vec::new(),
            // At most about 100 intervals, however long the run.
            interval_s: (cycles as f64 * period_ns as f64 / 1e9 / 100.0).max(1.0),
            current_interval: (0.0, LatencyHistogram::new()),
            cycles_without_record: 0,
            measurements_saturated: 0,
            final_seen_ns: None,
            latest_truth: None,
            live: None,
            kick: None,
        }
    }

    /// Hands the live view what this watch records, as it records it.
    pub fn set_live(&mut self, feed: LiveFeed) {
        self.live = Some(feed);
    }

    /// The go, at `go_ns`: each process's silence counts from it.
    pub fn go(&mut self, go_ns: u64) {
        self.last_seen = [go_ns; 3];
    }

    fn slot(&mut self, sequence: u64) -> Option<&mut Slot> {
        self.slots.get_mut(sequence as usize)
    }

    /// Records a stage's compute time, if its frame gives one.
    fn record_compute(&mut self, stage: usize, header: &frames::FrameHeader) {
        if header.compute_ns > 0 {
            self.histograms.compute[stage].record_ns(u64::from(header.compute_ns));
        }
    }

    pub fn put_measurement(&mut self, f: MeasurementFrame) {
        self.last_seen[0] = self.last_seen[0].max(f.header.publish_time_ns);
        self.last_cycle[0] = Some(f.header.sequence);
        // Measurements arrive in order (one publisher; the taps keep it).
        self.histograms.cycles.mark(f.header.publish_time_ns);
        self.record_compute(0, &f.header);
        if f.saturation != 0 {
            self.measurements_saturated += 1;
        }
        if let Some(s) = self.slot(f.header.sequence) {
            s.measurement = Some(f);
        }
    }

    pub fn put_truth(&mut self, f: TruthFrame) {
        self.latest_truth = self.latest_truth.max(Some(f.header.sequence));
        if f.header.flags & frames::FLAG_FINAL != 0 {
            self.final_seen_ns = Some(f.header.publish_time_ns);
        }
        if self.timed && f.header.sequence > 0 {
            // Every tick after the first was a wake-up on the plant's clock.
            self.histograms.tick_jitter.record_ns(f.tick_lateness_ns);
        }
        if self.timed && f.tick_lateness_ns > 0 {
            // The plant's own late wake-up marks a host stall as the supervisor's does.
            let woke = f.header.publish_time_ns;
            self.monitor
                .observe_wakeup(woke.saturating_sub(f.tick_lateness_ns), woke);
        }
        if let Some(s) = self.slot(f.header.sequence) {
            s.truth = Some(f);
        }
    }

    pub fn put_estimate(&mut self, f: EstimateFrame) {
        self.last_seen[1] = self.last_seen[1].max(f.header.publish_time_ns);
        self.last_cycle[1] = Some(f.header.sequence);
        self.record_compute(1, &f.header);
        if let Some(s) = self.slot(f.header.sequence) {
            s.estimate = Some(f);
        }
    }

    pub fn put_command(&mut self, f: CommandFrame) {
        self.last_seen[2] = self.last_seen[2].max(f.header.publish_time_ns);
        self.last_cycle[2] = Some(f.header.sequence);
        self.record_compute(2, &f.header);
        if let Some(s) = self.slot(f.header.sequence) {
            s.command = Some(f);
        }
    }

    /// Records every cycle that is complete, in order; a cycle whose frames were dropped
    /// is skipped (no row) once the loop is `record_lag` cycles further on, or once
    /// the plant's final frame has been in for 100 ms. Returns how the run must end if a
    /// cycle diverged or the controller gave up.
    pub fn record_ready(&mut self, now_ns: u64) -> Option<RunEnd> {
        loop {
            let k = self.next_record;
            let slot = self.slots.get(k)?;
            let Some((observed, infeasible)) = slot.observed() else {
                let later = self.loop_beyond(k);
                let finished = self
                    .final_seen_ns
                    .is_some_and(|t| now_ns.saturating_sub(t) > 100_000_000);
                if later || finished {
                    self.cycles_without_record += 1;
                    self.next_record += 1;
                    continue;
                }
                return None;
            };
            self.next_record += 1;
            if infeasible {
                return Some(RunEnd::Diverged {
                    reason: "controller: the estimate left the feasible set (see the controller's report)".to_owned(),
                    t_s: ns_to_s(observed.t_ns),
                });
            }
            match observed.record(&self.context) {
                Ok(record) => {
                    self.statistics.add(&record);
                    if let Some(kick) = self.kick.as_mut() {
                        kick.add(k as u64, &record);
                    }
                    if let Some(live) = self.live.as_mut() {
                        live.row(&record.row);
                    }
                    self.rows.push(record.row);
                }
                Err(divergence) => {
                    return Some(RunEnd::Diverged {
                        reason: divergence.to_string(),
                        t_s: ns_to_s(observed.t_ns),
                    })
                }
            }
        }
    }

    /// Whether every cycle has been recorded or skipped.
    pub fn done(&self) -> bool {
        self.next_record >= self.slots.len()
    }

    /// Accounts the timing of every cycle whose outcome is known (cycle k's command
    /// arrival is reported by the plant's truth frame of cycle k + 1) and, in real
    /// time, judges its deadline.
    pub fn account_cycles(&mut self) {
        while self.next_timed_cycle + 1 < self.slots.len() {
            let k = self.next_timed_cycle;
            if (k as u64) < self.judge_from_cycle {
                self.next_timed_cycle += 1;
                continue;
            }
            match self.cycle_timing(k) {
                CycleAccount::Pending => return,
                CycleAccount::Dropped => self.next_timed_cycle += 1,
                CycleAccount::Ready {
                    timing,
                    sample_time_ns,
                    lost,
                } => {
                    self.record_latencies(&timing, sample_time_ns);
                    self.next_timed_cycle += 1;
                    if self.timed {
                        self.judge(&timing, sample_time_ns, lost);
                    }
                }
            }
        }
    }

    /// Whether the loop is [`record_lag`] cycles beyond cycle `k` (a truth frame that
    /// late came in), so that a frame of `k` still missing was dropped, however many
    /// before it were.
    fn loop_beyond(&self, k: usize) -> bool {
        self.latest_truth
            .is_some_and(|t| t as usize >= k + record_lag(self.timed))
    }

    /// Whether cycle k can be accounted: once the plant has said whether the command
    /// came in time (its next truth frame) and the cycle's own frames are in, or, for
    /// frames that were dropped, once the loop is far enough on (lockstep: tap batches
    /// apart).
    fn cycle_timing(&self, k: usize) -> CycleAccount {
        let later = self.all_frames_in || self.loop_beyond(k);
        let slot = &self.slots[k];
        let complete = (slot.estimate.is_some() && slot.command.is_some()) || later;
        let (Some(m), Some(next), true) = (slot.measurement, self.slots[k + 1].truth, complete)
        else {
            // A measurement the plant dropped: nothing to account.
            return if later {
                CycleAccount::Dropped
            } else {
                CycleAccount::Pending
            };
        };
        let received = next.previous_command_received_ns;
        CycleAccount::Ready {
            timing: CycleTiming {
                cycle: k as u64,
                measurement_published: m.header.publish_time_ns,
                estimate_published: slot.estimate.map(|e| e.header.publish_time_ns),
                command_published: slot.command.map(|c| c.header.publish_time_ns),
                command_received: (received != 0).then_some(received),
                tick_lateness: slot.truth.map_or(0, |t| t.tick_lateness_ns),
            },
            sample_time_ns: m.header.sample_time_ns,
            lost: next.header.flags & FLAG_COMMAND_LATE != 0,
        }
    }

    /// Records one cycle's stage and end-to-end latencies.
    fn record_latencies(&mut self, timing: &CycleTiming, sample_time_ns: u64) {
        for (h, l) in self
            .histograms
            .stages
            .iter_mut()
            .zip(timing.stage_latencies())
        {
            if let Some(l) = l {
                h.record_ns(l);
            }
        }
        // A command that came after the next tick has no arrival time from the plant:
        // its end-to-end latency is counted up to its publication (a lower bound),
        // so that late cycles stay in the histogram and the timeline. A cycle
        // without a command (dropped) has no end-to-end latency at all.
        let end_to_end = timing.end_to_end().or_else(|| {
            timing
                .command_published
                .map(|p| p.saturating_sub(timing.measurement_published))
        });
        let Some(e) = end_to_end else {
            return;
        };
        self.histograms.end_to_end.record_ns(e);
        let t = ns_to_s(sample_time_ns);
        self.end_to_end_series.push((t, e as f64 / 1e3));
        if t >= self.current_interval.0 + self.interval_s {
            let start = (t / self.interval_s).floor() * self.interval_s;
            let closed =
                std::mem::replace(&mut self.current_interval, (start, LatencyHistogram::new()));
            self.intervals.push(closed);
        }
        self.current_interval.1.record_ns(e);
    }

    /// Judges one cycle's deadline and keeps the miss, if it is one.
    fn judge(&mut self, timing: &CycleTiming, sample_time_ns: u64, lost: bool) {
        let verdict = self.monitor.observe(timing, lost);
        let event = |class, stage: Option<Stage>, late_by_ns: u64| MissEvent {
            cycle: timing.cycle,
            t_s: ns_to_s(sample_time_ns),
            class,
            stage: stage.map(Stage::name),
            late_by_us: late_by_ns as f64 / 1e3,
        };
        let miss = match verdict {
            Verdict::OnTime => return,
            Verdict::StageLate { stage, late_by_ns } => {
                event(MissClass::StageLate, Some(stage), late_by_ns)
            }
            Verdict::HostStall { late_by_ns } => event(MissClass::HostStall, None, late_by_ns),
            Verdict::TickLate { lateness_ns } => event(MissClass::TickLate, None, lateness_ns),
            Verdict::Lost => event(MissClass::Lost, None, 0),
        };
        if self.misses.len() < self.misses.capacity() {
            if let Some(live) = self.live.as_mut() {
                live.miss(miss.t_s, miss.class);
            }
            self.misses.push(miss);
        }
    }

    /// Accounts every cycle left once the run is over and its last frames drained: a
    /// frame still missing will not come, whatever the lag (a drop near the end, or a
    /// run that ended early).
    pub fn account_remaining(&mut self) {
        self.all_frames_in = true;
        self.account_cycles();
    }

    /// The timing of every measurement received, in cycle order (a dropped
    /// measurement leaves no entry): its sample time, the plant's lateness for its tick
    /// (from its truth frame) and the arrival of the command that answered it (from the
    /// next truth frame), counted from the plant's wake-up: the measurement's
    /// publication less the plant's compute time before it.
    pub fn recorded_timing(&self) -> RecordedTiming {
        let samples = self
            .slots
            .iter()
            .enumerate()
            .filter_map(|(k, slot)| {
                let m = slot.measurement?;
                let woke = m
                    .header
                    .publish_time_ns
                    .saturating_sub(u64::from(m.header.compute_ns));
                let received = self
                    .slots
                    .get(k + 1)
                    .and_then(|next| next.truth)
                    .map_or(0, |t| t.previous_command_received_ns);
                Some(RecordedSample {
                    cycle: k as u64,
                    sample_time_ns: m.header.sample_time_ns,
                    tick_lateness_ns: slot.truth.map(|t| t.tick_lateness_ns),
                    command_delay_ns: (received != 0).then(|| received.saturating_sub(woke)),
                })
            })
            .collect();
        RecordedTiming::new(samples)
    }

    /// Whether deadlines are judged (real-time runs).
    pub fn timed(&self) -> bool {
        self.timed
    }

    /// Closes the last interval of the latency log.
    pub fn close_intervals(&mut self) {
        if !self.current_interval.1.inner().is_empty() {
            let last =
                std::mem::replace(&mut self.current_interval, (0.0, LatencyHistogram::new()));
            self.intervals.push(last);
        }
    }

    /// `(sample time s, class)` of each recorded miss.
    pub fn miss_times(&self) -> Vec<(f64, MissClass)> {
        self.misses.iter().map(|m| (m.t_s, m.class)).collect()
    }

    /// `silence_reported`: which stages iceoryx2's deadlines report silent (`None`
    /// without the silence watch: the frames' times alone decide).
    pub fn failsafe_due(
        &self,
        now_ns: u64,
        silence_reported: Option<[bool; 3]>,
    ) -> Option<FailsafeReason> {
        // After the plant's final frame the loop is over: its silence is the end.
        if self.final_seen_ns.is_some() {
            return None;
        }
        self.monitor.failsafe_due(
            now_ns,
            self.last_seen,
            silence_reported.unwrap_or([true; 3]),
        )
    }

    pub fn deadline_report(
        &self,
        config: &DeadlineConfig,
        steal_monitored: bool,
    ) -> Option<DeadlineReport> {
        if !self.timed {
            return None;
        }
        let counts = *self.monitor.counts();
        Some(DeadlineReport {
            config: *config,
            deadline_us: self.monitor.deadline_ns() as f64 / 1e3,
            counts,
            steal_monitored,
            misses_by_stage: Stage::ALL
                .iter()
                .map(|s| (s.name(), counts.stage_late[*s as usize]))
                .collect(),
            misses: self.misses.clone(),
        })
    }

    pub fn timing_report(&self) -> TimingReport {
        let h = &self.histograms;
        TimingReport {
            end_to_end: h.end_to_end.percentiles_us(),
            plant_to_estimator: h.stages[0].percentiles_us(),
            estimator_to_controller: h.stages[1].percentiles_us(),
            controller_to_plant: h.stages[2].percentiles_us(),
            compute: ComputeReport {
                plant: h.compute[0].percentiles_us(),
                estimator: h.compute[1].percentiles_us(),
                controller: h.compute[2].percentiles_us(),
            },
            tick_jitter: self.timed.then(|| h.tick_jitter.percentiles_us()),
            cycles: (!self.timed).then(|| h.cycles.report()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frames::{FrameHeader, FrameKind};

    const PERIOD_NS: u64 = 10_000;
    /// When cycle k's frames were published, relative to its measurement: estimate,
    /// command, the command's arrival at the plant.
    const SPANS_NS: [u64; 3] = [4_000, 8_200, 11_500];
    /// Compute times the stages' frames carry: plant, estimator, controller.
    const COMPUTE_NS: [u32; 3] = [210, 70, 260];

    fn header(kind: FrameKind, k: u64, published: u64, compute_ns: u32) -> FrameHeader {
        let mut h = FrameHeader::new(kind, k, k * PERIOD_NS, 0);
        h.publish_time_ns = published;
        h.compute_ns = compute_ns;
        h
    }

    /// Cycle k's four frames, as a lockstep loop stamps them: the plant's first
    /// measurement follows no step (compute 0) and its truth frame k says when command
    /// k - 1 arrived.
    fn cycle(k: u64) -> (MeasurementFrame, TruthFrame, EstimateFrame, CommandFrame) {
        let m_ns = 1_000_000 + k * PERIOD_NS;
        let plant_compute = if k == 0 { 0 } else { COMPUTE_NS[0] };
        let mut m = MeasurementFrame::new(k, k * PERIOD_NS, [0.0; 3], k.wrapping_sub(1), 0);
        m.header = header(FrameKind::Measurement, k, m_ns, plant_compute);
        let truth = TruthFrame {
            header: header(FrameKind::Truth, k, m_ns, plant_compute),
            state: [0.0; 12],
            tau4: 0.0,
            tick_lateness_ns: 0,
            previous_command_received_ns: if k == 0 {
                0
            } else {
                m_ns - PERIOD_NS + SPANS_NS[2]
            },
        };
        let e = EstimateFrame {
            header: header(FrameKind::Estimate, k, m_ns + SPANS_NS[0], COMPUTE_NS[1]),
            chains: [[0.0; 4]; 3],
            measurement_sequence: k,
            interval_s: 0.0,
        };
        let c = CommandFrame::thrust_only(
            header(FrameKind::Command, k, m_ns + SPANS_NS[1], COMPUTE_NS[2]),
            0.0,
            k,
        );
        (m, truth, e, c)
    }

    /// A lockstep watch of `n` cycles of the paper scenario (which its caller keeps).
    fn lockstep_watch(scenario: &scenario::validate::Scenario, n: u64) -> Watch<'_> {
        let params = scenario.config.plant.true_params(&scenario.config.vehicle);
        Watch::new(
            RecordContext::new(scenario, &params),
            1.0,
            n as usize,
            &scenario.config.deadlines,
            PERIOD_NS,
            false,
            0,
        )
    }

    fn paper() -> scenario::validate::Scenario {
        let mut config = scenario::config::preset("paper").expect("the paper preset");
        // The first 10 of these tests' 10 us cycles are not judged.
        config.deadlines.warmup_ms = 0.1;
        scenario::validate::validate(config, false).expect("valid preset")
    }

    fn equivalent(h: &LatencyHistogram, quantile: f64, ns: u64) -> bool {
        h.inner()
            .equivalent(h.inner().value_at_quantile(quantile), ns)
    }

    #[test]
    fn lockstep_timing_comes_from_the_stamps_and_waits_for_every_frame_of_a_cycle() {
        let scenario = paper();
        let deadlines = scenario.config.deadlines;
        // Fewer cycles than the lockstep lag after which a missing frame counts as
        // dropped.
        let n = 200u64;
        assert!((n as usize) < record_lag(false));
        let mut watch = lockstep_watch(&scenario, n);
        let frames: Vec<_> = (0..n).map(cycle).collect();
        // Everything but the estimates, as when the estimator's tap batch comes a
        // supervisor tick after the controller's: no cycle can be accounted yet.
        for (m, t, _, c) in &frames {
            watch.put_measurement(*m);
            watch.put_truth(*t);
            watch.put_command(*c);
        }
        watch.account_cycles();
        assert_eq!(watch.histograms.end_to_end.inner().len(), 0);
        for (_, _, e, _) in &frames {
            watch.put_estimate(*e);
        }
        watch.account_cycles();

        let h = &watch.histograms;
        // From the first judged cycle to the one before the last (whose arrival no truth
        // frame reports).
        let accounted = n - deadlines.first_judged_cycle(PERIOD_NS) - 1;
        assert_eq!(h.end_to_end.inner().len(), accounted);
        let stage_spans = [
            SPANS_NS[0],
            SPANS_NS[1] - SPANS_NS[0],
            SPANS_NS[2] - SPANS_NS[1],
        ];
        for (stage, span) in h.stages.iter().zip(stage_spans) {
            assert_eq!(stage.inner().len(), accounted);
            assert!(equivalent(stage, 0.0, span) && equivalent(stage, 1.0, span));
        }
        assert!(equivalent(&h.end_to_end, 0.0, SPANS_NS[2]));
        assert!(equivalent(&h.end_to_end, 1.0, SPANS_NS[2]));
        // Every frame that says how long it was computed, and only those.
        let counts: Vec<u64> = h.compute.iter().map(|c| c.inner().len()).collect();
        assert_eq!(counts, [n - 1, n, n]);
        for (c, ns) in h.compute.iter().zip(COMPUTE_NS) {
            assert!(equivalent(c, 0.5, u64::from(ns)));
        }
        let report = watch.timing_report();
        assert!(report.tick_jitter.is_none());
        let cycles = report.cycles.expect("lockstep counts its cycles");
        assert_eq!(cycles.cycles, n - 1);
        assert_eq!(cycles.window_s, ((n - 1) * PERIOD_NS) as f64 / 1e9);
    }

    #[test]
    fn frames_dropped_near_the_end_leave_gaps_not_a_stopped_account() {
        let scenario = paper();
        let n = 200u64;
        let mut watch = lockstep_watch(&scenario, n);
        // Estimate 150 dropped; command 160 dropped, so the plant's truth 161 says no
        // command arrived.
        for k in 0..n {
            let (m, mut t, e, c) = cycle(k);
            if k == 161 {
                t.previous_command_received_ns = 0;
            }
            watch.put_measurement(m);
            watch.put_truth(t);
            if k != 150 {
                watch.put_estimate(e);
            }
            if k != 160 {
                watch.put_command(c);
            }
        }
        let judge_from = scenario.config.deadlines.first_judged_cycle(PERIOD_NS);
        watch.account_cycles();
        // Cycle 150 might still come (its estimate a tap batch behind): it waits, and
        // every cycle after it.
        assert_eq!(watch.histograms.end_to_end.inner().len(), 150 - judge_from);
        // The run is over and everything drained: nothing more will come.
        watch.account_remaining();
        let h = &watch.histograms;
        let accounted = n - judge_from - 1;
        // 150 has its command's arrival (end to end, controller -> plant) but no
        // estimate stamp; 160 has no command: no end to end, only plant -> estimator.
        let counts = [
            h.stages[0].inner().len(),
            h.stages[1].inner().len(),
            h.stages[2].inner().len(),
            h.end_to_end.inner().len(),
        ];
        assert_eq!(
            counts,
            [accounted - 1, accounted - 2, accounted - 1, accounted - 1]
        );
        // No cycle's latency is made short by a missing frame.
        assert!(equivalent(&h.end_to_end, 0.0, SPANS_NS[2]));
    }

    #[test]
    fn a_gap_longer_than_the_lag_is_skipped_and_the_record_goes_on() {
        let scenario = paper();
        let n = 1000u64;
        let mut watch = lockstep_watch(&scenario, n);
        // The supervisor missed every frame of the first 400 cycles (it was not
        // draining yet), more than the lag after which a missing frame counts as
        // dropped.
        let gap = 400;
        assert!(gap > record_lag(false));
        for k in gap as u64..n {
            let (m, t, e, c) = cycle(k);
            watch.put_measurement(m);
            watch.put_truth(t);
            watch.put_estimate(e);
            watch.put_command(c);
        }
        assert_eq!(watch.record_ready(0), None);
        assert_eq!(watch.cycles_without_record, gap as u64);
        assert_eq!(watch.rows.len(), (n as usize) - gap);
        watch.account_cycles();
        assert!(!watch.histograms.end_to_end.inner().is_empty());
    }
}
