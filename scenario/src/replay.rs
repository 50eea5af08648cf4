//! A real run's timing, recorded and replayed.
//!
//! Every `supervisor run` writes `sample_times.csv`: for each measurement the
//! supervisor received, its cycle, when the plant sampled (ns since the run's start),
//! how late the plant woke for that tick, and how long after the sample the command
//! answering it reached the plant (empty: it came after the next tick, or never).
//! `supervisor sim --replay-timing RUN_DIR` and `supervisor sweep --mode replay` drive
//! the in-process loop with that timing, so that a grid sees this machine's jitter and
//! stalls in seconds instead of one real run per cell.
//!
//! A replay at another rate than the recording's keeps the recording's lateness *in
//! time*: the host's wake-up latency and its stalls are properties of the machine, not
//! of the loop's period. Cycle k's nominal tick `k T` takes the lateness (and the command
//! delay) of the last recorded tick at or before it, the recording repeated end to end
//! when the replay is longer. Where a stall makes successive ticks wake at once, the
//! samples come back to back, [`CATCH_UP_NS`] apart, as the real plant catches up. Replayed at the recording's own rate and length, the sample
//! times are the recorded ones exactly (a test checks it).

use std::path::{Path, PathBuf};

use quadloop_core::command_effects::{self, CommandEffects};
use quadloop_core::outcome::RunStatus;
use serde::{Deserialize, Serialize};

use crate::validate::Scenario;

/// How soon after the previous sample a replayed sample comes when its lateness would
/// put it before that one (the ticks after a stall): the realtime plant, finding its
/// next tick already past, samples again at once, at its own compute pace of a few us.
pub const CATCH_UP_NS: u64 = 1_000;

/// The name of the timing file in a run's folder.
pub const FILE_NAME: &str = "sample_times.csv";
/// Its header: the columns in order.
pub const HEADER: &str = "cycle,sample_time_ns,tick_lateness_ns,command_delay_ns";

/// One measurement of a real run, as the supervisor saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordedSample {
    pub cycle: u64,
    /// When the plant sampled, ns since the run's start.
    pub sample_time_ns: u64,
    /// How late the plant woke for this tick, ns (`None`: its truth frame did not
    /// reach the supervisor).
    pub tick_lateness_ns: Option<u64>,
    /// From the sample to the arrival at the plant of the command answering it, ns
    /// (`None`: it came after the next tick, or not at all).
    pub command_delay_ns: Option<u64>,
}

impl RecordedSample {
    /// The tick the plant meant to sample at, ns since the run's start.
    fn tick_ns(&self) -> Option<u64> {
        self.tick_lateness_ns
            .map(|l| self.sample_time_ns.saturating_sub(l))
    }
}

/// Why a timing file cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum TimingFileError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: the header is `{found}`, expected `{HEADER}` (a sample_times.csv that a `supervisor run` of this version writes{hint})")]
    Header {
        path: PathBuf,
        found: String,
        hint: &'static str,
    },
    #[error("{path}, line {line}: `{column}` = `{value}`: expected {accepted}")]
    Field {
        path: PathBuf,
        line: usize,
        column: &'static str,
        value: String,
        accepted: &'static str,
    },
    #[error("{path}, line {line}: the sample time {value} ns is not after the previous sample's {previous} ns; the samples must be in time order")]
    Order {
        path: PathBuf,
        line: usize,
        value: u64,
        previous: u64,
    },
    #[error(
        "{path}: no sample with a tick lateness (at least two are needed to replay a run's timing)"
    )]
    TooShort { path: PathBuf },
}

/// The timing of one real run.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedTiming {
    samples: Vec<RecordedSample>,
    /// The plant's own record of when each command took effect, or why the run can
    /// not be replayed bit for bit.
    effects: Result<CommandEffects, String>,
}

/// When one replayed cycle samples, and when its command takes effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScheduledSample {
    /// Sample time, ns since the run's start.
    pub t_ns: u64,
    pub command: CommandArrival,
}

/// When a replayed cycle's command takes effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandArrival {
    /// This long after the sample, ns, if that is before the next sample; otherwise
    /// (`None`, or later) at the next sample, after it was measured: the recorded
    /// timing's delay, which is all a replay at another rate or length can use.
    AfterDelay(Option<u64>),
    /// At this run time exactly, as the real plant applied it (`None`: it never did).
    At(Option<u64>),
}

