//! `run.mcap`: a run's record as an MCAP log that Foxglove, PlotJuggler and the `mcap`
//! tools open without plugins (docs/outputs.md, The MCAP log).
//!
//! Written after the run from what the supervisor recorded, never on the loop's path.
//! Every message is JSON under a JSON Schema. The poses, the transform, the reference
//! path and the log messages use Foxglove's well-known schema names and fields, so
//! that its 3-D panel flies the vehicle along its reference and its log panel lists the
//! deadline misses and the run's end. Each message's log and publish time is its
//! sample time since the run's start, ns.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use serde_json::{json, Value};

use crate::files::WriteError;
use crate::record::TrajectoryRow;
use crate::summary::Summary;

/// The topics, in the order their channels are added.
pub const CYCLE_TOPIC: &str = "/quadloop/cycle";
pub const VEHICLE_TOPIC: &str = "/vehicle/pose";
pub const ESTIMATE_TOPIC: &str = "/estimate/pose";
pub const REFERENCE_TOPIC: &str = "/reference/pose";
pub const TRANSFORM_TOPIC: &str = "/tf";
pub const PATH_TOPIC: &str = "/reference/path";
pub const LOG_TOPIC: &str = "/quadloop/log";

/// The fixed frame the poses are in, and the vehicle's own frame.
const WORLD_FRAME: &str = "world";
const VEHICLE_FRAME: &str = "vehicle";

/// The reference path's poses at most: a line, not a record (the poses topic is that).
const PATH_POSES: usize = 1000;

/// `foxglove.Log` levels.
const LOG_INFO: u8 = 2;
const LOG_WARNING: u8 = 3;
const LOG_ERROR: u8 = 4;

/// What a run's log is made of: the record, the deadline misses (time s, class; the
/// supervisor keeps the first 1,000) and the summary, whose status, reason and end
/// time become the last log message.
pub struct McapRecord<'a> {
    pub rows: &'a [TrajectoryRow],
    pub misses: &'a [(f64, &'static str)],
    pub summary: &'a Summary,
}

/// Writes `record` to `path`.
pub fn write(path: &Path, record: &McapRecord<'_>) -> Result<(), WriteError> {
    let file = File::create(path).map_err(WriteError::at(path))?;
    write_to(BufWriter::new(file), record).map_err(|e| WriteError::at(path)(mcap_io(e)))
}

/// An MCAP error as the I/O error that every write error of a run is.
fn mcap_io(e: mcap::McapError) -> std::io::Error {
    match e {
        mcap::McapError::Io(io) => io,
        other => std::io::Error::other(other),
    }
}

/// Writes `record` as MCAP to `out`, LZ4-compressed in chunks.
pub fn write_to<W: Write + Seek>(out: W, record: &McapRecord<'_>) -> Result<(), mcap::McapError> {
    let options = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Lz4))
        .profile("");
    let mut writer = options.create(out)?;
    let channels = Channels::add(&mut writer)?;
    let mut sequence = 0u32;
    let mut put = |writer: &mut mcap::Writer<W>, channel: u16, t_s: f64, message: &Value| {
        sequence = sequence.wrapping_add(1);
        let t_ns = ns(t_s);
        let data = serde_json::to_vec(message).map_err(|e| mcap_error(&e))?;
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence,
                log_time: t_ns,
                publish_time: t_ns,
            },
            &data,
        )
    };
    if let Some(first) = record.rows.first() {
        put(
            &mut writer,
            channels.path,
            first.t,
            &reference_path(record.rows),
        )?;
    }
    let mut misses = record.misses.iter().peekable();
    for row in record.rows {
        // The misses up to this sample, in time order with the record.
        while let Some(&&(t_s, class)) = misses.peek().filter(|m| m.0 <= row.t) {
            put(&mut writer, channels.log, t_s, &miss_log(t_s, class))?;
            misses.next();
        }
        let cycle = serde_json::to_value(row).map_err(|e| mcap_error(&e))?;
        put(&mut writer, channels.cycle, row.t, &cycle)?;
        let truth = Pose::of(row.position, row.attitude);
        // The estimate and the reference come out of the flatness map: no yaw.
        let flat = |position, [theta, phi]: [f64; 2]| Pose::of(position, [theta, phi, 0.0]);
        let poses = [
            (channels.vehicle, truth),
            (channels.estimate, flat(row.position_hat, row.attitude_hat)),
            (channels.reference, flat(row.position_ref, row.attitude_ref)),
        ];
        for (channel, pose) in poses {
            put(&mut writer, channel, row.t, &pose.in_frame(row.t))?;
        }
        put(
            &mut writer,
            channels.transform,
            row.t,
            &truth.transform(row.t),
        )?;
    }
    let mut last_t = record.rows.last().map_or(0.0, |r| r.t);
    for &(t_s, class) in misses {
        put(&mut writer, channels.log, t_s, &miss_log(t_s, class))?;
        last_t = last_t.max(t_s);
    }
    // The end is logged last, at its own time or, when misses were recorded after it
    // (the frames drained after a failsafe), after them: readers want time order.
    let end_t = record.summary.t_s.unwrap_or(last_t);
    let message = end_log(record.summary, end_t);
    put(&mut writer, channels.log, end_t.max(last_t), &message)?;
    writer.finish()?;
    Ok(())
}

