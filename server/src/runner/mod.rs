//! The campaign queue: runs campaigns' runs on the rig, stores each result as it completes, and
//! shows running runs live.
//!
//! One semaphore of `workers` slots is the rig. A lockstep run takes one slot (lockstep runs are
//! independent, each its own DUT, so they share the cores); a real-time or serial run takes all
//! of them, so it runs alone: one clock, one port, no lockstep run stealing its core. The
//! semaphore is fair, so campaigns run in the order they were submitted.
//!
//! The loops are synchronous and run on blocking threads; they talk to the async side only
//! through their tap's bounded channels (`try_send`), so the HTTP side never blocks or jitters
//! them, and they never await the store.

pub mod live;
mod persist;
pub mod record;
mod sink;

use crate::rig::campaign;
use crate::rig::link::SerialDevices;
use crate::rig::lockstep::{RigError, RunResult};
use crate::rig::plan::PlannedRun;
use crate::store::{CampaignId, CampaignStatus, ChunkRecord, RunId, Store, StoreError};
use live::LiveHub;
use persist::persistently;
use sink::{CHUNK_BACKLOG, StoreSink};
use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Semaphore, mpsc};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// One run the queue will carry out: its stored id and its planned run.
pub type QueuedRun = (RunId, PlannedRun);

/// The queue. Cheap to clone.
#[derive(Clone)]
pub struct Runner {
    inner: Arc<Inner>,
}

struct Inner {
    store: Store,
    /// How a serial link's device is read: the config's allowlist.
    devices: SerialDevices,
    workers: u32,
    slots: Semaphore,
    cancels: Mutex<HashSet<CampaignId>>,
    /// Stop flags of the runs in progress, and whether each is exclusive (real time or serial).
    running: Mutex<HashMap<RunId, (Arc<AtomicBool>, bool)>>,
    live: LiveHub,
    shutdown: CancellationToken,
    tracker: TaskTracker,
    /// The host's real-time check, as `/api/health` shows it.
    host: Mutex<serde_json::Value>,
}

impl Runner {
    pub fn new(store: Store, workers: usize, devices: SerialDevices) -> Self {
        let workers = workers.clamp(1, 64) as u32;
        Self {
            inner: Arc::new(Inner {
                store,
                devices,
                workers,
                slots: Semaphore::new(workers as usize),
                cancels: Mutex::default(),
                running: Mutex::default(),
                live: LiveHub::default(),
                shutdown: CancellationToken::new(),
                tracker: TaskTracker::new(),
                host: Mutex::new(serde_json::json!({"status": "off"})),
            }),
        }
    }

    pub fn workers(&self) -> usize {
        self.inner.workers as usize
    }

    pub fn live(&self) -> &LiveHub {
        &self.inner.live
    }

