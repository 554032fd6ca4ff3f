//! `/api/runs/{id}`: a run's record (metrics, criteria, timing, firmware), its series with
//! server-side decimation that keeps peaks, and the full-rate CSV.

use super::openapi::ErrorBody;
use super::series_cache::SeriesKey;
use super::{ApiError, AppState};
use crate::rig::series::CHANNELS;
use crate::store::RunId;
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::BTreeMap;

/// The run a path names: 400 for an id that is not a number, 404 for an unknown one.
async fn run_by_id(state: &AppState, id: &str) -> Result<crate::store::RunRow, ApiError> {
    let id = run_id(id)?;
    state
        .store
        .get_run(id)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))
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
    let run = run_by_id(&state, &id).await?;
    let id = run.id;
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
    /// Points per channel after min/max decimation (2..=10000, default 2000).
    max_points: Option<usize>,
}

/// Upper bound on points per channel a client may ask for. A browser draws a few thousand (the
/// dashboard asks at most 4000) and min/max decimation keeps every peak at any count, so more
/// only makes responses bigger (10000 points of 11 channels are ~4 MB of JSON) and lets each
/// count be a cache entry of its own. Full rate is the CSV's job.
const MAX_POINTS: usize = 10_000;

/// A name from a request, shortened for an error message (a request may send kilobytes).
fn shown(name: &str) -> String {
    const MAX: usize = 32;
    match name.char_indices().nth(MAX) {
        Some((cut, _)) => format!("{}...", &name[..cut]),
        None => name.to_string(),
    }
}

/// The channels a request names, each known and named once, in [`CHANNELS`] order (the
/// response is keyed by name, so the order asked for changes nothing, and one order means one
/// cache entry). Each channel is decoded and decimated once per request: a repeated name would
/// multiply that work for nothing, so it is refused, as an unknown one is, at the first.
fn channels_of(list: Option<&str>) -> Result<Vec<&'static str>, ApiError> {
    let Some(list) = list.filter(|s| !s.is_empty()) else {
        return Ok(CHANNELS.to_vec());
    };
    let mut named = [false; CHANNELS.len()];
    for name in list.split(',') {
        let Some(i) = CHANNELS.iter().position(|c| *c == name) else {
            return Err(ApiError::bad_request(
                "channels",
                format!(
                    "unknown channel `{}` (known: {})",
                    shown(name),
                    CHANNELS.join(", ")
                ),
            ));
        };
        if named[i] {
            return Err(ApiError::bad_request(
                "channels",
                format!("`{name}` is named twice; name each channel once"),
            ));
        }
        named[i] = true;
    }
    Ok(CHANNELS
        .iter()
        .zip(named)
        .filter_map(|(c, n)| n.then_some(*c))
        .collect())
}

/// Min/max decimation: each bucket of samples contributes its minimum and its maximum, in time
/// order, so a spike survives any zoom level (an average or a stride would drop it). One pass
/// over the chunks' pieces as they were decoded (no whole-run column is built). Within a bucket
/// the first of equal extremes is kept, and NaN is never picked over a number.
fn min_max(t: &[Vec<f64>], v: &[Vec<f64>], max_points: usize) -> (Vec<f64>, Vec<f64>) {
    let n: usize = v.iter().map(Vec::len).sum();
    if n <= max_points {
        return (t.concat(), v.concat());
    }
    let buckets = (max_points / 2).max(1);
    let size = n.div_ceil(buckets);
    let (mut ot, mut ov) = (
        Vec::with_capacity(2 * buckets),
        Vec::with_capacity(2 * buckets),
    );
    let mut emit = |lo: (usize, f64, f64), hi: (usize, f64, f64)| {
        for (_, t, v) in if lo.0 <= hi.0 { [lo, hi] } else { [hi, lo] } {
            ot.push(t);
            ov.push(v);
        }
    };
    // (index, t, v) of the bucket's minimum and maximum so far.
    let (mut lo, mut hi) = ((0, 0.0, 0.0), (0, 0.0, 0.0));
    let mut filled = 0;
    let samples = t.iter().flatten().zip(v.iter().flatten());
    for (i, (&ts, &x)) in samples.enumerate() {
        if filled == 0 {
            (lo, hi) = ((i, ts, x), (i, ts, x));
        } else {
            if x < lo.2 {
                lo = (i, ts, x);
            }
            if x > hi.2 {
                hi = (i, ts, x);
            }
        }
        filled += 1;
        if filled == size {
            emit(lo, hi);
            filled = 0;
        }
    }
    if filled > 0 {
        emit(lo, hi);
    }
    (ot, ov)
}