fn mcap_error(e: &serde_json::Error) -> mcap::McapError {
    mcap::McapError::Io(std::io::Error::other(e.to_string()))
}

/// Seconds to whole nanoseconds (sample times are never negative).
fn ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// Foxglove's `Time`: seconds and nanoseconds.
fn stamp(t_s: f64) -> Value {
    let t = ns(t_s);
    json!({ "sec": t / 1_000_000_000, "nsec": t % 1_000_000_000 })
}

/// The channel ids, one per topic.
struct Channels {
    cycle: u16,
    vehicle: u16,
    estimate: u16,
    reference: u16,
    transform: u16,
    path: u16,
    log: u16,
}

impl Channels {
    fn add<W: Write + Seek>(w: &mut mcap::Writer<W>) -> Result<Self, mcap::McapError> {
        let mut channel = |topic: &str, schema_name: &str, schema: &Value| {
            let text = serde_json::to_vec(schema).map_err(|e| mcap_error(&e))?;
            let id = w.add_schema(schema_name, "jsonschema", &text)?;
            w.add_channel(id, topic, "json", &BTreeMap::new())
        };
        let pose = pose_in_frame_schema();
        Ok(Self {
            cycle: channel(CYCLE_TOPIC, "quadloop.Cycle", &cycle_schema())?,
            vehicle: channel(VEHICLE_TOPIC, "foxglove.PoseInFrame", &pose)?,
            estimate: channel(ESTIMATE_TOPIC, "foxglove.PoseInFrame", &pose)?,
            reference: channel(REFERENCE_TOPIC, "foxglove.PoseInFrame", &pose)?,
            transform: channel(
                TRANSFORM_TOPIC,
                "foxglove.FrameTransform",
                &frame_transform_schema(),
            )?,
            path: channel(
                PATH_TOPIC,
                "foxglove.PosesInFrame",
                &poses_in_frame_schema(),
            )?,
            log: channel(LOG_TOPIC, "foxglove.Log", &log_schema())?,
        })
    }
}

/// A position and an orientation quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

impl Pose {
    /// The pose of a body at `position` with the paper's attitude `[theta, phi, psi]`
    /// (pitch, roll, yaw): the rotation `Rz(psi) Ry(theta) Rx(phi)`, the one whose third
    /// column is the plant's thrust direction (docs/paper.md).
    pub fn of(position: [f64; 3], attitude: [f64; 3]) -> Self {
        let [theta, phi, psi] = attitude;
        let (sp, cp) = (theta / 2.0).sin_cos();
        let (sr, cr) = (phi / 2.0).sin_cos();
        let (sy, cy) = (psi / 2.0).sin_cos();
        Self {
            position,
            orientation: [
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
                cr * cp * cy + sr * sp * sy,
            ],
        }
    }

