//! The live view without the loop: the feed's decimation and its never waiting, and
//! the server on a loopback socket with tungstenite's client.

use std::net::TcpStream;
use std::sync::mpsc::Receiver;

use serde_json::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

use super::*;
use crate::Channel;
use quadloop_core::outcome::{MissClass, RunStatus};

fn row(t: f64) -> TrajectoryRow {
    TrajectoryRow {
        t,
        position: [t, 0.0, 1.0],
        ..TrajectoryRow::default()
    }
}

/// A feed on a queue of `capacity` records that nothing drains.
fn feed(capacity: usize) -> (LiveFeed, Receiver<LiveRecord>) {
    let (queue, records) = mpsc::sync_channel(capacity);
    let feed = LiveFeed {
        queue,
        dropped: Arc::new(AtomicU64::new(0)),
        next_due_ns: 0,
    };
    (feed, records)
}

fn rows_taken(records: &Receiver<LiveRecord>) -> Vec<f64> {
    records
        .try_iter()
        .filter_map(|r| match r {
            LiveRecord::Row(row) => Some(row.t),
            _ => None,
        })
        .collect()
}

#[test]
fn the_feed_takes_the_first_row_of_each_bin_of_sample_time() {
    let bin = 1.0 / LIVE_RATE_HZ as f64;
    for (rate_hz, seconds) in [(1000u32, 1.0), (10_000, 0.2), (20, 1.0)] {
        let (mut feed, records) = feed(100_000);
        let n = (f64::from(rate_hz) * seconds).round() as u32;
        for k in 0..n {
            feed.row(&row(f64::from(k) / f64::from(rate_hz)));
        }
        let taken = rows_taken(&records);
        let expected = if f64::from(rate_hz) >= LIVE_RATE_HZ as f64 {
            (seconds * LIVE_RATE_HZ as f64).round() as usize
        } else {
            n as usize
        };
        assert_eq!(taken.len(), expected, "{rate_hz} Hz");
        // One per bin, each bin's first.
        for (i, t) in taken.iter().enumerate() {
            if f64::from(rate_hz) >= LIVE_RATE_HZ as f64 {
                assert!((t - i as f64 * bin).abs() < 1e-9, "{rate_hz} Hz: {t}");
            }
        }
    }
    // A row missing at a bin's start: the bin's next row stands in for it.
    let (mut feed, records) = feed(100);
    for t in [0.0, 0.001, 0.021, 0.022, 0.040] {
        feed.row(&row(t));
    }
    assert_eq!(rows_taken(&records), [0.0, 0.021, 0.040]);
    assert_eq!(feed.dropped.load(Ordering::Relaxed), 0);
}

#[test]
fn a_full_queue_drops_and_counts_and_never_waits() {
    let (mut feed, records) = feed(4);
    for k in 0..10 {
        feed.row(&row(f64::from(k) * 0.02));
    }
    feed.miss(0.5, MissClass::Lost);
    assert_eq!(rows_taken(&records).len(), 4);
    assert_eq!(feed.dropped.load(Ordering::Relaxed), 7);
    // The server gone: still no wait, still counted.
    drop(records);
    feed.row(&row(1.0));
    assert_eq!(feed.dropped.load(Ordering::Relaxed), 8);
}

/// A protocol client: a WebSocket offering the subprotocol.
fn connect(server: &LiveServer) -> tungstenite::WebSocket<TcpStream> {
    let url = format!("ws://{}/", server.address());
    let mut request = url.into_client_request().expect("request");
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
    );
    let stream = TcpStream::connect(server.address()).expect("connect");
    let (socket, response) = tungstenite::client(request, stream).expect("handshake");
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        SUBPROTOCOL,
        "the server chose the protocol"
    );
    socket
}

fn next_json(socket: &mut tungstenite::WebSocket<TcpStream>) -> Value {
    match socket.read().expect("a message") {
        Message::Text(text) => serde_json::from_str(text.as_str()).expect("JSON"),
        other => panic!("expected a text message, got {other:?}"),
    }
}

