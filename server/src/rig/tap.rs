//! What a run shows while it runs: decimated rows for live viewers, full-rate chunks for the
//! store (so a crash or a shutdown keeps the data so far), and a stop request.
//!
//! Everything here is non-blocking on the loop's side: `try_send` on bounded channels and an
//! atomic flag. A viewer or a store that cannot keep up loses live rows or early chunk writes
//! (the chunk is then written with the result), never a period of the loop.

use super::series::{CHANNELS, Row};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use tokio::sync::mpsc;

/// Samples per stored series chunk: the store cuts the same chunks from a finished run, so a
/// chunk written during the run is the chunk the result would write.
pub const CHUNK_SAMPLES: usize = 8192;

/// Rows per second sent to live viewers (a browser redraws far slower than a 1-10 kHz loop).
pub const LIVE_RATE_HZ: u32 = 50;

/// Full-rate samples `[first_sample, first_sample + n)` of every channel, in [`CHANNELS`] order.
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

/// The taps of one run; [`RunTap::default`] taps nothing.
#[derive(Debug, Clone, Default)]
pub struct RunTap {
    /// Every `LIVE_RATE_HZ`-th of a second's row.
    pub live: Option<mpsc::Sender<Row>>,
    /// Each chunk as soon as it is full.
    pub chunks: Option<mpsc::Sender<SeriesChunk>>,
    /// Set by the owner to end the run early (it ends as interrupted, its data kept).
    pub stop: Option<Arc<AtomicBool>>,
}

impl RunTap {
    pub fn stop_requested(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    }
}

/// The loop-side state of a tap: when the next live row and chunk are due.
#[derive(Debug)]
pub(super) struct TapState {
    tap: RunTap,
    live_every: usize,
    samples: usize,
    /// Live rows and chunks the receivers were too slow for (reported, never waited for).
    pub(super) live_dropped: u64,
    pub(super) chunks_deferred: u64,
}

impl TapState {
    pub(super) fn new(tap: RunTap, rate_hz: u32) -> Self {
        Self {
            tap,
            live_every: (rate_hz / LIVE_RATE_HZ).max(1) as usize,
            samples: 0,
            live_dropped: 0,
            chunks_deferred: 0,
        }
    }

    pub(super) fn stop_requested(&self) -> bool {
        self.tap.stop_requested()
    }

    /// After row `samples` was recorded; `columns` hold every row so far.
    pub(super) fn recorded(&mut self, row: &Row, columns: impl FnOnce(usize) -> Vec<Vec<f64>>) {
        let k = self.samples;
        self.samples += 1;
        if let Some(live) = &self.tap.live
            && k.is_multiple_of(self.live_every)
            && live.try_send(*row).is_err()
        {
            self.live_dropped += 1;
        }
        if self.samples.is_multiple_of(CHUNK_SAMPLES)
            && let Some(chunks) = &self.tap.chunks
        {
            let first_sample = self.samples - CHUNK_SAMPLES;
            let chunk = SeriesChunk {
                index: first_sample / CHUNK_SAMPLES,
                first_sample,
                columns: columns(first_sample),
            };
            debug_assert_eq!(chunk.columns.len(), CHANNELS.len());
            if chunks.try_send(chunk).is_err() {
                self.chunks_deferred += 1;
            }
        }
    }
}
