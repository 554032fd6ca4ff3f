//! The rig agents' side of the API (`/api/agent/...`), authenticated with `agent_token` (never
//! the user token; see [`super::auth`]). An agent registers, then long-polls for a run it may
//! take, and reports on the run while it holds its lease: chunks of its series, live rows, lease
//! renewals and its end. Every report names the agent and the session its registration was
//! given (`X-Wiprig-Agent`, `X-Wiprig-Session`), which together are the lease's holder: a
//! report on a run whose lease the agent does not hold is a 403. Any replica serves any agent:
//! everything an agent's request needs is in the database.

use super::{ApiError, AppState};
use crate::rig::series::{CHANNELS, Row};
use crate::rig::spec::requires::check_tag;
use crate::store::{AgentInfo, ChunkRecord, Claimer, RunId, RunRecord};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Duration;

/// Who is reporting: the agent's name and its registration's session.
struct Agent {
    name: String,
    owner: String,
}

fn agent_of(headers: &HeaderMap) -> Result<Agent, ApiError> {
    let header = |name: &str| {
        headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .map(str::to_string)
            .ok_or_else(|| ApiError::bad_request(name, format!("the `{name}` header is missing")))
    };
    let name = header("x-wiprig-agent")?;
    let session = header("x-wiprig-session")?;
    check_tag(&name).map_err(|e| ApiError::bad_request("x-wiprig-agent", e))?;
    check_tag(&session).map_err(|e| ApiError::bad_request("x-wiprig-session", e))?;
    Ok(Agent {
        owner: format!("agent:{name}:{session}"),
        name,
    })
}

fn forbidden(message: String) -> ApiError {
    ApiError {
        status: StatusCode::FORBIDDEN,
        code: "forbidden",
        message,
        field: None,
    }
}

fn parse<T: serde::de::DeserializeOwned>(body: &Bytes) -> Result<T, ApiError> {
    serde_json::from_slice(body).map_err(|e| ApiError::bad_request("body", e.to_string()))
}

/// The lease check every report makes.
async fn require_lease(state: &AppState, id: RunId, agent: &Agent) -> Result<(), ApiError> {
    if state.store.holds_lease(id, &agent.owner).await? {
        Ok(())
    } else {
        Err(forbidden(format!(
            "agent `{}` does not hold run {id}'s lease",
            agent.name
        )))
    }
}

#[utoipa::path(post, path = "/api/agent/register", tag = "agents", security(("agent" = [])),
    responses((status = 200, description = "Registered: the session to report under, the lease, the poll and the series' channels", body = Object),
              (status = 400, description = "A bad name, tag or device; `error.field` names it", body = super::openapi::ErrorBody),
              (status = 401, description = "No or a wrong agent token", body = super::openapi::ErrorBody),
              (status = 409, description = "The agent's version differs from the server's", body = super::openapi::ErrorBody)))]
pub(super) async fn register(
    State(state): State<AppState>,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let info: AgentInfo = parse(&body)?;
    check_tag(&info.name).map_err(|e| ApiError::bad_request("name", e))?;
    crate::rig::spec::requires::validate("tags", &info.tags)
        .map_err(|e| ApiError::bad_request(e.field, e.reason))?;
    for (i, d) in info.devices.iter().enumerate() {
        check_tag(d).map_err(|e| ApiError::bad_request(format!("devices[{i}]"), e))?;
    }
    let version = env!("CARGO_PKG_VERSION");
    if info.version != version {
        // Another version may plan, run or record a run differently: its results would not
        // be this server's.
        return Err(ApiError {
            status: StatusCode::CONFLICT,
            code: "conflict",
            message: format!(
                "agent version {} differs from the server's {version}: run the same build",
                info.version
            ),
            field: Some("version".into()),
        });
    }
    state.store.register_agent(&info).await?;
    let fleet = &state.config.fleet;
    let session = crate::runner::new_session();
    eprintln!(
        "wiprig: agent `{}` registered (tags [{}], devices [{}])",
        info.name,
        info.tags.join(", "),
        info.devices.join(", ")
    );
    Ok(Json(json!({
        "session": session,
        "lease_s": fleet.lease_s,
        "poll_s": fleet.poll_s,
        "channels": CHANNELS,
    })))
}

