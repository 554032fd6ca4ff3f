//! A run as an MCAP file: every channel a topic, one message per sample, log time = rig time.
//!
//! **Why JSON with a jsonschema schema, not protobuf.** Foxglove, Lichtblick and PlotJuggler
//! decode `json` messages described by a `jsonschema` schema with no plugin and no generated
//! code, and the reference readers (Python's `mcap`, the CLI) print them as they are; a
//! protobuf schema would have to ship a compiled `FileDescriptorSet` and every reader would
//! need its decoder. The price is size (a sample is ~20 bytes of text instead of 8), which the
//! zstd chunk compression takes back for the most part. Numbers are printed as the shortest
//! text that parses back to the same `f64` (serde_json's float printing), so the values are
//! exact; a sample that is not a number (NaN, ±inf) is `null`, as JSON has no such number.
//!
//! What goes in (the user doc, `docs/mcap.md`, says the same for users):
//! - `/wiprig/<channel>` for each channel but `t`: `{"value": x}`, the unit in the schema;
//! - `/wiprig/state`: every channel of a sample as the fields of one message (what a
//!   PlotJuggler user plots from), `t` among them as the exact seconds;
//! - `/wiprig/events`: the rig's stalls and the DUT's fault reports;
//! - metadata records (string maps) for the small key/values and JSON attachments for the
//!   whole documents.
//!
//! A sample's log time and publish time are both its rig time in nanoseconds from the run's
//! start (rounded to the nanosecond; the exact seconds are `t` of `/wiprig/state`).

use super::{Event, ExportError, RunDocuments, flatten, sort_events};
use crate::series::CHANNELS;
use ::mcap::records::{MessageHeader, Metadata};
use ::mcap::{Attachment, Compression, WriteOptions, Writer};
use serde_json::{Value, json};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

pub use ::mcap::write::NoSeek;

/// Every topic starts so.
pub const TOPIC_PREFIX: &str = "/wiprig/";
/// Every channel of a sample in one message.
pub const STATE_TOPIC: &str = "/wiprig/state";
/// Stalls and DUT fault reports.
pub const EVENTS_TOPIC: &str = "/wiprig/events";
/// The media type of the JSON attachments.
pub const JSON_MEDIA_TYPE: &str = "application/json";
/// Entries a metadata record holds at most (its document is attached whole besides).
const MAX_METADATA_ENTRIES: usize = 256;
/// Uncompressed bytes per chunk: what a streaming writer holds in memory at once, besides the
/// summary (a few hundred bytes per chunk).
const CHUNK_SIZE: u64 = 1024 * 1024;

/// Each channel's unit and meaning, in [`CHANNELS`] order.
pub const CHANNEL_UNITS: [(&str, &str, &str); CHANNELS.len()] = [
    ("t", "s", "rig time from the run's start"),
    ("phi", "rad", "wheel angle"),
    ("phi_dot", "rad/s", "wheel angular velocity"),
    ("theta", "rad", "body tilt (pitch)"),
    ("theta_dot", "rad/s", "body tilt rate"),
    ("theta_hat", "rad", "the DUT's tilt estimate"),
    ("fd_true", "N", "disturbance force applied to the robot"),
    ("fd_hat", "N", "the DUT's disturbance force estimate"),
    ("td_true", "N·m", "disturbance torque about the axle"),
    ("td_hat", "N·m", "the DUT's disturbance torque estimate"),
    ("voltage", "V", "motor voltage applied (after saturation)"),
    ("phi_ref", "rad", "wheel angle reference"),
];

/// The topic of a channel.
pub fn topic(channel: &str) -> String {
    format!("{TOPIC_PREFIX}{channel}")
}

/// The jsonschema of a channel's topic: `{"value": number}`, the unit in its description.
pub fn channel_schema(channel: &str, unit: &str, what: &str) -> Value {
    json!({
        "title": format!("wiprig.{channel}"),
        "description": format!("{channel}: {what}, in {unit}"),
        "type": "object",
        "properties": {
            "value": {
                "type": "number",
                "description": format!("{channel} in {unit} (null where the sample is not a number)"),
            },
        },
        "required": ["value"],
    })
}

