//! `/api/runs/{id}`: a run's record (metrics, criteria, timing, firmware), its series with
//! server-side decimation that keeps peaks, and the full-rate CSV.

use super::{ApiError, AppState};
use crate::rig::series::CHANNELS;
use crate::store::RunId;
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

fn run_id(id: &str) -> Result<RunId, ApiError> {
    id.parse()
        .map_err(|_| ApiError::bad_request("id", format!("`{id}` is not a run id")))
}

async fn get_one(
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

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SeriesQuery {
    channels: Option<String>,
    from: Option<f64>,
    to: Option<f64>,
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

async fn series(
    State(state): State<AppState>,
    Path(id): Path<String>,
    query: Result<Query<SeriesQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<Value>, ApiError> {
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
    state
        .store
        .get_run(id)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))?;
    let mut wanted: Vec<&str> = channels.clone();
    if !wanted.contains(&"t") {
        wanted.push("t");
    }
    let data = state.store.read_series(id, &wanted, q.from, q.to).await?;
    let t = data.get("t").cloned().unwrap_or_default();
    let mut out = BTreeMap::new();
    for ch in channels.iter().filter(|c| **c != "t") {
        let v = data.get(*ch).map(Vec::as_slice).unwrap_or(&[]);
        let (dt, dv) = min_max(&t, v, max_points);
        out.insert(*ch, json!({"t": dt, "v": dv}));
    }
    Ok(Json(
        json!({"run": id, "samples": t.len(), "decimated": t.len() > max_points, "channels": out}),
    ))
}

async fn series_csv(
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
