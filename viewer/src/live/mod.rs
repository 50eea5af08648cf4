//! `supervisor run --live [ADDR]`: what the supervisor records, served during the run
//! over Foxglove's WebSocket protocol (docs/outputs.md, The live view).
//!
//! It costs the loop nothing: the loop processes are not touched. The supervisor's
//! watch hands the rows it records (one per [`LIVE_RATE_HZ`] bin of sample time) and the
//! deadline misses it keeps to a [`LiveFeed`], which only ever tries a bounded queue: a
//! record the queue cannot take is dropped for the live view, and counted, never
//! waited for. A thread of its own (pinned to the supervisor's core, at the default
//! scheduling, below the supervisor's watch) drains the queue, encodes the messages
//! with [`crate`] (run.mcap's channels and JSON) and writes them to each client
//! without blocking: a client that reads too slowly loses messages, counted, and
//! slows no one else.

mod protocol;
mod server;

use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::sync::Arc;

use serde::Serialize;

use crate::RunEndNote;
use quadloop_core::outcome::MissClass;
use scenario::record::TrajectoryRow;

pub use protocol::{LIVE_CHANNELS, SUBPROTOCOL};

/// Where the live view listens when `--live` is given no address: Foxglove's default.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";

/// Rows per second of sample time on each per-row channel: a viewer needs no more, and
/// the record (1 kHz and up) is in run.mcap in full.
pub const LIVE_RATE_HZ: u64 = 50;

/// Records the queue holds: 20 s of rows at [`LIVE_RATE_HZ`], allocated at the start.
const QUEUE_RECORDS: usize = 1024;

/// What the watch hands the live view.
// A row is copied into the queue's slot, allocated before the run: boxed, it would
// allocate on the watch's path.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum LiveRecord {
    Row(TrajectoryRow),
    Miss {
        t_s: f64,
        class: MissClass,
    },
    /// The run's end (its log message, and its time, s): the last record.
    End {
        message: serde_json::Value,
        t_s: f64,
    },
}

/// The watch's side of the live view: hands it records without ever waiting.
#[derive(Debug, Clone)]
pub struct LiveFeed {
    queue: SyncSender<LiveRecord>,
    /// Records the queue could not take.
    dropped: Arc<AtomicU64>,
    /// The next bin of sample time (ns) a row is due in.
    next_due_ns: u64,
}

impl LiveFeed {
    /// Offers `row` if it is the first of its 1 / [`LIVE_RATE_HZ`] bin of sample time.
    pub fn row(&mut self, row: &TrajectoryRow) {
        let t_ns = crate::ns(row.t);
        if t_ns < self.next_due_ns {
            return;
        }
        let bin_ns = 1_000_000_000 / LIVE_RATE_HZ;
        self.next_due_ns = (t_ns / bin_ns + 1) * bin_ns;
        self.offer(LiveRecord::Row(*row));
    }

    /// Offers a deadline miss (the watch offers those it keeps, as run.mcap logs them).
    pub fn miss(&mut self, t_s: f64, class: MissClass) {
        self.offer(LiveRecord::Miss { t_s, class });
    }