    fn json(&self) -> Value {
        let [x, y, z] = self.position;
        let [qx, qy, qz, qw] = self.orientation;
        json!({
            "position": { "x": x, "y": y, "z": z },
            "orientation": { "x": qx, "y": qy, "z": qz, "w": qw },
        })
    }

    /// `foxglove.PoseInFrame` in the world frame.
    fn in_frame(&self, t_s: f64) -> Value {
        json!({ "timestamp": stamp(t_s), "frame_id": WORLD_FRAME, "pose": self.json() })
    }

    /// `foxglove.FrameTransform` from the world to the vehicle.
    fn transform(&self, t_s: f64) -> Value {
        let pose = self.json();
        json!({
            "timestamp": stamp(t_s),
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": VEHICLE_FRAME,
            "translation": pose["position"],
            "rotation": pose["orientation"],
        })
    }
}

/// `foxglove.PosesInFrame`: the reference positions over the run, at most
/// [`PATH_POSES`] of them, the last one always.
fn reference_path(rows: &[TrajectoryRow]) -> Value {
    let step = rows.len().div_ceil(PATH_POSES).max(1);
    let mut poses: Vec<Value> = rows
        .iter()
        .step_by(step)
        .map(|r| Pose::of(r.position_ref, [0.0; 3]).json())
        .collect();
    if let Some(last) = rows
        .last()
        .filter(|_| !(rows.len() - 1).is_multiple_of(step))
    {
        poses.push(Pose::of(last.position_ref, [0.0; 3]).json());
    }
    let t = rows.first().map_or(0.0, |r| r.t);
    json!({ "timestamp": stamp(t), "frame_id": WORLD_FRAME, "poses": poses })
}

/// `foxglove.Log` for one deadline miss.
fn miss_log(t_s: f64, class: &str) -> Value {
    log_message(t_s, LOG_WARNING, &format!("deadline miss: {class}"))
}

/// `foxglove.Log` for the run's end: its status and, if it ended early, why.
fn end_log(summary: &Summary, t_s: f64) -> Value {
    let level = match summary.status {
        "completed" => LOG_INFO,
        "interrupted" => LOG_WARNING,
        _ => LOG_ERROR,
    };
    let text = match &summary.reason {
        Some(reason) => format!("run {} at t = {t_s:.4} s: {reason}", summary.status),
        None => format!(
            "run {}: {} of {} cycles",
            summary.status, summary.cycles, summary.cycles_planned
        ),
    };
    log_message(t_s, level, &text)
}

fn log_message(t_s: f64, level: u8, message: &str) -> Value {
    json!({
        "timestamp": stamp(t_s),
        "level": level,
        "message": message,
        "name": "supervisor",
        "file": "",
        "line": 0,
    })
}

// The schemas. Foxglove recognizes its well-known schemas by name; the JSON Schemas
// here give their fields so that any other reader can decode them too.

fn number() -> Value {
    json!({ "type": "number" })
}

fn object(properties: &[(&str, Value)]) -> Value {
    let map: serde_json::Map<String, Value> = properties
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect();
    json!({ "type": "object", "properties": map })
}

fn time_schema() -> Value {
    object(&[
        ("sec", json!({ "type": "integer", "minimum": 0 })),
        ("nsec", json!({ "type": "integer", "minimum": 0 })),
    ])
}

fn vector3_schema() -> Value {
    object(&[("x", number()), ("y", number()), ("z", number())])
}

fn quaternion_schema() -> Value {
    object(&[
        ("x", number()),
        ("y", number()),
        ("z", number()),
        ("w", number()),
    ])
}

fn pose_schema() -> Value {
    object(&[
        ("position", vector3_schema()),
        ("orientation", quaternion_schema()),
    ])
}

fn pose_in_frame_schema() -> Value {
    object(&[
        ("timestamp", time_schema()),
        ("frame_id", json!({ "type": "string" })),
        ("pose", pose_schema()),
    ])
}

