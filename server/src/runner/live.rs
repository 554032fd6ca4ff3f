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
    /// Where this server's events also go for the other replicas' viewers (see
    /// [`super::live_relay`]); unset with one server.
    relay: Arc<std::sync::OnceLock<mpsc::UnboundedSender<(RunId, LiveEvent)>>>,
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
        let relay = self.relay.get().cloned();
        let send = move |event: LiveEvent| {
            if let Some(relay) = &relay {
                let _ = relay.send((id, event.clone()));
            }
            // No viewer is not an error: the rows are simply not shown.
            let _ = out.send(event);
        };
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
                            send(LiveEvent::Samples(Arc::new(std::mem::take(&mut batch))));
                        }
                    }
                }
            }
            if !batch.is_empty() {
                send(LiveEvent::Samples(Arc::new(batch)));
            }
        });
        (tx, batcher)
    }

    /// Rows of run `id` that a rig agent sent this server: to its viewers here, and relayed
    /// to the other replicas'.
    pub fn publish(&self, id: RunId, rows: Vec<Row>) {
        let event = LiveEvent::Samples(Arc::new(rows));
        if let Some(relay) = self.relay.get() {
            let _ = relay.send((id, event.clone()));
        }
        self.deliver(id, event);
    }

    /// An event of run `id` from elsewhere (relayed by another replica): to its viewers here,
    /// opening its channel on the first batch and closing it on the end.
    pub fn deliver(&self, id: RunId, event: LiveEvent) {
        let Ok(mut runs) = self.runs.lock() else {
            return;
        };
        if let LiveEvent::End(_) = event {
            if let Some(out) = runs.remove(&id) {
                let _ = out.send(event);
            }
            return;
        }
        let out = runs
            .entry(id)
            .or_insert_with(|| broadcast::channel(VIEWER_BACKLOG).0);
        let _ = out.send(event);
    }

    /// Relays this server's events to `relay` from now on (set once).
    pub fn relay_to(&self, relay: mpsc::UnboundedSender<(RunId, LiveEvent)>) {
        let _ = self.relay.set(relay);
    }

    /// A viewer of run `id`, if it is running.
    pub fn subscribe(&self, id: RunId) -> Option<broadcast::Receiver<LiveEvent>> {
        self.runs.lock().ok()?.get(&id).map(|s| s.subscribe())
    }

    /// Ends run `id`'s channel: viewers get `End(status)`.
    pub fn close(&self, id: RunId, status: &str) {
        if let Some(relay) = self.relay.get() {
            let _ = relay.send((id, LiveEvent::End(status.to_string())));
        }
        let sender = self.runs.lock().ok().and_then(|mut r| r.remove(&id));
        if let Some(s) = sender {
            let _ = s.send(LiveEvent::End(status.to_string()));
        }
    }
}
