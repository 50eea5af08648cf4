//! The handshake: iceoryx2 connects lazily, so a run (or the bench's ring) says go
//! only once every port it expects is there. The port tables say who opens what; the
//! wait itself watches the children too, so that one that dies while connecting ends
//! the wait at once.

use std::time::{Duration, Instant};

use bus::Mode;
use bus::{Role, ServiceSet, Topic};

use crate::children::{ChildExit, Children};

/// A kind of port a handshake counts.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Port {
    Publisher,
    /// A publisher on the topic's tap service (lockstep).
    TapPublisher,
    Notifier,
    Subscriber,
    Listener,
}

impl Port {
    fn name(self) -> &'static str {
        match self {
            Port::Publisher => "publisher",
            Port::TapPublisher => "tap publisher",
            Port::Notifier => "notifier",
            Port::Subscriber => "subscriber",
            Port::Listener => "listener",
        }
    }

    /// How many ports of this kind `topic` has.
    fn count(self, services: &ServiceSet, topic: Topic) -> usize {
        let c = services.connections(topic);
        match self {
            Port::Publisher => c.publishers,
            Port::TapPublisher => services.tap_connections(topic).publishers,
            Port::Notifier => c.notifiers,
            Port::Subscriber => c.subscribers,
            Port::Listener => c.listeners,
        }
    }
}

/// A port count the handshake waits for: on `topic`, at least `expected` ports of
/// kind `port`, which `from` opens; in `only` that mode, if set.
pub struct ExpectedPorts {
    topic: Topic,
    port: Port,
    only: Option<Mode>,
    expected: usize,
    from: &'static str,
}

pub const fn ports(topic: Topic, port: Port, expected: usize, from: &'static str) -> ExpectedPorts {
    ExpectedPorts {
        topic,
        port,
        only: None,
        expected,
        from,
    }
}

impl ExpectedPorts {
    /// What is missing, if `topic` has fewer than `expected` such ports besides `own`
    /// ones of the caller's.
    pub fn missing(&self, services: &ServiceSet, own: usize) -> Option<String> {
        let have = self.port.count(services, self.topic);
        (have < self.expected + own).then(|| {
            format!(
                "{} has {} of {} {}s (from {})",
                self.topic.short_name(),
                have.saturating_sub(own),
                self.expected,
                self.port.name(),
                self.from
            )
        })
    }
}

const fn tap_publisher(topic: Topic, from: &'static str) -> ExpectedPorts {
    ExpectedPorts {
        only: Some(Mode::Lockstep),
        ..ports(topic, Port::TapPublisher, 1, from)
    }
}

/// The loop processes' ports (the supervisor's own are added by [`run_readiness`]).
const RUN_PORTS: [ExpectedPorts; 15] = [
    ports(Topic::Measurement, Port::Publisher, 1, "plant"),
    ports(Topic::Estimate, Port::Publisher, 1, "estimator"),
    ports(Topic::Command, Port::Publisher, 1, "controller"),
    // In lockstep the truth goes through its tap alone.
    ExpectedPorts {
        only: Some(Mode::Realtime),
        ..ports(Topic::Truth, Port::Publisher, 1, "plant")
    },
    tap_publisher(Topic::Measurement, "plant"),
    tap_publisher(Topic::Truth, "plant"),
    tap_publisher(Topic::Estimate, "estimator"),
    tap_publisher(Topic::Command, "controller"),
    ports(Topic::Measurement, Port::Subscriber, 1, "estimator"),
    ports(Topic::Estimate, Port::Subscriber, 1, "controller"),
    ports(Topic::Command, Port::Subscriber, 1, "plant"),
    ports(
        Topic::Control,
        Port::Subscriber,
        3,
        "plant, estimator and controller",
    ),
    // Each loop process sleeps on its input's listener, which the run control wakes
    // too.
    ports(Topic::Measurement, Port::Listener, 1, "estimator"),
    ports(Topic::Estimate, Port::Listener, 1, "controller"),
    ports(Topic::Command, Port::Listener, 1, "plant"),
];

/// Checks that every port of a run is connected; otherwise says who is missing.
/// The supervisor's own ports are counted apart: in real time a subscriber on each
/// data topic and the silence watch's listener (`watched`); in lockstep it is on the
/// taps, which the other processes only publish to.
pub fn run_readiness(
    services: &ServiceSet,
    mode: Mode,
    external: &[Role],
    watched: &[Topic],
) -> Result<(), String> {
    let missing = RUN_PORTS
        .iter()
        .filter(|e| e.only.is_none_or(|m| m == mode))
        .filter_map(|e| {
            let own = match e.port {
                Port::Subscriber => {
                    usize::from(mode == Mode::Realtime && e.topic != Topic::Control)
                }
                Port::Listener => usize::from(watched.contains(&e.topic)),
                Port::Publisher | Port::TapPublisher | Port::Notifier => 0,
            };
            e.missing(services, own)
        });
    all_connected(missing).map_err(|missing| {
        if external.is_empty() {
            return missing;
        }
        let names: Vec<&str> = external.iter().map(|r| r.as_str()).collect();
        format!("{missing} (started externally: {})", names.join(", "))
    })
}

/// Every port of `table` connected (none of them the caller's), or who is missing.
pub fn table_readiness(table: &[ExpectedPorts], services: &ServiceSet) -> Result<(), String> {
    all_connected(table.iter().filter_map(|e| e.missing(services, 0)))
}

/// `Ok` with nothing `missing`, else what is, in one line.
fn all_connected(missing: impl Iterator<Item = String>) -> Result<(), String> {
    let missing: Vec<String> = missing.collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(missing.join("; "))
    }
}

/// Why a handshake did not complete.
pub enum NotConnected {
    /// A child ended before every port was there.
    Exited(ChildExit),
    /// The time ran out; what was still missing.
    TimedOut(String),
    /// A signal that ends the supervisor came first (`quadloop_console::signals`).
    Interrupted(i32),
}

/// Waits until `ready` says every port is there, at most `timeout` from `since`;
/// returns the time from `since` to connected, s.
pub fn await_connected(
    children: &mut Children,
    since: Instant,
    timeout: Duration,
    mut ready: impl FnMut() -> Result<(), String>,
) -> Result<f64, NotConnected> {
    loop {
        match ready() {
            Ok(()) => return Ok(since.elapsed().as_secs_f64()),
            Err(missing) => {
                if let Some(dead) = children.reap().into_iter().next() {
                    return Err(NotConnected::Exited(dead));
                }
                if since.elapsed() > timeout {
                    return Err(NotConnected::TimedOut(missing));
                }
                if let Some(signal) = quadloop_console::signals::received() {
                    return Err(NotConnected::Interrupted(signal));
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }
}
