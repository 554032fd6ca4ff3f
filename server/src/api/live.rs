//! `GET /api/runs/{id}/live`: Server-Sent Events of a run while it runs.
//!
//! Events: `status` (`{"status"}`) first; `samples` (`{"channels": [...], "rows": [[...], ...]}`)
//! about five times a second, the rows decimated to 50 per second of rig time; `lagged`
//! (`{"skipped"}`) when this viewer fell behind and batches were skipped; `end` (`{"status"}`)
//! once the run is over, then the stream closes. A queued run is waited for; a finished run
//! answers `status` and `end` at once. The stream also ends when the server shuts down.

use super::openapi::ErrorBody;
use super::{ApiError, AppState};
use crate::rig::series::CHANNELS;
use crate::runner::live::LiveEvent;
use crate::store::{RunId, RunStatus};
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::response::sse::{Event, KeepAlive, Sse};
use serde_json::json;
use std::convert::Infallible;
use std::time::Duration;
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;

/// How often a viewer of a queued run checks whether it has started (in memory, cheap).
const QUEUED_POLL: Duration = Duration::from_millis(200);
/// Every how many of those checks it also reads the run's status from the store (to see it
/// cancelled or failed before it started): a query per viewer every 200 ms would let a crowd
/// of viewers of a queued run load the database the runs write to. A run that starts and ends
/// between two checks is seen ended within a second.
const STORE_POLL_EVERY: u32 = 5;
/// How long a stream of a running run may go without an event before it asks the store
/// whether the run is still running.
const QUIET_CHECK: Duration = Duration::from_secs(2);

#[utoipa::path(get, path = "/api/runs/{id}/live", tag = "runs",
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, description = "Server-Sent Events: `status`, then `samples` ({channels, rows}, 50 rows per second of rig time) while it runs, `lagged` when this viewer fell behind, `end` ({status})", content_type = "text/event-stream", body = String),
              (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody),
              (status = 503, description = "As many streams as the server serves at once are open (`limits.max_live_streams`)", body = ErrorBody)))]
pub(super) async fn live(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let id = super::runs::run_id(&id)?;
    let run = state
        .store
        .get_run(id)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))?;
    // A stream holds its connection for the whole run: past the cap, refuse rather than let
    // viewers take every connection of the server.
    let slot = state
        .live_slots
        .clone()
        .try_acquire_owned()
        .map_err(|_| ApiError {
            status: StatusCode::SERVICE_UNAVAILABLE,
            code: "busy",
            message: format!(
                "{} live streams are open, as many as this server serves at once; try again later",
                state.config.limits.live_streams()
            ),
            field: None,
        })?;
    let (tx, rx) = mpsc::channel(16);
    let first = run.status;
    tokio::spawn(async move {
        let _slot = slot;
        let runner = state.runner.clone();
        tokio::select! {
            _ = stream_run(&state, id, first, &tx) => {}
            _ = runner.shutting_down() => {
                let _ = tx.send(Ok(event("end", json!({"status": "server_shutting_down"})))).await;
            }
        }
    });
    Ok(Sse::new(ReceiverStream::new(rx)).keep_alive(KeepAlive::default()))
}

fn event(name: &str, data: serde_json::Value) -> Event {
    Event::default().event(name).data(data.to_string())
}

type Tx = mpsc::Sender<Result<Event, Infallible>>;

/// Feeds one viewer until the run ends or the viewer goes away (a failed send).
async fn stream_run(state: &AppState, id: RunId, first: RunStatus, tx: &Tx) {
    let send = |name: &str, data: serde_json::Value| {
        let e = event(name, data);
        async move { tx.send(Ok(e)).await.is_ok() }
    };
    if !send("status", json!({"status": first})).await {
        return;
    }
    let mut status = first;
    let mut polls = 0u32;
    let mut events = loop {
        // Subscribe before re-reading the status: a run that starts in between is not missed.
        if let Some(rx) = state.runner.live().subscribe(id) {
            break rx;
        }
        if status != RunStatus::Queued && status != RunStatus::Running {
            let _ = send("end", json!({"status": status})).await;
            return;
        }
        tokio::time::sleep(QUEUED_POLL).await;
        if tx.is_closed() {
            return;
        }
        polls += 1;
        if polls.is_multiple_of(STORE_POLL_EVERY) {
            match state.store.get_run(id).await {
                Ok(Some(run)) => status = run.status,
                _ => return,
            }
        }
    };
    loop {
        // A run carried out elsewhere whose end never arrives here (its replica died before
        // relaying it) is seen ended in the store: a quiet stream checks it every so often.
        let event = match tokio::time::timeout(QUIET_CHECK, events.recv()).await {
            Ok(event) => event,
            Err(_) => match state.store.get_run(id).await {
                Ok(Some(run)) if !matches!(run.status, RunStatus::Queued | RunStatus::Running) => {
                    let _ = send("end", json!({"status": run.status})).await;
                    return;
                }
                Ok(Some(_)) => continue,
                _ => return,
            },
        };
        match event {
            Ok(LiveEvent::Samples(rows)) => {
                let rows: Vec<&[f64]> = rows.iter().map(|r| r.0.as_slice()).collect();
                if !send("samples", json!({"channels": CHANNELS, "rows": rows})).await {
                    return;
                }
            }
            Ok(LiveEvent::End(end)) => {
                let _ = send("end", json!({"status": end})).await;
                return;
            }
            Err(broadcast::error::RecvError::Lagged(skipped)) => {
                if !send("lagged", json!({"skipped": skipped})).await {
                    return;
                }
            }
            Err(broadcast::error::RecvError::Closed) => {
                // Closed without an end event: the run's channel went away; say how it ended.
                let status = match state.store.get_run(id).await {
                    Ok(Some(run)) => json!(run.status),
                    _ => json!("unknown"),
                };
                let _ = send("end", json!({"status": status})).await;
                return;
            }
        }
    }
}
