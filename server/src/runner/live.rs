//! Live telemetry of running runs: the loop's decimated rows, batched and fanned out to any
//! number of viewers (Server-Sent Events). A slow viewer lags and skips rows; it never slows the
//! loop or the other viewers.

use crate::rig::series::Row;
use crate::store::RunId;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc};

/// How often the batched rows go out (a browser redraws at most this often anyway).
pub const BATCH_PERIOD: Duration = Duration::from_millis(200);
/// Batches a viewer may fall behind before it skips some.
const VIEWER_BACKLOG: usize = 64;
/// Rows the loop may get ahead of the batcher.
pub const LOOP_BACKLOG: usize = 1024;

/// What a viewer receives.
#[derive(Debug, Clone, PartialEq)]
pub enum LiveEvent {
    Samples(Arc<Vec<Row>>),
    /// The run is over with this status; nothing follows.
    End(String),
}

/// The running runs' channels.
#[derive(Debug, Clone, Default)]
pub struct LiveHub {
    runs: Arc<Mutex<HashMap<RunId, broadcast::Sender<LiveEvent>>>>,
}

impl LiveHub {
    /// Opens run `id`'s channel; returns the sender the loop's tap feeds and the task that
    /// batches its rows until the loop drops the sender (await it before [`LiveHub::close`] so
    /// the last rows go out before the end).
    pub fn open(&self, id: RunId) -> (mpsc::Sender<Row>, tokio::task::JoinHandle<()>) {
        let (tx, mut rx) = mpsc::channel::<Row>(LOOP_BACKLOG);
        let (out, _) = broadcast::channel(VIEWER_BACKLOG);
        if let Ok(mut runs) = self.runs.lock() {
            runs.insert(id, out.clone());
        }
        let batcher = tokio::spawn(async move {
            let mut batch = Vec::new();
            let mut tick = tokio::time::interval(BATCH_PERIOD);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    row = rx.recv() => match row {
                        Some(r) => batch.push(r),
                        None => break,
                    },
                    _ = tick.tick() => {
                        if !batch.is_empty() {
                            // No viewer is not an error: the rows are simply not shown.
                            let _ = out.send(LiveEvent::Samples(Arc::new(std::mem::take(&mut batch))));
                        }
                    }
                }
            }
            if !batch.is_empty() {
                let _ = out.send(LiveEvent::Samples(Arc::new(batch)));
            }
        });
        (tx, batcher)
    }

    /// A viewer of run `id`, if it is running.
    pub fn subscribe(&self, id: RunId) -> Option<broadcast::Receiver<LiveEvent>> {
        self.runs.lock().ok()?.get(&id).map(|s| s.subscribe())
    }

    /// Ends run `id`'s channel: viewers get `End(status)`.
    pub fn close(&self, id: RunId, status: &str) {
        let sender = self.runs.lock().ok().and_then(|mut r| r.remove(&id));
        if let Some(s) = sender {
            let _ = s.send(LiveEvent::End(status.to_string()));
        }
    }
}