/// The decimated series response (fields in the order `serde_json::json!` sorted them before:
/// the bytes did not change when the `Value` tree was dropped for speed).
#[derive(serde::Serialize)]
struct DecimatedBody<'a> {
    channels: BTreeMap<&'a str, TimeValues>,
    decimated: bool,
    run: RunId,
    samples: usize,
}

#[derive(serde::Serialize)]
struct TimeValues {
    t: Vec<f64>,
    v: Vec<f64>,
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
    // Decoding and decimating take every core: a few at a time, the rest wait their turn.
    let _slot = state.decode_slot().await;
    let data = state
        .store
        .read_series_pieces(id, &wanted, from, to)
        .await?;
    tokio::task::spawn_blocking(move || {
        let t = data.get("t").map(Vec::as_slice).unwrap_or(&[]);
        let samples = t.iter().map(Vec::len).sum::<usize>();
        let mut out = BTreeMap::new();
        for ch in channels.iter().filter(|c| **c != "t") {
            let v = data.get(*ch).map(Vec::as_slice).unwrap_or(&[]);
            let (t, v) = min_max(t, v, max_points);
            out.insert(*ch, TimeValues { t, v });
        }
        let body = DecimatedBody {
            channels: out,
            decimated: samples > max_points,
            run: id,
            samples,
        };
        // Only numbers (NaN as null) and strings: serializing cannot fail.
        Bytes::from(serde_json::to_vec(&body).expect("numbers and strings serialize"))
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
    responses((status = 200, description = "Every channel at full rate, one sample per line, a header row (streamed)", content_type = "text/csv", body = String),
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
    let windows = {
        let _slot = state.decode_slot().await;
        csv_windows(&state, id).await?
    };
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<Bytes, std::io::Error>>(1);
    tokio::spawn(async move {
        for (k, (from, to)) in windows.into_iter().enumerate() {
            let part = csv_part(&state, id, from, to, k == 0).await;
            if let Err(e) = &part {
                // The status line is long gone: the body ends without its last chunk, which
                // a client sees as an incomplete transfer. The reason goes to the log.
                eprintln!("wiprig: run {id}: CSV export stopped: {e}");
            }
            let failed = part.is_err();
            if tx.send(part.map_err(std::io::Error::other)).await.is_err() || failed {
                return;
            }
        }
    });
    let body = axum::body::Body::from_stream(tokio_stream::wrappers::ReceiverStream::new(rx));
    Ok(([(header::CONTENT_TYPE, "text/csv")], body))
}

#[utoipa::path(get, path = "/api/runs/{id}/series.mcap", tag = "runs",
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, description = "The run as an MCAP file (streamed, zstd chunks): every channel a topic `/wiprig/<channel>` of JSON messages `{\"value\": x}` with a jsonschema, log time = rig time in ns; `/wiprig/state` with every channel of a sample; `/wiprig/events` with stalls and DUT fault reports; the run's documents as metadata and JSON attachments. A run with no samples yet gives a valid file with every topic and no messages.", content_type = "application/octet-stream", body = Vec<u8>),
              (status = 400, description = "A malformed id; `error.field` names it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody),
              (status = 500, description = "A stored document of the run cannot be exported (`error.code` `export`)", body = ErrorBody)))]
pub(super) async fn series_mcap(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let run = run_by_id(&state, &id).await?;
    let id = run.id;
    let body = super::runs_mcap::stream(state, run).await?;
    // MCAP has no registered media type: a download of bytes, named for the run.
    let disposition = format!("attachment; filename=\"run-{id}.mcap\"");
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        body,
    ))
}

/// Chunks of the store per CSV part: ~2.5 MB of text, so an export holds a few parts in memory
/// however long the run (a whole 10 kHz, 600 s run would be ~1.4 GB of CSV).
const CSV_PART_CHUNKS: usize = 2;

