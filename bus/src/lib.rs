//! The one place that touches iceoryx2.
//!
//! - Every run has its own iceoryx2 configuration: the prefix `ql_<run-id>_` for its
//!   shared-memory files and the root `/tmp/quadloop-iox2/<run-id>/` for the rest, so two
//!   runs on one machine never see each other and one run's resources can be removed
//!   whole ([`remove_run_resources`]).
//! - Service names live under `quadloop/<run-id>/`; each data service is a
//!   publish-subscribe service paired with an event service of the same name, so a
//!   consumer sleeps until its input arrives.
//! - The supervisor creates every service ([`Bus::create_services`]) before any process
//!   starts, with the event deadline and the notifier-created, -dropped and -dead events
//!   set at creation; the processes only open what exists.

pub mod fault;
pub mod node;
pub mod silence;

use std::path::PathBuf;
use std::time::Duration;

use frames::{
    CommandFrame, ControlFrame, EstimateFrame, Frame, FrameCounters, MeasurementFrame, TapBatch,
    Tappable, TruthFrame,
};
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::{Notifier, NotifierNotifyError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// Event ids on every event service.
pub const EVENT_DATA: usize = 1;
pub const EVENT_NOTIFIER_CREATED: usize = 2;
pub const EVENT_NOTIFIER_DROPPED: usize = 3;
pub const EVENT_NOTIFIER_DEAD: usize = 4;
/// Sent by the supervisor on the loop's data event services (measurement, estimate,
/// command) when it publishes a run command: every loop process then sleeps on the one
/// descriptor of its input's listener, as a bare ring does, and reads the run control
/// only when this id arrives.
pub const EVENT_CONTROL: usize = 5;

/// The event services a run command wakes (with [`EVENT_CONTROL`]): each is the input
/// a loop process sleeps on.
pub const CONTROL_WAKES: [Topic; 3] = [Topic::Measurement, Topic::Estimate, Topic::Command];

/// Where the per-run iceoryx2 roots live.
pub const RUNS_ROOT: &str = "/tmp/quadloop-iox2";

/// The largest buffer a subscriber may ask for: the supervisor, which watches every
/// frame passively, needs room to fall behind for a while without losing any.
pub const MAX_SUBSCRIBER_BUFFER: usize = 8192;
/// Gone publishers whose unread frames a subscriber keeps (iceoryx2's
/// `subscriber_expired_connection_buffer`, 128 by default). A topic has at most two
/// publishers (the stage and a replacement), so a few suffice; and every receive that
/// finds nothing scans all of these slots: with 128 that scan was about 500 of the
/// ~700 instructions of an empty receive, which every stage makes once a cycle
/// (callgrind, per cycle of a lockstep run). Not below the subscribers' 2 borrowed
/// samples, as iceoryx2 requires.
pub const EXPIRED_CONNECTIONS: usize = 4;

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("run id `{0}` must be 1-40 characters of [A-Za-z0-9_-]")]
    BadRunId(String),
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx { what: String, detail: String },
    #[error("cannot remove run resources at {path}: {source}")]
    Cleanup {
        path: String,
        source: std::io::Error,
    },
}