fn end_note() -> RunEndNote<'static> {
    RunEndNote {
        status: RunStatus::Completed,
        reason: None,
        cycles: 3,
        cycles_planned: 3,
    }
}

#[test]
fn a_client_is_told_the_channels_gets_what_it_subscribed_and_the_end() {
    let server = LiveServer::start("127.0.0.1:0".parse().expect("address"), None, "test")
        .expect("listening");
    let mut socket = connect(&server);
    let info = next_json(&mut socket);
    assert_eq!(info["op"], "serverInfo");
    assert_eq!(info["name"], "test");
    let advertised = next_json(&mut socket);
    assert_eq!(advertised["op"], "advertise");
    let id_of = |channel: Channel| {
        advertised["channels"]
            .as_array()
            .and_then(|cs| cs.iter().find(|c| c["topic"] == channel.topic()))
            .and_then(|c| c["id"].as_u64())
            .unwrap_or_else(|| panic!("{channel:?} advertised"))
    };
    let status = next_json(&mut socket);
    assert_eq!(status["op"], "status");
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [
            { "id": 40, "channelId": id_of(Channel::VehiclePose) },
            { "id": 41, "channelId": id_of(Channel::Log) },
            { "id": 42, "channelId": 999 },
        ],
    });
    socket
        .send(Message::text(subscribe.to_string()))
        .expect("subscribe");
    // The unknown channel's error comes before any data: requests are read before the
    // next record.
    let error = next_json(&mut socket);
    assert_eq!(error["op"], "status");
    assert_eq!(error["level"], 2);
    assert!(
        error["message"]
            .as_str()
            .unwrap_or_default()
            .contains("999"),
        "{error}"
    );
    let mut feed = server.feed();
    for k in 0..3 {
        feed.row(&row(f64::from(k) * 0.02));
    }
    feed.miss(0.03, MissClass::HostStall);
    let mut data = Vec::new();
    while data.len() < 4 {
        match socket.read().expect("a message") {
            Message::Binary(frame) => data.push(frame),
            other => panic!("expected message data, got {other:?}"),
        }
    }
    let report = std::thread::scope(|s| {
        let finishing = s.spawn(|| server.finish(&end_note(), 0.04));
        // The end on the log, then the close.
        let end = match socket.read().expect("the end") {
            Message::Binary(frame) => frame,
            other => panic!("expected the end's log message, got {other:?}"),
        };
        let closed = match socket.read() {
            Ok(Message::Close(frame)) => frame,
            Ok(other) => panic!("expected the close, got {other:?}"),
            Err(e) => panic!("expected the close, got {e}"),
        };
        assert!(closed.is_some_and(|c| c.reason.as_str() == "the run ended"));
        data.push(end);
        finishing.join().expect("finish")
    });
    let decoded: Vec<(u32, u64, Value)> = data
        .iter()
        .map(|frame| {
            assert_eq!(frame[0], 1, "message data opcode");
            let id = u32::from_le_bytes(frame[1..5].try_into().expect("4 bytes"));
            let t = u64::from_le_bytes(frame[5..13].try_into().expect("8 bytes"));
            (id, t, serde_json::from_slice(&frame[13..]).expect("JSON"))
        })
        .collect();
    let ids: Vec<u32> = decoded.iter().map(|d| d.0).collect();
    assert_eq!(ids, [40, 40, 40, 41, 41]);
    let times: Vec<u64> = decoded.iter().map(|d| d.1).collect();
    assert_eq!(times, [0, 20_000_000, 40_000_000, 30_000_000, 40_000_000]);
    assert_eq!(decoded[1].2["pose"]["position"]["x"], 0.02);
    assert_eq!(decoded[3].2["message"], "deadline miss: host-stall");
    assert_eq!(decoded[4].2["message"], "run completed: 3 of 3 cycles");
    assert_eq!(report.clients, 1);
    assert_eq!(report.messages_sent, 5);
    assert_eq!(report.messages_dropped + report.records_dropped, 0);
    assert!(report.error.is_none());
}

