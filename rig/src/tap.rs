//! What a run shows while it runs: decimated rows for live viewers, full-rate chunks for the
//! store (so a crash or a shutdown keeps the data so far), and a stop request.
//!
//! Everything here is non-blocking on the loop's side: `try_send` on bounded channels and an
//! atomic flag. A viewer or a store that cannot keep up loses live rows or early chunk writes
//! (the chunk is then written with the result), never a period of the loop.

use super::series::{CHANNELS, Row};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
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

/// Where full chunks go, and where their buffers come back: the loop fills buffers allocated
/// before it starts (a chunk is ~0.8 MB; allocating it mid-run would cost a real-time period
/// its page faults).
#[derive(Debug, Clone)]
pub struct ChunkSink {
    pub tx: mpsc::Sender<SeriesChunk>,
    /// Buffers the receiver is done with (a std channel: the loop polls it without a runtime).
    pub recycled: Arc<Mutex<std::sync::mpsc::Receiver<Vec<Vec<f64>>>>>,
    /// Buffers to allocate before the run (with more than this in flight, a chunk is written
    /// with the result instead).
    pub buffers: usize,
}

/// The taps of one run; [`RunTap::default`] taps nothing.
#[derive(Debug, Clone, Default)]
pub struct RunTap {
    /// Every `LIVE_RATE_HZ`-th of a second's row.
    pub live: Option<mpsc::Sender<Row>>,
    /// Each chunk as soon as it is full.
    pub chunks: Option<ChunkSink>,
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
    /// Chunk buffers ready to fill (allocated up front, refilled from the sink's returns).
    spare: Vec<Vec<Vec<f64>>>,
    live_every: usize,
    samples: usize,
    /// Live rows and chunks the receivers were too slow for (logged when the run ends; the
    /// loop never waits for them).
    pub(super) live_dropped: u64,
    pub(super) chunks_deferred: u64,
}

impl TapState {
    pub(super) fn new(tap: RunTap, rate_hz: u32) -> Self {
        let buffers = tap.chunks.as_ref().map_or(0, |c| c.buffers);
        let spare = (0..buffers)
            .map(|_| {
                (0..CHANNELS.len())
                    .map(|_| Vec::with_capacity(CHUNK_SAMPLES))
                    .collect()
            })
            .collect();
        Self {
            tap,
            spare,
            live_every: (rate_hz / LIVE_RATE_HZ).max(1) as usize,
            samples: 0,
            live_dropped: 0,
            chunks_deferred: 0,
        }
    }

    pub(super) fn stop_requested(&self) -> bool {
        self.tap.stop_requested()
    }

    /// After row `samples` was recorded; `columns` holds every channel's samples so far.
    pub(super) fn recorded(&mut self, row: &Row, columns: &[Vec<f64>]) {
        let k = self.samples;
        self.samples += 1;
        if let Some(live) = &self.tap.live
            && k.is_multiple_of(self.live_every)
            && live.try_send(*row).is_err()
        {
            self.live_dropped += 1;
        }
        if self.samples.is_multiple_of(CHUNK_SAMPLES)
            && let Some(sink) = &self.tap.chunks
        {
            if let Ok(recycled) = sink.recycled.try_lock() {
                self.spare.extend(recycled.try_iter());
            }
            // No buffer free: the receiver is behind; the chunk goes with the result.
            let Some(mut buffer) = self.spare.pop() else {
                self.chunks_deferred += 1;
                return;
            };
            let first_sample = self.samples - CHUNK_SAMPLES;
            for (dst, src) in buffer.iter_mut().zip(columns) {
                dst.clear();
                dst.extend_from_slice(&src[first_sample..self.samples]);
            }
            let chunk = SeriesChunk {
                index: first_sample / CHUNK_SAMPLES,
                first_sample,
                columns: buffer,
            };
            if let Err(e) = sink.tx.try_send(chunk) {
                self.chunks_deferred += 1;
                let (mpsc::error::TrySendError::Full(chunk)
                | mpsc::error::TrySendError::Closed(chunk)) = e;
                self.spare.push(chunk.columns);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn push_rows(state: &mut TapState, columns: &mut [Vec<f64>], n: usize) {
        for _ in 0..n {
            let k = columns[0].len() as f64;
            let row = Row([k; CHANNELS.len()]);
            for (c, v) in columns.iter_mut().zip(row.0) {
                c.push(v);
            }
            state.recorded(&row, columns);
        }
    }

    #[test]
    fn chunks_reuse_the_buffers_allocated_up_front_and_wait_for_returns() {
        let (tx, mut rx) = mpsc::channel(8);
        let (recycle_tx, recycle_rx) = std::sync::mpsc::channel();
        let tap = RunTap {
            chunks: Some(ChunkSink {
                tx,
                recycled: Arc::new(Mutex::new(recycle_rx)),
                buffers: 1,
            }),
            ..RunTap::default()
        };
        let mut state = TapState::new(tap, 1000);
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); CHANNELS.len()];
        push_rows(&mut state, &mut columns, CHUNK_SAMPLES);
        let first = rx.try_recv().unwrap();
        assert_eq!(
            (first.index, first.first_sample, first.len()),
            (0, 0, CHUNK_SAMPLES)
        );
        assert_eq!(first.columns[3][17], 17.0);
        let buffer_at = first.columns[0].as_ptr();
        // The one buffer is out: the next chunk waits for the result.
        push_rows(&mut state, &mut columns, CHUNK_SAMPLES);
        assert!(rx.try_recv().is_err());
        assert_eq!(state.chunks_deferred, 1);
        // Returned, it carries the third chunk: the same allocation, the new samples.
        recycle_tx.send(first.columns).unwrap();
        push_rows(&mut state, &mut columns, CHUNK_SAMPLES);
        let third = rx.try_recv().unwrap();
        assert_eq!((third.index, third.first_sample), (2, 2 * CHUNK_SAMPLES));
        assert_eq!(third.columns[0].as_ptr(), buffer_at);
        assert_eq!(third.columns[5][0], (2 * CHUNK_SAMPLES) as f64);
    }
}
