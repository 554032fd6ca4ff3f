//! `GET /api/runs/{id}/series.mcap`: a run as an MCAP file (`docs/mcap.md`), streamed.
//!
//! The store is read in the CSV's windows (a few chunks at a time, each under a decode slot),
//! each window encoded on the blocking pool into the writer, whose output is then sent to the
//! client; so an export holds one window of samples, one MCAP chunk (1 MiB before compression)
//! and one window's compressed bytes at a time, however long the run. A decode slot is never
//! held while the client is slow to read: the bytes are sent after the slot is given back.

use super::runs::csv_windows;
use super::{ApiError, AppState};
use crate::rig::export::mcap::{McapExport, NoSeek};
use crate::rig::export::{RunDocuments, events_from_json};
use crate::rig::series::CHANNELS;
use crate::store::{RunId, RunRow};
use axum::body::Bytes;
use axum::http::StatusCode;
use serde_json::Value;
use std::io::Write;
use std::sync::{Arc, Mutex, PoisonError};

/// The MCAP writer's output: bytes wait here until the async side sends them.
#[derive(Clone, Default)]
struct Pending(Arc<Mutex<Vec<u8>>>);

impl Pending {
    fn take(&self) -> Vec<u8> {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(PoisonError::into_inner))
    }
}

impl Write for Pending {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        let mut pending = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        pending.extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

type Export = McapExport<NoSeek<Pending>>;
type Body = tokio::sync::mpsc::Sender<Result<Bytes, std::io::Error>>;

fn failed(message: String) -> ApiError {
    ApiError {
        status: StatusCode::INTERNAL_SERVER_ERROR,
        code: "export",
        message,
        field: None,
    }
}

/// What the file says of the run besides its samples, from its stored documents. A stored
/// document of the wrong shape is the server's fault (500), named by its field.
async fn documents(state: &AppState, run: &RunRow) -> Result<RunDocuments, ApiError> {
    let verdicts = state.store.run_verdicts(run.id).await?;
    let campaign = state.store.get_campaign(run.campaign_id).await?;
    let name = match campaign {
        Some(c) => format!("{}/{}", c.name, run.label),
        None => run.label.clone(),
    };
    let json = |v: Result<Value, serde_json::Error>| v.map_err(|e| failed(e.to_string()));
    let events = events_from_json(run.budget.as_ref(), run.dut_reports.as_ref())
        .map_err(|e| failed(format!("run {}: {e}", run.id)))?;
    let extra = [
        ("budget", &run.budget),
        ("realtime", &run.realtime),
        ("host", &run.host),
        ("dut_reports", &run.dut_reports),
    ];
    Ok(RunDocuments {
        name,
        seed: run.seed,
        status: json(serde_json::to_value(run.status))?
            .as_str()
            .unwrap_or_default()
            .to_string(),
        verdict: run.verdict.map(str::to_string),
        spec: run.run_spec.clone(),
        criteria: json(serde_json::to_value(&verdicts))?,
        firmware: json(serde_json::to_value(&run.firmware))?,
        timing: run.timing.clone().unwrap_or(Value::Null),
        metrics: run.metrics.clone().unwrap_or(Value::Null),
        end: run.end.clone().unwrap_or(Value::Null),
        extra: (extra.into_iter())
            .filter_map(|(n, v)| v.clone().map(|v| (n.to_string(), v)))
            .collect(),
        events,
    })
}

/// The body of run `run`'s MCAP file, as a stream; its documents are read before the status
/// line goes out, so a run whose documents cannot be read is an error status, not a cut body.
pub(super) async fn stream(state: AppState, run: RunRow) -> Result<axum::body::Body, ApiError> {
    let docs = documents(&state, &run).await?;
    let windows = {
        let _slot = state.decode_slot().await;
        csv_windows(&state, run.id).await?
    };
    let pending = Pending::default();
    let out = pending.clone();
    let export = tokio::task::spawn_blocking(move || Export::streaming(out, &docs))
        .await
        .map_err(|e| failed(format!("export failed: {e}")))?
        .map_err(|e| failed(e.to_string()))?;
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<Bytes, std::io::Error>>(2);
    let id = run.id;
    tokio::spawn(async move {
        if let Err(e) = write_all(&state, id, export, &pending, windows, &tx).await {
            // The status line is long gone: the body ends without its last chunk, which a
            // client sees as an incomplete transfer. The reason goes to the log.
            eprintln!("wiprig: run {id}: MCAP export stopped: {e}");
            let _ = tx.send(Err(std::io::Error::other(e))).await;
        }
    });
    Ok(axum::body::Body::from_stream(
        tokio_stream::wrappers::ReceiverStream::new(rx),
    ))
}

/// Sends what the writer wrote so far; false when the client went away.
async fn send(pending: &Pending, tx: &Body) -> bool {
    let bytes = pending.take();
    bytes.is_empty() || tx.send(Ok(Bytes::from(bytes))).await.is_ok()
}

async fn write_all(
    state: &AppState,
    id: RunId,
    mut export: Export,
    pending: &Pending,
    windows: Vec<(Option<f64>, Option<f64>)>,
    tx: &Body,
) -> Result<(), String> {
    for (from, to) in windows {
        if !send(pending, tx).await {
            return Ok(());
        }
        let _slot = state.decode_slot().await;
        let data =
            (state.store.read_series(id, &CHANNELS, from, to).await).map_err(|e| e.to_string())?;
        export = tokio::task::spawn_blocking(move || {
            let columns: Vec<&[f64]> = (CHANNELS.iter())
                .map(|c| data.get(*c).map(Vec::as_slice).unwrap_or(&[]))
                .collect();
            export.write_columns(&columns).map(|()| export)
        })
        .await
        .map_err(|e| format!("encoding failed: {e}"))?
        .map_err(|e| e.to_string())?;
    }
    tokio::task::spawn_blocking(move || export.finish())
        .await
        .map_err(|e| format!("encoding failed: {e}"))?
        .map_err(|e| e.to_string())?;
    send(pending, tx).await;
    Ok(())
}