impl RecordedTiming {
    /// `samples` without the plant's record (a recording made in memory): replayed
    /// with the recorded delays, not bit for bit.
    pub fn new(samples: Vec<RecordedSample>) -> Self {
        Self {
            samples,
            effects: Err("the timing was given without its run's folder".to_owned()),
        }
    }

    /// A recording made up rather than measured, for tests and benchmarks: `cycles`
    /// ticks of `period_ns`, cycle k woken `lateness(k)` late (the first on time) and
    /// its command arriving `delay(k)` after the sample. Where lateness would put a
    /// sample before the previous one, it comes `catch_up_ns` after it, as a plant
    /// catching up after a stall.
    pub fn synthetic(
        period_ns: u64,
        cycles: u64,
        catch_up_ns: u64,
        lateness: impl Fn(u64) -> u64,
        delay: impl Fn(u64) -> Option<u64>,
    ) -> Self {
        let mut samples: Vec<RecordedSample> = Vec::new();
        for k in 0..cycles {
            let tick = k * period_ns;
            let mut t = tick + if k == 0 { 0 } else { lateness(k) };
            if let Some(p) = samples.last() {
                t = t.max(p.sample_time_ns + catch_up_ns);
            }
            samples.push(RecordedSample {
                cycle: k,
                sample_time_ns: t,
                tick_lateness_ns: Some(t - tick),
                command_delay_ns: delay(k),
            });
        }
        Self::new(samples)
    }

    pub fn samples(&self) -> &[RecordedSample] {
        &self.samples
    }

    /// The file as `supervisor run` writes it.
    pub fn to_csv(&self) -> String {
        let mut text = String::with_capacity(40 * self.samples.len() + HEADER.len() + 1);
        text.push_str(HEADER);
        text.push('\n');
        let opt = |v: Option<u64>| v.map_or(String::new(), |v| v.to_string());
        for s in &self.samples {
            text.push_str(&format!(
                "{},{},{},{}\n",
                s.cycle,
                s.sample_time_ns,
                opt(s.tick_lateness_ns),
                opt(s.command_delay_ns)
            ));
        }
        text
    }

    /// Reads `path`: a run's folder (its `sample_times.csv`, and what the run's other
    /// files say of a bit-for-bit replay: [`run_folder_effects`]) or the file itself.
    pub fn load(path: &Path) -> Result<Self, TimingFileError> {
        let file = if path.is_dir() {
            path.join(FILE_NAME)
        } else {
            path.to_path_buf()
        };
        let text = std::fs::read_to_string(&file).map_err(|source| TimingFileError::Read {
            path: file.clone(),
            source,
        })?;
        let mut timing = Self::parse(&text, &file)?;
        if path.is_dir() {
            let cycles = timing.samples.last().map_or(0, |s| s.cycle + 1);
            timing.effects = run_folder_effects(path, cycles);
        } else {
            timing.effects = Err(format!(
                "{} was given alone, without its run's folder (the plant's {})",
                path.display(),
                command_effects::FILE_NAME
            ));
        }
        Ok(timing)
    }

    /// Whether `cycles` cycles of period `period_ns` on this timing replay its run
    /// bit for bit, and if not, why.
    pub fn bit_for_bit(&self, period_ns: u64, cycles: u64) -> Result<(), String> {
        self.replay_schedule(period_ns, cycles).1
    }

    /// Whether `legacy`, this timing's schedule of `cycles` cycles with the recorded
    /// delays, can take each command at the moment its plant applied it.
    fn exactness(&self, legacy: &[ScheduledSample], cycles: u64) -> Result<(), String> {
        self.effects.as_ref().map_err(String::clone)?;
        let own_length = usize::try_from(cycles).is_ok_and(|c| c == self.samples.len());
        let every_cycle = self
            .samples
            .iter()
            .enumerate()
            .all(|(k, s)| s.cycle == k as u64);
        if !own_length || !every_cycle {
            return Err(format!(
                "the replay's {cycles} cycles are not the recording's {} (a measurement the \
                 supervisor missed, or a replay of another length)",
                self.samples.len()
            ));
        }
        let own_times = legacy
            .iter()
            .zip(&self.samples)
            .all(|(scheduled, recorded)| scheduled.t_ns == recorded.sample_time_ns);
        if !own_times {
            return Err("the replay's rate is not the recording's".to_owned());
        }
        Ok(())
    }

