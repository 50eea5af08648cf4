//! iceoryx2's own silence detection for a realtime run: a WaitSet deadline on the
//! commands' event service, in a thread of its own, and what it reported.

use std::time::Duration;

use bus::silence::SilenceWatch;
use bus::Mode;
use bus::{RunId, Topic};

use super::report::SilenceWatchReport;

/// The service whose silence iceoryx2's deadline watches: the commands, the end of the
/// chain, which stop whichever stage goes silent. One listener, so one more datagram
/// per cycle (a listener per stage costs the realtime loop latency); which stage went
/// silent the frames' own times tell.
pub(super) const SILENCE_TOPIC: Topic = Topic::Command;

/// The run's silence watch, if it has one.
pub(super) struct RunSilence {
    watch: Option<SilenceWatch>,
    deadline: Duration,
    /// Deadlines missed while the processes were starting, which are not the run's.
    missed_before_go: Vec<(Topic, u64)>,
}

impl RunSilence {
    /// Starts the watch in real time; lockstep has none (its listeners would make
    /// every notify send one more datagram; there the frames' times judge silence).
    pub(super) fn start(run: &RunId, mode: Mode, deadline: Duration, core: Option<usize>) -> Self {
        let watch = match mode {
            Mode::Realtime => match SilenceWatch::start(run, &[SILENCE_TOPIC], deadline, core) {
                Ok(w) => Some(w),
                Err(e) => {
                    stderr_line!("warning: no iceoryx2 silence watch ({e}); silence is judged from the frames' times alone");
                    None
                }
            },
            Mode::Lockstep => None,
        };
        Self {
            watch,
            deadline,
            missed_before_go: Vec::new(),
        }
    }

    /// The topics whose listener the watch holds (the handshake counts it as ours).
    pub(super) fn watched_topics(&self) -> &'static [Topic] {
        if self.watch.is_some() {
            &[SILENCE_TOPIC]
        } else {
            &[]
        }
    }

    /// Marks the go: what was missed before it is not counted.
    pub(super) fn go(&mut self) {
        self.missed_before_go = self
            .watch
            .as_ref()
            .map(SilenceWatch::missed_deadlines)
            .unwrap_or_default();
    }

    /// Which stages iceoryx2 reports silent; `None` when it reports nothing (no watch,
    /// or its thread has ended): then the frames' times alone judge silence.
    pub(super) fn reported(&self) -> Option<[bool; 3]> {
        self.watch
            .as_ref()
            .filter(|w| w.is_watching())
            .map(|w| [w.silent_since_report(SILENCE_TOPIC).is_some(); 3])
    }

    /// What the watch reported during the run; stops it (stopping the processes
    /// silences all).
    pub(super) fn finish(self) -> Option<SilenceWatchReport> {
        let w = self.watch.as_ref()?;
        let before = &self.missed_before_go;
        Some(SilenceWatchReport {
            mechanism: "iceoryx2 WaitSet::attach_deadline on the event services",
            deadline_ms: self.deadline.as_secs_f64() * 1e3,
            missed_deadlines: w
                .missed_deadlines()
                .into_iter()
                .map(|(t, n)| {
                    let earlier = before.iter().find(|(b, _)| *b == t).map_or(0, |(_, n)| *n);
                    (t.short_name(), n - earlier)
                })
                .collect(),
            failure: w.failure(),
        })
    }
}