#[utoipa::path(post, path = "/api/agent/claim", tag = "agents", security(("agent" = [])),
    responses((status = 200, description = "A run to carry out, under a lease: `{run: {id, run_spec, ...}}`", body = Object),
              (status = 204, description = "No run for this agent within the poll"),
              (status = 401, description = "No or a wrong agent token", body = super::openapi::ErrorBody),
              (status = 409, description = "The agent has not registered", body = super::openapi::ErrorBody)))]
pub(super) async fn claim(
    State(state): State<AppState>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let agent = agent_of(&headers)?;
    let registered = state
        .store
        .list_agents()
        .await?
        .into_iter()
        .find(|a| a.info.name == agent.name)
        .ok_or_else(|| ApiError {
            status: StatusCode::CONFLICT,
            code: "conflict",
            message: format!("agent `{}` has not registered", agent.name),
            field: Some("x-wiprig-agent".into()),
        })?;
    let lease_ms = (state.config.fleet.lease_s * 1000.0) as i64;
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(state.config.fleet.poll_s);
    let mut changes = state.runner.queue_changes();
    // A waiting agent is heard from once a second, not at every look at the queue (a write
    // each time).
    let mut touched: Option<tokio::time::Instant> = None;
    loop {
        if touched.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            state.store.touch_agent(&agent.name).await?;
            touched = Some(tokio::time::Instant::now());
        }
        let claimer = Claimer {
            owner: &agent.owner,
            rig: &agent.name,
            tags: &registered.info.tags,
            devices: &registered.info.devices,
            exclusive_ok: true,
            lease_ms,
        };
        if let Some(run) = state.store.claim_run(&claimer).await? {
            eprintln!("wiprig: run {}: to agent `{}`", run.id, agent.name);
            return Ok(Json(json!({"run": run})).into_response());
        }
        let now = tokio::time::Instant::now();
        if now >= deadline || state.runner.is_shutting_down() {
            return Ok(StatusCode::NO_CONTENT.into_response());
        }
        let wait = (deadline - now).min(crate::runner::QUEUE_POLL);
        tokio::select! {
            _ = changes.changed() => {}
            _ = tokio::time::sleep(wait) => {}
            _ = state.runner.shutting_down() => {}
        }
    }
}

#[utoipa::path(post, path = "/api/agent/runs/{id}/renew", tag = "agents", security(("agent" = [])),
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, description = "The lease is extended: `{held: true, cancel}`, `cancel` when the run's campaign was cancelled (a real-time or serial run then stops)", body = Object),
              (status = 401, description = "No or a wrong agent token", body = super::openapi::ErrorBody),
              (status = 403, description = "The agent does not hold this run's lease (it lapsed)", body = super::openapi::ErrorBody)))]
pub(super) async fn renew(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Json<Value>, ApiError> {
    let id = super::runs::run_id(&id)?;
    let agent = agent_of(&headers)?;
    let lease_ms = (state.config.fleet.lease_s * 1000.0) as i64;
    state.store.touch_agent(&agent.name).await?;
    let renewal = state.store.renew_lease(id, &agent.owner, lease_ms).await?;
    if !renewal.held {
        return Err(forbidden(format!(
            "agent `{}` does not hold run {id}'s lease",
            agent.name
        )));
    }
    // `cancel`: the run's campaign was cancelled; a run that has the rig to itself stops.
    Ok(Json(json!({"held": true, "cancel": renewal.cancelled})))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct ChunkParams {
    /// The chunk's index in the run.
    index: usize,
    /// Its first sample's index.
    first_sample: usize,
    /// Samples per channel.
    n: usize,
}

#[utoipa::path(post, path = "/api/agent/runs/{id}/chunk", tag = "agents", security(("agent" = [])),
    params(("id" = i64, Path, description = "Run id"), ChunkParams),
    request_body(content = String, content_type = "application/octet-stream", description = "Every channel of `/api/agent/register`'s `channels`, in order, `n` little-endian f64 each"),
    responses((status = 204, description = "Stored (again: chunks are idempotent)"),
              (status = 400, description = "A body of the wrong length; `error.field` names it", body = super::openapi::ErrorBody),
              (status = 401, description = "No or a wrong agent token", body = super::openapi::ErrorBody),
              (status = 403, description = "The agent does not hold this run's lease", body = super::openapi::ErrorBody)))]
