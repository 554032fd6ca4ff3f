//! Where a run's data goes: the rig emits live rows, full-rate chunks and the end of a run
//! through a [`RunSink`] and knows nothing of who listens (ripgrep's searcher and its `Sink`
//! work the same way). The server's runner stores chunks and feeds live viewers; `wiprig run`
//! collects the series for its CSV files; a test collects it to compare.
//!
//! The series leaves a run only as chunks: the chunks a sink took during the run, then, after
//! the loop, every chunk it has not taken yet, in order, through [`RunSink::last_chunk`]. So
//! a sink that stores them (a crash keeps the data so far) and one that keeps them whole see
//! the same samples.

use super::result::RunResult;
use super::series::{CHANNELS, Row, Series};
use std::collections::BTreeMap;

/// Samples per series chunk: 64 KiB of f64 per channel. Every chunk but a run's last is full.
pub const CHUNK_SAMPLES: usize = 8192;

/// Rows per second of run time sent to live viewers (a browser redraws far slower than a
/// 1-10 kHz loop).
pub const LIVE_RATE_HZ: u32 = 50;

/// Full-rate samples `[first_sample, first_sample + len)` of every channel, in [`CHANNELS`]
/// order.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesChunk {
    pub index: usize,
    pub first_sample: usize,
    pub columns: Vec<Vec<f64>>,
}

impl SeriesChunk {
    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What a run tells its owner while it runs and when it ends. Every method has a default that
/// does nothing, so a sink implements only what it wants.
///
/// The loop calls `stop_requested`, `live`, `chunk` and `recycled` from inside its periods
/// (a real-time loop among them): they must return at once, never wait. `last_chunk` and
/// `finish` come after the loop and may take their time.
pub trait RunSink: Send {
    /// Checked once per period: `Some(why)` ends the run now, as interrupted for that reason
    /// (`"stopped: its campaign was cancelled"`), its data kept.
    fn stop_requested(&self) -> Option<&'static str> {
        None
    }

    /// Every `1 / LIVE_RATE_HZ` s of run time, the row just recorded.
    fn live(&mut self, _row: &Row) {}

    /// How many chunk buffers the rig allocates before the loop starts (a chunk is ~0.8 MB;
    /// allocating one mid-run would cost a real-time period its page faults). With none, every
    /// chunk comes after the loop; with all of them out, a full chunk waits for the end too.
    fn chunk_buffers(&self) -> usize {
        0
    }

    /// A full chunk, as soon as it is recorded. `Err` hands it back when it cannot be taken
    /// now: the rig offers it again through `last_chunk` after the loop.
    fn chunk(&mut self, chunk: SeriesChunk) -> Result<(), SeriesChunk> {
        drop(chunk);
        Ok(())
    }

    /// A buffer of a chunk the sink is done with, to fill again (asked at each chunk).
    fn recycled(&mut self) -> Option<Vec<Vec<f64>>> {
        None
    }

    /// After the loop: each chunk not yet taken, then the last, partial one, in order.
    fn last_chunk(&mut self, chunk: SeriesChunk) {
        let _ = self.chunk(chunk);
    }

    /// The run ended with a result (after its last chunk). A run that could not be carried
    /// out at all ends with the error its caller gets, and no `finish`.
    fn finish(&mut self, _result: &RunResult) {}
}

/// A sink that keeps nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoSink;

impl RunSink for NoSink {}

/// A sink that keeps the whole series, whatever order its chunks come in.
#[derive(Debug, Default)]
pub struct SeriesCollector {
    chunks: BTreeMap<usize, SeriesChunk>,
}

impl SeriesCollector {
    /// The samples collected, in time order.
    pub fn series(&self) -> Series {
        let samples = self.chunks.values().map(SeriesChunk::len).sum();
        let mut series = Series::with_capacity(samples);
        for chunk in self.chunks.values() {
            series.extend_columns(&chunk.columns);
        }
        series
    }
}

impl RunSink for SeriesCollector {
    fn chunk(&mut self, chunk: SeriesChunk) -> Result<(), SeriesChunk> {
        debug_assert_eq!(chunk.columns.len(), CHANNELS.len());
        self.chunks.insert(chunk.index, chunk);
        Ok(())
    }
}

/// A sink for another: `&mut S` is a sink too, so a caller keeps its sink after the run.
impl<S: RunSink + ?Sized> RunSink for &mut S {
    fn stop_requested(&self) -> Option<&'static str> {
        (**self).stop_requested()
    }
    fn live(&mut self, row: &Row) {
        (**self).live(row)
    }
    fn chunk_buffers(&self) -> usize {
        (**self).chunk_buffers()
    }
    fn chunk(&mut self, chunk: SeriesChunk) -> Result<(), SeriesChunk> {
        (**self).chunk(chunk)
    }
    fn recycled(&mut self) -> Option<Vec<Vec<f64>>> {
        (**self).recycled()
    }
    fn last_chunk(&mut self, chunk: SeriesChunk) {
        (**self).last_chunk(chunk)
    }
    fn finish(&mut self, result: &RunResult) {
        (**self).finish(result)
    }
}