    /// Parses the file's text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, TimingFileError> {
        let mut lines = text.lines();
        let header = lines.next().unwrap_or_default().trim();
        if header != HEADER {
            return Err(TimingFileError::Header {
                path: path.to_path_buf(),
                found: header.to_owned(),
                hint: if header == "sample_time_ns" {
                    "; this one has the sample times only, as runs before the replay wrote it"
                } else {
                    ""
                },
            });
        }
        let mut samples: Vec<RecordedSample> = Vec::new();
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let sample = parse_row(line, i + 2, path)?;
            if let Some(previous) = samples.last() {
                if sample.sample_time_ns <= previous.sample_time_ns {
                    return Err(TimingFileError::Order {
                        path: path.to_path_buf(),
                        line: i + 2,
                        value: sample.sample_time_ns,
                        previous: previous.sample_time_ns,
                    });
                }
            }
            samples.push(sample);
        }
        if samples
            .iter()
            .filter(|s| s.tick_lateness_ns.is_some())
            .count()
            < 2
        {
            return Err(TimingFileError::TooShort {
                path: path.to_path_buf(),
            });
        }
        Ok(Self::new(samples))
    }

    /// The sample times of `cycles` cycles of period `period_ns` replayed on this
    /// timing (the module's doc says how), each command at the moment the real plant
    /// applied it where the replay is bit for bit ([`Self::bit_for_bit`]).
    pub fn schedule(&self, period_ns: u64, cycles: u64) -> Vec<ScheduledSample> {
        self.replay_schedule(period_ns, cycles).0
    }

    /// [`Self::schedule`] and [`Self::bit_for_bit`], computed once.
    pub fn replay_schedule(
        &self,
        period_ns: u64,
        cycles: u64,
    ) -> (Vec<ScheduledSample>, Result<(), String>) {
        let mut schedule = self.legacy_schedule(period_ns, cycles);
        let exact = self.exactness(&schedule, cycles);
        if let (Ok(()), Ok(effects)) = (&exact, &self.effects) {
            for (k, sample) in schedule.iter_mut().enumerate() {
                sample.command = CommandArrival::At(effects.effect_ns(k as u64));
            }
        }
        (schedule, exact)
    }

    /// [`Self::schedule`] with the recorded delays.
    fn legacy_schedule(&self, period_ns: u64, cycles: u64) -> Vec<ScheduledSample> {
        // (tick, sample) of every sample whose lateness is known, in order.
        let ticked: Vec<(u64, &RecordedSample)> = self
            .samples
            .iter()
            .filter_map(|s| s.tick_ns().map(|t| (t, s)))
            .collect();
        // The recording repeats after its last tick and one of its periods.
        let last_tick = ticked.last().map_or(0, |(t, _)| *t);
        let span = last_tick + median_step(&ticked).max(1);
        // Never more than the recording's own shortest interval, so that at its own
        // rate the recorded times come out unchanged.
        let min_gap = self.shortest_interval_ns().clamp(1, CATCH_UP_NS);
        let mut out: Vec<ScheduledSample> =
            Vec::with_capacity(usize::try_from(cycles).unwrap_or(0));
        for k in 0..cycles {
            let tick = k.saturating_mul(period_ns);
            let wrapped = tick % span;
            let j = ticked
                .partition_point(|(t, _)| *t <= wrapped)
                .saturating_sub(1);
            let Some(&(recorded_tick, recorded)) = ticked.get(j) else {
                break;
            };
            let lateness = if k == 0 {
                0
            } else {
                recorded.sample_time_ns - recorded_tick
            };
            let t_ns = match out.last() {
                Some(previous) => (tick + lateness).max(previous.t_ns + min_gap),
                None => tick + lateness,
            };
            out.push(ScheduledSample {
                t_ns,
                command: CommandArrival::AfterDelay(recorded.command_delay_ns),
            });
        }
        out
    }

    /// From the first sample to the last, ns.
    pub fn span_ns(&self) -> u64 {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => b.sample_time_ns - a.sample_time_ns,
            _ => 0,
        }
    }

    /// The shortest interval between two recorded samples, ns.
    fn shortest_interval_ns(&self) -> u64 {
        self.samples
            .windows(2)
            .map(|w| w[1].sample_time_ns - w[0].sample_time_ns)
            .min()
            .unwrap_or(1)
    }
}

