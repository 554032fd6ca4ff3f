//! The server's own rig workers, and the queue's upkeep. The queue itself is in the database
//! ([`crate::store::Store::claim_run`]): campaigns are stored with their runs `queued`, and
//! every worker (this server's, another replica's, a rig agent's) claims its next run there
//! under a lease it renews. So any replica accepts a campaign, and whoever is free runs it.
//!
//! One semaphore of `workers` slots is this server's rig. A lockstep run takes one slot
//! (lockstep runs are independent, each its own DUT, so they share the cores); a real-time or
//! serial run takes all of them, so it runs alone: one clock, one port, no lockstep run
//! stealing its core. `workers = 0` makes the server a pure coordinator that runs nothing.
//!
//! The loops are synchronous and run on blocking threads; they talk to the async side only
//! through their sink's bounded channels (`try_send`), so the HTTP side never blocks or jitters
//! them, and they never await the store.

mod dispatch;
pub mod live;
mod live_relay;
mod persist;
pub mod record;
pub mod search;
pub mod sink;

use crate::rig::link::SerialDevices;
use crate::rig::lockstep::{RigError, RunResult};
use crate::store::{ChunkRecord, RunId, Store, StoreError};
pub use dispatch::{QUEUE_POLL, new_session, planned_run, renew_every};
use live::LiveHub;
use persist::persistently;
use sink::{Stop, StopCause};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Semaphore, mpsc, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// How the server takes part in the queue.
#[derive(Debug, Clone)]
pub struct RunnerConfig {
    /// Runs at once on this server (0: none, a coordinator).
    pub workers: usize,
    /// How a serial link's device is read: the config's allowlist.
    pub devices: SerialDevices,
    /// The allowlist's names (the devices this server may be handed runs for).
    pub device_names: Vec<String>,
    /// How long a claimed run's lease lasts without renewal.
    pub lease: Duration,
    /// Times a lockstep run is handed out before a lapsed lease gives it up.
    pub max_attempts: u32,
}

/// The server's rig workers and the queue's upkeep. Cheap to clone.
#[derive(Clone)]
pub struct Runner {
    inner: Arc<Inner>,
}

struct Inner {
    store: Store,
    config: RunnerConfig,
    /// This process's identity as a lease holder: `replica:ID`, new at every start.
    owner: String,
    slots: Semaphore,
    /// Stop flags of the runs in progress here, and whether each is exclusive (real time or
    /// serial).
    running: Mutex<HashMap<RunId, (Stop, bool)>>,
    live: LiveHub,
    /// Bumped whenever the queue may have work (a campaign stored, a run ended here): the
    /// dispatcher and agents' long polls wake on it instead of waiting for their next poll.
    queue_changed: watch::Sender<u64>,
    shutdown: CancellationToken,
    tracker: TaskTracker,
    /// The host's real-time check, as `/api/health` shows it.
    host: Mutex<serde_json::Value>,
    /// Searches this replica drives now (see [`search`]).
    searches_driven: std::sync::atomic::AtomicUsize,
}

impl Runner {
    /// The runner; its dispatcher and the queue's upkeep start at once (on the current tokio
    /// runtime).
    pub fn new(store: Store, config: RunnerConfig) -> Self {
        let workers = config.workers.min(64);
        let runner = Self {
            inner: Arc::new(Inner {
                store,
                owner: format!("replica:{}", dispatch::process_id()),
                slots: Semaphore::new(workers),
                config: RunnerConfig { workers, ..config },
                running: Mutex::default(),
                live: LiveHub::default(),
                queue_changed: watch::Sender::new(0),
                shutdown: CancellationToken::new(),
                tracker: TaskTracker::new(),
                host: Mutex::new(serde_json::json!({"status": "off"})),
                searches_driven: Default::default(),
            }),
        };
        runner.start();
        runner
    }

    pub fn workers(&self) -> usize {
        self.inner.config.workers
    }

    pub fn store(&self) -> &Store {
        &self.inner.store
    }

    pub fn config(&self) -> &RunnerConfig {
        &self.inner.config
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

    /// This process's identity as a lease holder.
    pub fn owner(&self) -> &str {
        &self.inner.owner
    }

    /// The queue may have work: wakes the dispatcher and the agents waiting for a run.
    pub fn wake(&self) {
        self.inner
            .queue_changed
            .send_modify(|n| *n = n.wrapping_add(1));
        // On PostgreSQL every other replica too (their workers and agents' long polls).
        if let Some(pool) = self.inner.store.postgres_pool()
            && tokio::runtime::Handle::try_current().is_ok()
        {
            let (pool, origin) = (pool.clone(), self.inner.owner.clone());
            tokio::spawn(async move { live_relay::announce_work(&pool, &origin).await });
        }
    }

    /// A receiver that sees [`Runner::wake`].
    pub fn queue_changes(&self) -> watch::Receiver<u64> {
        self.inner.queue_changed.subscribe()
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
        let workers = self.workers() as u32;
        self.inner.tracker.spawn(async move {
            let Ok(_rig) = runner.inner.slots.acquire_many(workers).await else {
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

    /// Graceful shutdown: no run starts here any more; real-time and serial runs stop now
    /// (stored `interrupted` with their data so far); lockstep runs get `grace` to finish, then
    /// stop and go back in the queue for another worker (or this server's next start). Returns
    /// once every run task has stored what it has.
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
                    stop.request(StopCause::Shutdown);
                }
            }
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
                            store.finish_run_as(run_id, Some(&self.inner.owner), &rec)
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
            store.fail_run_as(run_id, Some(&self.inner.owner), &failure)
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
    stop: Stop,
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
                stop.request(StopCause::DiskFull);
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
