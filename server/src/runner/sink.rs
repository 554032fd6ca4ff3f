//! The runner's run sink: live rows to the run's viewers, chunks to the store's writer task,
//! a stop flag from the queue. Everything the loop calls is non-blocking (`try_send` on
//! bounded channels, an atomic flag), so a slow viewer or a busy store costs live rows or an
//! early chunk write, never a period of the loop; after the loop the chunks not yet taken go
//! to the writer, waiting for room.

use crate::rig::series::Row;
use crate::rig::sink::{RunSink, SeriesChunk};
use crate::store::ChunkRecord;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use tokio::sync::mpsc;

/// Full chunks a run may get ahead of the store writer (each ~0.8 MB in memory).
pub const CHUNK_BACKLOG: usize = 4;

pub struct StoreSink {
    pub live: mpsc::Sender<Row>,
    pub chunks: mpsc::Sender<ChunkRecord>,
    /// Buffers the writer is done with (a std channel: the loop polls it without a runtime).
    pub recycled: std::sync::mpsc::Receiver<Vec<Vec<f64>>>,
    pub stop: Arc<AtomicBool>,
}

impl RunSink for StoreSink {
    fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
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
