//! This server's part of the queue: the dispatcher that claims runs for the local workers, the
//! lease each local run renews while it runs, and the upkeep every replica does (lapsed leases,
//! campaigns to settle). Several replicas doing the upkeep at once is safe: each lapsed run is
//! taken by one of them (`FOR UPDATE SKIP LOCKED`), and settling is idempotent.

use super::sink::{CHUNK_BACKLOG, Stop, StopCause, StoreSink};
use super::{Runner, persistently, write_chunks};
use crate::rig::campaign;
use crate::rig::plan::{Limits, PlannedRun};
use crate::rig::spec::CampaignSpec;
use crate::store::{ChunkRecord, ClaimedRun, Claimer, RunId, StoreError};
use std::time::Duration;
use tokio::sync::mpsc;

/// How often an idle dispatcher (or an agent's long poll) looks at the queue when nothing woke
/// it: a campaign stored by another replica is seen within this.
pub const QUEUE_POLL: Duration = Duration::from_millis(200);
/// How often the upkeep looks for lapsed leases and campaigns to settle.
const UPKEEP_EVERY: Duration = Duration::from_millis(500);
/// Every how many upkeep rounds campaigns are settled regardless.
const SETTLE_EVERY_ROUNDS: u32 = 10;

/// A name for this process unlikely to repeat: its pid and start time.
pub(super) fn process_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{:x}-{:x}", std::process::id(), nanos)
}

/// A fresh session name for an agent's registration (its leases' holder is
/// `agent:NAME:SESSION`, so a restarted agent never reports for its former self).
pub fn new_session() -> String {
    process_id()
}

/// A lease's renewal period: a third of it, so two renewals may fail before it lapses.
pub fn renew_every(lease: Duration) -> Duration {
    (lease / 3).max(Duration::from_millis(50))
}

impl Runner {
    pub(super) fn start(&self) {
        if tokio::runtime::Handle::try_current().is_err() {
            return;
        }
        if self.workers() > 0 {
            let runner = self.clone();
            self.inner
                .tracker
                .spawn(async move { runner.dispatch().await });
        }
        if let Some(pool) = self.inner.store.postgres_pool() {
            super::live_relay::start(
                &self.inner.live,
                pool.clone(),
                self.inner.owner.clone(),
                self.inner.queue_changed.clone(),
            );
        }
        let runner = self.clone();
        // Not tracked: the upkeep has nothing to finish at shutdown.
        tokio::spawn(async move { runner.upkeep().await });
    }

    /// Claims runs while this server has a free slot, and runs each in its own task.
    async fn dispatch(&self) {
        let workers = self.workers() as u32;
        let mut changes = self.queue_changes();
        let devices = self.inner.config.device_names.clone();
        let mut last_error: Option<std::time::Instant> = None;
        loop {
            let permit = tokio::select! {
                p = self.inner.slots.acquire_many(1) => match p {
                    Ok(p) => p,
                    Err(_) => return,
                },
                _ = self.inner.shutdown.cancelled() => return,
            };
            // Idle: the slot just taken was the last one held.
            let idle = self.inner.slots.available_permits() as u32 + 1 == workers;
            let claimer = Claimer {
                owner: &self.inner.owner,
                rig: "local",
                tags: &[],
                devices: &devices,
                exclusive_ok: idle,
                lease_ms: self.inner.config.lease.as_millis() as i64,
            };
            match self.inner.store.claim_run(&claimer).await {
                Ok(Some(run)) => {
                    let rest = if run.exclusive && workers > 1 {
                        // Idle was checked with the other slots free, and only this loop takes
                        // slots (the host check is done before anything is claimed).
                        match self.inner.slots.acquire_many(workers - 1).await {
                            Ok(p) => Some(p),
                            Err(_) => return,
                        }
                    } else {
                        None
                    };
                    permit.forget();
                    if let Some(rest) = rest {
                        rest.forget();
                    }
                    let runner = self.clone();
                    let need = if run.exclusive { workers } else { 1 };
                    self.inner.tracker.spawn(async move {
                        runner.run_claimed(run).await;
                        runner.inner.slots.add_permits(need as usize);
                        runner.wake();
                    });
                    continue;
                }
                Ok(None) => {}
                Err(e) => {
                    if last_error.is_none_or(|t| t.elapsed() > Duration::from_secs(30)) {
                        eprintln!("wiprig: queue: cannot claim a run: {e}; retrying");
                        last_error = Some(std::time::Instant::now());
                    }
                }
            }
            drop(permit);
            tokio::select! {
                _ = changes.changed() => {}
                _ = tokio::time::sleep(QUEUE_POLL) => {}
                _ = self.inner.shutdown.cancelled() => return,
            }
        }
    }

