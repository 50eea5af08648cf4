//! The one place that touches iceoryx2, and the loop processes' runtime.
//!
//! - Every run has its own iceoryx2 configuration: the prefix `ql_<run-id>_` for its
//!   shared-memory files and the root `<state folder>/<run-id>/` for the rest, so two
//!   runs on one machine never see each other and one run's resources can be removed
//!   whole ([`remove_run_resources`]). The state folder is the user's own,
//!   `/tmp/quadloop-<euid>/` (0700; [`state_dir`]); a run exists once a supervisor has
//!   claimed it ([`claim_run`]), and [`Bus::join`] joins no other.
//! - Service names live under `quadloop/<run-id>/`; each data service is a
//!   publish-subscribe service paired with an event service of the same name, so a
//!   consumer sleeps until its input arrives.
//! - The supervisor creates every service ([`Bus::create_services`]) before any process
//!   starts, with the event deadline and the notifier-created, -dropped and -dead events
//!   set at creation; the processes only open what exists.
//!
//! Where things are: this file has the run's id, topics and node ([`Bus`]);
//! `services` the supervisor's creation of them, `output` and `input` the ports
//! (taps included), `event` the event ids, `resources` the state folder, the claim
//! and the cleanup of a run's files.
//! The loop processes' runtime: `role`, `process` (flags, mode, report, entry point),
//! `scheduling` (core, SCHED_FIFO, absolute sleep), `allocation` (the counting
//! allocator), `run_control` (both sides of the run control), `stage` (the loop of an
//! event-driven stage), and `fault` (fault injection at the publish point).

pub mod fault;
pub mod silence;

mod allocation;
mod event;
mod input;
mod output;
mod process;
mod resources;
mod role;
mod run_control;
mod scheduling;
mod services;
mod stage;

pub use allocation::{allocations, AllocationWindow, CountingAllocator};
pub use event::Event;
pub use input::{Input, Observer, Wake};
pub use output::{Output, TAP_MAX_AGE_NS};
pub use process::{
    process_main, write_report, InputReport, Mode, ProcessArgs, ProcessReport,
    LOCKSTEP_COMMAND_WAIT_NS,
};
pub use resources::{
    claim_run, cleanup_dead_nodes, existing_state_dir, live_node_names, open_state_dir,
    remove_run_resources, run_resources, stale_runs, state_dir, DeadNode, MAX_SOCKET_PATH,
    OWNER_FILE, STATE_DIR_ENV, STATE_DIR_PREFIX,
};
pub use role::{Role, UnknownRole};
pub use run_control::{
    LoopEnd, RunControl, RunControlOutput, SupervisorWatch, Turn, INPUT_WAIT, SUPERVISOR_CHECK_NS,
    SUPERVISOR_GONE,
};
pub use scheduling::{apply_scheduling, core_exists, sleep_until_ns, Scheduling};
pub use services::{
    record_refusal, refusals, Connections, ServiceSet, FINGERPRINT_ATTRIBUTE,
    LAYOUT_ATTRIBUTE_PREFIX, MAX_PUBLISHERS, REFUSALS_DIR, TAP_BUFFER,
};
pub use stage::{Stage, StageLoop};

use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// The event services a run command wakes (with [`Event::Control`]): each is the input
/// a loop process sleeps on.
pub const CONTROL_WAKES: [Topic; 3] = [Topic::Measurement, Topic::Estimate, Topic::Command];

/// The largest buffer a subscriber may ask for: the supervisor, which watches every
/// frame passively, needs room to fall behind for a while without losing any.
pub const MAX_SUBSCRIBER_BUFFER: usize = 8192;
/// Gone publishers whose unread frames a subscriber keeps (iceoryx2's
/// `subscriber_expired_connection_buffer`, 128 by default). A topic has one publisher
/// at a time ([`MAX_PUBLISHERS`]), and a replacement's predecessor leaves its unread
/// frames here, so a few suffice; and every receive that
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
    #[error("refusing the iceoryx2 {what} {path}: found {found}; expected {expected}")]
    UnsafeStateDir {
        what: &'static str,
        path: String,
        found: String,
        expected: String,
    },
    #[error("cannot create or inspect the iceoryx2 state folder {path}: {source}")]
    StateDir {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot claim the run's folder {path}: {reason}")]
    Claim { path: String, reason: String },
    #[error(
        "run `{run}` was never claimed: no owner file {owner} ({found}); a supervisor claims \
         a run before its processes start: check --run-id, and that this process runs as the \
         supervisor's user with the same {env}",
        env = resources::STATE_DIR_ENV
    )]
    NotClaimed {
        run: String,
        owner: String,
        found: String,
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

    /// This run's iceoryx2 root directory, in the state folder ([`state_dir`]).
    pub fn root_dir(&self) -> PathBuf {
        state_dir().join(&self.0)
    }

    /// The iceoryx2 configuration every process of this run must build identically.
    pub fn iceoryx_config(&self) -> Result<Config, BusError> {
        self.iceoryx_config_at(&self.root_dir())
    }

    /// This run's configuration with its root at `root`.
    fn iceoryx_config_at(&self, root: &Path) -> Result<Config, BusError> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix().as_bytes()).map_err(iox("prefix"))?;
        let root = format!("{}/", root.display());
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

    /// The topic's tap service: its frames in [`frames::TapBatch`]es, for the supervisor.
    pub fn tap_service_name(self, run: &RunId) -> Result<ServiceName, BusError> {
        let name = format!("quadloop/{}/tap/{}", run.as_str(), self.short_name());
        ServiceName::new(&name).map_err(iox(format!("service name {name}")))
    }
}

/// A process's node on the run's bus.
pub struct Bus {
    node: Node<ipc::Service>,
    run: RunId,
}

impl Bus {
    /// Joins the run's bus as node `name`; refuses a run no supervisor of this user's
    /// has claimed ([`claim_run`]) before iceoryx2 creates any file for it.
    pub fn join(run: &RunId, name: &str) -> Result<Self, BusError> {
        resources::check_claimed(run)?;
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

    /// A publisher on the service `name` (a topic's or its tap's); refused, with the
    /// cause, for another layout or frame type, or when the role already has one.
    fn publisher<P: frames::Frame>(
        &self,
        name: &ServiceName,
        what: &str,
    ) -> Result<Publisher<ipc::Service, P, ()>, BusError> {
        self.checked_publisher(name, what)
    }

    /// A subscriber on the service `name` (a topic's or its tap's); refused, with the
    /// cause, for another layout or frame type.
    fn subscriber<P: frames::Frame>(
        &self,
        name: &ServiceName,
        buffer: usize,
        what: &str,
    ) -> Result<Subscriber<ipc::Service, P, ()>, BusError> {
        self.checked_subscriber(name, buffer, what)
    }

    fn notifier(
        &self,
        topic: Topic,
        event: Event,
        what: &str,
    ) -> Result<Notifier<ipc::Service>, BusError> {
        self.node
            .service_builder(&topic.service_name(&self.run)?)
            .event()
            .open()
            .map_err(iox(what))?
            .notifier_builder()
            .default_event_id(event.id())
            .create()
            .map_err(iox(what))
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
}