    /// Completes when the server starts shutting down (SSE streams end on it).
    pub fn shutting_down(&self) -> tokio_util::sync::WaitForCancellationFuture<'_> {
        self.inner.shutdown.cancelled()
    }

    pub fn is_shutting_down(&self) -> bool {
        self.inner.shutdown.is_cancelled()
    }

    /// The host's real-time check: `{"status": "off" | "checking" | "failed", ...}`, or, once
    /// done, `"done"` with the report (`rig::host::HostReport`).
    pub fn host_report(&self) -> serde_json::Value {
        self.inner
            .host
            .lock()
            .map(|h| h.clone())
            .unwrap_or_default()
    }

    /// Checks what real-time runs can expect of this host (the bare timer of `wiprig
    /// check-host`, `seconds_per_rate` at each rate; 0 skips it), in the background. It holds
    /// every rig slot while it runs: a run beside it would disturb its figures, and it would
    /// disturb the run's timing.
    pub fn check_host(&self, seconds_per_rate: f64) {
        if seconds_per_rate <= 0.0 {
            return;
        }
        self.set_host(serde_json::json!({"status": "checking"}));
        let runner = self.clone();
        self.inner.tracker.spawn(async move {
            let Ok(_rig) = runner.inner.slots.acquire_many(runner.inner.workers).await else {
                return;
            };
            let check = tokio::task::spawn_blocking(move || {
                crate::rig::host::check(seconds_per_rate, &crate::rig::host::CHECK_RATES_HZ)
            });
            let report = match check.await {
                Ok(Ok(report)) => {
                    let mut v = serde_json::to_value(&report).unwrap_or_default();
                    v["status"] = "done".into();
                    eprintln!("wiprig: host check: {}", report.verdict.reason);
                    v
                }
                Ok(Err(e)) => serde_json::json!({"status": "failed", "error": e.to_string()}),
                Err(e) => serde_json::json!({"status": "failed", "error": e.to_string()}),
            };
            runner.set_host(report);
        });
    }

    fn set_host(&self, value: serde_json::Value) {
        if let Ok(mut h) = self.inner.host.lock() {
            *h = value;
        }
    }

    /// Queues campaign `id`'s runs (already stored as `queued`, in order).
    pub fn submit(&self, id: CampaignId, runs: Vec<QueuedRun>, exclusive: bool) {
        let parallel = if exclusive {
            1
        } else {
            (self.inner.workers as usize).min(runs.len()).max(1)
        };
        let runner = self.clone();
        self.inner
            .tracker
            .spawn(async move { runner.execute(id, runs, exclusive, parallel).await });
    }

    /// No further run of campaign `id` starts; runs in progress finish and are kept.
    pub fn cancel(&self, id: CampaignId) {
        if let Ok(mut c) = self.inner.cancels.lock() {
            c.insert(id);
        }
    }

    fn cancelled(&self, id: CampaignId) -> bool {
        self.is_shutting_down()
            || self
                .inner
                .cancels
                .lock()
                .map(|c| c.contains(&id))
                .unwrap_or(false)
    }

    /// Graceful shutdown: no run starts any more; real-time and serial runs stop now (stored
    /// `interrupted` with their data so far); lockstep runs get `grace` to finish, then stop
    /// too. Returns once every campaign task has stored what it has.
    pub async fn shutdown(&self, grace: Duration) {
        self.inner.shutdown.cancel();
        self.stop_runs(true);
        self.inner.tracker.close();
        if tokio::time::timeout(grace, self.inner.tracker.wait())
            .await
            .is_err()
        {
            self.stop_runs(false);
            self.inner.tracker.wait().await;
        }
    }

    fn stop_runs(&self, exclusive_only: bool) {
        if let Ok(running) = self.inner.running.lock() {
            for (stop, exclusive) in running.values() {
                if *exclusive || !exclusive_only {
                    stop.store(true, Ordering::Relaxed);
                }
            }
        }
    }

    async fn execute(
        &self,
        id: CampaignId,
        runs: Vec<QueuedRun>,
        exclusive: bool,
        parallel: usize,
    ) {
        let store = &self.inner.store;
        let what = format!("campaign {id}: status running");
        let started = persistently(
            &what,
            &self.inner.shutdown,
            StoreError::is_transient,
            || store.set_campaign_status(id, CampaignStatus::Running, None),
        );
        // Invalid: the campaign was cancelled before it began; its runs then start nothing.
        if let Err(e) = started.await
            && !matches!(e, StoreError::Invalid { .. })
        {
            eprintln!("wiprig: {what}: not stored: {e}");
        }
        let queue = Arc::new(Mutex::new(runs.into_iter()));
        let mut lanes = tokio::task::JoinSet::new();
        for _ in 0..parallel {
            let (runner, queue) = (self.clone(), queue.clone());
            lanes.spawn(async move { runner.lane(id, &queue, exclusive).await });
        }
        while lanes.join_next().await.is_some() {}
        let (end, error) = if self.is_shutting_down() {
            (CampaignStatus::Cancelled, Some("the server shut down"))
        } else if self.cancelled(id) {
            (CampaignStatus::Cancelled, None)
        } else {
            (CampaignStatus::Completed, None)
        };
        if end == CampaignStatus::Cancelled {
            let what = format!("campaign {id}: cancelling its queued runs");
            let done = persistently(
                &what,
                &self.inner.shutdown,
                StoreError::is_transient,
                || store.cancel_queued_runs(id),
            );
            self.log_failure(&what, done.await.map(|_| ()));
        }
        let what = format!("campaign {id}: status {end}");
        let done = persistently(
            &what,
            &self.inner.shutdown,
            StoreError::is_transient,
            || store.set_campaign_status(id, end, error),
        );
        self.log_failure(&what, done.await);
        if let Ok(mut c) = self.inner.cancels.lock() {
            c.remove(&id);
        }
    }

    /// Takes the campaign's next run while there is one, each on a rig slot.
    async fn lane(
        &self,
        id: CampaignId,
        queue: &Mutex<std::vec::IntoIter<QueuedRun>>,
        exclusive: bool,
    ) {
        let need = if exclusive { self.inner.workers } else { 1 };
        loop {
            if self.cancelled(id) {
                return;
            }
            let permit = tokio::select! {
                p = self.inner.slots.acquire_many(need) => match p {
                    Ok(p) => p,
                    Err(_) => return,
                },
                _ = self.inner.shutdown.cancelled() => return,
            };
            // Cancelled while waiting for the rig: start nothing.
            if self.cancelled(id) {
                return;
            }
            let next = queue.lock().map(|mut it| it.next()).unwrap_or(None);
            let Some((run_id, planned)) = next else {
                return;
            };
            self.run_one(run_id, planned, exclusive).await;
            drop(permit);
        }
    }

    /// Carries out one run: marks it running, runs it on a blocking thread with its taps, and
    /// stores the result (or the error).
    async fn run_one(&self, run_id: RunId, planned: PlannedRun, exclusive: bool) {
        let store = &self.inner.store;
        // Fails for good when the run was cancelled meanwhile: skip it.
        let what = format!("run {run_id}: status running");
        let marked = persistently(
            &what,
            &self.inner.shutdown,
            StoreError::is_transient,
            || store.mark_run_running(run_id),
        );
        if let Err(e) = marked.await {
            if !matches!(e, StoreError::Invalid { .. }) {
                eprintln!("wiprig: {what}: {e}; the run is not started");
            }
            return;
        }
        let stop = Arc::new(AtomicBool::new(false));
        if let Ok(mut running) = self.inner.running.lock() {
            running.insert(run_id, (stop.clone(), exclusive));
        }
        // A shutdown that began before the flag was registered still stops the run.
        if self.is_shutting_down() && exclusive {
            stop.store(true, Ordering::Relaxed);
        }
        let (live_tx, batcher) = self.inner.live.open(run_id);
        let (chunk_tx, chunk_rx) = mpsc::channel::<ChunkRecord>(CHUNK_BACKLOG);
        let (recycle_tx, recycle_rx) = std::sync::mpsc::channel();
        let writer = tokio::spawn(write_chunks(
            self.clone(),
            run_id,
            chunk_rx,
            recycle_tx,
            stop.clone(),
        ));
        let mut sink = StoreSink {
            live: live_tx,
            chunks: chunk_tx,
            recycled: recycle_rx,
            stop,
        };
        let devices = self.inner.devices.clone();
        let result =
            tokio::task::spawn_blocking(move || campaign::run(&planned, &devices, &mut sink)).await;
        // The sink's senders went with the run: the writer stores every chunk and ends; the
        // run's end goes in after its last chunk.
        let disk_full = writer.await.unwrap_or(None);
        let status = self.store_result(run_id, result, disk_full).await;
        let _ = batcher.await;
        self.inner.live.close(run_id, status);
        if let Ok(mut running) = self.inner.running.lock() {
            running.remove(&run_id);
        }
    }

    /// Stores a run's end, retrying while the storage fault passes (see [`persist`]), and
    /// says which status it got. `disk_full` is set when the chunk writer stopped the run
    /// because the disk was full: the result is then not attempted, and the run ends as
    /// `error` naming the disk.
    async fn store_result(
        &self,
        run_id: RunId,
        result: Result<Result<RunResult, RigError>, tokio::task::JoinError>,
        disk_full: Option<StoreError>,
    ) -> &'static str {
        let store = &self.inner.store;
        let shutdown = &self.inner.shutdown;
        let what = format!("run {run_id}: its end");
        let failure = match (result, disk_full) {
            (_, Some(full)) => format!("the run was stopped: {full}"),
            (Ok(Ok(r)), None) => {
                let stored = match record::run_record(&r) {
                    Ok(rec) => {
                        persistently(&what, shutdown, retry_result, || {
                            store.finish_run(run_id, &rec)
                        })
                        .await
                    }
                    Err(e) => Err(e),
                };
                match stored {
                    Ok(()) => return r.end.status(),
                    // A full disk is retried as the short error record below: the whole
                    // result will not fit, but the few bytes that say why may.
                    Err(e) => format!("cannot store the result: {e}"),
                }
            }
            (Ok(Err(e)), None) => e.to_string(),
            (Err(e), None) => format!("the run panicked: {e}"),
        };
        let stored = persistently(&what, shutdown, StoreError::is_transient, || {
            store.fail_run(run_id, &failure)
        })
        .await;
        self.log_failure(&what, stored);
        "error"
    }

    /// A write the queue could not make: always logged (its caller carries on).
    fn log_failure(&self, what: &str, result: Result<(), StoreError>) {
        if let Err(e) = result {
            eprintln!("wiprig: {what}: not stored: {e}");
        }
    }
}

