//! The live view's thread: accepts clients, answers their subscriptions, and writes each
//! record's messages to the clients subscribed to their channels. Every socket is
//! non-blocking after its handshake: a slow client's messages wait in its own bounded
//! buffer, and past that are dropped for it alone.

use std::collections::BTreeMap;
use std::io::ErrorKind;
use std::net::{TcpListener, TcpStream};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tungstenite::{Message, WebSocket};

use super::protocol::{self, ClientRequest, StatusLevel, LIVE_CHANNELS};
use super::{LiveRecord, LIVE_RATE_HZ};
use crate::Channel;

/// How long the thread waits for a record before it looks at its sockets again.
const POLL: Duration = Duration::from_millis(10);

/// How long a client has for its handshake, and for the last messages at the end.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);
const CLOSE_TIMEOUT: Duration = Duration::from_secs(1);

/// A client's messages not yet taken by its socket, at most: about 2 s of every
/// channel at [`LIVE_RATE_HZ`]. Past it, its messages are dropped.
const CLIENT_BUFFER_BYTES: usize = 1 << 20;

/// Records taken from the queue per round, at most, so that the sockets are looked at
/// between them.
const RECORDS_PER_ROUND: usize = 256;

/// What the thread counted.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ServeCounts {
    pub clients: u64,
    pub refused: u64,
    pub sent: u64,
    pub dropped: u64,
}

struct Client {
    socket: WebSocket<TcpStream>,
    /// Subscription id -> channel.
    subscriptions: BTreeMap<u32, Channel>,
    /// Whether the connection is over (closed, or failed).
    gone: bool,
}

pub(super) struct Server {
    listener: TcpListener,
    name: String,
    session_id: String,
    clients: Vec<Client>,
    counts: ServeCounts,
}

impl Server {
    pub(super) fn new(listener: TcpListener, name: String) -> Self {
        // A new session for each run: a client that reconnects to a later run starts
        // its timeline again.
        let session_id = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
            .to_string();
        Self {
            listener,
            name,
            session_id,
            clients: Vec::new(),
            counts: ServeCounts::default(),
        }
    }

    /// Serves until the run's end comes through `records` (or every feed is gone).
    pub(super) fn serve(mut self, records: &Receiver<LiveRecord>) -> ServeCounts {
        loop {
            let mut ended = false;
            let first = records.recv_timeout(POLL);
            let disconnected = matches!(first, Err(RecvTimeoutError::Disconnected));
            let pending = first
                .ok()
                .into_iter()
                .chain(std::iter::from_fn(|| records.try_recv().ok()))
                .take(RECORDS_PER_ROUND);
            for record in pending {
                ended |= matches!(record, LiveRecord::End { .. });
                self.publish(&record);
            }
            self.accept();
            self.read_requests();
            self.flush();
            self.clients.retain(|c| !c.gone);
            if ended || disconnected {
                self.close_all();
                return self.counts;
            }
        }
    }

    /// Writes a record's messages to every subscription of their channels.
    fn publish(&mut self, record: &LiveRecord) {
        let messages: Vec<(Channel, f64, serde_json::Value)> = match record {
            LiveRecord::Row(row) => match crate::row_messages(row) {
                Ok(messages) => messages.into_iter().map(|(c, m)| (c, row.t, m)).collect(),
                Err(_) => return,
            },
            LiveRecord::Miss { t_s, class } => {
                vec![(Channel::Log, *t_s, crate::miss_log(*t_s, *class))]
            }
            LiveRecord::End { message, t_s } => vec![(Channel::Log, *t_s, message.clone())],
        };
        for (channel, t_s, message) in messages {
            let subscribed = self
                .clients
                .iter()
                .any(|c| c.subscriptions.values().any(|s| *s == channel));
            if !subscribed {
                continue;
            }
            let Ok(payload) = serde_json::to_vec(&message) else {
                continue;
            };
            let t_ns = crate::ns(t_s);
            for client in self.clients.iter_mut().filter(|c| !c.gone) {
                let ids: Vec<u32> = client
                    .subscriptions
                    .iter()
                    .filter(|(_, c)| **c == channel)
                    .map(|(id, _)| *id)
                    .collect();
                for id in ids {
                    let frame = protocol::message_data(id, t_ns, &payload);
                    match client.write(Message::binary(frame)) {
                        Written::Yes => self.counts.sent += 1,
                        Written::Dropped => self.counts.dropped += 1,
                        Written::Gone => {}
                    }
                }
            }
        }
    }

    /// Takes every connection waiting: a WebSocket handshake with the protocol, then
    /// serverInfo and the channels.
    fn accept(&mut self) {
        loop {
            let stream = match self.listener.accept() {
                Ok((stream, _)) => stream,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                // A connection reset before it was taken, or no descriptor left: the
                // rest wait for the next round.
                Err(_) => {
                    self.counts.refused += 1;
                    return;
                }
            };
            match self.handshake(stream) {
                Some(mut client) => {
                    let info = protocol::server_info(
                        &self.name,
                        &self.session_id,
                        &[("rate_hz", LIVE_RATE_HZ.to_string())],
                    );
                    client.write(Message::text(info));
                    client.write(Message::text(protocol::advertise(&LIVE_CHANNELS)));
                    let note = format!(
                        "quadloop live view: each channel at most {LIVE_RATE_HZ} Hz of sample time; the full record is in the run's run.mcap"
                    );
                    client.write(Message::text(protocol::status(StatusLevel::Info, &note)));
                    self.counts.clients += 1;
                    self.clients.push(client);
                }
                None => self.counts.refused += 1,
            }
        }
    }