/// Maps an iceoryx2 error, allocating its text only when there is an error: this is
/// on the loop's path.
fn iox<E: core::fmt::Debug, W: Into<String>>(what: W) -> impl FnOnce(E) -> BusError {
    move |e| BusError::Iceoryx {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// CLOCK_MONOTONIC, ns.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A checked run id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunId(String);

impl RunId {
    pub fn new(id: &str) -> Result<Self, BusError> {
        let ok = !id.is_empty()
            && id.len() <= 40
            && id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if ok {
            Ok(Self(id.to_owned()))
        } else {
            Err(BusError::BadRunId(id.to_owned()))
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The prefix of this run's files in /dev/shm and in its root.
    pub fn prefix(&self) -> String {
        format!("ql_{}_", self.0)
    }

    /// This run's iceoryx2 root directory.
    pub fn root_dir(&self) -> PathBuf {
        PathBuf::from(RUNS_ROOT).join(&self.0)
    }

    /// The iceoryx2 configuration every process of this run must build identically.
    pub fn iceoryx_config(&self) -> Result<Config, BusError> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix().as_bytes()).map_err(iox("prefix"))?;
        let root = format!("{}/", self.root_dir().display());
        config.global.set_root_path(
            &iceoryx2::prelude::Path::new(root.as_bytes()).map_err(iox("root path"))?,
        );
        config
            .defaults
            .publish_subscribe
            .subscriber_expired_connection_buffer = EXPIRED_CONNECTIONS;
        Ok(config)
    }
}

/// The services of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    Measurement,
    Estimate,
    Command,
    Truth,
    Control,
}

impl Topic {
    pub const ALL: [Topic; 5] = [
        Topic::Measurement,
        Topic::Estimate,
        Topic::Command,
        Topic::Truth,
        Topic::Control,
    ];

    pub fn short_name(self) -> &'static str {
        match self {
            Topic::Measurement => "measurement",
            Topic::Estimate => "estimate",
            Topic::Command => "command",
            Topic::Truth => "truth",
            Topic::Control => "control",
        }
    }

    pub fn service_name(self, run: &RunId) -> Result<ServiceName, BusError> {
        let name = format!("quadloop/{}/{}", run.as_str(), self.short_name());
        ServiceName::new(&name).map_err(iox(format!("service name {name}")))
    }

    /// The topic's tap service: its frames in [`TapBatch`]es, for the supervisor.
    pub fn tap_service_name(self, run: &RunId) -> Result<ServiceName, BusError> {
        let name = format!("quadloop/{}/tap/{}", run.as_str(), self.short_name());
        ServiceName::new(&name).map_err(iox(format!("service name {name}")))
    }
}

/// Batches a tap's subscriber (the supervisor) may fall behind by: 131,072 frames
/// (1,024 batches of 128), about 2 s of a lockstep loop at 60,000 cycles/s. The
/// supervisor's core stalls for a few hundred milliseconds now and then on this shared
/// host (a 300 s lockstep run lost frames with room for 16,384).
pub const TAP_BUFFER: usize = 1024;

/// The longest a frame waits in a stage's tap batch while the loop runs: a slow loop's
/// frames still reach the supervisor promptly. A stage that stops sends what it holds
/// when its wait for input times out ([`Output::flush_tap`]).
pub const TAP_MAX_AGE_NS: u64 = 2_000_000;

/// Removes everything iceoryx2 left for `run`: its root directory and its
/// shared-memory files. Call only when no process of the run is alive.
pub fn remove_run_resources(run: &RunId) -> Result<usize, BusError> {
    let mut removed = 0;
    let root = run.root_dir();
    if root.exists() {
        std::fs::remove_dir_all(&root).map_err(|source| BusError::Cleanup {
            path: root.display().to_string(),
            source,
        })?;
        removed += 1;
    }
    let prefix = run.prefix();
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                std::fs::remove_file(entry.path()).map_err(|source| BusError::Cleanup {
                    path: entry.path().display().to_string(),
                    source,
                })?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// Files of `run` still present (for tests: zero after a clean run).
pub fn run_resources(run: &RunId) -> Vec<PathBuf> {
    let mut found = Vec::new();
    if run.root_dir().exists() {
        found.push(run.root_dir());
    }
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        let prefix = run.prefix();
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(entry.path());
            }
        }
    }
    found
}

/// The file a supervisor writes into its run's root with its pid, so that a later
/// supervisor can tell a stale run (owner dead) from a live one.
pub const OWNER_FILE: &str = "owner.pid";

/// Runs under [`RUNS_ROOT`] whose owner process is gone.
pub fn stale_runs() -> Vec<RunId> {
    let Ok(entries) = std::fs::read_dir(RUNS_ROOT) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|entry| {
            let id = RunId::new(&entry.file_name().to_string_lossy()).ok()?;
            let owner = std::fs::read_to_string(entry.path().join(OWNER_FILE))
                .ok()
                .and_then(|s| s.trim().parse::<i32>().ok());
            let alive = owner.is_some_and(|pid| {
                // SAFETY: kill with signal 0 only checks whether the process exists.
                unsafe { libc::kill(pid, 0) == 0 }
            });
            (!alive).then_some(id)
        })
        .collect()
}