/// The median difference between successive ticks (the recording's period).
fn median_step(ticked: &[(u64, &RecordedSample)]) -> u64 {
    let mut steps: Vec<u64> = ticked.windows(2).map(|w| w[1].0 - w[0].0).collect();
    steps.sort_unstable();
    steps.get(steps.len() / 2).copied().unwrap_or(0)
}

fn parse_row(line: &str, line_no: usize, path: &Path) -> Result<RecordedSample, TimingFileError> {
    let mut fields = line.split(',').map(str::trim);
    let mut next = |column: &'static str, optional: bool| -> Result<Option<u64>, TimingFileError> {
        let value = fields.next().unwrap_or_default();
        if value.is_empty() && optional {
            return Ok(None);
        }
        value
            .parse::<u64>()
            .map(Some)
            .map_err(|_| TimingFileError::Field {
                path: path.to_path_buf(),
                line: line_no,
                column,
                value: value.to_owned(),
                accepted: if optional {
                    "a whole number of nanoseconds, or nothing"
                } else {
                    "a whole number"
                },
            })
    };
    let cycle = next("cycle", false)?.unwrap_or(0);
    let sample_time_ns = next("sample_time_ns", false)?.unwrap_or(0);
    let tick_lateness_ns = next("tick_lateness_ns", true)?;
    let command_delay_ns = next("command_delay_ns", true)?;
    Ok(RecordedSample {
        cycle,
        sample_time_ns,
        tick_lateness_ns,
        command_delay_ns,
    })
}

/// The plant's record of when its commands took effect in the run of `dir`
/// (`cycles` cycles), or why that run cannot be replayed bit for bit: no record (a
/// plant other than the built-in one, or a run before the record existed), a bridged
/// vehicle (its physics are not the in-process plant's), injected faults, or an early
/// end.
pub fn run_folder_effects(dir: &Path, cycles: u64) -> Result<CommandEffects, String> {
    let read_json = |name: &str| -> Option<serde_json::Value> {
        let text = std::fs::read_to_string(dir.join(name)).ok()?;
        serde_json::from_str(&text).ok()
    };
    if let Some(plant) = read_json("plant.json") {
        // The process report holds its stage's fields at its top level.
        if !plant["vehicle_link"].is_null() {
            return Err(
                "the plant role was a bridged vehicle, whose physics are not the \
                        in-process plant's"
                    .to_owned(),
            );
        }
    }
    if let Some(summary) = read_json("summary.json") {
        let faults: Vec<&str> = summary["loop"]["faults"]
            .as_array()
            .map(|f| f.iter().filter_map(serde_json::Value::as_str).collect())
            .unwrap_or_default();
        if !faults.is_empty() {
            return Err(format!("the run injected faults ({})", faults.join(", ")));
        }
        let status = RunStatus::deserialize(&summary["status"]).ok();
        if let Some(status) = status.filter(|s| *s != RunStatus::Completed) {
            return Err(format!("the run ended {status}, before its planned end"));
        }
    }
    let path = dir.join(command_effects::FILE_NAME);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "{} cannot be read ({e}): the run's plant was not the built-in one, or the run \
             is older than that record",
            path.display()
        )
    })?;
    CommandEffects::parse(&text, cycles).map_err(|e| format!("{}: {e}", path.display()))
}

/// The largest Lyapunov exponent of the sampled closed loop (chain, observer, outer
/// law) over the intervals between the measurements this run really took, per second,
/// and the observer's own: negative, an error dies out under exactly this timing;
/// positive, it grows. Each is the rate of this timing repeated end to end
/// ([`estimator::analysis::repeated_growth_rate`]), so that a short run tells the sign
/// a long run of the same timing would.
#[derive(Debug, Clone, Serialize)]
pub struct GrowthRate {
    /// Intervals it was taken over.
    pub intervals: usize,
    /// With the scenario's interval policy.
    pub configured_per_s: f64,
    /// The observer computing its matrices for the measured interval of each sample.
    pub measured_intervals_per_s: f64,
    /// The observer assuming the nominal period whatever passed.
    pub nominal_interval_per_s: f64,
    /// The observer's own estimation error under these intervals, with the scenario's
    /// interval policy: its margin, which the closed loop's rate (its slowest mode, the
    /// outer law's) does not show.
    pub observer_per_s: f64,
}