    fn handshake(&self, stream: TcpStream) -> Option<Client> {
        // Blocking, with a time limit, for the handshake alone.
        stream.set_nonblocking(false).ok()?;
        stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT)).ok()?;
        stream.set_write_timeout(Some(HANDSHAKE_TIMEOUT)).ok()?;
        let _ = stream.set_nodelay(true);
        let config = WebSocketConfig::default()
            .write_buffer_size(0)
            .max_write_buffer_size(CLIENT_BUFFER_BYTES);
        let socket =
            tungstenite::accept_hdr_with_config(stream, choose_subprotocol, Some(config)).ok()?;
        socket.get_ref().set_nonblocking(true).ok()?;
        Some(Client {
            socket,
            subscriptions: BTreeMap::new(),
            gone: false,
        })
    }

    /// Reads every client's requests so far.
    fn read_requests(&mut self) {
        for client in self.clients.iter_mut().filter(|c| !c.gone) {
            loop {
                match client.socket.read() {
                    Ok(Message::Text(text)) => client.answer(text.as_str()),
                    Ok(Message::Binary(_)) => {
                        let note = "this server takes no client messages (no clientPublish)";
                        client.write(Message::text(protocol::status(StatusLevel::Warning, note)));
                    }
                    // Pings are answered by the library; a close is completed by it.
                    Ok(_) => {}
                    Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(_) => {
                        client.gone = true;
                        break;
                    }
                }
            }
        }
    }

    fn flush(&mut self) {
        for client in self.clients.iter_mut().filter(|c| !c.gone) {
            match client.socket.flush() {
                Ok(()) => {}
                Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => {}
                Err(_) => client.gone = true,
            }
        }
    }

    /// The run is over: what each client has still to take, within a time limit, then
    /// a close.
    fn close_all(&mut self) {
        for client in self.clients.iter_mut().filter(|c| !c.gone) {
            let stream = client.socket.get_ref();
            let blocking = stream.set_nonblocking(false).is_ok()
                && stream.set_write_timeout(Some(CLOSE_TIMEOUT)).is_ok()
                && stream.set_read_timeout(Some(CLOSE_TIMEOUT)).is_ok();
            if !blocking {
                continue;
            }
            let _ = client.socket.flush();
            let _ = client.socket.close(Some(CloseFrame {
                code: CloseCode::Normal,
                reason: "the run ended".into(),
            }));
            // Until the client's close comes back (or the time is up).
            while client.socket.read().is_ok() {}
        }
        self.clients.clear();
    }
}

/// The handshake's answer: the protocol when the client offers it, else a refusal.
fn choose_subprotocol(
    request: &Request,
    mut response: Response,
) -> Result<Response, ErrorResponse> {
    let offered = request
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .any(protocol::offers_subprotocol);
    if !offered {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this is a Foxglove WebSocket server: connect with the subprotocol {}",
            protocol::SUBPROTOCOL
        )));
        *refusal.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
        return Err(refusal);
    }
    response.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        tungstenite::http::HeaderValue::from_static(protocol::SUBPROTOCOL),
    );
    Ok(response)
}

/// How a write went.
enum Written {
    /// Taken (sent, or in the client's buffer).
    Yes,
    /// The client's buffer is full: dropped for it.
    Dropped,
    Gone,
}

impl Client {
    fn write(&mut self, message: Message) -> Written {
        if self.gone {
            return Written::Gone;
        }
        match self.socket.write(message) {
            Ok(()) => Written::Yes,
            // Buffered: the socket takes it later.
            Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => Written::Yes,
            Err(tungstenite::Error::WriteBufferFull(_)) => Written::Dropped,
            Err(_) => {
                self.gone = true;
                Written::Gone
            }
        }
    }

    /// Answers one request; a bad one gets an error status, the connection stays.
    fn answer(&mut self, text: &str) {
        let request = match protocol::parse_request(text) {
            Ok(request) => request,
            Err(e) => return self.status(StatusLevel::Error, &e.to_string()),
        };
        match request {
            ClientRequest::Subscribe(subscriptions) => {
                for (id, channel_id) in subscriptions {
                    self.subscribe(id, channel_id);
                }
            }
            ClientRequest::Unsubscribe(ids) => {
                for id in ids {
                    if self.subscriptions.remove(&id).is_none() {
                        self.status(
                            StatusLevel::Warning,
                            &format!("unsubscribe: no subscription {id}"),
                        );
                    }
                }
            }
            ClientRequest::Unsupported(op) => self.status(
                StatusLevel::Warning,
                &format!("{op}: not offered by this server (no capability); it only publishes"),
            ),
        }
    }

    fn subscribe(&mut self, id: u32, channel_id: u32) {
        let Some(channel) = protocol::channel_of(channel_id) else {
            return self.status(
                StatusLevel::Error,
                &format!("subscribe: no channel {channel_id} (see the advertised channels)"),
            );
        };
        if self.subscriptions.contains_key(&id) {
            return self.status(
                StatusLevel::Error,
                &format!("subscribe: subscription id {id} is in use"),
            );
        }
        if self.subscriptions.values().any(|c| *c == channel) {
            return self.status(
                StatusLevel::Error,
                &format!(
                    "subscribe: already subscribed to channel {channel_id} ({})",
                    channel.topic()
                ),
            );
        }
        self.subscriptions.insert(id, channel);
    }

    fn status(&mut self, level: StatusLevel, message: &str) {
        self.write(Message::text(protocol::status(level, message)));
    }
}
