//! Exports of a finished (or running) run for tools outside the rig. The exporters take plain
//! data, the series' columns and the run's documents as JSON, not the store's or the runner's
//! types, so `wiprig run`, the server's API and a test all hand them the same thing.
//!
//! [`mcap`] writes an MCAP file, the container Foxglove, Lichtblick, PlotJuggler and Rerun open.

pub mod mcap;

use crate::budget::Stall;
use serde_json::Value;

/// Why an export could not be written. Each variant names the field of the input at fault.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A time that cannot be a log time: not finite, negative, or past `u64` nanoseconds.
    #[error("{field}: {value} is not a rig time (seconds, finite, >= 0)")]
    Time { field: String, value: f64 },
    /// The series was not one column per channel.
    #[error("columns: {got} columns, a series has {want} (one per channel)")]
    Columns { got: usize, want: usize },
    /// A document or an event list of the wrong shape.
    #[error("{field}: {message}")]
    Shape { field: String, message: String },
    /// A run longer than the 2^32 messages a topic's sequence numbers count.
    #[error("{field}: more messages than a topic's sequence number counts")]
    TooMany { field: String },
    #[error("mcap: {0}")]
    Mcap(#[from] ::mcap::McapError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// What a timeline event is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// The rig's own loop stalled (a real-time run's timing budget records these).
    Stall,
    /// The DUT sent a Fault frame.
    DutReport,
}

impl EventKind {
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::Stall => "stall",
            EventKind::DutReport => "dut_report",
        }
    }
}

/// One event on a run's timeline, at rig time `t_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub kind: EventKind,
    pub t_s: f64,
    /// How long it lasted (a stall's lateness); `None` for an instant.
    pub duration_s: Option<f64>,
    /// What happened, for people.
    pub what: String,
}

impl Event {
    /// A stall of the rig's loop, as its budget report keeps it.
    pub fn stall(stall: &Stall) -> Self {
        Event {
            kind: EventKind::Stall,
            t_s: stall.at_s,
            duration_s: Some(stall.late_ms / 1e3),
            what: format!(
                "the rig's loop woke {} ms late; {} periods missed",
                stall.late_ms, stall.missed
            ),
        }
    }

    /// A Fault frame the DUT sent at `t_s`.
    pub fn dut_report(t_s: f64, what: &str) -> Self {
        Event {
            kind: EventKind::DutReport,
            t_s,
            duration_s: None,
            what: what.to_string(),
        }
    }
}

/// The events of a run from its documents as stored: the stalls of its `budget` record
/// (`{"stalls": [{"at_s", "late_ms", "missed"}, ...]}`, absent or null for a lockstep run) and
/// its `dut_reports` (`[[t_s, "what"], ...]`), sorted by time.
pub fn events_from_json(
    budget: Option<&Value>,
    dut_reports: Option<&Value>,
) -> Result<Vec<Event>, ExportError> {
    let mut events = Vec::new();
    let shape = |field: String, message: &str| ExportError::Shape {
        field,
        message: message.to_string(),
    };
    if let Some(stalls) = budget
        .filter(|b| !b.is_null())
        .and_then(|b| b.get("stalls"))
    {
        let stalls = stalls
            .as_array()
            .ok_or_else(|| shape("budget.stalls".into(), "not a list"))?;
        for (i, s) in stalls.iter().enumerate() {
            let stall: Stall =
                serde_json::from_value(s.clone()).map_err(|e| ExportError::Shape {
                    field: format!("budget.stalls[{i}]"),
                    message: e.to_string(),
                })?;
            events.push(Event::stall(&stall));
        }
    }
    if let Some(reports) = dut_reports.filter(|r| !r.is_null()) {
        let reports = reports
            .as_array()
            .ok_or_else(|| shape("dut_reports".into(), "not a list"))?;
        for (i, r) in reports.iter().enumerate() {
            let (t, what) = match r.as_array().map(Vec::as_slice) {
                Some([t, what]) => (t.as_f64(), what.as_str()),
                _ => (None, None),
            };
            match (t, what) {
                (Some(t), Some(what)) => events.push(Event::dut_report(t, what)),
                _ => {
                    return Err(shape(
                        format!("dut_reports[{i}]"),
                        "not a [t_s, \"what\"] pair",
                    ));
                }
            }
        }
    }
    sort_events(&mut events);
    Ok(events)
}

/// Events in time order (a NaN time sorts last; the writer refuses it by name).
pub fn sort_events(events: &mut [Event]) {
    events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
}

/// What an export says of its run besides its samples. Every document is JSON as the run
/// stored or produced it; `Value::Null` means the run has none (yet: a running run has no
/// metrics), and is left out of the file.
#[derive(Debug, Clone, Default)]
pub struct RunDocuments {
    /// The run's name for people: `campaign/label`.
    pub name: String,
    pub seed: u64,
    /// `completed`, `link_lost`, `interrupted`, or the stored status of an unfinished run.
    pub status: String,
    /// `pass`, `fail` or `invalid`, once judged.
    pub verdict: Option<String>,
    /// The exact spec the run ran.
    pub spec: Value,
    /// The criteria verdicts (a list of `{metric, op, limit, value, passed, ...}`).
    pub criteria: Value,
    /// The DUT as it introduced itself.
    pub firmware: Value,
    pub timing: Value,
    pub metrics: Value,
    /// How the run ended.
    pub end: Value,
    /// More documents (`budget`, `realtime`, `host`, ...), attached under their names.
    pub extra: Vec<(String, Value)>,
    /// Stalls and DUT fault reports; the writer sorts them.
    pub events: Vec<Event>,
}

/// The scalar leaves of a JSON document as `path -> text`, for an MCAP metadata record (a
/// string map): `{"a": {"b": 1}}` gives `a.b = 1`. At most `max` entries, so a large document
/// cannot grow a record without bound; the whole document is attached besides.
pub(crate) fn flatten(value: &Value, max: usize) -> Vec<(String, String)> {
    fn walk(prefix: &str, v: &Value, max: usize, out: &mut Vec<(String, String)>) {
        if out.len() >= max {
            return;
        }
        let key = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        match v {
            Value::Object(m) => m.iter().for_each(|(k, v)| walk(&key(k), v, max, out)),
            Value::Array(a) => {
                (a.iter().enumerate()).for_each(|(i, v)| walk(&key(&i.to_string()), v, max, out))
            }
            scalar => {
                // A document that is a scalar itself is one entry, `value`.
                let k = if prefix.is_empty() { "value" } else { prefix };
                let text = match scalar {
                    Value::String(s) => s.clone(),
                    other => other.to_string(),
                };
                out.push((k.to_string(), text));
            }
        }
    }
    let mut out = Vec::new();
    walk("", value, max, &mut out);
    out
}

#[cfg(test)]
mod tests;
