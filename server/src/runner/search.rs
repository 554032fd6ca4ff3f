//! Driving the worst-case searches submitted to the API. A search campaign has no runs until
//! its driver asks for them: every replica's upkeep takes a search no live driver holds
//! ([`Store::claim_search`]), and runs the rig's seeded search on a blocking thread with
//! [`QueuedRuns`] as its evaluator. Each batch of points becomes runs in the database's queue
//! (so this server's workers, other replicas' and the rig agents all take them, like any
//! campaign's), and the evaluator waits for them and reads back their stored robustness.
//!
//! A driver that dies leaves its lease to lapse; the next replica replays the search from its
//! seed. The points come out the same, so every evaluation already stored is read back instead
//! of run again, and the search goes on from where it was. Progress (evaluations, best so far,
//! history) is stored after every batch, so the dashboard plots convergence while it runs.

use super::Runner;
use crate::rig::plan::{Limits, Plan};
use crate::rig::search::{Evaluate, Evaluated, Point, SearchReport, SearchSpec};
use crate::rig::spec::CampaignSpec;
use crate::runner::record::PlanDocuments;
use crate::store::{CampaignId, CampaignStatus, RunStatus, StoreError};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

/// Searches one replica drives at once (driving is cheap: its runs are the queue's).
const MAX_DRIVEN: usize = 4;
/// How often a driver looks at its batch's runs when nothing woke it.
const BATCH_POLL: Duration = Duration::from_millis(100);

/// Why a driver stopped before the search's end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Halt {
    Cancelled,
    /// Another replica holds the search now (this one was cut off for longer than the lease).
    Lost,
    Shutdown,
    /// The database refused a read or write that may succeed later: the search is left for
    /// the next look (this replica's or another's), which replays it.
    Storage,
}

/// The progress a search stores after every batch, before its report replaces it.
pub fn initial_state(search: &SearchSpec, batch: usize) -> Value {
    json!({"phase": "queued", "method": search.method, "budget": search.budget,
           "batch": batch, "evaluations": 0, "falsified": false, "worst": null,
           "history": []})
}

impl Runner {
    /// Looks for searches to drive now rather than at the next upkeep (a search was stored).
    pub fn take_searches_now(&self) {
        let runner = self.clone();
        tokio::spawn(async move { runner.take_searches().await });
    }

    /// Takes the searches no live driver holds, up to [`MAX_DRIVEN`] at once (from the upkeep).
    pub(super) async fn take_searches(&self) {
        while !self.is_shutting_down()
            && self.inner.searches_driven.load(Ordering::SeqCst) < MAX_DRIVEN
        {
            let lease = self.inner.config.lease.as_millis() as i64;
            let Ok(Some(id)) = self
                .inner
                .store
                .claim_search(&self.inner.owner, lease)
                .await
            else {
                return;
            };
            self.inner.searches_driven.fetch_add(1, Ordering::SeqCst);
            let runner = self.clone();
            self.inner.tracker.spawn(async move {
                runner.drive_search(id).await;
                runner.inner.searches_driven.fetch_sub(1, Ordering::SeqCst);
            });
        }
    }