/// How many ports of each kind a topic has connected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Connections {
    pub publishers: usize,
    pub subscribers: usize,
    pub notifiers: usize,
    pub listeners: usize,
}

type PubSubFactory<F> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, F, ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// The supervisor's handles on every service of the run: they keep the services
/// alive for the whole run and show who is connected.
pub struct ServiceSet {
    measurement: (PubSubFactory<MeasurementFrame>, EventFactory),
    estimate: (PubSubFactory<EstimateFrame>, EventFactory),
    command: (PubSubFactory<CommandFrame>, EventFactory),
    truth: (PubSubFactory<TruthFrame>, EventFactory),
    control: (PubSubFactory<ControlFrame>, EventFactory),
    taps: Option<Taps>,
}

/// The tap services of a lockstep run.
struct Taps {
    measurement: PubSubFactory<TapBatch<MeasurementFrame>>,
    estimate: PubSubFactory<TapBatch<EstimateFrame>>,
    command: PubSubFactory<TapBatch<CommandFrame>>,
    truth: PubSubFactory<TapBatch<TruthFrame>>,
}

impl ServiceSet {
    pub fn connections(&self, topic: Topic) -> Connections {
        fn of<F: Frame>(f: &(PubSubFactory<F>, EventFactory)) -> Connections {
            Connections {
                publishers: f.0.dynamic_config().number_of_publishers(),
                subscribers: f.0.dynamic_config().number_of_subscribers(),
                notifiers: f.1.dynamic_config().number_of_notifiers(),
                listeners: f.1.dynamic_config().number_of_listeners(),
            }
        }
        match topic {
            Topic::Measurement => of(&self.measurement),
            Topic::Estimate => of(&self.estimate),
            Topic::Command => of(&self.command),
            Topic::Truth => of(&self.truth),
            Topic::Control => of(&self.control),
        }
    }

    /// Who is connected to `topic`'s tap service (all zero without taps).
    pub fn tap_connections(&self, topic: Topic) -> Connections {
        fn of<F: Tappable>(f: &PubSubFactory<TapBatch<F>>) -> Connections {
            Connections {
                publishers: f.dynamic_config().number_of_publishers(),
                subscribers: f.dynamic_config().number_of_subscribers(),
                notifiers: 0,
                listeners: 0,
            }
        }
        match (&self.taps, topic) {
            (Some(t), Topic::Measurement) => of(&t.measurement),
            (Some(t), Topic::Estimate) => of(&t.estimate),
            (Some(t), Topic::Command) => of(&t.command),
            (Some(t), Topic::Truth) => of(&t.truth),
            _ => Connections::default(),
        }
    }
}

/// A process's node on the run's bus.
pub struct Bus {
    node: Node<ipc::Service>,
    run: RunId,
}