    /// Lapsed leases and campaigns to settle, twice a second, on every replica.
    async fn upkeep(&self) {
        let mut last_error: Option<std::time::Instant> = None;
        let mut round = 0u32;
        loop {
            let store = &self.inner.store;
            round = round.wrapping_add(1);
            // Campaigns settle when their last run ends; this catches one whose settling was
            // lost (a crash between the run's end and it), every few seconds.
            if round.is_multiple_of(SETTLE_EVERY_ROUNDS) {
                let _ = store.settle_campaigns().await;
            }
            // Searches whose driver died (or that none has taken yet).
            self.take_searches().await;
            match store.expire_leases(self.inner.config.max_attempts).await {
                Ok(expired) => {
                    for id in &expired.requeued {
                        eprintln!("wiprig: run {id}: its rig's lease lapsed; queued again");
                    }
                    for id in &expired.interrupted {
                        eprintln!("wiprig: run {id}: its rig's lease lapsed; interrupted");
                        self.inner.live.close(*id, "interrupted");
                    }
                    for id in &expired.given_up {
                        eprintln!("wiprig: run {id}: its rig's lease lapsed too often; error");
                        self.inner.live.close(*id, "error");
                    }
                    if !expired.requeued.is_empty() {
                        self.wake();
                    }
                }
                Err(e) => {
                    if last_error.is_none_or(|t| t.elapsed() > Duration::from_secs(30)) {
                        eprintln!("wiprig: queue upkeep: {e}; retrying");
                        last_error = Some(std::time::Instant::now());
                    }
                }
            }
            tokio::select! {
                _ = tokio::time::sleep(UPKEEP_EVERY) => {}
                _ = self.inner.shutdown.cancelled() => return,
            }
        }
    }

