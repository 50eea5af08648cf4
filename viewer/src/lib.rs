//! What a viewer (Foxglove, PlotJuggler, the `mcap` tools) is shown of a run's record:
//! the channels (topic, schema name, JSON Schema) and the JSON messages on them. Both
//! ways out of the supervisor use these, so that one topic means one thing: `run.mcap`
//! after the run ([`crate::mcap_log`]) and the live view during it ([`crate::live`]).
//!
//! Every message is JSON under a JSON Schema. The poses, the transform, the reference
//! path and the log messages use Foxglove's well-known schema names and fields, so that
//! its 3-D panel flies the vehicle along its reference and its log panel lists the
//! deadline misses and the run's end. docs/outputs.md (run.mcap) lists the topics.

pub mod live;
pub mod mcap_log;

use serde_json::{json, Value};

use quadloop_core::outcome::{MissClass, RunStatus};
use scenario::record::TrajectoryRow;

/// How every message is encoded, and its schema.
pub const MESSAGE_ENCODING: &str = "json";
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The fixed frame the poses are in, and the vehicle's own frame.
pub const WORLD_FRAME: &str = "world";
pub const VEHICLE_FRAME: &str = "vehicle";

/// `foxglove.Log` levels.
pub const LOG_INFO: u8 = 2;
pub const LOG_WARNING: u8 = 3;
pub const LOG_ERROR: u8 = 4;

/// The reference path's poses at most: a line, not a record (the poses topic is that).
pub const PATH_POSES: usize = 1000;

/// A topic a run is shown on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Channel {
    /// The record's row.
    Cycle,
    VehiclePose,
    EstimatePose,
    ReferencePose,
    /// `world` to `vehicle`: the true pose.
    Transform,
    /// The reference positions over the whole run.
    ReferencePath,
    /// Deadline misses and the run's end.
    Log,
}

impl Channel {
    /// Every channel, in the order `run.mcap` adds them.
    pub const ALL: [Self; 7] = [
        Self::Cycle,
        Self::VehiclePose,
        Self::EstimatePose,
        Self::ReferencePose,
        Self::Transform,
        Self::ReferencePath,
        Self::Log,
    ];

    /// The channels with one message per row of the record, in [`row_messages`]' order.
    pub const PER_ROW: [Self; 5] = [
        Self::Cycle,
        Self::VehiclePose,
        Self::EstimatePose,
        Self::ReferencePose,
        Self::Transform,
    ];

    pub fn topic(self) -> &'static str {
        match self {
            Self::Cycle => "/quadloop/cycle",
            Self::VehiclePose => "/vehicle/pose",
            Self::EstimatePose => "/estimate/pose",
            Self::ReferencePose => "/reference/pose",
            Self::Transform => "/tf",
            Self::ReferencePath => "/reference/path",
            Self::Log => "/quadloop/log",
        }
    }

    /// The schema's name: Foxglove's well-known ones, or the record's own.
    pub fn schema_name(self) -> &'static str {
        match self {
            Self::Cycle => "quadloop.Cycle",
            Self::VehiclePose | Self::EstimatePose | Self::ReferencePose => "foxglove.PoseInFrame",
            Self::Transform => "foxglove.FrameTransform",
            Self::ReferencePath => "foxglove.PosesInFrame",
            Self::Log => "foxglove.Log",
        }
    }

    /// The JSON Schema of its messages.
    pub fn schema(self) -> Value {
        match self {
            Self::Cycle => cycle_schema(),
            Self::VehiclePose | Self::EstimatePose | Self::ReferencePose => pose_in_frame_schema(),
            Self::Transform => frame_transform_schema(),
            Self::ReferencePath => poses_in_frame_schema(),
            Self::Log => log_schema(),
        }
    }

    /// The JSON Schema as the text a channel's definition carries.
    pub fn schema_text(self) -> String {
        self.schema().to_string()
    }
}