/// The `[from, to)` windows of the CSV's parts: cut at chunk starts (so no chunk is decoded
/// twice), the first and last open so nothing before or after is missed (a running run's last
/// part includes what was stored since `t` was read).
pub(super) async fn csv_windows(
    state: &AppState,
    id: RunId,
) -> Result<Vec<(Option<f64>, Option<f64>)>, ApiError> {
    // Only `t`, one twelfth of the run, and only the chunks' first times are kept.
    let t = state
        .store
        .read_series_pieces(id, &["t"], None, None)
        .await?;
    let starts: Vec<f64> = t
        .get("t")
        .into_iter()
        .flatten()
        .step_by(CSV_PART_CHUNKS)
        .skip(1)
        .filter_map(|piece| piece.first().copied())
        .collect();
    let mut windows = Vec::with_capacity(starts.len() + 1);
    let mut from = None;
    for start in starts {
        windows.push((from, Some(start)));
        from = Some(start);
    }
    windows.push((from, None));
    Ok(windows)
}

/// One part of the CSV: the window's rows, with the header row if it is the first.
async fn csv_part(
    state: &AppState,
    id: RunId,
    from: Option<f64>,
    to: Option<f64>,
    first: bool,
) -> Result<Bytes, String> {
    let _slot = state.decode_slot().await;
    let data = state
        .store
        .read_series(id, &CHANNELS, from, to)
        .await
        .map_err(|e| e.to_string())?;
    tokio::task::spawn_blocking(move || {
        let columns: Vec<&[f64]> = CHANNELS.iter().map(|c| data[*c].as_slice()).collect();
        let csv = Bytes::from(crate::rig::series::csv_of(&columns));
        // `csv_of` writes the header row every time; the parts after the first go without.
        let header = if first {
            0
        } else {
            CHANNELS.join(",").len() + 1
        };
        csv.slice(header..)
    })
    .await
    .map_err(|e| format!("formatting failed: {e}"))
}

#[cfg(test)]
mod tests {
    use super::min_max;

    /// The decimation by index over one whole column (what `min_max` did before it streamed
    /// over pieces): the oracle.
    fn by_index(t: &[f64], v: &[f64], max_points: usize) -> (Vec<f64>, Vec<f64>) {
        if v.len() <= max_points {
            return (t.to_vec(), v.to_vec());
        }
        let size = v.len().div_ceil((max_points / 2).max(1));
        let (mut ot, mut ov) = (Vec::new(), Vec::new());
        for start in (0..v.len()).step_by(size) {
            let (mut lo, mut hi) = (start, start);
            for i in start..(start + size).min(v.len()) {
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

    #[test]
    fn pieces_decimate_like_one_column() {
        let mut x = 7u64;
        let mut rand = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for trial in 0..200 {
            let n = (rand() % 5000) as usize;
            let t: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
            // Plateaus (ties), spikes and the odd NaN.
            let v: Vec<f64> = (0..n)
                .map(|k| match rand() % 50 {
                    0 => f64::NAN,
                    1..=20 => (k / 37) as f64,
                    _ => (rand() % 1000) as f64 * 0.01 - 5.0,
                })
                .collect();
            let max_points = [1, 2, 3, 10, 999, 2000, 6000][trial % 7];
            // Cut both columns at the same random places, as chunks are.
            let mut cuts: Vec<usize> = (0..(rand() % 6))
                .map(|_| (rand() as usize) % (n + 1))
                .collect();
            cuts.extend([0, n]);
            cuts.sort_unstable();
            let split = |c: &[f64]| -> Vec<Vec<f64>> {
                cuts.windows(2).map(|w| c[w[0]..w[1]].to_vec()).collect()
            };
            let (want_t, want_v) = by_index(&t, &v, max_points);
            let (got_t, got_v) = min_max(&split(&t), &split(&v), max_points);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&got_t),
                bits(&want_t),
                "trial {trial}: n {n}, max {max_points}"
            );
            assert_eq!(
                bits(&got_v),
                bits(&want_v),
                "trial {trial}: n {n}, max {max_points}"
            );
        }
    }
}
