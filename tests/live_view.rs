//! `supervisor run --live`: a Foxglove WebSocket client (tungstenite, speaking
//! `foxglove.websocket.v1` as its specification gives it) connects to a real run,
//! checks what the server says it has, subscribes, and receives every channel during
//! the run; what it received is what the run recorded (its run.mcap).

mod common;

use std::collections::BTreeMap;
use std::fs::File;
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

use common::{summary, supervisor, text, Scratch, SUPERVISOR};

const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// The channels the live view serves, with their schemas' names.
const CHANNELS: [(&str, &str); 6] = [
    ("/quadloop/cycle", "quadloop.Cycle"),
    ("/vehicle/pose", "foxglove.PoseInFrame"),
    ("/estimate/pose", "foxglove.PoseInFrame"),
    ("/reference/pose", "foxglove.PoseInFrame"),
    ("/tf", "foxglove.FrameTransform"),
    ("/quadloop/log", "foxglove.Log"),
];

/// The live view's rate: one row per 20 ms of sample time on each per-row channel.
const BIN_NS: u64 = 20_000_000;

fn free_port() -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").expect("a free port");
    listener.local_addr().expect("its address").port()
}

type Socket = tungstenite::WebSocket<TcpStream>;

/// Connects as Foxglove does, once the supervisor listens (it may still be starting).
fn connect(address: &str, child: &mut std::process::Child, stderr: &Path) -> Socket {
    let stream = loop {
        match TcpStream::connect(address) {
            Ok(stream) => break stream,
            Err(_) => {
                if let Ok(Some(status)) = child.try_wait() {
                    panic!(
                        "the supervisor ended ({status}) before it listened: {}",
                        std::fs::read_to_string(stderr).unwrap_or_default()
                    );
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    };
    // Against a hang only: the run is 3 s.
    stream
        .set_read_timeout(Some(Duration::from_secs(60)))
        .expect("timeout");
    let mut request = format!("ws://{address}/")
        .into_client_request()
        .expect("request");
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
    );
    let (socket, response) = tungstenite::client(request, stream).expect("handshake");
    assert_eq!(response.headers()["Sec-WebSocket-Protocol"], SUBPROTOCOL);
    socket
}

fn read_json(socket: &mut Socket) -> Value {
    match socket.read().expect("a message") {
        Message::Text(t) => serde_json::from_str(t.as_str()).expect("a JSON message"),
        other => panic!("expected a JSON message, got {other:?}"),
    }
}

/// A message data frame: subscription id, log time, payload.
fn decode(frame: &[u8]) -> (u32, u64, Value) {
    assert!(
        frame.len() > 13,
        "a message data frame: {} bytes",
        frame.len()
    );
    assert_eq!(frame[0], 0x01, "message data opcode");
    let id = u32::from_le_bytes(frame[1..5].try_into().expect("4 bytes"));
    let t = u64::from_le_bytes(frame[5..13].try_into().expect("8 bytes"));
    let payload = serde_json::from_slice(&frame[13..]).expect("a JSON payload");
    (id, t, payload)
}

/// run.mcap's schemas by topic and its cycle messages by log time.
fn recorded(dir: &Path) -> (BTreeMap<String, (String, Value)>, BTreeMap<u64, Value>) {
    let bytes = std::fs::read(dir.join("run.mcap")).expect("run.mcap");
    let mut schemas = BTreeMap::new();
    let mut cycles = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = message.expect("a message");
        if let Some(schema) = &m.channel.schema {
            let text: Value = serde_json::from_slice(&schema.data).expect("a JSON schema");
            schemas.insert(m.channel.topic.clone(), (schema.name.clone(), text));
        }
        if m.channel.topic == "/quadloop/cycle" {
            cycles.insert(
                m.log_time,
                serde_json::from_slice(&m.data).expect("a JSON row"),
            );
        }
    }
    (schemas, cycles)
}

#[test]
fn a_protocol_client_subscribes_during_a_run_and_receives_every_channel() {
    let _serial = common::serial();
    let scratch = Scratch::new("live");
    let out = scratch.path("run");
    let address = format!("127.0.0.1:{}", free_port());
    let (stdout, stderr) = (scratch.path("stdout"), scratch.path("stderr"));
    let mut child = Command::new(SUPERVISOR)
        .args(["run", "--live", &address, "--duration", "3", "--no-plots"])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::from(File::create(&stdout).expect("stdout file")))
        .stderr(Stdio::from(File::create(&stderr).expect("stderr file")))
        .spawn()
        .expect("the supervisor starts");
    let mut socket = connect(&address, &mut child, &stderr);

    // serverInfo first, then the channels.
    let info = read_json(&mut socket);
    assert_eq!(info["op"], "serverInfo", "{info}");
    assert!(info["capabilities"].is_array(), "{info}");
    assert!(info["sessionId"].is_string(), "{info}");
    assert!(
        info["name"].as_str().unwrap_or_default().contains("paper"),
        "{info}"
    );
    let advertise = read_json(&mut socket);
    assert_eq!(advertise["op"], "advertise", "{advertise}");
    let mut channels: BTreeMap<String, (u64, String, Value)> = BTreeMap::new();
    for c in advertise["channels"].as_array().expect("channels") {
        assert_eq!(c["encoding"], "json", "{c}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{c}");
        let schema: Value =
            serde_json::from_str(c["schema"].as_str().expect("schema text")).expect("schema");
        assert_eq!(schema["type"], "object", "{c}");
        let topic = c["topic"].as_str().expect("topic").to_owned();
        let name = c["schemaName"].as_str().expect("schema name").to_owned();
        channels.insert(topic, (c["id"].as_u64().expect("id"), name, schema));
    }
    let topics: Vec<&str> = channels.keys().map(String::as_str).collect();
    let mut expected_topics: Vec<&str> = CHANNELS.iter().map(|c| c.0).collect();
    expected_topics.sort_unstable();
    assert_eq!(topics, expected_topics);
    for (topic, schema_name) in CHANNELS {
        assert_eq!(channels[topic].1, schema_name, "{topic}");
    }

    // Subscription ids of the client's choosing, not the channel ids.
    let subscription = |i: usize| 100 + i as u32;
    let subscriptions: Vec<Value> = CHANNELS
        .iter()
        .enumerate()
        .map(|(i, (topic, _))| json!({ "id": subscription(i), "channelId": channels[*topic].0 }))
        .collect();
    socket
        .send(Message::text(
            json!({ "op": "subscribe", "subscriptions": subscriptions }).to_string(),
        ))
        .expect("subscribe");
    let topic_of: BTreeMap<u32, &str> = CHANNELS
        .iter()
        .enumerate()
        .map(|(i, c)| (subscription(i), c.0))
        .collect();

    // The estimate's subscription is replaced during the run: once the new one's
    // first message is in, the old one's must have stopped (the server answers
    // requests in order).
    let (estimate_old, estimate_new) = (subscription(2), 200u32);
    let mut replaced = false;
    let mut new_started = false;
    let mut received: BTreeMap<u32, Vec<(u64, Value)>> = BTreeMap::new();
    let mut statuses = Vec::new();
    let close = loop {
        match socket.read() {
            Ok(Message::Binary(frame)) => {
                let (id, t, payload) = decode(&frame);
                assert!(
                    topic_of.contains_key(&id) || id == estimate_new,
                    "subscription {id} was never asked for"
                );
                if id == estimate_new {
                    new_started = true;
                }
                assert!(
                    !(new_started && id == estimate_old),
                    "a message on the old subscription after the new one's first"
                );
                received.entry(id).or_default().push((t, payload));
                let estimates = received.get(&estimate_old).map_or(0, Vec::len);
                if !replaced && estimates >= 5 {
                    replaced = true;
                    let channel = channels["/estimate/pose"].0;
                    for request in [
                        json!({ "op": "unsubscribe", "subscriptionIds": [estimate_old] }),
                        json!({ "op": "subscribe", "subscriptions": [{ "id": estimate_new, "channelId": channel }] }),
                    ] {
                        socket
                            .send(Message::text(request.to_string()))
                            .expect("request");
                    }
                }
            }
            Ok(Message::Text(t)) => statuses.push(t.as_str().to_owned()),
            Ok(Message::Close(frame)) => break frame,
            Ok(_) => {}
            Err(e) => panic!("the connection failed before the run's end: {e}"),
        }
    };
    assert!(
        close.is_some_and(|c| c.reason.as_str() == "the run ended"),
        "closed with the run's end"
    );
    let status = child.wait().expect("the supervisor ends");
    let console = std::fs::read_to_string(&stdout).unwrap_or_default();
    let errors = std::fs::read_to_string(&stderr).unwrap_or_default();
    // A failsafe (exit 4) on a host that stalls the loop is served like a completion.
    assert!(
        matches!(status.code(), Some(0 | 4)),
        "{status}: {errors}\n{console}"
    );
    assert!(
        errors.contains(&format!("live view on ws://{address}")),
        "{errors}"
    );
    assert!(
        console.contains(&format!("live view on ws://{address}: 1 client")),
        "{console}"
    );
    assert!(
        statuses.iter().all(|s| s.contains("\"op\":\"status\"")),
        "{statuses:?}"
    );
    assert!(replaced && new_started, "the estimate was resubscribed");

    // Every channel, times increasing, one row per 20 ms bin of sample time, and each
    // pose stamped with its log time.
    let (schemas, cycles) = recorded(&out);
    for (topic, (_, schema_name, schema)) in &channels {
        assert_eq!(
            &schemas[topic],
            &(schema_name.clone(), schema.clone()),
            "{topic}: the schema run.mcap has"
        );
    }
    for (id, messages) in &received {
        let topic = topic_of.get(id).copied().unwrap_or("/estimate/pose");
        assert!(!messages.is_empty(), "{topic}");
        for pair in messages.windows(2) {
            assert!(pair[0].0 < pair[1].0, "{topic}: times increase");
            if topic != "/quadloop/log" {
                assert!(
                    pair[0].0 / BIN_NS < pair[1].0 / BIN_NS,
                    "{topic}: one per bin: {} then {}",
                    pair[0].0,
                    pair[1].0
                );
            }
        }
        for (t, payload) in messages {
            if let Some(stamp) = payload.get("timestamp") {
                let stamped = stamp["sec"].as_u64().expect("sec") * 1_000_000_000
                    + stamp["nsec"].as_u64().expect("nsec");
                assert_eq!(stamped, *t, "{topic}");
            }
        }
    }
    for (topic, _) in CHANNELS {
        let id = topic_of.iter().find(|(_, t)| **t == topic).map(|(i, _)| *i);
        assert!(
            id.is_some_and(|i| received.contains_key(&i)),
            "nothing on {topic}"
        );
    }
    assert!(received.contains_key(&estimate_new));

    // The rows served are the rows recorded, each bin's first after the first served.
    let served = &received[&subscription(0)];
    for (t, row) in served {
        assert_eq!(
            cycles.get(t),
            Some(row),
            "the row at {t} ns as run.mcap has it"
        );
    }
    let first = served[0].0;
    let bins_recorded: std::collections::BTreeSet<u64> = cycles
        .keys()
        .filter(|t| **t >= first)
        .map(|t| t / BIN_NS)
        .collect();
    // summary.json says what the live view served and dropped, as the console does.
    let s = summary(&out);
    let live = &s["live"];
    assert_eq!(live["clients"], 1, "{live}");
    let dropped = |key: &str| live[key].as_u64().expect(key);
    assert!(
        console.contains(&format!(
            "{} records the server was behind on, {} messages a client read too slowly",
            dropped("records_dropped"),
            dropped("messages_dropped")
        )),
        "{console}"
    );
    assert!(dropped("messages_sent") >= served.len() as u64, "{live}");
    if dropped("records_dropped") + dropped("messages_dropped") == 0 {
        assert_eq!(served.len(), bins_recorded.len());
    } else {
        assert!(served.len() < bins_recorded.len(), "{console}");
    }

    // The log: the misses it keeps, then the run's end, as the summary says it ended.
    let log = &received[&subscription(5)];
    let (end, misses) = log.split_last().expect("the end on the log");
    let end_text = end.1["message"].as_str().unwrap_or_default();
    let status_word = s["status"].as_str().expect("status");
    assert!(
        end_text.starts_with(&format!("run {status_word}")),
        "{end_text}"
    );
    let kept = s["loop"]["deadlines"]["misses"]
        .as_array()
        .map_or(0, Vec::len);
    assert!(misses.len() <= kept, "{} of {kept}", misses.len());
    for (_, miss) in misses {
        assert!(
            miss["message"]
                .as_str()
                .unwrap_or_default()
                .starts_with("deadline miss: "),
            "{miss}"
        );
    }
    common::assert_no_resources_left(&s);
}