impl GrowthRate {
    /// From the sample times of a run's measurements; `None` with fewer than two, or
    /// when the observer cannot be built.
    pub fn of_run(scenario: &Scenario, timing: &RecordedTiming) -> Option<Self> {
        let times: Vec<u64> = timing.samples().iter().map(|s| s.sample_time_ns).collect();
        Self::of_sample_times(scenario, &times)
    }

    /// From sample times, ns, in order.
    pub fn of_sample_times(scenario: &Scenario, sample_times_ns: &[u64]) -> Option<Self> {
        let intervals: Vec<f64> = sample_times_ns
            .windows(2)
            .map(|w| quadloop_core::clock::ns_to_s(w[1].saturating_sub(w[0])))
            .collect();
        let c = &scenario.config;
        let observer = estimator::HighGainObserver::new(&c.observer, scenario.period_s).ok()?;
        let rate = |policy| {
            estimator::analysis::closed_loop_growth_rate(
                &observer,
                c.controller.gains_k,
                &intervals,
                policy,
                scenario.period_s,
            )
        };
        let measured = rate(estimator::IntervalPolicy::Measured)?;
        let nominal = rate(estimator::IntervalPolicy::Nominal)?;
        let observer_per_s = estimator::analysis::observer_growth_rate(
            &observer,
            &intervals,
            c.observer.interval,
            scenario.period_s,
        )?;
        Some(Self {
            observer_per_s,
            intervals: intervals.len(),
            configured_per_s: match c.observer.interval {
                estimator::IntervalPolicy::Measured => measured,
                estimator::IntervalPolicy::Nominal => nominal,
            },
            measured_intervals_per_s: measured,
            nominal_interval_per_s: nominal,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;
    use rand_core::{RngCore, SeedableRng};

    /// A run's folder holding `files` (name, text), removed when dropped.
    struct RunFolder(std::path::PathBuf);

    impl RunFolder {
        fn with(tag: &str, files: &[(&str, String)]) -> Self {
            let dir =
                std::env::temp_dir().join(format!("quadloop-replay-{tag}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).expect("folder");
            for (name, text) in files {
                std::fs::write(dir.join(name), text).expect("written");
            }
            Self(dir)
        }
    }

    impl Drop for RunFolder {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// A replay is bit for bit only of its own run's folder, at its rate and length,
    /// with the plant's record, a simulated vehicle, no faults and a completed run;
    /// otherwise it says why.
    #[test]
    fn a_run_folder_replays_bit_for_bit_only_when_nothing_says_otherwise() {
        let period = 1_000_000;
        let timing = RecordedTiming::synthetic(period, 5, 20_000, |k| 1_000 * k, |_| Some(300_000));
        let mut effects = CommandEffects::new(5);
        for k in 0..4 {
            effects.record(k, k * period + 301_000 + 1_000 * k);
        }
        let sample_times = (FILE_NAME, timing.to_csv());
        let record = (command_effects::FILE_NAME, effects.to_csv());
        let completed = (
            "summary.json",
            r#"{"status": "completed", "loop": {"faults": []}}"#.to_owned(),
        );
        let plant = (
            "plant.json",
            r#"{"role": "plant", "commands_late": 2}"#.to_owned(),
        );
        let whole = RunFolder::with(
            "whole",
            &[
                sample_times.clone(),
                record.clone(),
                completed.clone(),
                plant,
            ],
        );
        let loaded = RecordedTiming::load(&whole.0).expect("loads");
        assert_eq!(loaded.bit_for_bit(period, 5), Ok(()));
        let schedule = loaded.schedule(period, 5);
        assert_eq!(
            schedule[2].command,
            CommandArrival::At(Some(2 * period + 303_000))
        );
        assert_eq!(
            schedule[4].command,
            CommandArrival::At(None),
            "never applied"
        );
        for (k, s) in schedule.iter().enumerate() {
            assert_eq!(s.t_ns, timing.samples()[k].sample_time_ns);
        }
        let not = |timing: &RecordedTiming, period_ns, cycles| {
            timing
                .bit_for_bit(period_ns, cycles)
                .expect_err("not bit for bit")
        };
        assert!(not(&loaded, period / 2, 10).contains("not the recording's 5"));
        assert!(not(&loaded, 2 * period, 5).contains("rate is not the recording's"));
        assert!(matches!(
            loaded.schedule(2 * period, 5)[1].command,
            CommandArrival::AfterDelay(Some(300_000))
        ));
        let cases = [
            (
                "no-record",
                vec![sample_times.clone(), completed.clone()],
                "command_effects.csv cannot be read",
            ),
            (
                "bridged",
                vec![
                    sample_times.clone(),
                    record.clone(),
                    ("plant.json", r#"{"vehicle_link": {"sent": 3}}"#.to_owned()),
                ],
                "a bridged vehicle",
            ),
            (
                "faults",
                vec![
                    sample_times.clone(),
                    record.clone(),
                    (
                        "summary.json",
                        r#"{"status": "failsafe", "loop": {"faults": ["kill:controller:t=0.5"]}}"#
                            .to_owned(),
                    ),
                ],
                "the run injected faults (kill:controller:t=0.5)",
            ),
            (
                "failsafe",
                vec![
                    sample_times.clone(),
                    record.clone(),
                    (
                        "summary.json",
                        r#"{"status": "failsafe", "loop": {"faults": []}}"#.to_owned(),
                    ),
                ],
                "the run ended failsafe",
            ),
            (
                "bad-record",
                vec![
                    sample_times.clone(),
                    (
                        command_effects::FILE_NAME,
                        "cycle,effect_ns\n9,1\n".to_owned(),
                    ),
                ],
                "cycle 9 is past the run's 5 cycles",
            ),
        ];
        for (tag, files, says) in cases {
            let folder = RunFolder::with(tag, &files);
            let loaded = RecordedTiming::load(&folder.0).expect("loads");
            let why = not(&loaded, period, 5);
            assert!(why.contains(says), "{tag}: {why}");
            assert!(matches!(
                loaded.schedule(period, 5)[0].command,
                CommandArrival::AfterDelay(_)
            ));
        }
        let alone = RecordedTiming::load(&whole.0.join(FILE_NAME)).expect("loads");
        assert!(not(&alone, period, 5).contains("was given alone"));
        assert!(not(&timing, period, 5).contains("without its run's folder"));
    }

    fn recording(
        period_ns: u64,
        cycles: u64,
        lateness: impl Fn(u64) -> u64,
        delay: impl Fn(u64) -> Option<u64>,
    ) -> RecordedTiming {
        RecordedTiming::synthetic(period_ns, cycles, 20_000, lateness, delay)
    }

    fn jittery(seed: u64) -> RecordedTiming {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let late: Vec<u64> = (0..2000)
            .map(|k| {
                if k % 500 == 250 {
                    20_000_000
                } else {
                    rng.next_u64() % 300_000
                }
            })
            .collect();
        recording(
            1_000_000,
            2000,
            |k| late[k as usize],
            |k| (k % 7 != 3).then_some(40_000 + k),
        )
    }

    #[test]
    fn the_file_reads_back_what_was_written() {
        let timing = jittery(1);
        let text = timing.to_csv();
        let back = RecordedTiming::parse(&text, Path::new("t.csv")).expect("parses");
        assert_eq!(back, timing);
    }

    #[test]
    fn replayed_at_its_own_rate_and_length_the_sample_times_are_the_recorded_ones() {
        for seed in 0..20 {
            let timing = jittery(seed);
            let schedule = timing.schedule(1_000_000, 2000);
            assert_eq!(schedule.len(), 2000);
            for (s, r) in schedule.iter().zip(timing.samples()) {
                assert_eq!(s.t_ns, r.sample_time_ns, "seed {seed}, cycle {}", r.cycle);
                assert_eq!(s.command, CommandArrival::AfterDelay(r.command_delay_ns));
            }
        }
    }

    #[test]
    fn at_any_rate_the_samples_are_in_order_and_no_earlier_than_their_ticks() {
        let timing = jittery(3);
        for period_ns in [100_000, 200_000, 500_000, 4_000_000] {
            let schedule = timing.schedule(period_ns, 50_000);
            assert_eq!(schedule.len(), 50_000);
            assert_eq!(schedule[0].t_ns, 0);
            for (k, w) in schedule.windows(2).enumerate() {
                assert!(w[1].t_ns > w[0].t_ns, "{period_ns} ns, cycle {k}");
                assert!(w[1].t_ns >= (k as u64 + 1) * period_ns);
            }
        }
    }

    #[test]
    fn at_a_faster_rate_each_sample_is_its_own_tick_plus_the_recorded_lateness() {
        // A 1 kHz recording whose shortest interval (a late tick, then an on-time one)
        // is far longer than a 10 kHz period.
        let timing = recording(
            1_000_000,
            1000,
            |k| if k % 10 == 3 { 800_000 } else { 0 },
            |_| Some(10_000),
        );
        let t: Vec<u64> = timing
            .schedule(100_000, 10_000)
            .iter()
            .map(|s| s.t_ns)
            .collect();
        // On time: the replay's own period, not the recording's shortest interval.
        assert_eq!((t[1], t[21] - t[20]), (100_000, 100_000));
        // The ticks of the late millisecond (3 to 4 ms) each wake 0.8 ms late ...
        assert_eq!((t[30], t[39]), (3_800_000, 4_700_000));
        // ... and those it held up come back to back, then the clock takes over again.
        assert_eq!(t[40], 4_700_000 + CATCH_UP_NS);
        assert_eq!(t[47], 4_700_000 + 8 * CATCH_UP_NS);
        assert_eq!(t[48], 4_800_000);
    }

    #[test]
    fn a_stall_lasts_as_long_in_time_at_a_faster_rate() {
        // One 20 ms stall at cycle 250 of a 1 kHz recording, nothing else.
        let timing = recording(
            1_000_000,
            1000,
            |k| if k == 250 { 20_000_000 } else { 0 },
            |_| Some(10_000),
        );
        let schedule = timing.schedule(100_000, 10_000);
        let longest = schedule
            .windows(2)
            .map(|w| w[1].t_ns - w[0].t_ns)
            .max()
            .unwrap_or(0);
        // The gap before the stalled sample: 250 ms + 20 ms, from the tick before.
        assert_eq!(longest, 20_000_000 + 100_000);
        let stalled = schedule.iter().position(|s| s.t_ns >= 270_000_000);
        assert_eq!(stalled, Some(2500));
    }

    #[test]
    fn a_longer_replay_repeats_the_recording() {
        let timing = recording(1_000_000, 100, |k| k * 1000, |_| None);
        let schedule = timing.schedule(1_000_000, 300);
        assert_eq!(schedule.len(), 300);
        for k in 1..100 {
            assert_eq!(schedule[k + 100].t_ns - schedule[k].t_ns, 100_000_000);
        }
    }

    #[test]
    fn bad_files_are_refused_naming_the_line_the_column_and_the_value() {
        let p = Path::new("run/sample_times.csv");
        let cases = [
            ("sample_time_ns\n0\n1000\n", "has the sample times only"),
            (
                "cycle,sample_time_ns,tick_lateness_ns,command_delay_ns\n0,0,0,\n1,abc,0,\n",
                "line 3: `sample_time_ns` = `abc`",
            ),
            (
                "cycle,sample_time_ns,tick_lateness_ns,command_delay_ns\n0,0,0,\n1,5,0,-3\n",
                "`command_delay_ns` = `-3`: expected a whole number of nanoseconds, or nothing",
            ),
            (
                "cycle,sample_time_ns,tick_lateness_ns,command_delay_ns\n0,10,0,\n1,5,0,\n",
                "line 3: the sample time 5 ns is not after",
            ),
            (
                "cycle,sample_time_ns,tick_lateness_ns,command_delay_ns\n0,0,0,\n",
                "at least two",
            ),
        ];
        for (text, expected) in cases {
            let err = RecordedTiming::parse(text, p)
                .expect_err("refused")
                .to_string();
            assert!(err.contains(expected), "{err}");
            assert!(err.contains("run/sample_times.csv"), "{err}");
        }
    }
}