/// The jsonschema of `/wiprig/state`: every channel a field.
pub fn state_schema() -> Value {
    let properties: serde_json::Map<String, Value> = CHANNEL_UNITS
        .iter()
        .map(|(c, unit, what)| {
            let d = format!("{what}, in {unit}");
            (c.to_string(), json!({"type": "number", "description": d}))
        })
        .collect();
    json!({
        "title": "wiprig.State",
        "description": "One sample of every channel of the run, at full rate",
        "type": "object",
        "properties": properties,
        "required": CHANNELS,
    })
}

/// The jsonschema of `/wiprig/events`.
pub fn event_schema() -> Value {
    json!({
        "title": "wiprig.Event",
        "description": "A stall of the rig's loop or a fault report of the DUT",
        "type": "object",
        "properties": {
            "kind": {"type": "string", "enum": ["stall", "dut_report"], "description": "what happened"},
            "t_s": {"type": "number", "description": "rig time of the event, in s"},
            "duration_s": {"type": "number", "description": "how long a stall made the loop late, in s; absent for a DUT report"},
            "what": {"type": "string", "description": "the event for people"},
        },
        "required": ["kind", "t_s", "what"],
    })
}

/// The writer's options: zstd chunks of [`CHUNK_SIZE`], compressed on the calling thread (a
/// server exporting for several clients must not start a thread pool per export).
fn options() -> WriteOptions {
    WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(CHUNK_SIZE))
}

/// The time `t_s` (seconds) as a log time (nanoseconds); an error names `field`.
fn log_time(t_s: f64, field: impl FnOnce() -> String) -> Result<u64, ExportError> {
    let ns = (t_s * 1e9).round();
    // `u64::MAX as f64` rounds up to 2^64, which itself does not fit: refuse it too.
    if t_s.is_finite() && t_s >= 0.0 && ns < u64::MAX as f64 {
        Ok(ns as u64)
    } else {
        Err(ExportError::Time {
            field: field(),
            value: t_s,
        })
    }
}

/// Writes `x` as JSON: the shortest text that parses back to it, `null` if not finite.
fn push_number(buf: &mut Vec<u8>, x: f64) {
    // Writing into a Vec cannot fail, and an f64 always serializes.
    let _ = serde_json::to_writer(&mut *buf, &x);
}

/// A run being written as MCAP: its topics, metadata and attachments go in at [`Self::new`],
/// its samples a window at a time through [`Self::write_columns`], and [`Self::finish`] writes
/// the summary. Events are merged into the samples by time.
pub struct McapExport<W: Write + Seek> {
    writer: Writer<W>,
    /// The topic of each channel but `t`: (column, channel id).
    topics: Vec<(usize, u16)>,
    state: u16,
    events_channel: u16,
    events: Vec<Event>,
    next_event: usize,
    samples: u64,
    buf: Vec<u8>,
}

impl<W: Write + Seek> McapExport<W> {
    /// Starts a file on a seekable output (a file: the writer seeks back to fill in each
    /// chunk's length instead of holding the chunk).
    pub fn new(out: W, docs: &RunDocuments) -> Result<Self, ExportError> {
        Self::with_options(out, docs, options())
    }

    fn with_options(out: W, docs: &RunDocuments, opts: WriteOptions) -> Result<Self, ExportError> {
        let mut events = docs.events.clone();
        sort_events(&mut events);
        for (i, e) in events.iter().enumerate() {
            log_time(e.t_s, || format!("events[{i}].t_s"))?;
        }
        let mut writer = opts.create(out)?;
        let no_metadata = BTreeMap::new();
        let mut topics = Vec::with_capacity(CHANNELS.len() - 1);
        for (column, (channel, unit, what)) in CHANNEL_UNITS.iter().enumerate().skip(1) {
            let schema = channel_schema(channel, unit, what).to_string();
            let schema_id = writer.add_schema(
                &format!("wiprig.{channel}"),
                "jsonschema",
                schema.as_bytes(),
            )?;
            let metadata = BTreeMap::from([
                ("channel".to_string(), channel.to_string()),
                ("unit".to_string(), unit.to_string()),
            ]);
            let id = writer.add_channel(schema_id, &topic(channel), "json", &metadata)?;
            topics.push((column, id));
        }
        let schema = writer.add_schema(
            "wiprig.State",
            "jsonschema",
            state_schema().to_string().as_bytes(),
        )?;
        let state = writer.add_channel(schema, STATE_TOPIC, "json", &no_metadata)?;
        let schema = writer.add_schema(
            "wiprig.Event",
            "jsonschema",
            event_schema().to_string().as_bytes(),
        )?;
        let events_channel = writer.add_channel(schema, EVENTS_TOPIC, "json", &no_metadata)?;
        write_documents(&mut writer, docs)?;
        Ok(Self {
            writer,
            topics,
            state,
            events_channel,
            events,
            next_event: 0,
            samples: 0,
            buf: Vec::with_capacity(512),
        })
    }