#[test]
fn a_port_in_use_refuses_the_run_before_it_starts() {
    let scratch = Scratch::new("live-in-use");
    let out = scratch.path("run");
    let taken = TcpListener::bind("127.0.0.1:0").expect("a port");
    let address = taken.local_addr().expect("its address").to_string();
    let o = supervisor(&[
        "run",
        "--live",
        &address,
        "--duration",
        "1",
        "--no-plots",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    let errors = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{errors}");
    assert!(
        errors.contains(&format!("`--live` = {address}: cannot listen there")),
        "{errors}"
    );
    assert!(errors.contains("give another"), "{errors}");
    assert!(!out.exists(), "nothing of the run started");
}

/// `--live` alone means Foxglove's default address: held here, it is the one refused.
#[test]
fn live_without_an_address_listens_on_foxgloves_default() {
    let scratch = Scratch::new("live-default");
    let out = scratch.path("run");
    // Whoever holds the port (this test, or another program), the run must be refused.
    let _held = TcpListener::bind("127.0.0.1:8765");
    let o = supervisor(&[
        "run",
        "--live",
        "--duration",
        "1",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    let errors = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{errors}");
    assert!(
        errors.contains("`--live` = 127.0.0.1:8765: cannot listen there"),
        "{errors}"
    );
}

#[test]
fn a_bad_live_address_is_refused_naming_the_flag() {
    for bad in ["8765", "127.0.0.1:99999"] {
        let o = supervisor(&["run", "--live", bad, "--duration", "1"]);
        let errors = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bad}: {errors}");
        assert!(
            errors.contains("--live") && errors.contains(bad),
            "{bad}: {errors}"
        );
        assert!(errors.contains("HOST:PORT"), "{bad}: {errors}");
    }
}