    /// Carries out search `id`, held by this replica, to its end (or until it is halted).
    async fn drive_search(&self, id: CampaignId) {
        let store = self.inner.store.clone();
        let owner = self.inner.owner.clone();
        let loaded = self.load_search(id).await;
        let (spec, search, scenario, batch) = match loaded {
            Ok(x) => x,
            Err(None) => {
                // The database refused the read: left for the next look.
                let _ = store.release_search(id, &owner).await;
                return;
            }
            Err(Some(e)) => {
                let state = json!({"phase": "failed"});
                let _ = store
                    .finish_search(id, &owner, CampaignStatus::Failed, &state, Some(&e))
                    .await;
                return;
            }
        };
        let halt = Arc::new(Mutex::new(None::<Halt>));
        let stop = CancellationToken::new();
        let renewal = tokio::spawn(self.clone().renew_search(id, halt.clone(), stop.clone()));
        let mut evaluator = QueuedRuns {
            runner: self.clone(),
            handle: tokio::runtime::Handle::current(),
            id,
            spec,
            scenario,
            budget: search.budget,
            batch,
            next: 0,
            worst: None,
            history: Vec::new(),
            halt: halt.clone(),
            stop: stop.clone(),
        };
        let outcome = tokio::task::spawn_blocking(move || {
            let result = crate::rig::search::run(&search, batch, &mut evaluator);
            (result, evaluator)
        })
        .await;
        renewal.abort();
        let Ok((result, evaluator)) = outcome else {
            let _ = store.release_search(id, &owner).await;
            return;
        };
        let halted = *halt.lock().unwrap_or_else(|e| e.into_inner());
        let (status, state, error) = match (result, halted) {
            (Ok(report), _) => (
                CampaignStatus::Completed,
                evaluator.report_state(&report),
                None,
            ),
            (Err(_), Some(Halt::Cancelled)) => (
                CampaignStatus::Cancelled,
                evaluator.progress("cancelled"),
                None,
            ),
            (Err(_), Some(Halt::Lost)) => return,
            (Err(_), Some(Halt::Shutdown | Halt::Storage)) => {
                let _ = store.release_search(id, &owner).await;
                return;
            }
            (Err(e), None) => (
                CampaignStatus::Failed,
                evaluator.progress("failed"),
                Some(e),
            ),
        };
        let what = format!("search {id}: its end");
        let done = super::persistently(
            &what,
            &self.inner.shutdown,
            StoreError::is_transient,
            || store.finish_search(id, &owner, status, &state, error.as_deref()),
        )
        .await;
        if let Err(e) = done {
            // Left running under a lease that lapses: the next driver replays it and ends it.
            eprintln!("wiprig: {what} not stored ({e}); another look will end it");
            let _ = store.release_search(id, &owner).await;
        }
        self.wake();
    }

    /// The search's campaign, its `search` section, its scenario and its batch size.
    async fn load_search(
        &self,
        id: CampaignId,
    ) -> Result<(CampaignSpec, SearchSpec, usize, usize), Option<String>> {
        let store = &self.inner.store;
        let row = (store.get_campaign(id).await.map_err(|_| None)?)
            .ok_or_else(|| Some("the campaign is gone".to_string()))?;
        let state = store.search_state(id).await.map_err(|_| None)?;
        let mut spec = CampaignSpec::parse(&row.spec.to_string())
            .map_err(|e| Some(format!("the campaign's spec does not plan here: {e}")))?;
        let search = (spec.search.take())
            .ok_or_else(|| Some("the campaign has no `search` section".to_string()))?;
        let scenario = search
            .validate(&spec, &Limits::default())
            .map_err(|e| Some(format!("the search does not plan here: {e}")))?;
        let batch = state
            .as_ref()
            .and_then(|s| s["batch"].as_u64())
            .unwrap_or(1)
            .max(1) as usize;
        Ok((spec, search, scenario, batch))
    }

    /// Renews the search's lease while it runs; sets the halt when cancel is asked for or the
    /// lease is found lost, or the server shuts down.
    async fn renew_search(
        self,
        id: CampaignId,
        halt: Arc<Mutex<Option<Halt>>>,
        stop: CancellationToken,
    ) {
        let lease = self.inner.config.lease;
        let mut failing_since: Option<tokio::time::Instant> = None;
        loop {
            tokio::select! {
                _ = tokio::time::sleep(super::renew_every(lease)) => {}
                _ = self.inner.shutdown.cancelled() => {
                    set_halt(&halt, &stop, Halt::Shutdown);
                    return;
                }
            }
            let renewal = (self.inner.store)
                .renew_search(id, &self.inner.owner, lease.as_millis() as i64)
                .await;
            match renewal {
                Ok(hold) if !hold.held => return set_halt(&halt, &stop, Halt::Lost),
                Ok(hold) if hold.cancelled => return set_halt(&halt, &stop, Halt::Cancelled),
                Ok(_) => failing_since = None,
                Err(_) => {
                    // Past the lease another replica may take it over: stop driving.
                    let since = *failing_since.get_or_insert_with(tokio::time::Instant::now);
                    if since.elapsed() >= lease {
                        return set_halt(&halt, &stop, Halt::Storage);
                    }
                }
            }
        }
    }
}