impl Bus {
    /// Joins the run's bus as node `name`.
    pub fn join(run: &RunId, name: &str) -> Result<Self, BusError> {
        set_log_level_from_env_or(LogLevel::Error);
        let config = run.iceoryx_config()?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(iox("node name"))?)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(iox(format!("create node {name}")))?;
        Ok(Self {
            node,
            run: run.clone(),
        })
    }

    pub fn run(&self) -> &RunId {
        &self.run
    }

    fn create_pair<F: Frame>(
        &self,
        topic: Topic,
        history: usize,
        deadline: Option<Duration>,
    ) -> Result<(PubSubFactory<F>, EventFactory), BusError> {
        let name = topic.service_name(&self.run)?;
        let what = format!("create service {}", topic.short_name());
        let pubsub = self
            .node
            .service_builder(&name)
            .publish_subscribe::<F>()
            // One spare publisher slot: a replacement process (a bridge) can open the
            // service before the dead one it replaces has been cleaned up.
            .max_publishers(2)
            .max_subscribers(6)
            .max_nodes(8)
            .history_size(history)
            .subscriber_max_buffer_size(MAX_SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .create()
            .map_err(iox(what.clone()))?;
        let event = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(4)
            .max_listeners(6)
            .max_nodes(8)
            .event_id_max_value(8)
            .notifier_created_event(EventId::new(EVENT_NOTIFIER_CREATED))
            .notifier_dropped_event(EventId::new(EVENT_NOTIFIER_DROPPED))
            .notifier_dead_event(EventId::new(EVENT_NOTIFIER_DEAD));
        let event = match deadline {
            Some(deadline) => event.deadline(deadline),
            None => event,
        }
        .create()
        .map_err(iox(what))?;
        Ok((pubsub, event))
    }

    fn create_tap<F: Tappable>(
        &self,
        topic: Topic,
    ) -> Result<PubSubFactory<TapBatch<F>>, BusError> {
        self.node
            .service_builder(&topic.tap_service_name(&self.run)?)
            .publish_subscribe::<TapBatch<F>>()
            .max_publishers(2)
            // The supervisor alone: each subscriber slot costs the publisher a pool of
            // TAP_BUFFER batches (about 20 MB).
            .max_subscribers(1)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(TAP_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .create()
            .map_err(iox(format!("create tap service {}", topic.short_name())))
    }

    /// Creates every service of the run (the supervisor does this, once, before any
    /// process starts). `deadline`: the longest silence a data event service expects,
    /// for a [`silence::SilenceWatch`]; `None` sets none, and then a notify does not
    /// read the clock (iceoryx2 times every notification of a service with a deadline).
    /// `taps`: also the tap services (lockstep runs).
    pub fn create_services(
        &self,
        deadline: Option<Duration>,
        taps: bool,
    ) -> Result<ServiceSet, BusError> {
        let taps = if taps {
            Some(Taps {
                measurement: self.create_tap(Topic::Measurement)?,
                estimate: self.create_tap(Topic::Estimate)?,
                command: self.create_tap(Topic::Command)?,
                truth: self.create_tap(Topic::Truth)?,
            })
        } else {
            None
        };
        Ok(ServiceSet {
            measurement: self.create_pair(Topic::Measurement, 0, deadline)?,
            estimate: self.create_pair(Topic::Estimate, 0, deadline)?,
            command: self.create_pair(Topic::Command, 0, deadline)?,
            truth: self.create_pair(Topic::Truth, 0, None)?,
            // The last run command stays readable for a process that connects late.
            control: self.create_pair(Topic::Control, 1, None)?,
            taps,
        })
    }

    /// Opens `topic` for publishing frames of type `F`; every frame notifies the
    /// topic's listeners.
    pub fn output<F: Frame>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        let what = format!("open {} for publishing", topic.short_name());
        Ok(Output {
            publisher: Some(self.publisher(&topic.service_name(&self.run)?, &what)?),
            notifier: Some(self.notifier(topic, EVENT_DATA, &what)?),
            tap: None,
            sent: Default::default(),
        })
    }

    /// Like [`Bus::output`], and every frame is also copied into the topic's tap
    /// (lockstep runs: the supervisor reads the taps, not the data topics).
    pub fn tapped_output<F: Tappable>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        Ok(Output {
            tap: Some(Box::new(self.tap(topic)?)),
            ..self.output(topic)?
        })
    }

    /// Frames for the supervisor alone, through the topic's tap only (the truth in
    /// lockstep runs).
    pub fn tap_output<F: Tappable>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        Ok(Output {
            publisher: None,
            notifier: None,
            tap: Some(Box::new(self.tap(topic)?)),
            sent: Default::default(),
        })
    }

    fn tap<F: Tappable>(&self, topic: Topic) -> Result<Tap<F>, BusError> {
        let what = format!("open the {} tap for publishing", topic.short_name());
        Ok(Tap {
            publisher: self.publisher(&topic.tap_service_name(&self.run)?, &what)?,
            batch: std::cell::RefCell::new(Box::new(TapBatch::empty())),
        })
    }

    /// How the supervisor watches `topic`: through its tap (`tapped`, lockstep runs)
    /// or by subscribing to the topic itself, without a listener either way.
    pub fn observer<F: Tappable>(
        &self,
        topic: Topic,
        tapped: bool,
    ) -> Result<Observer<F>, BusError> {
        if !tapped {
            return Ok(Observer::Direct(
                self.polled_input(topic, MAX_SUBSCRIBER_BUFFER)?,
            ));
        }
        let what = format!("open the {} tap for receiving", topic.short_name());
        let name = topic.tap_service_name(&self.run)?;
        Ok(Observer::Tapped {
            batches: Input::new(self.subscriber(&name, TAP_BUFFER, &what)?, None),
            frames: FrameCounters::default(),
        })
    }

    /// Like [`Bus::output`] but without notifications: for a topic nobody sleeps on
    /// (the truth, which the supervisor polls on its own clock). Saves the notify's
    /// work on every frame.
    pub fn polled_output<F: Frame>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        let what = format!("open {} for publishing", topic.short_name());
        Ok(Output {
            publisher: Some(self.publisher(&topic.service_name(&self.run)?, &what)?),
            notifier: None,
            tap: None,
            sent: Default::default(),
        })
    }

    /// The run control's publisher (the supervisor's, or the bench's): the control
    /// frames, and a wake-up ([`EVENT_CONTROL`]) on each of [`CONTROL_WAKES`].
    pub fn run_control_output(&self) -> Result<RunControlOutput, BusError> {
        let what = "open the run control's wake-ups";
        Ok(RunControlOutput {
            frames: self.output(Topic::Control)?,
            wakes: CONTROL_WAKES
                .iter()
                .map(|&t| self.notifier(t, EVENT_CONTROL, what))
                .collect::<Result<_, _>>()?,
            sequence: std::cell::Cell::new(0),
        })
    }

    /// A publisher on the service `name` (a topic's or its tap's).
    fn publisher<P: core::fmt::Debug + ZeroCopySend>(
        &self,
        name: &ServiceName,
        what: &str,
    ) -> Result<Publisher<ipc::Service, P, ()>, BusError> {
        self.node
            .service_builder(name)
            .publish_subscribe::<P>()
            .open()
            .map_err(iox(what))?
            .publisher_builder()
            .create()
            .map_err(iox(what))
    }

    /// A subscriber on the service `name` (a topic's or its tap's).
    fn subscriber<P: core::fmt::Debug + ZeroCopySend>(
        &self,
        name: &ServiceName,
        buffer: usize,
        what: &str,
    ) -> Result<Subscriber<ipc::Service, P, ()>, BusError> {
        self.node
            .service_builder(name)
            .publish_subscribe::<P>()
            .open()
            .map_err(iox(what))?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(iox(what))
    }

    fn notifier(
        &self,
        topic: Topic,
        event: usize,
        what: &str,
    ) -> Result<Notifier<ipc::Service>, BusError> {
        self.node
            .service_builder(&topic.service_name(&self.run)?)
            .event()
            .open()
            .map_err(iox(what))?
            .notifier_builder()
            .default_event_id(EventId::new(event))
            .create()
            .map_err(iox(what))
    }

    /// Opens `topic` for receiving frames of type `F`, buffering up to `buffer` frames,
    /// with a listener so that [`Input::wait`] sleeps until a frame arrives.
    pub fn input<F: Frame>(&self, topic: Topic, buffer: usize) -> Result<Input<F>, BusError> {
        self.open_input(topic, buffer, true)
    }

    /// Like [`Bus::input`] but without a listener: for an observer that polls on its own
    /// clock (the supervisor). Publishers then notify one listener fewer, a system
    /// call per frame saved on the loop's path.
    pub fn polled_input<F: Frame>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<Input<F>, BusError> {
        self.open_input(topic, buffer, false)
    }

    /// A listener on `topic`'s event service (`what`: for the error).
    fn listener(&self, topic: Topic, what: &str) -> Result<Listener<ipc::Service>, BusError> {
        self.node
            .service_builder(&topic.service_name(&self.run)?)
            .event()
            .open()
            .map_err(iox(what))?
            .listener_builder()
            .create()
            .map_err(iox(what))
    }

    fn open_input<F: Frame>(
        &self,
        topic: Topic,
        buffer: usize,
        listen: bool,
    ) -> Result<Input<F>, BusError> {
        let name = topic.service_name(&self.run)?;
        let what = format!("open {} for receiving", topic.short_name());
        let subscriber = self.subscriber(&name, buffer.clamp(1, MAX_SUBSCRIBER_BUFFER), &what)?;
        let listener = if listen {
            Some(self.listener(topic, &what)?)
        } else {
            None
        };
        Ok(Input::new(subscriber, listener))
    }
}