    /// Carries out a run claimed for this server: renews its lease while it runs, runs it on a
    /// blocking thread with its sink, and stores the result (or the error). A run whose lease
    /// was lost (this server was cut off from the database for longer than the lease) is
    /// stopped, and its result is not stored: the run belongs to whoever claimed it next.
    async fn run_claimed(&self, claimed: ClaimedRun) {
        let run_id = claimed.id;
        let exclusive = claimed.exclusive;
        let planned = match planned_run(&claimed) {
            Ok(p) => p,
            Err(e) => {
                let what = format!("run {run_id}: its end");
                let store = &self.inner.store;
                let stored = persistently(
                    &what,
                    &self.inner.shutdown,
                    StoreError::is_transient,
                    || store.fail_run_as(run_id, Some(&self.inner.owner), &e),
                )
                .await;
                self.log_failure(&what, stored);
                return;
            }
        };
        let lockstep = planned.spec().timing.mode == crate::rig::spec::TimingMode::Lockstep;
        let stop = Stop::default();
        if let Ok(mut running) = self.inner.running.lock() {
            running.insert(run_id, (stop.clone(), exclusive));
        }
        // A shutdown that began before the flag was registered still stops the run.
        if self.is_shutting_down() && exclusive {
            stop.request(StopCause::Shutdown);
        }
        let renewal = tokio::spawn(self.clone().renew(run_id, stop.clone(), exclusive));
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
            stop: stop.clone(),
        };
        let devices = self.inner.config.devices.clone();
        let result =
            tokio::task::spawn_blocking(move || campaign::run(&planned, &devices, &mut sink)).await;
        // The sink's senders went with the run: the writer stores every chunk and ends; the
        // run's end goes in after its last chunk.
        let disk_full = writer.await.unwrap_or(None);
        let status = if stop.cause() == Some(StopCause::LeaseLost) {
            eprintln!("wiprig: run {run_id}: its lease was lost; its result is not stored");
            "lost"
        } else if lockstep && stop.cause() == Some(StopCause::Shutdown) && stopped(&result) {
            // Stopped by the shutdown: deterministic, so it goes back in the queue whole.
            self.release(run_id).await
        } else {
            self.store_result(run_id, result, disk_full).await
        };
        renewal.abort();
        let _ = batcher.await;
        self.inner.live.close(run_id, status);
        if let Ok(mut running) = self.inner.running.lock() {
            running.remove(&run_id);
        }
    }

    /// Renews run `id`'s lease until aborted. When the lease is found gone (it lapsed and the
    /// run went to another rig) the run is stopped and marked `lost`. A renewal the database
    /// refuses (busy, full) is only retried: every other replica's writes fail the same way
    /// meanwhile, and should another one take the run anyway, this server's end of it is
    /// refused (it no longer holds the lease) rather than stored twice.
    async fn renew(self, id: RunId, stop: Stop, exclusive: bool) {
        let lease = self.inner.config.lease;
        let every = renew_every(lease);
        // When renewals began to fail, and whether that was logged.
        let mut failing: Option<(tokio::time::Instant, bool)> = None;
        loop {
            tokio::time::sleep(every).await;
            match self
                .inner
                .store
                .renew_lease(id, &self.inner.owner, lease.as_millis() as i64)
                .await
            {
                Ok(renewal) if renewal.held => {
                    failing = None;
                    // Cancel stops a run that has the rig to itself (a real-time run may
                    // take an hour); a lockstep run finishes, in well under a second.
                    if renewal.cancelled && exclusive {
                        stop.request(StopCause::Cancelled);
                    }
                }
                Ok(_) => break,
                Err(e) => {
                    // The write that failed is logged where it matters (the run's chunks and
                    // end); the lease only once it may have lapsed for others to see.
                    let (since, logged) =
                        failing.get_or_insert((tokio::time::Instant::now(), false));
                    if !*logged && since.elapsed() >= lease {
                        eprintln!(
                            "wiprig: run {id}: lease not renewed for {lease:?} ({e}); another rig \
                             may take the run, and this one's end would then be refused"
                        );
                        *logged = true;
                    }
                }
            }
        }
        stop.request(StopCause::LeaseLost);
    }

    /// Puts a lockstep run this server stopped back in the queue; its status as the live view
    /// ends on.
    async fn release(&self, id: RunId) -> &'static str {
        let what = format!("run {id}: back in the queue");
        let store = &self.inner.store;
        let done = persistently(
            &what,
            &self.inner.shutdown,
            StoreError::is_transient,
            || store.release_run(id, &self.inner.owner),
        )
        .await;
        self.log_failure(&what, done);
        "queued"
    }
}

/// Whether a run ended because it was stopped (rather than completing or losing its link).
fn stopped(
    result: &Result<
        Result<crate::rig::lockstep::RunResult, crate::rig::lockstep::RigError>,
        tokio::task::JoinError,
    >,
) -> bool {
    matches!(result, Ok(Ok(r)) if matches!(r.end, crate::rig::result::RunEnd::Interrupted { .. }))
}

/// The planned run a claimed run carries, or why it cannot run (its spec did not parse or
/// plan here: a server or agent of another version).
pub fn planned_run(claimed: &ClaimedRun) -> Result<PlannedRun, String> {
    let spec = CampaignSpec::parse(&claimed.run_spec.to_string())
        .map_err(|e| format!("the run's spec does not plan here: {e}"))?;
    PlannedRun::from_run_spec(
        spec,
        claimed.ordinal,
        claimed.label.clone(),
        &Limits::default(),
    )
    .map_err(|e| format!("the run's spec does not plan here: {e}"))
}