#[test]
fn a_client_without_the_protocol_is_refused_with_why() {
    let server = LiveServer::start("127.0.0.1:0".parse().expect("address"), None, "test")
        .expect("listening");
    let stream = TcpStream::connect(server.address()).expect("connect");
    let url = format!("ws://{}/", server.address());
    match tungstenite::client(url.as_str(), stream) {
        Err(tungstenite::HandshakeError::Failure(tungstenite::Error::Http(response))) => {
            assert_eq!(response.status(), 400);
            let body = String::from_utf8_lossy(response.body().as_deref().unwrap_or_default())
                .into_owned();
            assert!(body.contains(SUBPROTOCOL), "{body}");
        }
        Ok(_) => panic!("a client without the protocol was taken"),
        Err(e) => panic!("expected a 400 refusal, got {e}"),
    }
    let report = server.finish(&end_note(), 0.0);
    assert_eq!((report.clients, report.connections_refused), (0, 1));
}

/// A client that never reads: once its socket and its buffer are full its messages are
/// dropped and counted, and the server goes on (every record is still taken).
#[test]
fn a_client_that_does_not_read_loses_messages_not_the_server() {
    let server = LiveServer::start("127.0.0.1:0".parse().expect("address"), None, "test")
        .expect("listening");
    let mut socket = connect(&server);
    for _ in 0..3 {
        next_json(&mut socket);
    }
    let subscriptions: Vec<Value> = Channel::PER_ROW
        .iter()
        .enumerate()
        .map(|(i, c)| serde_json::json!({ "id": i, "channelId": protocol::channel_id(*c) }))
        .collect();
    let subscribe = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
    socket
        .send(Message::text(subscribe.to_string()))
        .expect("subscribe");
    // Until the server has the subscription: a status for an unsupported op comes
    // after it.
    socket
        .send(Message::text(r#"{"op":"getParameters"}"#))
        .expect("ask");
    assert_eq!(next_json(&mut socket)["level"], 1);
    // Far more than the kernel's socket buffers and the client's buffer: about 1.7 kB a
    // row, 68 MB. Sent with waiting (the test's own path, not the feed's), so that every
    // record reaches the server and its only drops are the client's.
    let rows = 40_000u32;
    for k in 0..rows {
        server
            .queue
            .send(LiveRecord::Row(row(f64::from(k) * 0.02)))
            .expect("the server takes records");
    }
    let report = server.finish(&end_note(), 800.0);
    let per_row = Channel::PER_ROW.len() as u64;
    assert_eq!(
        report.messages_sent + report.messages_dropped,
        u64::from(rows) * per_row
    );
    assert!(report.messages_dropped > 0, "{report:?}");
    assert_eq!(report.records_dropped, 0);
    drop(socket);
}

#[test]
fn a_bad_address_and_a_port_in_use_say_what_to_give() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
    let address = taken.local_addr().expect("address");
    let e = LiveServer::start(address, None, "test")
        .err()
        .expect("the port is in use")
        .to_string();
    assert!(
        e.starts_with(&format!("`--live` = {address}: cannot listen there")),
        "{e}"
    );
    assert!(e.contains("give another"), "{e}");
    assert_eq!(
        parse_address("127.0.0.1:8765"),
        Ok(address_of("127.0.0.1:8765"))
    );
    assert_eq!(parse_address("[::1]:9000"), Ok(address_of("[::1]:9000")));
    let bad = parse_address("8765").expect_err("no host");
    assert!(bad.contains("expected where to listen, HOST:PORT"), "{bad}");
    assert!(parse_address("127.0.0.1:99999").is_err());
}

fn address_of(text: &str) -> SocketAddr {
    text.parse().expect("an address")
}