/// Publishes frames of one type and wakes their consumers.
pub struct Output<F: Frame> {
    /// `None` for a frame that goes to the tap alone ([`Bus::tap_output`]).
    publisher: Option<Publisher<ipc::Service, F, ()>>,
    /// `None` for a polled topic ([`Bus::polled_output`]).
    notifier: Option<Notifier<ipc::Service>>,
    tap: Option<Box<dyn TapSink<F>>>,
    /// Samples handed to iceoryx2 on the topic itself.
    sent: std::cell::Cell<u64>,
}

impl<F: Frame> Output<F> {
    /// Stamps `publish_time_ns`, publishes and notifies. Returns the number of
    /// subscribers the frame reached.
    pub fn publish(&self, frame: &mut F) -> Result<usize, BusError> {
        self.publish_at(frame, now_ns())
    }

    /// Like [`Output::publish`], stamped `now_ns`: a clock reading the caller has just
    /// taken (the end of the computation that made the frame), so that a loop stage
    /// reads the clock once for its compute time and its publish time (each reading
    /// is about 40 ns here, several per cycle).
    pub fn publish_at(&self, frame: &mut F, now_ns: u64) -> Result<usize, BusError> {
        frame.header_mut().publish_time_ns = now_ns;
        self.publish_as_is(frame)
    }