/// Whether a failed attempt to store a whole result is tried again: not on a full disk (the
/// result will not fit; the run's end is then stored as the short error that says so).
fn retry_result(e: &StoreError) -> bool {
    e.is_transient() && !matches!(e, StoreError::Full(_))
}

/// Stores the chunks a run sends and hands their buffers back to the loop (so it never
/// allocates one). A chunk write that fails for a while is retried like every other write of
/// the queue ([`persist`]): the run's samples reach the store only as chunks, so none is
/// dropped. A full disk stops the run (`stop`): nothing more of it can be stored, and running
/// on would only hide that; the writer then takes no more chunks and returns that error.
async fn write_chunks(
    runner: Runner,
    run_id: RunId,
    mut chunks: mpsc::Receiver<ChunkRecord>,
    recycle: std::sync::mpsc::Sender<Vec<Vec<f64>>>,
    stop: Arc<AtomicBool>,
) -> Option<StoreError> {
    let store = &runner.inner.store;
    while let Some(first) = chunks.recv().await {
        // Whatever queued up meanwhile goes in the same transaction.
        let mut batch = vec![Arc::new(first)];
        while let Ok(more) = chunks.try_recv() {
            batch.push(Arc::new(more));
        }
        let what = match batch.as_slice() {
            [one] => format!("run {run_id}: series chunk {}", one.index),
            more => format!("run {run_id}: {} series chunks", more.len()),
        };
        let stored = persistently(&what, &runner.inner.shutdown, retry_result, || {
            store.append_chunks(run_id, batch.clone())
        })
        .await;
        match stored {
            Ok(()) => {}
            Err(e @ StoreError::Full(_)) => {
                eprintln!("wiprig: run {run_id}: stopped: {e}");
                stop.store(true, Ordering::Relaxed);
                return Some(e);
            }
            Err(e) => eprintln!("wiprig: {what}: not stored: {e}"),
        }
        for chunk in batch {
            if let Ok(chunk) = Arc::try_unwrap(chunk) {
                let _ = recycle.send(chunk.columns);
            }
        }
    }
    None
}
