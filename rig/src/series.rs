//! The recorded time series of a run: one column per channel, full rate, preallocated for the
//! run's length so recording never allocates in the loop.

use serde::Serialize;

/// Channel names (DESIGN.md), in column order.
pub const CHANNELS: [&str; 12] = [
    "t",
    "phi",
    "phi_dot",
    "theta",
    "theta_dot",
    "theta_hat",
    "fd_true",
    "fd_hat",
    "td_true",
    "td_hat",
    "voltage",
    "phi_ref",
];

/// One sample of every channel.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Row(pub [f64; CHANNELS.len()]);

/// Columns of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Series {
    columns: Vec<Vec<f64>>,
}

impl Series {
    pub fn with_capacity(samples: usize) -> Self {
        Self {
            columns: (0..CHANNELS.len())
                .map(|_| Vec::with_capacity(samples))
                .collect(),
        }
    }

    pub fn push(&mut self, row: &Row) {
        if self.columns.is_empty() {
            *self = Self::with_capacity(0);
        }
        for (col, v) in self.columns.iter_mut().zip(row.0) {
            col.push(v);
        }
    }

    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A channel by name.
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        let i = CHANNELS.iter().position(|c| *c == name)?;
        self.columns.get(i).map(Vec::as_slice)
    }

    /// Every channel's samples, in [`CHANNELS`] order.
    pub fn columns(&self) -> &[Vec<f64>] {
        &self.columns
    }

    /// Appends equal-length columns, one per channel in [`CHANNELS`] order (a chunk's).
    pub fn extend_columns(&mut self, columns: &[Vec<f64>]) {
        if self.columns.is_empty() {
            *self = Self::with_capacity(0);
        }
        for (col, more) in self.columns.iter_mut().zip(columns) {
            col.extend_from_slice(more);
        }
    }

    /// A copy of samples `[first, first + n)` of every channel (clipped to what exists).
    pub fn copy_range(&self, first: usize, n: usize) -> Vec<Vec<f64>> {
        self.columns
            .iter()
            .map(|c| c[first.min(c.len())..(first + n).min(c.len())].to_vec())
            .collect()
    }

    /// CSV with a header row, full rate.
    pub fn to_csv(&self) -> String {
        let columns: Vec<&[f64]> = self.columns.iter().map(Vec::as_slice).collect();
        csv_of(&columns)
    }
}

/// Full-rate CSV of the channels in [`CHANNELS`] order (a header row, then one sample per
/// line): the one writer behind `wiprig run --csv-dir` and `GET /api/runs/{id}/series.csv`.
/// Columns shorter than the first end the table early rather than panic.
pub fn csv_of(columns: &[&[f64]]) -> String {
    let mut out = CHANNELS.join(",");
    out.push('\n');
    let n = columns.iter().map(|c| c.len()).min().unwrap_or(0);
    for k in 0..n {
        for (i, col) in columns.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            out.push_str(&col[k].to_string());
        }
        out.push('\n');
    }
    out
}