fn set_halt(halt: &Mutex<Option<Halt>>, stop: &CancellationToken, why: Halt) {
    let mut h = halt.lock().unwrap_or_else(|e| e.into_inner());
    h.get_or_insert(why);
    stop.cancel();
}

/// The search's evaluator: each batch of points becomes runs in the queue, and comes back as
/// their stored robustness. Called on a blocking thread; it blocks on the store's futures.
struct QueuedRuns {
    runner: Runner,
    handle: tokio::runtime::Handle,
    id: CampaignId,
    spec: CampaignSpec,
    scenario: usize,
    budget: u32,
    batch: usize,
    /// The ordinal of the next evaluation.
    next: u32,
    worst: Option<Evaluated>,
    history: Vec<(u32, f64)>,
    halt: Arc<Mutex<Option<Halt>>>,
    stop: CancellationToken,
}

impl Evaluate for QueuedRuns {
    fn evaluate(&mut self, points: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String> {
        let handle = self.handle.clone();
        let got = handle.block_on(self.evaluate_batch(points))?;
        let from = self.next;
        self.next += points.len() as u32;
        for (point, (robustness, run)) in points.iter().zip(&got) {
            if self
                .worst
                .as_ref()
                .is_none_or(|w| *robustness < w.robustness)
            {
                self.worst = Some(Evaluated {
                    point: point.iter().cloned().collect(),
                    robustness: *robustness,
                    run: *run,
                });
            }
        }
        // The convergence plot is the main search's: its first `budget` evaluations.
        if from < self.budget
            && let Some(w) = &self.worst
        {
            self.history
                .push((self.next.min(self.budget), w.robustness));
        }
        let state = self.progress("running");
        let store = self.runner.inner.store.clone();
        let owner = self.runner.inner.owner.clone();
        // Progress is for watching: a refused write is made good by the next batch's.
        let _ = handle.block_on(store.save_search_state(self.id, &owner, &state));
        Ok(got)
    }
}

impl QueuedRuns {
    fn halted(&self, why: Halt) -> String {
        set_halt(&self.halt, &self.stop, why);
        format!("the search stopped ({why:?})")
    }

    fn progress(&self, phase: &str) -> Value {
        json!({"phase": phase, "budget": self.budget, "batch": self.batch,
               "evaluations": self.next,
               "falsified": self.worst.as_ref().is_some_and(|w| w.robustness < 0.0),
               "worst": self.worst, "history": self.history})
    }

    /// The report as the API serves it: the CLI's JSON (with the campaign and the scenario, so
    /// `wiprig run --from-search` replays a case of it) and the phase.
    fn report_state(&self, report: &SearchReport) -> Value {
        let mut state = serde_json::to_value(report).unwrap_or_else(|_| json!({}));
        state["phase"] = "done".into();
        state["batch"] = self.batch.into();
        state["budget"] = self.budget.into();
        state["scenario"] = self.scenario.into();
        state
    }

