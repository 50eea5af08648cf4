//! Silence detection by iceoryx2 itself: a thread of the supervisor holds a listener
//! on each stage's event service, attached to a `WaitSet` with `attach_deadline`, and
//! records when iceoryx2 reports that a stage has not notified for the deadline.
//!
//! It sits beside the data path, not in it: a listener makes every notify of that
//! service send one more datagram (to this thread's socket), which is the cost of
//! being told of silence by the transport rather than by polling.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::prelude::*;

use crate::{iox, now_ns, Bus, BusError, RunId, Topic};

/// What the watch thread saw of one stage (CLOCK_MONOTONIC ns; 0: never).
#[derive(Default)]
struct StageState {
    last_notified: AtomicU64,
    last_missed_deadline: AtomicU64,
    missed_deadlines: AtomicU64,
}

/// The watch's shared state.
struct Shared {
    stages: Vec<StageState>,
    stop: AtomicBool,
    /// Cleared when the thread ends, whatever the reason.
    alive: AtomicBool,
    /// Set when the thread ended (an iceoryx2 error ends it): why.
    failed: std::sync::Mutex<Option<String>>,
}

/// Iceoryx2's deadline reports for a set of topics, from a background thread.
pub struct SilenceWatch {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    topics: Vec<Topic>,
}

/// How often the thread looks at its stop flag when nothing arrives.
const STOP_POLL: Duration = Duration::from_millis(20);

impl SilenceWatch {
    /// Starts watching `topics` of `run`: a stage that does not notify for `deadline`
    /// is reported (and again every `deadline` while it stays silent). Returns once the
    /// listeners exist, so that readiness checks count them.
    /// `core`: where the thread runs (the supervisor's core: never the loop's).
    pub fn start(
        run: &RunId,
        topics: &[Topic],
        deadline: Duration,
        core: Option<usize>,
    ) -> Result<Self, BusError> {
        let shared = Arc::new(Shared {
            stages: topics.iter().map(|_| StageState::default()).collect(),
            stop: AtomicBool::new(false),
            alive: AtomicBool::new(true),
            failed: std::sync::Mutex::new(None),
        });
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), BusError>>();
        let thread = {
            let (shared, run, topics) = (shared.clone(), run.clone(), topics.to_vec());
            std::thread::Builder::new()
                .name("silence-watch".into())
                .spawn(move || {
                    if let Some(id) = core {
                        // Best effort: unpinned it still works, only noisier.
                        let _ = core_affinity::set_for_current(core_affinity::CoreId { id });
                    }
                    if let Err(e) = watch(&run, &topics, deadline, &shared, &ready_tx) {
                        // Kept for the report; `start`, if still waiting, returns it too.
                        if let Ok(mut failed) = shared.failed.lock() {
                            *failed = Some(e.to_string());
                        }
                        let _ = ready_tx.send(Err(e));
                    }
                    shared.alive.store(false, Ordering::Release);
                })
                .map_err(|e| BusError::Iceoryx {
                    what: "start the silence watch thread".into(),
                    detail: e.to_string(),
                })?
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self {
                shared,
                thread: Some(thread),
                topics: topics.to_vec(),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                let _ = thread.join();
                Err(BusError::Iceoryx {
                    what: "start the silence watch".into(),
                    detail: "the thread ended before its listeners were ready".into(),
                })
            }
        }
    }

    /// If iceoryx2 has reported `topic` silent and it has not notified since: when it
    /// did so (ns).
    pub fn silent_since_report(&self, topic: Topic) -> Option<u64> {
        let i = self.topics.iter().position(|t| *t == topic)?;
        let s = &self.shared.stages[i];
        let missed = s.last_missed_deadline.load(Ordering::Acquire);
        (missed != 0 && missed > s.last_notified.load(Ordering::Acquire)).then_some(missed)
    }

    /// How many times iceoryx2 reported each topic's deadline missed.
    pub fn missed_deadlines(&self) -> Vec<(Topic, u64)> {
        self.topics
            .iter()
            .zip(&self.shared.stages)
            .map(|(t, s)| (*t, s.missed_deadlines.load(Ordering::Acquire)))
            .collect()
    }

    /// Whether the watch is still watching: if its thread has ended (an iceoryx2 error,
    /// see [`SilenceWatch::failure`]), its reports are stale and must not be relied on.
    pub fn is_watching(&self) -> bool {
        self.shared.alive.load(Ordering::Acquire) && !self.shared.stop.load(Ordering::Acquire)
    }

    /// Why the watch thread stopped early, if it did.
    pub fn failure(&self) -> Option<String> {
        self.shared.failed.lock().ok().and_then(|f| f.clone())
    }
}

impl Drop for SilenceWatch {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn watch(
    run: &RunId,
    topics: &[Topic],
    deadline: Duration,
    shared: &Shared,
    ready: &std::sync::mpsc::Sender<Result<(), BusError>>,
) -> Result<(), BusError> {
    let bus = Bus::join(run, "supervisor-silence-watch")?;
    let listeners = topics
        .iter()
        .map(|&topic| {
            bus.listener(
                topic,
                &format!("open {} for its deadline", topic.short_name()),
            )
        })
        .collect::<Result<Vec<_>, BusError>>()?;
    let waitset = WaitSetBuilder::new()
        // The supervisor handles SIGINT/SIGTERM itself.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox("create the silence watch's WaitSet"))?;
    let guards = listeners
        .iter()
        .map(|l| waitset.attach_deadline(l, deadline))
        .collect::<Result<Vec<_>, _>>()
        .map_err(iox("attach a deadline"))?;
    // Only wakes the loop to look at the stop flag; kept alive for the whole wait.
    let _stop_tick = waitset
        .attach_interval(STOP_POLL)
        .map_err(iox("attach the stop interval"))?;
    let _ = ready.send(Ok(()));
    let mut drain_error = None;
    waitset
        .wait_and_process(|id| {
            let now = now_ns();
            for ((guard, listener), stage) in guards.iter().zip(&listeners).zip(&shared.stages) {
                if id.has_event_from(guard) {
                    // Drain, or the descriptor stays readable and the WaitSet spins.
                    if let Err(e) = listener.try_wait(|_| {}) {
                        drain_error = Some(format!("{e:?}"));
                        return CallbackProgression::Stop;
                    }
                    stage.last_notified.store(now, Ordering::Release);
                }
                if id.has_missed_deadline(guard) {
                    stage.last_missed_deadline.store(now, Ordering::Release);
                    stage.missed_deadlines.fetch_add(1, Ordering::AcqRel);
                }
            }
            if shared.stop.load(Ordering::Acquire) {
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        })
        .map_err(iox("wait for deadlines"))?;
    match drain_error {
        Some(detail) => Err(BusError::Iceoryx {
            what: "drain a listener".into(),
            detail,
        }),
        None => Ok(()),
    }
}
