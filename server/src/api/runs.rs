//! `/api/runs/{id}`: a run's record (metrics, criteria, timing, firmware), its series with
//! server-side decimation that keeps peaks, and the full-rate CSV.

use super::openapi::ErrorBody;
use super::series_cache::SeriesKey;
use super::{ApiError, AppState};
use crate::rig::series::CHANNELS;
use crate::store::RunId;
use axum::body::Bytes;
use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::BTreeMap;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/runs/{id}", get(get_one))
        .route("/runs/{id}/series", get(series))
        .route("/runs/{id}/series.csv", get(series_csv))
}

/// The run a path names: 400 for an id that is not a number.
pub(super) fn run_id(id: &str) -> Result<RunId, ApiError> {
    id.parse()
        .map_err(|_| ApiError::bad_request("id", format!("`{id}` is not a run id")))
}

#[utoipa::path(get, path = "/api/runs/{id}", tag = "runs",
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, description = "The run: status, verdict, metrics, timing, firmware, exact spec and seed; and its criteria verdicts", body = Object),
              (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody)))]
pub(super) async fn get_one(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let id = run_id(&id)?;
    let run = state
        .store
        .get_run(id)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))?;
    let verdicts = state.store.run_verdicts(id).await?;
    Ok(Json(json!({"run": run, "criteria": verdicts})))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(super) struct SeriesQuery {
    /// Comma-separated channel names (all when absent): t, phi, phi_dot, theta, theta_dot,
    /// theta_hat, fd_true, fd_hat, td_true, td_hat, voltage, phi_ref.
    channels: Option<String>,
    /// Window start, seconds of rig time.
    from: Option<f64>,
    /// Window end (exclusive), seconds.
    to: Option<f64>,
    /// Points per channel after min/max decimation (2..=100000, default 2000).
    max_points: Option<usize>,
}

/// Upper bound on points per channel a client may ask for (a browser draws a few thousand).
const MAX_POINTS: usize = 100_000;

fn channels_of(list: Option<&str>) -> Result<Vec<&'static str>, ApiError> {
    let Some(list) = list.filter(|s| !s.is_empty()) else {
        return Ok(CHANNELS.to_vec());
    };
    list.split(',')
        .map(|name| {
            CHANNELS
                .iter()
                .copied()
                .find(|c| *c == name)
                .ok_or_else(|| {
                    ApiError::bad_request(
                        "channels",
                        format!("unknown channel `{name}` (known: {})", CHANNELS.join(", ")),
                    )
                })
        })
        .collect()
}

/// Min/max decimation: each bucket of samples contributes its minimum and its maximum, in time
/// order, so a spike survives any zoom level (an average or a stride would drop it).
fn min_max(t: &[f64], v: &[f64], max_points: usize) -> (Vec<f64>, Vec<f64>) {
    if v.len() <= max_points {
        return (t.to_vec(), v.to_vec());
    }
    let buckets = (max_points / 2).max(1);
    let size = v.len().div_ceil(buckets);
    let (mut ot, mut ov) = (
        Vec::with_capacity(2 * buckets),
        Vec::with_capacity(2 * buckets),
    );
    for start in (0..v.len()).step_by(size) {
        let end = (start + size).min(v.len());
        let (mut lo, mut hi) = (start, start);
        for i in start..end {
            if v[i] < v[lo] {
                lo = i;
            }
            if v[i] > v[hi] {
                hi = i;
            }
        }
        for i in if lo <= hi { [lo, hi] } else { [hi, lo] } {
            ot.push(t[i]);
            ov.push(v[i]);
        }
    }
    (ot, ov)
}

#[utoipa::path(get, path = "/api/runs/{id}/series", tag = "runs",
    params(("id" = i64, Path, description = "Run id"), SeriesQuery),
    responses((status = 200, description = "Per channel `t` and `v` arrays, min/max-decimated so peaks survive; `samples` counts the full-rate samples in the window", body = Object),
              (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody)))]
pub(super) async fn series(
    State(state): State<AppState>,
    Path(id): Path<String>,
    query: Result<Query<SeriesQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let id = run_id(&id)?;
    let Query(q) = query.map_err(|e| ApiError::bad_request("query", e.body_text()))?;
    let channels = channels_of(q.channels.as_deref())?;
    for (name, v) in [("from", q.from), ("to", q.to)] {
        if v.is_some_and(|v| !v.is_finite()) {
            return Err(ApiError::bad_request(
                name,
                "must be a finite time in seconds",
            ));
        }
    }
    if let (Some(a), Some(b)) = (q.from, q.to)
        && a >= b
    {
        return Err(ApiError::bad_request("from", "must be before `to`"));
    }
    let max_points = q.max_points.unwrap_or(2000);
    if !(2..=MAX_POINTS).contains(&max_points) {
        return Err(ApiError::bad_request(
            "max_points",
            format!("must be in 2..={MAX_POINTS}"),
        ));
    }
    let run = state
        .store
        .get_run(id)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))?;
    let compute = || decimated(&state, id, channels.clone(), q.from, q.to, max_points);
    let body = if run.status.is_terminal() {
        let key = SeriesKey {
            run: id,
            channels: channels.clone(),
            from: q.from.map(f64::to_bits),
            to: q.to.map(f64::to_bits),
            max_points,
        };
        state.series_cache.get_or_try_insert(key, compute).await?
    } else {
        // Still running: the stored chunks grow, so nothing is cached.
        compute().await?
    };
    Ok(([(header::CONTENT_TYPE, "application/json")], body))
}

/// Reads the window and decimates each channel, as the response's JSON bytes. The decoding and
/// decimation are CPU work: off the async workers.
async fn decimated(
    state: &AppState,
    id: RunId,
    channels: Vec<&'static str>,
    from: Option<f64>,
    to: Option<f64>,
    max_points: usize,
) -> Result<Bytes, ApiError> {
    let mut wanted: Vec<&str> = channels.clone();
    if !wanted.contains(&"t") {
        wanted.push("t");
    }
    let data = state.store.read_series(id, &wanted, from, to).await?;
    tokio::task::spawn_blocking(move || {
        let t = data.get("t").map(Vec::as_slice).unwrap_or(&[]);
        let mut out = BTreeMap::new();
        for ch in channels.iter().filter(|c| **c != "t") {
            let v = data.get(*ch).map(Vec::as_slice).unwrap_or(&[]);
            let (dt, dv) = min_max(t, v, max_points);
            out.insert(*ch, json!({"t": dt, "v": dv}));
        }
        let body = json!({"run": id, "samples": t.len(), "decimated": t.len() > max_points, "channels": out});
        Bytes::from(body.to_string())
    })
    .await
    .map_err(|e| ApiError {
        status: axum::http::StatusCode::INTERNAL_SERVER_ERROR,
        code: "decimation",
        message: format!("decimation failed: {e}"),
        field: None,
    })
}

#[utoipa::path(get, path = "/api/runs/{id}/series.csv", tag = "runs",
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, description = "Every channel at full rate, one sample per line, a header row", content_type = "text/csv", body = String),
              (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody)))]
pub(super) async fn series_csv(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let id = run_id(&id)?;
    state
        .store
        .get_run(id)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))?;
    let data = state.store.read_series(id, &CHANNELS, None, None).await?;
    let columns: Vec<&[f64]> = CHANNELS.iter().map(|c| data[*c].as_slice()).collect();
    let csv = crate::rig::series::csv_of(&columns);
    Ok(([(header::CONTENT_TYPE, "text/csv")], csv))
}