    /// Appends samples: one column per channel in [`CHANNELS`] order (a store's window or a
    /// chunk's). Columns shorter than the first end the window early, as the CSV does.
    pub fn write_columns(&mut self, columns: &[&[f64]]) -> Result<(), ExportError> {
        if columns.len() != CHANNELS.len() {
            return Err(ExportError::Columns {
                got: columns.len(),
                want: CHANNELS.len(),
            });
        }
        let n = columns.iter().map(|c| c.len()).min().unwrap_or(0);
        for (k, &t) in columns[0][..n].iter().enumerate() {
            let index = self.samples;
            let time = log_time(t, || format!("t[{index}]"))?;
            self.events_until(Some(time))?;
            let sequence =
                u32::try_from(index).map_err(|_| ExportError::TooMany { field: "t".into() })?;
            let mut header = MessageHeader {
                channel_id: 0,
                sequence,
                log_time: time,
                publish_time: time,
            };
            for &(column, id) in &self.topics {
                self.buf.clear();
                self.buf.extend_from_slice(b"{\"value\":");
                push_number(&mut self.buf, columns[column][k]);
                self.buf.push(b'}');
                header.channel_id = id;
                self.writer.write_to_known_channel(&header, &self.buf)?;
            }
            self.buf.clear();
            for (i, channel) in CHANNELS.iter().enumerate() {
                self.buf.push(if i == 0 { b'{' } else { b',' });
                self.buf.push(b'"');
                self.buf.extend_from_slice(channel.as_bytes());
                self.buf.extend_from_slice(b"\":");
                push_number(&mut self.buf, columns[i][k]);
            }
            self.buf.push(b'}');
            header.channel_id = self.state;
            self.writer.write_to_known_channel(&header, &self.buf)?;
            self.samples += 1;
        }
        Ok(())
    }

    /// Writes the events not yet written up to log time `until` (all of them with `None`): an
    /// event comes before the sample at its time.
    fn events_until(&mut self, until: Option<u64>) -> Result<(), ExportError> {
        while let Some(e) = self.events.get(self.next_event) {
            let i = self.next_event;
            let time = log_time(e.t_s, || format!("events[{i}].t_s"))?;
            if until.is_some_and(|u| time > u) {
                break;
            }
            let mut msg = json!({"kind": e.kind.as_str(), "t_s": e.t_s, "what": e.what});
            if let Some(d) = e.duration_s {
                msg["duration_s"] = json!(d);
            }
            let header = MessageHeader {
                channel_id: self.events_channel,
                sequence: u32::try_from(i).map_err(|_| ExportError::TooMany {
                    field: "events".into(),
                })?,
                log_time: time,
                publish_time: time,
            };
            self.writer
                .write_to_known_channel(&header, msg.to_string().as_bytes())?;
            self.next_event += 1;
        }
        Ok(())
    }

