//! The runner's run sink: live rows to the run's viewers, chunks to the store's writer task,
//! a stop flag from the queue. Everything the loop calls is non-blocking (`try_send` on
//! bounded channels, an atomic flag), so a slow viewer or a busy store costs live rows or an
//! early chunk write, never a period of the loop; after the loop the chunks not yet taken go
//! to the writer, waiting for room.

use crate::rig::series::Row;
use crate::rig::sink::{RunSink, SeriesChunk};
use crate::store::ChunkRecord;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use tokio::sync::mpsc;

/// Why a run's owner stops it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StopCause {
    Shutdown = 1,
    Cancelled = 2,
    /// Its lease lapsed and went to another rig: nothing more of it is stored.
    LeaseLost = 3,
    DiskFull = 4,
}

impl StopCause {
    /// What the run's end says.
    pub fn reason(self) -> &'static str {
        match self {
            StopCause::Shutdown => "stopped by the server (shutting down)",
            StopCause::Cancelled => "stopped: its campaign was cancelled",
            StopCause::LeaseLost => "stopped: its lease lapsed and the run went to another rig",
            StopCause::DiskFull => "stopped: the disk holding the database is full",
        }
    }

    fn from_code(code: u8) -> Option<StopCause> {
        [
            StopCause::Shutdown,
            StopCause::Cancelled,
            StopCause::LeaseLost,
            StopCause::DiskFull,
        ]
        .into_iter()
        .find(|c| *c as u8 == code)
    }
}

/// A run's stop flag, shared by everyone who may stop it; the first cause given is kept.
#[derive(Debug, Clone, Default)]
pub struct Stop(Arc<AtomicU8>);

impl Stop {
    pub fn request(&self, cause: StopCause) {
        let _ = self
            .0
            .compare_exchange(0, cause as u8, Ordering::Relaxed, Ordering::Relaxed);
    }

    pub fn cause(&self) -> Option<StopCause> {
        StopCause::from_code(self.0.load(Ordering::Relaxed))
    }
}

/// Full chunks a run may get ahead of the store writer (each ~0.8 MB in memory).
pub const CHUNK_BACKLOG: usize = 4;

pub struct StoreSink {
    pub live: mpsc::Sender<Row>,
    pub chunks: mpsc::Sender<ChunkRecord>,
    /// Buffers the writer is done with (a std channel: the loop polls it without a runtime).
    pub recycled: std::sync::mpsc::Receiver<Vec<Vec<f64>>>,
    pub stop: Stop,
}

impl RunSink for StoreSink {
    fn stop_requested(&self) -> Option<&'static str> {
        self.stop.cause().map(StopCause::reason)
    }

    fn live(&mut self, row: &Row) {
        // A viewer that cannot keep up skips rows (the batcher drops none it got).
        let _ = self.live.try_send(*row);
    }

    fn chunk_buffers(&self) -> usize {
        CHUNK_BACKLOG + 1
    }

    fn chunk(&mut self, chunk: SeriesChunk) -> Result<(), SeriesChunk> {
        self.chunks
            .try_send(super::record::chunk_record(chunk))
            .map_err(|e| {
                let (mpsc::error::TrySendError::Full(c) | mpsc::error::TrySendError::Closed(c)) = e;
                SeriesChunk {
                    index: c.index,
                    first_sample: c.first_sample,
                    columns: c.columns,
                }
            })
    }

    fn recycled(&mut self) -> Option<Vec<Vec<f64>>> {
        self.recycled.try_recv().ok()
    }

    fn last_chunk(&mut self, chunk: SeriesChunk) {
        // After the loop: wait for room (the writer is on the async side, this on a blocking
        // thread). A closed writer has stopped the run (a full disk) and wants no more.
        let _ = self
            .chunks
            .blocking_send(super::record::chunk_record(chunk));
    }
}