/// One row's messages, one on each of [`Channel::PER_ROW`], all at the row's sample time.
pub fn row_messages(row: &TrajectoryRow) -> Result<[(Channel, Value); 5], serde_json::Error> {
    let cycle = serde_json::to_value(row)?;
    let truth = Pose::of(row.position, row.attitude);
    // The estimate and the reference come out of the flatness map: no yaw.
    let flat = |position, [theta, phi]: [f64; 2]| Pose::of(position, [theta, phi, 0.0]);
    Ok([
        (Channel::Cycle, cycle),
        (Channel::VehiclePose, truth.in_frame(row.t)),
        (
            Channel::EstimatePose,
            flat(row.position_hat, row.attitude_hat).in_frame(row.t),
        ),
        (
            Channel::ReferencePose,
            flat(row.position_ref, row.attitude_ref).in_frame(row.t),
        ),
        (Channel::Transform, truth.transform(row.t)),
    ])
}

/// Seconds to whole nanoseconds (sample times are never negative).
pub fn ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// Foxglove's `Time`: seconds and nanoseconds.
fn stamp(t_s: f64) -> Value {
    let t = ns(t_s);
    json!({ "sec": t / 1_000_000_000, "nsec": t % 1_000_000_000 })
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
    pub fn in_frame(&self, t_s: f64) -> Value {
        json!({ "timestamp": stamp(t_s), "frame_id": WORLD_FRAME, "pose": self.json() })
    }

    /// `foxglove.FrameTransform` from the world to the vehicle.
    pub fn transform(&self, t_s: f64) -> Value {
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
pub fn reference_path(rows: &[TrajectoryRow]) -> Value {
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
pub fn miss_log(t_s: f64, class: MissClass) -> Value {
    log_message(t_s, LOG_WARNING, &format!("deadline miss: {class}"))
}

/// How a run ended, as its end's log message tells it (the summary's fields).
pub struct RunEndNote<'a> {
    pub status: RunStatus,
    /// Why it ended early, if it did.
    pub reason: Option<&'a str>,
    pub cycles: u64,
    pub cycles_planned: u64,
}

/// `foxglove.Log` for the run's end, at `t_s`: its status and, if it ended early, why.
pub fn end_log(end: &RunEndNote<'_>, t_s: f64) -> Value {
    let level = match end.status {
        RunStatus::Completed => LOG_INFO,
        RunStatus::Interrupted => LOG_WARNING,
        RunStatus::Diverged | RunStatus::Failsafe | RunStatus::Failed => LOG_ERROR,
    };
    let text = match end.reason {
        Some(reason) => format!("run {} at t = {t_s:.4} s: {reason}", end.status),
        None => format!(
            "run {}: {} of {} cycles",
            end.status, end.cycles, end.cycles_planned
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

    /// `run.mcap` and the live view index their channel ids by the discriminant.
    #[test]
    fn every_channel_is_in_all_at_its_discriminant_with_its_own_topic() {
        for (i, channel) in Channel::ALL.into_iter().enumerate() {
            assert_eq!(channel as usize, i);
        }
        let mut topics: Vec<&str> = Channel::ALL.iter().map(|c| c.topic()).collect();
        topics.sort_unstable();
        topics.dedup();
        assert_eq!(topics.len(), Channel::ALL.len());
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

    /// Each message of a row has every field its channel's schema names, of the type
    /// it names, and the row's sample time as its timestamp.
    #[test]
    fn a_rows_messages_have_their_schemas_fields() {
        let row = TrajectoryRow {
            t: 1.25,
            position: [1.0, 2.0, 3.0],
            ..TrajectoryRow::default()
        };
        let messages = row_messages(&row).expect("messages");
        let channels: Vec<Channel> = messages.iter().map(|(c, _)| *c).collect();
        assert_eq!(channels, Channel::PER_ROW);
        fn conforms(value: &Value, schema: &Value) -> bool {
            match schema["type"].as_str() {
                Some("object") => schema["properties"]
                    .as_object()
                    .is_some_and(|p| p.iter().all(|(k, s)| conforms(&value[k], s))),
                Some("array") => value.is_array(),
                Some("number") => value.is_number(),
                Some("integer") => value.is_u64(),
                Some("string") => value.is_string(),
                _ => false,
            }
        }
        for (channel, message) in &messages {
            assert!(
                conforms(message, &channel.schema()),
                "{channel:?}: {message}"
            );
            if *channel != Channel::Cycle {
                assert_eq!(
                    message["timestamp"],
                    json!({ "sec": 1, "nsec": 250_000_000 })
                );
            }
        }
        assert_eq!(messages[1].1["pose"]["position"]["z"], 3.0);
        assert_eq!(messages[4].1["child_frame_id"], VEHICLE_FRAME);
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