fn poses_in_frame_schema() -> Value {
    object(&[
        ("timestamp", time_schema()),
        ("frame_id", json!({ "type": "string" })),
        ("poses", json!({ "type": "array", "items": pose_schema() })),
    ])
}

fn frame_transform_schema() -> Value {
    object(&[
        ("timestamp", time_schema()),
        ("parent_frame_id", json!({ "type": "string" })),
        ("child_frame_id", json!({ "type": "string" })),
        ("translation", vector3_schema()),
        ("rotation", quaternion_schema()),
    ])
}

fn log_schema() -> Value {
    object(&[
        ("timestamp", time_schema()),
        (
            "level",
            json!({ "type": "integer", "minimum": 0, "maximum": 5 }),
        ),
        ("message", json!({ "type": "string" })),
        ("name", json!({ "type": "string" })),
        ("file", json!({ "type": "string" })),
        ("line", json!({ "type": "integer", "minimum": 0 })),
    ])
}

/// The record's row: every field of [`TrajectoryRow`] (docs/outputs.md gives the units),
/// a number or an array of numbers.
fn cycle_schema() -> Value {
    let fields = serde_json::to_value(TrajectoryRow::default()).unwrap_or_default();
    let properties: Vec<(&str, Value)> = fields
        .as_object()
        .map(|o| {
            o.iter()
                .map(|(name, value)| {
                    let schema = match value.as_array() {
                        Some(items) => json!({
                            "type": "array",
                            "items": number(),
                            "minItems": items.len(),
                            "maxItems": items.len(),
                        }),
                        None => number(),
                    };
                    (name.as_str(), schema)
                })
                .collect()
        })
        .unwrap_or_default();
    object(&properties)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// `q v q*` for a unit quaternion `[x, y, z, w]`.
    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let [x, y, z, w] = q;
        let u = [x, y, z];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = cross(u, v).map(|c| 2.0 * c);
        let ut = cross(u, t);
        std::array::from_fn(|i| v[i] + w * t[i] + ut[i])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// The quaternion turns the body's z axis into the plant's thrust direction
        /// (plant::model::flat_truth's `q`) and its x axis into `Rz Ry Rx e1`.
        #[test]
        fn the_orientation_is_the_plants_rotation(
            theta in -1.5f64..1.5, phi in -1.5f64..1.5, psi in -3.1f64..3.1,
        ) {
            let q = Pose::of([0.0; 3], [theta, phi, psi]).orientation;
            let norm: f64 = q.iter().map(|c| c * c).sum();
            prop_assert!((norm - 1.0).abs() < 1e-12);
            let (s_th, c_th) = theta.sin_cos();
            let (s_ph, c_ph) = phi.sin_cos();
            let (s_ps, c_ps) = psi.sin_cos();
            let thrust = [
                c_ps * s_th * c_ph + s_ps * s_ph,
                s_ps * s_th * c_ph - c_ps * s_ph,
                c_th * c_ph,
            ];
            let x_axis = [c_ps * c_th, s_ps * c_th, -s_th];
            let z = rotate(q, [0.0, 0.0, 1.0]);
            let x = rotate(q, [1.0, 0.0, 0.0]);
            for i in 0..3 {
                prop_assert!((z[i] - thrust[i]).abs() < 1e-12, "{:?} against {:?}", z, thrust);
                prop_assert!((x[i] - x_axis[i]).abs() < 1e-12, "{:?} against {:?}", x, x_axis);
            }
        }
    }

    #[test]
    fn the_cycle_schema_names_every_field_of_the_row() {
        let schema = cycle_schema();
        let properties = schema["properties"].as_object().expect("properties");
        let row = serde_json::to_value(TrajectoryRow::default()).expect("row");
        let fields = row.as_object().expect("fields");
        assert_eq!(properties.len(), fields.len());
        assert!(fields.keys().all(|k| properties.contains_key(k)));
        assert_eq!(properties["position"]["maxItems"], 3);
        assert_eq!(properties["t"]["type"], "number");
    }

    /// A 3-row record with two misses and a failsafe end, written and read back with
    /// the crate's own reader.
    #[test]
    fn a_record_reads_back_with_every_channel_schema_and_message() {
        let scenario =
            crate::validate::validate(crate::config::preset("paper").expect("preset"), false)
                .expect("valid");
        let rows: Vec<TrajectoryRow> = (0..3)
            .map(|k| TrajectoryRow {
                t: k as f64 * 1e-3,
                position: [k as f64, 0.0, 1.0],
                ..TrajectoryRow::default()
            })
            .collect();
        let outcome = crate::record::RunOutcome {
            end: crate::record::RunEnd::Failsafe {
                reason: "controller silent".to_owned(),
                t_s: 0.002,
            },
            rows: rows.clone(),
            statistics: crate::record::RunStatistics::new(1.0),
            wall_time_s: 0.0,
            adaptive_eps: None,
            deadline_misses: vec![(0.0005, "host-stall"), (0.0035, "lost")],
        };
        let summary = Summary::of(&scenario, &outcome, None);
        let record = McapRecord {
            rows: &rows,
            misses: &outcome.deadline_misses,
            summary: &summary,
        };
        let mut buf = std::io::Cursor::new(Vec::new());
        write_to(&mut buf, &record).expect("written");
        let bytes = buf.into_inner();
        let mut count: BTreeMap<String, usize> = BTreeMap::new();
        let mut log = Vec::new();
        let mut last_time = 0;
        for message in mcap::MessageStream::new(&bytes).expect("mcap") {
            let m = message.expect("message");
            assert_eq!(m.channel.message_encoding, "json");
            let schema = m.channel.schema.as_ref().expect("schema");
            assert_eq!(schema.encoding, "jsonschema");
            *count.entry(m.channel.topic.clone()).or_default() += 1;
            let value: Value = serde_json::from_slice(&m.data).expect("JSON");
            assert!(m.log_time >= last_time, "messages in time order");
            last_time = m.log_time;
            if m.channel.topic == LOG_TOPIC {
                assert_eq!(schema.name, "foxglove.Log");
                log.push((m.log_time, value["level"].clone(), value["message"].clone()));
            }
            if m.channel.topic == VEHICLE_TOPIC {
                assert_eq!(schema.name, "foxglove.PoseInFrame");
                assert_eq!(value["frame_id"], "world");
            }
        }
        for topic in [
            CYCLE_TOPIC,
            VEHICLE_TOPIC,
            ESTIMATE_TOPIC,
            REFERENCE_TOPIC,
            TRANSFORM_TOPIC,
        ] {
            assert_eq!(count[topic], 3, "{topic}");
        }
        assert_eq!(count[PATH_TOPIC], 1);
        assert_eq!(log.len(), 3, "{log:?}");
        // After the miss at 3.5 ms, though it says when the run ended.
        assert_eq!(log[2].0, 3_500_000);
        assert_eq!(log[0].0, 500_000);
        assert_eq!(log[0].2, "deadline miss: host-stall");
        assert_eq!(log[2].1, LOG_ERROR);
        let end = log[2].2.as_str().unwrap_or_default();
        assert!(
            end.contains("failsafe at t = 0.0020 s: controller silent"),
            "{end}"
        );
    }

    #[test]
    fn the_path_keeps_its_ends_and_at_most_its_share_of_poses() {
        for n in [1usize, 2, 999, 1000, 1001, 10_000, 12_345] {
            let rows: Vec<TrajectoryRow> = (0..n)
                .map(|k| TrajectoryRow {
                    t: k as f64 * 1e-3,
                    position_ref: [k as f64, 0.0, 0.0],
                    ..TrajectoryRow::default()
                })
                .collect();
            let path = reference_path(&rows);
            let poses = path["poses"].as_array().expect("poses");
            assert!(poses.len() <= PATH_POSES + 1, "{n}: {}", poses.len());
            assert_eq!(poses[0]["position"]["x"], 0.0);
            assert_eq!(poses.last().expect("last")["position"]["x"], (n - 1) as f64);
        }
    }
}
