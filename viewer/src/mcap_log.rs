//! `run.mcap`: a run's record as an MCAP log that Foxglove, PlotJuggler and the `mcap`
//! tools open without plugins (docs/outputs.md, run.mcap).
//!
//! Written after the run from what the supervisor recorded, never on the loop's path.
//! The channels and their messages are [`crate`]'s, the live view's too. Each
//! message's log and publish time is its sample time since the run's start, ns.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use serde_json::Value;

use crate::{Channel, RunEndNote};
use quadloop_console::files::WriteError;
use quadloop_core::outcome::MissClass;
use scenario::record::TrajectoryRow;

/// What a run's log is made of: the record, the deadline misses (time s, class; the
/// supervisor keeps the first 1,000) and how the run ended, which becomes the last log
/// message, at `end_t_s` (the record's last time when the end has none).
pub struct McapRecord<'a> {
    pub rows: &'a [TrajectoryRow],
    pub misses: &'a [(f64, MissClass)],
    pub end: RunEndNote<'a>,
    pub end_t_s: Option<f64>,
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
    let mut put = |writer: &mut mcap::Writer<W>, channel: Channel, t_s: f64, message: &Value| {
        sequence = sequence.wrapping_add(1);
        let t_ns = crate::ns(t_s);
        let data = serde_json::to_vec(message).map_err(|e| mcap_error(&e))?;
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channels.id(channel),
                sequence,
                log_time: t_ns,
                publish_time: t_ns,
            },
            &data,
        )
    };
    if let Some(first) = record.rows.first() {
        let path = crate::reference_path(record.rows);
        put(&mut writer, Channel::ReferencePath, first.t, &path)?;
    }
    let mut misses = record.misses.iter().peekable();
    for row in record.rows {
        // The misses up to this sample, in time order with the record.
        while let Some(&&(t_s, class)) = misses.peek().filter(|m| m.0 <= row.t) {
            put(&mut writer, Channel::Log, t_s, &crate::miss_log(t_s, class))?;
            misses.next();
        }
        for (channel, message) in crate::row_messages(row).map_err(|e| mcap_error(&e))? {
            put(&mut writer, channel, row.t, &message)?;
        }
    }
    let mut last_t = record.rows.last().map_or(0.0, |r| r.t);
    for &(t_s, class) in misses {
        put(&mut writer, Channel::Log, t_s, &crate::miss_log(t_s, class))?;
        last_t = last_t.max(t_s);
    }
    // The end is logged last, at its own time or, when misses were recorded after it
    // (the frames drained after a failsafe), after them: readers want time order.
    let end_t = record.end_t_s.unwrap_or(last_t);
    let message = crate::end_log(&record.end, end_t);
    put(&mut writer, Channel::Log, end_t.max(last_t), &message)?;
    writer.finish()?;
    Ok(())
}

fn mcap_error(e: &serde_json::Error) -> mcap::McapError {
    mcap::McapError::Io(std::io::Error::other(e.to_string()))
}

/// The channel ids, one per [`Channel`], in [`Channel::ALL`]'s order.
struct Channels {
    ids: [u16; Channel::ALL.len()],
}

impl Channels {
    fn add<W: Write + Seek>(w: &mut mcap::Writer<W>) -> Result<Self, mcap::McapError> {
        let mut ids = [0; Channel::ALL.len()];
        // One schema record per schema name (the three poses share one).
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        for (id, channel) in ids.iter_mut().zip(Channel::ALL) {
            let name = channel.schema_name();
            let schema = match schemas.get(name) {
                Some(&schema) => schema,
                None => {
                    let text = channel.schema_text();
                    let schema = w.add_schema(name, crate::SCHEMA_ENCODING, text.as_bytes())?;
                    schemas.insert(name, schema);
                    schema
                }
            };
            *id = w.add_channel(
                schema,
                channel.topic(),
                crate::MESSAGE_ENCODING,
                &BTreeMap::new(),
            )?;
        }
        Ok(Self { ids })
    }

    fn id(&self, channel: Channel) -> u16 {
        self.ids[channel as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadloop_core::outcome::RunStatus;

    /// A 3-row record with two misses and a failsafe end, written and read back with
    /// the crate's own reader.
    #[test]
    fn a_record_reads_back_with_every_channel_schema_and_message() {
        let rows: Vec<TrajectoryRow> = (0..3)
            .map(|k| TrajectoryRow {
                t: k as f64 * 1e-3,
                position: [k as f64, 0.0, 1.0],
                ..TrajectoryRow::default()
            })
            .collect();
        let misses = [(0.0005, MissClass::HostStall), (0.0035, MissClass::Lost)];
        let record = McapRecord {
            rows: &rows,
            misses: &misses,
            end: RunEndNote {
                status: RunStatus::Failsafe,
                reason: Some("controller silent"),
                cycles: 3,
                cycles_planned: 10,
            },
            end_t_s: Some(0.002),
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
            if m.channel.topic == Channel::Log.topic() {
                assert_eq!(schema.name, "foxglove.Log");
                log.push((m.log_time, value["level"].clone(), value["message"].clone()));
            }
            if m.channel.topic == Channel::VehiclePose.topic() {
                assert_eq!(schema.name, "foxglove.PoseInFrame");
                assert_eq!(value["frame_id"], "world");
            }
        }
        for channel in Channel::PER_ROW {
            assert_eq!(count[channel.topic()], 3, "{channel:?}");
        }
        assert_eq!(count[Channel::ReferencePath.topic()], 1);
        assert_eq!(log.len(), 3, "{log:?}");
        // After the miss at 3.5 ms, though it says when the run ended.
        assert_eq!(log[2].0, 3_500_000);
        assert_eq!(log[0].0, 500_000);
        assert_eq!(log[0].2, "deadline miss: host-stall");
        assert_eq!(log[2].1, crate::LOG_ERROR);
        let end = log[2].2.as_str().unwrap_or_default();
        assert!(
            end.contains("failsafe at t = 0.0020 s: controller silent"),
            "{end}"
        );
    }
}