    fn offer(&self, record: LiveRecord) {
        match self.queue.try_send(record) {
            Ok(()) => {}
            // Full: the server is behind. Disconnected: it has stopped (failed); either
            // way the live view goes without this record, and says so.
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// A live view that could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("`--live` = {address}: cannot listen there: {source}{hint}")]
    Bind {
        address: SocketAddr,
        source: std::io::Error,
        hint: &'static str,
    },
    #[error("`--live` = {address}: the live view's thread could not start: {source}")]
    Thread {
        address: SocketAddr,
        source: std::io::Error,
    },
}

/// What the live view did, for the console.
#[derive(Debug, Clone, Serialize)]
pub struct LiveReport {
    pub address: String,
    pub rate_hz: u64,
    /// Clients that connected with the protocol.
    pub clients: u64,
    /// Connections refused: not a WebSocket, or without the protocol.
    pub connections_refused: u64,
    /// Message data frames written to clients.
    pub messages_sent: u64,
    /// Records the queue could not take (lost to every client): the server was behind.
    pub records_dropped: u64,
    /// Message data frames dropped because a client read too slowly.
    pub messages_dropped: u64,
    /// Set if the server's thread failed.
    pub error: Option<String>,
}

/// A running live view.
pub struct LiveServer {
    address: SocketAddr,
    queue: SyncSender<LiveRecord>,
    dropped: Arc<AtomicU64>,
    thread: std::thread::JoinHandle<server::ServeCounts>,
}

impl LiveServer {
    /// Listens on `address` and starts serving; the thread runs on `core` (the
    /// supervisor's) when given. `name` is what clients are told the server is.
    pub fn start(address: SocketAddr, core: Option<usize>, name: &str) -> Result<Self, LiveError> {
        let listener = TcpListener::bind(address).map_err(|source| LiveError::Bind {
            address,
            hint: bind_hint(&source),
            source,
        })?;
        let bound = listener.local_addr().unwrap_or(address);
        listener
            .set_nonblocking(true)
            .map_err(|source| LiveError::Bind {
                address,
                source,
                hint: "",
            })?;
        let (queue, records) = mpsc::sync_channel(QUEUE_RECORDS);
        let server = server::Server::new(listener, name.to_owned());
        let thread = std::thread::Builder::new()
            .name("live view".to_owned())
            .spawn(move || {
                // Beside the supervisor's watch, never on the loop's core; the
                // default scheduler, so that the watch (SCHED_FIFO) always comes first.
                if core.is_some() {
                    bus::apply_scheduling("live view", core, None);
                }
                server.serve(&records)
            })
            .map_err(|source| LiveError::Thread { address, source })?;
        Ok(Self {
            address: bound,
            queue,
            dropped: Arc::new(AtomicU64::new(0)),
            thread,
        })
    }

    /// The address it listens on (with the port the system chose for port 0).
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// A feed for the watch.
    pub fn feed(&self) -> LiveFeed {
        LiveFeed {
            queue: self.queue.clone(),
            dropped: Arc::clone(&self.dropped),
            next_due_ns: 0,
        }
    }

    /// Sends the run's end (logged at `t_s`), closes every connection and stops.
    pub fn finish(self, end: &RunEndNote<'_>, t_s: f64) -> LiveReport {
        let message = crate::end_log(end, t_s);
        // The loop is over: waiting for room is fine now (the server drains).
        let sent = self.queue.send(LiveRecord::End { message, t_s });
        let (counts, error) = match self.thread.join() {
            Ok(counts) => (counts, None),
            Err(_) => (
                server::ServeCounts::default(),
                Some("the live view's thread panicked".to_owned()),
            ),
        };
        let error = error.or_else(|| {
            sent.is_err()
                .then(|| "the live view's thread had stopped before the run's end".to_owned())
        });
        LiveReport {
            address: format!("ws://{}", self.address),
            rate_hz: LIVE_RATE_HZ,
            clients: counts.clients,
            connections_refused: counts.refused,
            messages_sent: counts.sent,
            records_dropped: self.dropped.load(Ordering::Relaxed),
            messages_dropped: counts.dropped,
            error,
        }
    }
}

/// What to do about a bind error.
fn bind_hint(e: &std::io::Error) -> &'static str {
    match e.kind() {
        std::io::ErrorKind::AddrInUse => {
            "; another program (another run's live view, a Foxglove bridge) has that port: give another, e.g. `--live 127.0.0.1:8766`"
        }
        std::io::ErrorKind::AddrNotAvailable => {
            "; that address is none of this machine's: 127.0.0.1 serves this machine only, 0.0.0.0 every network"
        }
        std::io::ErrorKind::PermissionDenied => "; ports below 1024 need privileges",
        _ => "",
    }
}

/// Parses `--live`'s value: `IP:PORT`, or `HOST:PORT` for a host name that resolves.
pub fn parse_address(text: &str) -> Result<SocketAddr, String> {
    use std::net::ToSocketAddrs;
    if let Ok(address) = text.parse() {
        return Ok(address);
    }
    let expected = "expected where to listen, HOST:PORT, e.g. 127.0.0.1:8765 (this machine only) or 0.0.0.0:8765 (every network)";
    match text.to_socket_addrs() {
        Ok(mut addresses) => addresses
            .next()
            .ok_or_else(|| format!("{text} resolves to no address; {expected}")),
        Err(e) => Err(format!("{e}; {expected}")),
    }
}

#[cfg(test)]
mod tests;