    /// Publishes `frame` without touching it (fault injection: corrupt frames).
    pub fn publish_as_is(&self, frame: &F) -> Result<usize, BusError> {
        let mut reached = 0;
        if let Some(publisher) = &self.publisher {
            let sample = publisher.loan_uninit().map_err(iox("loan"))?;
            reached = sample.write_payload(*frame).send().map_err(iox("send"))?;
            self.sent.set(self.sent.get() + 1);
        }
        if let Some(notifier) = &self.notifier {
            notify(notifier)?;
        }
        if let Some(tap) = &self.tap {
            tap.push(frame)?;
        }
        Ok(reached)
    }

    /// Sends the frames waiting in the tap, if any: for a stage whose input has gone
    /// quiet, so that the supervisor sees its last frames (and no one else's later).
    pub fn flush_tap(&self) -> Result<(), BusError> {
        self.tap.as_ref().map_or(Ok(()), |t| t.flush())
    }

    /// Samples handed to iceoryx2 so far: frames on the topic plus tap batches (each
    /// costs iceoryx2 one small allocation: docs/architecture.md, Allocation).
    pub fn samples_sent(&self) -> u64 {
        self.sent.get() + self.tap.as_ref().map_or(0, |t| t.sent())
    }
}

/// Where an [`Output`] copies its frames for the supervisor.
trait TapSink<F> {
    fn push(&self, frame: &F) -> Result<(), BusError>;
    fn flush(&self) -> Result<(), BusError>;
    /// Batches sent.
    fn sent(&self) -> u64;
}

/// A topic's tap: frames gathered into a [`TapBatch`], sent as one sample when it is
/// full, holds the final frame, or is [`TAP_MAX_AGE_NS`] old. The batch lives on the
/// heap from the start (no allocation per frame).
struct Tap<F: Tappable> {
    publisher: Publisher<ipc::Service, TapBatch<F>, ()>,
    batch: std::cell::RefCell<Box<TapBatch<F>>>,
}

