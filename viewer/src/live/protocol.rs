//! The part of Foxglove's WebSocket protocol (`foxglove.websocket.v1`) the live view
//! speaks, as bytes and text: the server's serverInfo, advertise, status and binary
//! message data, and the client's subscribe and unsubscribe. Pure: no socket here.
//!
//! The specification: github.com/foxglove/ws-protocol, docs/spec.md.

use serde_json::{json, Value};

use crate::Channel;

/// The WebSocket subprotocol a client must offer.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// The opcode of a binary message data frame (server to client).
pub const MESSAGE_DATA: u8 = 0x01;

/// Message data's header: opcode, subscription id (u32), log time (u64, ns).
pub const MESSAGE_DATA_HEADER_BYTES: usize = 1 + 4 + 8;

/// Status levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusLevel {
    Info = 0,
    Warning = 1,
    Error = 2,
}

/// The channels the live view serves: every channel of `run.mcap` with a message per
/// row, and the log; not the reference path, which is the whole run's.
pub const LIVE_CHANNELS: [Channel; 6] = [
    Channel::Cycle,
    Channel::VehiclePose,
    Channel::EstimatePose,
    Channel::ReferencePose,
    Channel::Transform,
    Channel::Log,
];

/// A channel's id: its place in [`Channel::ALL`] plus one, the same in every session.
pub fn channel_id(channel: Channel) -> u32 {
    channel as u32 + 1
}

/// The live channel with id `id`.
pub fn channel_of(id: u32) -> Option<Channel> {
    LIVE_CHANNELS.into_iter().find(|c| channel_id(*c) == id)
}

/// Whether a `Sec-WebSocket-Protocol` header (a comma-separated list) offers
/// [`SUBPROTOCOL`].
pub fn offers_subprotocol(header: &str) -> bool {
    header.split(',').any(|p| p.trim() == SUBPROTOCOL)
}

/// `serverInfo`: the first message to every client. No optional capability: the
/// live view only publishes.
pub fn server_info(name: &str, session_id: &str, metadata: &[(&str, String)]) -> String {
    let metadata: serde_json::Map<String, Value> = metadata
        .iter()
        .map(|(k, v)| ((*k).to_owned(), Value::String(v.clone())))
        .collect();
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "metadata": metadata,
        "sessionId": session_id,
    })
    .to_string()
}