    async fn evaluate_batch(&self, points: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String> {
        if let Some(why) = *self.halt.lock().unwrap_or_else(|e| e.into_inner()) {
            return Err(self.halted(why));
        }
        let store = &self.runner.inner.store;
        let from = self.next;
        let to = from + points.len() as u32;
        let mut plan = Plan::at_points(&self.spec, self.scenario, points, &Limits::default())
            .map_err(|e| e.to_string())?;
        for (i, run) in plan.runs.iter_mut().enumerate() {
            run.ordinal = from + i as u32;
        }
        // What an earlier driver of this search stored already: read back, never run twice.
        let stored = match store.search_evaluations(self.id, from, to).await {
            Ok(s) => s,
            Err(e) => return Err(self.storage(e)),
        };
        let stored: BTreeMap<u32, _> = stored.into_iter().map(|e| (e.ordinal, e)).collect();
        for run in &plan.runs {
            if let Some(e) = stored.get(&run.ordinal)
                && e.sweep_values != run.values
            {
                return Err(format!(
                    "evaluation {}: the stored run {} is at {:?}, the replayed search asks for \
                     {:?} (was the server changed mid-search?)",
                    run.ordinal, e.run, e.sweep_values, run.values
                ));
            }
        }
        let missing = Plan {
            spec: plan.spec.clone(),
            runs: (plan.runs.iter())
                .filter(|r| !stored.contains_key(&r.ordinal))
                .cloned()
                .collect(),
        };
        if !missing.runs.is_empty() {
            let documents = PlanDocuments::of(&missing).map_err(|e| e.to_string())?;
            let owner = &self.runner.inner.owner;
            match (store.add_search_runs(self.id, owner, &documents.runs(&missing))).await {
                Ok(_) => self.runner.wake(),
                Err(StoreError::Invalid { .. }) => {
                    // Cancelled, or taken over: the renewal says which.
                    let hold = store
                        .renew_search(
                            self.id,
                            owner,
                            self.runner.inner.config.lease.as_millis() as i64,
                        )
                        .await;
                    return Err(self.halted(match hold {
                        Ok(h) if h.cancelled => Halt::Cancelled,
                        Ok(h) if !h.held => Halt::Lost,
                        _ => Halt::Storage,
                    }));
                }
                Err(StoreError::Full(e)) => return Err(format!("the disk is full: {e}")),
                Err(e) => return Err(self.storage(e)),
            }
        }
        let mut changes = self.runner.queue_changes();
        loop {
            let rows = match store.search_evaluations(self.id, from, to).await {
                Ok(rows) => rows,
                Err(e) => return Err(self.storage(e)),
            };
            if rows.len() == points.len() && rows.iter().all(|r| r.status.is_terminal()) {
                // Only a cancel (or the search's own end) cancels a search's runs.
                if rows.iter().any(|r| r.status == RunStatus::Cancelled) {
                    return Err(self.halted(Halt::Cancelled));
                }
                return rows
                    .iter()
                    .zip(&plan.runs)
                    .map(|(r, p)| outcome(r, &p.label))
                    .collect();
            }
            tokio::select! {
                _ = changes.changed() => {}
                _ = tokio::time::sleep(BATCH_POLL) => {}
                _ = self.stop.cancelled() => {
                    let why = (*self.halt.lock().unwrap_or_else(|e| e.into_inner()))
                        .unwrap_or(Halt::Shutdown);
                    return Err(self.halted(why));
                }
            }
        }
    }

    fn storage(&self, e: StoreError) -> String {
        eprintln!("wiprig: search {}: {e}; left for the next look", self.id);
        self.halted(Halt::Storage)
    }
}

/// An evaluation's robustness and run, or why it gave none.
fn outcome(
    row: &crate::store::SearchEvaluation,
    label: &str,
) -> Result<(f64, Option<i64>), String> {
    match (row.status, row.robustness) {
        (RunStatus::Completed, Some(r)) => Ok((r, Some(row.run))),
        (status, _) => Err(format!(
            "evaluation {} ({label}): run {} ended {status}{}",
            row.ordinal,
            row.run,
            row.error
                .as_deref()
                .map(|e| format!(": {e}"))
                .unwrap_or_default()
        )),
    }
}