impl<F: Tappable> TapSink<F> for Tap<F> {
    fn push(&self, frame: &F) -> Result<(), BusError> {
        let due = self.batch.borrow_mut().push(frame, TAP_MAX_AGE_NS);
        if due {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&self) -> Result<(), BusError> {
        let mut batch = self.batch.borrow_mut();
        if batch.count == 0 {
            return Ok(());
        }
        batch.header.publish_time_ns = now_ns();
        let sample = self.publisher.loan_uninit().map_err(iox("loan tap"))?;
        sample
            .write_payload(**batch)
            .send()
            .map_err(iox("send tap"))?;
        batch.restart();
        Ok(())
    }

    fn sent(&self) -> u64 {
        // The batch's number is the count of batches sent before it.
        self.batch.borrow().header.sequence
    }
}

impl<F: Tappable> Drop for Tap<F> {
    fn drop(&mut self) {
        // Whatever the end, what was published reaches the supervisor.
        let _ = self.flush();
    }
}

/// How the supervisor reads one topic: subscribed to it, or through its tap.
pub enum Observer<F: Tappable> {
    Direct(Input<F>),
    Tapped {
        batches: Input<TapBatch<F>>,
        /// The frames inside the batches, checked as a direct subscriber checks them.
        frames: FrameCounters,
    },
}

impl<F: Tappable> Observer<F> {
    /// Hands every accepted frame received since the last call to `each`, in order.
    pub fn drain(&mut self, mut each: impl FnMut(F)) -> Result<(), BusError> {
        match self {
            Observer::Direct(input) => {
                while let Some(f) = input.receive()? {
                    each(f);
                }
            }
            Observer::Tapped { batches, frames } => {
                while let Some(batch) = batches.receive()? {
                    for f in batch.frames().unwrap_or(&[]) {
                        if frames.check(f).is_ok() {
                            each(*f);
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The topic's frame counts (for a tap: of the frames inside its batches).
    pub fn counters(&self) -> &FrameCounters {
        match self {
            Observer::Direct(input) => &input.counters,
            Observer::Tapped { frames, .. } => frames,
        }
    }
}

fn notify(notifier: &Notifier<ipc::Service>) -> Result<(), BusError> {
    match notifier.notify() {
        // Delivered; only the service's deadline between notifications was exceeded,
        // which the supervisor's own deadline accounting reports.
        Ok(_) | Err(NotifierNotifyError::MissedDeadline) => Ok(()),
        Err(e) => Err(iox::<NotifierNotifyError, _>("notify")(e)),
    }
}

/// The run control as the supervisor sends it: each command is a control frame (the
/// last one stays readable for a late reader) and an [`EVENT_CONTROL`] wake-up on the
/// input every loop process sleeps on, so a process has one descriptor to sleep on
/// and reads the control only when told to.
pub struct RunControlOutput {
    frames: Output<frames::ControlFrame>,
    wakes: Vec<Notifier<ipc::Service>>,
    sequence: std::cell::Cell<u64>,
}

impl RunControlOutput {
    pub fn send(&self, command: frames::RunCommand) -> Result<(), BusError> {
        let sequence = self.sequence.get();
        self.sequence.set(sequence + 1);
        self.frames
            .publish(&mut frames::ControlFrame::new(sequence, command, 0))?;
        for wake in &self.wakes {
            notify(wake)?;
        }
        Ok(())
    }
}

/// What woke a consumer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Wake {
    /// Data notifications arrived.
    pub data: bool,
    /// The producer's notifier was dropped (it stopped) or found dead.
    pub producer_gone: bool,
    /// The supervisor published a run command ([`EVENT_CONTROL`]): read the control.
    pub control: bool,
}

/// Receives and validates frames of one type.
pub struct Input<F: Frame> {
    subscriber: Subscriber<ipc::Service, F, ()>,
    listener: Option<Listener<ipc::Service>>,
    pub counters: FrameCounters,
    upstream_dead: bool,
    upstream_dropped: bool,
}

impl<F: Frame> Input<F> {
    fn new(
        subscriber: Subscriber<ipc::Service, F, ()>,
        listener: Option<Listener<ipc::Service>>,
    ) -> Self {
        Self {
            subscriber,
            listener,
            counters: FrameCounters::default(),
            upstream_dead: false,
            upstream_dropped: false,
        }
    }

    /// Sleeps until a notification arrives or `timeout` passes, then drains the
    /// notifications (frames are then read with [`Input::receive`]).
    ///
    /// Sleeps in `ppoll` on the listener's descriptor rather than in iceoryx2's
    /// `Listener::timed_wait`, whose socket timeout is rounded to the kernel's tick
    /// (measured here: 7-12 ms for a 0.2-5 ms timeout), far too coarse for a 1 kHz loop.
    /// Without a listener ([`Bus::polled_input`]) it simply sleeps for `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Result<Wake, BusError> {
        let mut fds = [self.pollfd()];
        ppoll(&mut fds, timeout);
        self.poll()
    }

    /// The listener's descriptor to poll for input; -1 (ignored by `ppoll`) without one.
    fn pollfd(&self) -> libc::pollfd {
        use iceoryx2::prelude::FileDescriptorBased;
        let fd = match &self.listener {
            // SAFETY: the descriptor belongs to our listener, which outlives every
            // poll of it (the caller holds `&self`); we only poll it.
            Some(listener) => unsafe { listener.file_descriptor().native_handle() },
            None => -1,
        };
        libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        }
    }

    /// Drains notifications without sleeping.
    pub fn poll(&mut self) -> Result<Wake, BusError> {
        let Some(listener) = &self.listener else {
            return Ok(Wake::default());
        };
        let mut wake = Wake::default();
        let (mut dead, mut dropped) = (false, false);
        listener
            .try_wait(|e| match e.id.as_value() {
                EVENT_DATA => wake.data = true,
                EVENT_CONTROL => wake.control = true,
                EVENT_NOTIFIER_DEAD => dead = true,
                EVENT_NOTIFIER_DROPPED => dropped = true,
                _ => {}
            })
            .map_err(iox("wait"))?;
        self.upstream_dead |= dead;
        self.upstream_dropped |= dropped;
        wake.producer_gone = dead || dropped;
        Ok(wake)
    }

    /// The next accepted frame, if any; rejected frames are counted and skipped.
    pub fn receive(&mut self) -> Result<Option<F>, BusError> {
        loop {
            let Some(sample) = self.subscriber.receive().map_err(iox("receive"))? else {
                return Ok(None);
            };
            let frame = *sample;
            drop(sample);
            if self.counters.check(&frame).is_ok() {
                return Ok(Some(frame));
            }
        }
    }

    /// Whether the producer was reported dead or gone.
    pub fn producer_gone(&self) -> bool {
        self.upstream_dead || self.upstream_dropped
    }

    pub fn producer_dead(&self) -> bool {
        self.upstream_dead
    }
}

impl Input<frames::ControlFrame> {
    /// The last run command received since the previous call, if any.
    pub fn latest_command(&mut self) -> Result<Option<frames::RunCommand>, BusError> {
        self.poll()?;
        let mut last = None;
        while let Some(f) = self.receive()? {
            last = frames::RunCommand::from_u32(f.command).or(last);
        }
        Ok(last)
    }
}

/// Sleeps until one of `fds` is readable or `timeout` passes. Descriptors of -1 are
/// ignored, so a set of only those is a plain sleep. An interrupted or failed poll
/// just returns early: every caller looks at what arrived and waits again.
fn ppoll(fds: &mut [libc::pollfd], timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `fds` is a valid, exclusively borrowed array of its length; `ts` is a
    // valid timespec; no signal mask is passed.
    unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
}

/// A node of the run that iceoryx2 found dead.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadNode {
    pub name: String,
    pub pid: u32,
    /// Whether its stale resources were removed.
    pub cleaned: bool,
}

/// Finds the run's dead nodes (iceoryx2's own liveness: a process that died holds no
/// lock on its node file any more) and removes their stale resources, which also sends
/// their notifier-dead events to the listeners.
pub fn cleanup_dead_nodes(run: &RunId) -> Result<Vec<DeadNode>, BusError> {
    use iceoryx2::node::NodeView;
    let config = run.iceoryx_config()?;
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            let (name, pid) = view
                .details()
                .as_ref()
                .map(|d| (d.name().to_string(), d.process_id().value() as u32))
                .unwrap_or_default();
            let cleaned = view.try_remove_stale_resources().is_ok();
            dead.push(DeadNode { name, pid, cleaned });
        }
        CallbackProgression::Continue
    })
    .map_err(iox("list nodes"))?;
    Ok(dead)
}