/// `advertise`: `channels` with their ids, topics, encodings and JSON Schemas.
pub fn advertise(channels: &[Channel]) -> String {
    let channels: Vec<Value> = channels
        .iter()
        .map(|c| {
            json!({
                "id": channel_id(*c),
                "topic": c.topic(),
                "encoding": crate::MESSAGE_ENCODING,
                "schemaName": c.schema_name(),
                "schema": c.schema_text(),
                "schemaEncoding": crate::SCHEMA_ENCODING,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// `status`: a note for the client's user.
pub fn status(level: StatusLevel, message: &str) -> String {
    json!({ "op": "status", "level": level as u8, "message": message }).to_string()
}

/// A binary message data frame: opcode, subscription id and log time little-endian,
/// then the payload.
pub fn message_data(subscription_id: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(MESSAGE_DATA_HEADER_BYTES + payload.len());
    frame.push(MESSAGE_DATA);
    frame.extend_from_slice(&subscription_id.to_le_bytes());
    frame.extend_from_slice(&log_time_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// What a client asks, from its text messages.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientRequest {
    /// `(subscription id, channel id)` pairs.
    Subscribe(Vec<(u32, u32)>),
    /// Subscription ids.
    Unsubscribe(Vec<u32>),
    /// An op this server does not offer (publishing, parameters, services, ...).
    Unsupported(String),
}

/// A client's text message that is not the protocol.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    #[error("not a JSON object: {0}")]
    NotJson(String),
    #[error("no \"op\" string")]
    NoOp,
    #[error("{op}: {field} is {found}; expected {expected}")]
    Field {
        op: &'static str,
        field: String,
        found: String,
        expected: &'static str,
    },
}

/// Parses a client's text message.
pub fn parse_request(text: &str) -> Result<ClientRequest, RequestError> {
    let value: Value =
        serde_json::from_str(text).map_err(|e| RequestError::NotJson(e.to_string()))?;
    let op = value
        .as_object()
        .ok_or_else(|| RequestError::NotJson(text.chars().take(80).collect()))?
        .get("op")
        .and_then(Value::as_str)
        .ok_or(RequestError::NoOp)?;
    match op {
        "subscribe" => {
            let subscriptions = array_field("subscribe", &value, "subscriptions")?;
            subscriptions
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let id = u32_field("subscribe", s, &format!("subscriptions[{i}].id"), "id")?;
                    let channel = u32_field(
                        "subscribe",
                        s,
                        &format!("subscriptions[{i}].channelId"),
                        "channelId",
                    )?;
                    Ok((id, channel))
                })
                .collect::<Result<_, _>>()
                .map(ClientRequest::Subscribe)
        }
        "unsubscribe" => {
            let ids = array_field("unsubscribe", &value, "subscriptionIds")?;
            ids.iter()
                .enumerate()
                .map(|(i, id)| as_u32("unsubscribe", id, &format!("subscriptionIds[{i}]")))
                .collect::<Result<_, _>>()
                .map(ClientRequest::Unsubscribe)
        }
        other => Ok(ClientRequest::Unsupported(other.to_owned())),
    }
}

fn array_field<'a>(
    op: &'static str,
    value: &'a Value,
    field: &str,
) -> Result<&'a Vec<Value>, RequestError> {
    value[field].as_array().ok_or_else(|| RequestError::Field {
        op,
        field: field.to_owned(),
        found: value[field].to_string(),
        expected: "an array",
    })
}

fn u32_field(
    op: &'static str,
    value: &Value,
    path: &str,
    field: &str,
) -> Result<u32, RequestError> {
    as_u32(op, &value[field], path)
}

fn as_u32(op: &'static str, value: &Value, path: &str) -> Result<u32, RequestError> {
    value
        .as_u64()
        .and_then(|v| u32::try_from(v).ok())
        .ok_or_else(|| RequestError::Field {
            op,
            field: path.to_owned(),
            found: value.to_string(),
            expected: "an integer from 0 to 4294967295",
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_data_is_opcode_subscription_and_time_little_endian_then_the_payload() {
        let frame = message_data(0x0403_0201, 0x0c0b_0a09_0807_0605, b"{}");
        assert_eq!(
            frame,
            [1, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, b'{', b'}']
        );
        assert_eq!(frame.len(), MESSAGE_DATA_HEADER_BYTES + 2);
    }

    #[test]
    fn server_info_offers_no_capability_and_names_its_session() {
        let info: Value = serde_json::from_str(&server_info(
            "quadloop",
            "17",
            &[("rate_hz", "50".to_owned())],
        ))
        .expect("JSON");
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(info["name"], "quadloop");
        assert_eq!(info["capabilities"], json!([]));
        assert_eq!(info["sessionId"], "17");
        assert_eq!(info["metadata"]["rate_hz"], "50");
    }

    /// Each channel with its own id, its topic, JSON under its JSON Schema (as text
    /// that parses back to the viewer's schema), the well-known schema names.
    #[test]
    fn advertise_gives_every_channel_its_id_topic_and_schema() {
        let text = advertise(&LIVE_CHANNELS);
        let message: Value = serde_json::from_str(&text).expect("JSON");
        assert_eq!(message["op"], "advertise");
        let channels = message["channels"].as_array().expect("channels");
        assert_eq!(channels.len(), LIVE_CHANNELS.len());
        let mut ids: Vec<u64> = Vec::new();
        for (advertised, channel) in channels.iter().zip(LIVE_CHANNELS) {
            assert_eq!(advertised["topic"], channel.topic());
            assert_eq!(advertised["encoding"], "json");
            assert_eq!(advertised["schemaEncoding"], "jsonschema");
            assert_eq!(advertised["schemaName"], channel.schema_name());
            let schema: Value =
                serde_json::from_str(advertised["schema"].as_str().expect("schema text"))
                    .expect("schema JSON");
            assert_eq!(schema, channel.schema());
            let id = advertised["id"].as_u64().expect("id");
            assert_eq!(channel_of(id as u32), Some(channel));
            ids.push(id);
        }
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), LIVE_CHANNELS.len(), "ids are unique");
        assert_eq!(channel_of(channel_id(Channel::ReferencePath)), None);
        assert_eq!(channels[1]["schemaName"], "foxglove.PoseInFrame");
        assert_eq!(channels[5]["schemaName"], "foxglove.Log");
    }

    #[test]
    fn subscribe_and_unsubscribe_parse_and_bad_ones_say_which_field() {
        assert_eq!(
            parse_request(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":7,"channelId":1}]}"#
            ),
            Ok(ClientRequest::Subscribe(vec![(0, 3), (7, 1)]))
        );
        assert_eq!(
            parse_request(r#"{"op":"unsubscribe","subscriptionIds":[0,7]}"#),
            Ok(ClientRequest::Unsubscribe(vec![0, 7]))
        );
        assert_eq!(
            parse_request(r#"{"op":"getParameters","parameterNames":[]}"#),
            Ok(ClientRequest::Unsupported("getParameters".to_owned()))
        );
        assert_eq!(
            parse_request(r#"{"subscriptions":[]}"#),
            Err(RequestError::NoOp)
        );
        assert!(matches!(
            parse_request("subscribe"),
            Err(RequestError::NotJson(_))
        ));
        let bad = parse_request(r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":3}]}"#)
            .expect_err("a negative id");
        assert_eq!(
            bad.to_string(),
            "subscribe: subscriptions[0].id is -1; expected an integer from 0 to 4294967295"
        );
        let bad =
            parse_request(r#"{"op":"unsubscribe","subscriptionIds":5}"#).expect_err("not an array");
        assert_eq!(
            bad.to_string(),
            "unsubscribe: subscriptionIds is 5; expected an array"
        );
    }

    #[test]
    fn the_subprotocol_is_found_in_a_list() {
        assert!(offers_subprotocol("foxglove.websocket.v1"));
        assert!(offers_subprotocol("a.v2, foxglove.websocket.v1"));
        assert!(!offers_subprotocol("foxglove.websocket.v2"));
        assert!(!offers_subprotocol(""));
    }

    #[test]
    fn status_carries_its_level_as_a_number() {
        let s: Value = serde_json::from_str(&status(StatusLevel::Warning, "slow")).expect("JSON");
        assert_eq!(s, json!({ "op": "status", "level": 1, "message": "slow" }));
    }
}