    /// Samples written so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Writes the events left, the summary and the footer; the output back.
    pub fn finish(mut self) -> Result<W, ExportError> {
        self.events_until(None)?;
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}

impl<S: Write> McapExport<NoSeek<S>> {
    /// Starts a file on an output that cannot seek (an HTTP body): each chunk is held until
    /// it is whole ([`CHUNK_SIZE`] bytes before compression), then written.
    pub fn streaming(out: S, docs: &RunDocuments) -> Result<Self, ExportError> {
        Self::with_options(NoSeek::new(out), docs, options().disable_seeking(true))
    }
}

/// A whole run at once: `columns` in [`CHANNELS`] order.
pub fn write_run<W: Write + Seek>(
    out: W,
    docs: &RunDocuments,
    columns: &[&[f64]],
) -> Result<W, ExportError> {
    let mut export = McapExport::new(out, docs)?;
    export.write_columns(columns)?;
    export.finish()
}

/// The documents: metadata records for the small key/values, JSON attachments for the whole.
fn write_documents<W: Write + Seek>(
    writer: &mut Writer<W>,
    docs: &RunDocuments,
) -> Result<(), ExportError> {
    let mut run = BTreeMap::from([
        ("name".to_string(), docs.name.clone()),
        ("seed".to_string(), docs.seed.to_string()),
        ("status".to_string(), docs.status.clone()),
        (
            "exporter".to_string(),
            format!("wiprig-rig {}", env!("CARGO_PKG_VERSION")),
        ),
        (
            "time_base".to_string(),
            "log_time = rig time in ns from the run's start".to_string(),
        ),
    ]);
    if let Some(v) = &docs.verdict {
        run.insert("verdict".into(), v.clone());
    }
    for (k, v) in flatten(&docs.firmware, MAX_METADATA_ENTRIES) {
        run.insert(format!("firmware.{k}"), v);
    }
    let mut records = vec![("wiprig.run", run)];
    for (name, doc) in [
        ("wiprig.metrics", &docs.metrics),
        ("wiprig.timing", &docs.timing),
        ("wiprig.end", &docs.end),
    ] {
        if !doc.is_null() {
            records.push((
                name,
                flatten(doc, MAX_METADATA_ENTRIES).into_iter().collect(),
            ));
        }
    }
    if !docs.criteria.is_null() {
        records.push(("wiprig.criteria", criteria_metadata(&docs.criteria)));
    }
    for (name, metadata) in records {
        writer.write_metadata(&Metadata {
            name: name.to_string(),
            metadata,
        })?;
    }
    let named = [
        ("spec", &docs.spec),
        ("criteria", &docs.criteria),
        ("firmware", &docs.firmware),
        ("timing", &docs.timing),
        ("metrics", &docs.metrics),
        ("end", &docs.end),
    ];
    let extra = docs.extra.iter().map(|(n, d)| (n.as_str(), d));
    for (name, doc) in named.into_iter().chain(extra) {
        if doc.is_null() {
            continue;
        }
        let data = serde_json::to_vec_pretty(doc).map_err(|e| ExportError::Shape {
            field: name.to_string(),
            message: e.to_string(),
        })?;
        writer.attach(&Attachment {
            // Rig time has no wall clock: the documents belong to the run's start.
            log_time: 0,
            create_time: 0,
            name: format!("{name}.json"),
            media_type: JSON_MEDIA_TYPE.to_string(),
            data: Cow::Owned(data),
        })?;
    }
    Ok(())
}

/// One entry per criterion, `metric op limit = pass|fail (value V)`; a criterion named twice
/// gets its place in the list after its name.
fn criteria_metadata(criteria: &Value) -> BTreeMap<String, String> {
    let Some(list) = criteria.as_array() else {
        return flatten(criteria, MAX_METADATA_ENTRIES)
            .into_iter()
            .collect();
    };
    let mut out = BTreeMap::new();
    for (i, c) in list.iter().enumerate().take(MAX_METADATA_ENTRIES) {
        let text = |k: &str| match &c[k] {
            Value::String(s) => s.clone(),
            Value::Null => "-".to_string(),
            other => other.to_string(),
        };
        let mut key = format!("{} {} {}", text("metric"), text("op"), text("limit"));
        if out.contains_key(&key) {
            key = format!("{key} [{i}]");
        }
        let verdict = match c["passed"].as_bool() {
            Some(true) => "pass",
            Some(false) => "fail",
            None => "not judged",
        };
        out.insert(key, format!("{verdict} (value {})", text("value")));
    }
    out
}