pub(super) async fn chunk(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(params): Query<ChunkParams>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<StatusCode, ApiError> {
    let id = super::runs::run_id(&id)?;
    let agent = agent_of(&headers)?;
    let want = CHANNELS.len() * params.n * 8;
    if params.n == 0 || body.len() != want {
        return Err(ApiError::bad_request(
            "body",
            format!(
                "{} channels of n = {} f64 are {want} bytes, got {}",
                CHANNELS.len(),
                params.n,
                body.len()
            ),
        ));
    }
    require_lease(&state, id, &agent).await?;
    let columns = body
        .chunks_exact(params.n * 8)
        .map(|col| {
            col.chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
                .collect()
        })
        .collect();
    let chunk = ChunkRecord {
        index: params.index,
        first_sample: params.first_sample,
        channels: &CHANNELS,
        columns,
    };
    state.store.append_chunks(id, vec![Arc::new(chunk)]).await?;
    Ok(StatusCode::NO_CONTENT)
}

#[utoipa::path(post, path = "/api/agent/runs/{id}/live", tag = "agents", security(("agent" = [])),
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 204, description = "Sent to the run's viewers"),
              (status = 401, description = "No or a wrong agent token", body = super::openapi::ErrorBody),
              (status = 403, description = "The agent does not hold this run's lease", body = super::openapi::ErrorBody)))]
pub(super) async fn live(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<StatusCode, ApiError> {
    let id = super::runs::run_id(&id)?;
    let agent = agent_of(&headers)?;
    #[derive(Deserialize)]
    struct Rows {
        rows: Vec<[f64; CHANNELS.len()]>,
    }
    let rows: Rows = parse(&body)?;
    require_lease(&state, id, &agent).await?;
    let rows: Vec<Row> = rows.rows.into_iter().map(Row).collect();
    state.runner.live().publish(id, rows);
    Ok(StatusCode::NO_CONTENT)
}

/// How an agent's run ended: its record, or the error that says why there is none.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Finish {
    #[serde(default)]
    record: Option<RunRecord>,
    #[serde(default)]
    error: Option<String>,
}

#[utoipa::path(post, path = "/api/agent/runs/{id}/finish", tag = "agents", security(("agent" = [])),
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, description = "Stored (or already stored from an earlier send: the end is acknowledged again)", body = Object),
              (status = 400, description = "Neither or both of `record` and `error`", body = super::openapi::ErrorBody),
              (status = 401, description = "No or a wrong agent token", body = super::openapi::ErrorBody),
              (status = 403, description = "The agent does not hold this run's lease", body = super::openapi::ErrorBody)))]
pub(super) async fn finish(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let id = super::runs::run_id(&id)?;
    let agent = agent_of(&headers)?;
    let end: Finish = parse(&body)?;
    if state.store.ended_by(id, &agent.owner).await? {
        // A resend after a lost acknowledgement.
        return Ok(Json(json!({"id": id, "stored": true})));
    }
    require_lease(&state, id, &agent).await?;
    let status = match (&end.record, &end.error) {
        (Some(record), None) => {
            state
                .store
                .finish_run_as(id, Some(&agent.owner), record)
                .await?;
            record.status.as_str()
        }
        (None, Some(error)) => {
            state
                .store
                .fail_run_as(id, Some(&agent.owner), error)
                .await?;
            "error"
        }
        _ => {
            return Err(ApiError::bad_request(
                "body",
                "give exactly one of `record` and `error`",
            ));
        }
    };
    state.runner.live().close(id, status);
    state.runner.wake();
    Ok(Json(json!({"id": id, "stored": true, "status": status})))
}
