//! What the store is given to keep, in its own terms: a finished run as a row of scalars and
//! JSON documents, its metric values and verdict rows, and series chunks as named columns of
//! f64. The store never sees the rig's types; the runner maps a rig result to these once
//! (`runner/record.rs`).

use super::RunStatus;
use serde_json::Value;

/// Name of the series channel that holds time (s, finite, never decreasing): windowed reads
/// cut chunks by it.
pub const TIME_CHANNEL: &str = "t";

/// A run's end with a result: the run row, its metric values and its verdicts.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunRecord {
    /// `completed`, `link_lost` or `interrupted` (an `error` run has no result: `fail_run`).
    pub status: RunStatus,
    /// `pass` or `fail`: what the criteria said (with `invalid` set it counts for nothing).
    pub passed: bool,
    /// How the run ended, as JSON.
    pub end: Value,
    /// Why it ended early, if it did.
    pub error: Option<String>,
    pub link: String,
    pub firmware: super::StoredFirmware,
    pub metrics: Value,
    pub timing: Value,
    pub realtime: Option<Value>,
    pub dut_reports: Value,
    /// Why the DUT was not judged, if it was not.
    pub invalid: Option<String>,
    pub budget: Option<Value>,
    pub host: Option<Value>,
    /// Every scalar metric measured, by name (one `run_metrics` row each).
    pub metric_values: Vec<(String, f64)>,
    pub verdicts: Vec<VerdictRecord>,
}

/// One criterion's verdict, as stored and served.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VerdictRecord {
    pub metric: String,
    /// The comparison, as its symbol (`<=`, `==`, ...).
    pub op: String,
    pub limit: f64,
    /// The measured value; none when the metric was not measured.
    pub value: Option<f64>,
    pub passed: bool,
    /// The signed margin of the verdict (positive exactly when it passed); none for a run
    /// stored before margins were.
    #[serde(default)]
    pub robustness: Option<f64>,
    /// The time window the criterion judged, as JSON; none (and left out) for the whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<Value>,
    pub message: String,
}

/// Samples `[first_sample, first_sample + len)` of a run's channels: `columns[i]` holds
/// channel `channels[i]`, all of the same length, one of them [`TIME_CHANNEL`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkRecord {
    pub index: usize,
    pub first_sample: usize,
    pub channels: &'static [&'static str],
    pub columns: Vec<Vec<f64>>,
}

impl ChunkRecord {
    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The time column.
    pub(super) fn time(&self) -> Option<&[f64]> {
        let i = self.channels.iter().position(|c| *c == TIME_CHANNEL)?;
        self.columns.get(i).map(Vec::as_slice)
    }
}
