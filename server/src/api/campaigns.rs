//! `/api/campaigns`: create (from a preset or a spec; 202, runs in the background), list, get.
//! Lockstep campaigns run on blocking worker threads; the HTTP side only reads the store.

use super::openapi::{Created, ErrorBody};
use super::{ApiError, AppState};
use crate::rig::link::LinkKind;
use crate::rig::plan::Plan;
use crate::rig::presets;
use crate::rig::spec::CampaignSpec;
use crate::runner::record::PlanDocuments;
use crate::store::{CampaignFilter, CampaignId, CampaignStatus};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{FromRequest, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::{Value, json};

/// A request body: a preset by name, or a full spec, optionally with a link override.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct CreateCampaign {
    /// A built-in campaign by name (see `GET /api/presets`).
    preset: Option<String>,
    /// A full campaign spec (the JSON `wiprig run` takes).
    #[schema(value_type = Option<Object>)]
    spec: Option<Value>,
    /// Overrides the spec's link: `in-process`, `wire`, `pty`, or `serial:NAME[@BAUD]` of the
    /// server's allowlist.
    link: Option<String>,
}

#[utoipa::path(post, path = "/api/campaigns", tag = "campaigns", request_body = CreateCampaign,
    security((), ("bearer" = [])),
    responses((status = 202, description = "Stored and queued; poll `location`", body = Created,
               headers(("location" = String, description = "The campaign's URL"))),
              (status = 400, description = "The spec is invalid or over a limit; `error.field` names it", body = ErrorBody),
              (status = 401, description = "A token is configured and the request lacks it", body = ErrorBody),
              (status = 408, description = "The body did not arrive within the read timeout (`limits.body_read_timeout_s`)", body = ErrorBody),
              (status = 413, description = "The body is over the size limit (`limits.max_body_bytes`), refused before it is read when its declared length is", body = ErrorBody),
              (status = 415, description = "Not JSON", body = ErrorBody),
              (status = 503, description = "The server is shutting down", body = ErrorBody)))]
pub(super) async fn create(
    State(state): State<AppState>,
    headers: HeaderMap,
    bytes: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let bytes = bytes.map_err(|e| ApiError {
        status: e.status(),
        ..ApiError::bad_request("body", e.body_text())
    })?;
    // The bytes are kept (shared, not copied) for the duplicate-key check; axum's `Json` still
    // checks the content type and parses, so its refusals read as they always did.
    let mut request = axum::extract::Request::new(axum::body::Body::from(bytes.clone()));
    *request.headers_mut() = headers;
    let parsed = Json::<CreateCampaign>::from_request(request, &()).await;
    // A duplicate key is named as such, also where it makes the body's own schema fail
    // (`"link"` twice is "duplicate field" to serde); not in a body that is no JSON request.
    let foreign = parsed.as_ref().is_err_and(|e| {
        matches!(
            e.status(),
            StatusCode::PAYLOAD_TOO_LARGE | StatusCode::UNSUPPORTED_MEDIA_TYPE
        )
    });
    if !foreign {
        crate::json_strict::check_unique_keys(&bytes).map_err(|dup| {
            // Inside the spec, fields are named from the spec, as the spec's other errors are.
            let field = dup
                .path
                .strip_prefix("spec.")
                .unwrap_or(&dup.path)
                .to_string();
            ApiError::bad_request(field, dup.to_string())
        })?;
    }
    // Keep the rejection's status for an oversized body (413) or a wrong content type (415);
    // JSON that does not parse or does not fit the schema is one kind of mistake: 400.
    let Json(req) = parsed.map_err(|e| {
        let status = match e.status() {
            s @ (StatusCode::PAYLOAD_TOO_LARGE | StatusCode::UNSUPPORTED_MEDIA_TYPE) => s,
            _ => StatusCode::BAD_REQUEST,
        };
        ApiError {
            status,
            ..ApiError::bad_request("body", e.body_text())
        }
    })?;
    let mut spec = match (&req.preset, req.spec) {
        (Some(name), None) => presets::preset(name).ok_or_else(|| {
            let known: Vec<_> = presets::PRESETS.iter().map(|(n, _)| *n).collect();
            ApiError::bad_request(
                "preset",
                format!("unknown preset `{name}` (known: {})", known.join(", ")),
            )
        })?,
        (None, Some(spec)) => CampaignSpec::parse(&spec.to_string())?,
        _ => {
            return Err(ApiError::bad_request(
                "body",
                "give exactly one of `preset` and `spec`",
            ));
        }
    };
    if let Some(link) = &req.link {
        spec.link = link
            .parse()
            .map_err(|e: String| ApiError::bad_request("link", e))?;
    }
    let preset = req.preset.clone();
    start(&state, spec, preset.as_deref()).await
}

/// Validates, plans and stores a campaign, then runs it in the background: 202 with its
/// location. Shared by create and rerun.
pub(super) async fn start(
    state: &AppState,
    spec: CampaignSpec,
    preset: Option<&str>,
) -> Result<(StatusCode, [(header::HeaderName, String); 1], Json<Value>), ApiError> {
    if state.runner.is_shutting_down() {
        return Err(ApiError {
            status: StatusCode::SERVICE_UNAVAILABLE,
            code: "shutting_down",
            message: "the server is shutting down and starts no campaign".into(),
            field: None,
        });
    }
    let mut spec = spec;
    resolve_serial(state, &mut spec.link).await?;
    // Validated, limited, budgeted and expanded once: a bad sweep point, a link that cannot
    // carry the loop or a run over the limits is a 400 now, not a failed run later.
    let plan = Plan::build(spec, &state.config.limits.plan_limits())?;
    let id = if plan.spec.search.is_some() {
        // A search: its runs are made batch by batch, by the replica that drives it.
        super::search::store_search(state, &plan, preset).await?
    } else {
        let documents = PlanDocuments::of(&plan)?;
        // One transaction: a storage fault leaves neither a campaign nor any of its runs.
        let (id, _runs) = state
            .store
            .create_campaign_with_runs(&documents.campaign(&plan, preset), &documents.runs(&plan))
            .await?;
        // The runs are in the database's queue now; whoever is free takes them.
        state.runner.wake();
        id
    };
    let location = format!("/api/campaigns/{id}");
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location.clone())],
        Json(json!({"id": id, "location": location})),
    ))
}

/// A serial link may only name a device of the config's allowlist (by name or exact path), or
/// a device a registered rig agent has (by name: its runs then go to that agent). A local one is
/// rewritten to the allowlist's name, which the link opens through the device table
/// [`AppState::new`](super::AppState::new) registered: a request can never open an arbitrary
/// device, and the stored spec, the run records and their errors show the name, not the path
/// (they are readable without a token).
async fn resolve_serial(state: &AppState, link: &mut LinkKind) -> Result<(), ApiError> {
    let LinkKind::Serial { path, baud } = link else {
        return Ok(());
    };
    let local = state.config.serial_device(path, *baud);
    if let Ok(device) = &local {
        path.clone_from(&device.name);
        return Ok(());
    }
    let agents = state.store.list_agents().await?;
    if agents.iter().any(|a| a.info.devices.contains(path)) {
        return Ok(());
    }
    let reason = local.err().unwrap_or_default();
    Err(ApiError::bad_request(
        "link",
        format!("{reason}; no registered rig agent has a device `{path}` either"),
    ))
}

/// The campaign a path names: 400 for an id that is not a number, 404 for an unknown one.
pub(super) async fn campaign_by_id(
    state: &AppState,
    id: &str,
) -> Result<crate::store::CampaignRow, ApiError> {
    let id: CampaignId = id
        .parse()
        .map_err(|_| ApiError::bad_request("id", format!("`{id}` is not a campaign id")))?;
    state
        .store
        .get_campaign(id)
        .await?
        .ok_or_else(|| ApiError::not_found("campaign", id))
}

/// `POST /api/campaigns/{id}/rerun`: the same spec and seeds again, as a new campaign (a replay:
/// on the simulated links the runs are bit-identical; on others, a comparison).
#[utoipa::path(post, path = "/api/campaigns/{id}/rerun", tag = "campaigns",
    params(("id" = i64, Path, description = "Campaign id")), security((), ("bearer" = [])),
    responses((status = 202, description = "The same spec and seeds queued as a new campaign", body = Created),
              (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 401, description = "A token is configured and the request lacks it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody)))]
pub(super) async fn rerun(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let campaign = campaign_by_id(&state, &id).await?;
    let spec = CampaignSpec::parse(&campaign.spec.to_string())?;
    start(&state, spec, campaign.preset.as_deref()).await
}

/// `POST /api/campaigns/{id}/cancel`: no queued run starts, on any replica or agent; a
/// real-time or serial run in progress stops at its holder's next lease renewal (stored
/// `interrupted` with its data so far); lockstep runs in progress finish (well under a second)
/// and are kept. The campaign ends `cancelled` once none of its runs is running.
#[utoipa::path(post, path = "/api/campaigns/{id}/cancel", tag = "campaigns",
    params(("id" = i64, Path, description = "Campaign id")), security((), ("bearer" = [])),
    responses((status = 202, description = "No queued run starts anywhere; a real-time or serial run in progress stops (interrupted, its data kept); lockstep runs in progress finish", body = Object),
              (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 401, description = "A token is configured and the request lacks it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody),
              (status = 409, description = "The campaign has already ended", body = ErrorBody)))]
pub(super) async fn cancel(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let campaign = campaign_by_id(&state, &id).await?;
    let id = campaign.id;
    if campaign.status.is_terminal() {
        return Err(ApiError {
            status: StatusCode::CONFLICT,
            code: "conflict",
            message: format!("campaign {id} is already {}", campaign.status),
            field: Some("status".into()),
        });
    }
    // In the database: no replica or agent claims its queued runs from now on.
    let cancelled = state.store.cancel_campaign(id).await?;
    Ok((
        StatusCode::ACCEPTED,
        Json(json!({"id": id, "status": "cancelling", "runs_cancelled": cancelled})),
    ))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(super) struct ListQuery {
    /// queued, running, completed, cancelled or failed.
    status: Option<String>,
    /// A preset name.
    preset: Option<String>,
    /// Firmware name, version, or `name version` of any of its runs.
    firmware: Option<String>,
    /// From 1.
    page: Option<u32>,
    /// 1..=500, default 50.
    per_page: Option<u32>,
}

#[utoipa::path(get, path = "/api/campaigns", tag = "campaigns", params(ListQuery),
    responses((status = 200, description = "A page of campaigns, newest first, with progress and pass counts", body = Object), (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody)))]
pub(super) async fn list(
    State(state): State<AppState>,
    query: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<Value>, ApiError> {
    let Query(q) = query.map_err(|e| ApiError::bad_request("query", e.body_text()))?;
    let status = match &q.status {
        Some(s) => Some(s.parse::<CampaignStatus>().map_err(|_| {
            ApiError::bad_request(
                "status",
                format!("unknown status `{s}` (queued, running, completed, cancelled, failed)"),
            )
        })?),
        None => None,
    };
    let page = q.page.unwrap_or(1);
    let per_page = q.per_page.unwrap_or(50);
    if page == 0 {
        return Err(ApiError::bad_request("page", "pages count from 1"));
    }
    if per_page == 0 || per_page > crate::store::MAX_PER_PAGE {
        return Err(ApiError::bad_request(
            "per_page",
            format!("must be in 1..={}", crate::store::MAX_PER_PAGE),
        ));
    }
    let filter = CampaignFilter {
        status,
        preset: q.preset,
        firmware: q.firmware,
    };
    let page = state.store.list_campaigns(&filter, page, per_page).await?;
    Ok(Json(serde_json::to_value(page).map_err(|e| {
        ApiError::bad_request("page", e.to_string())
    })?))
}

#[utoipa::path(get, path = "/api/campaigns/{id}", tag = "campaigns",
    params(("id" = i64, Path, description = "Campaign id")),
    responses((status = 200, description = "The campaign (status, progress, spec) and its runs with their verdicts", body = Object), (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody)))]
pub(super) async fn get_one(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let campaign = campaign_by_id(&state, &id).await?;
    let id = campaign.id;
    let runs_rows = state.store.list_runs(id).await?;
    let runs = &runs_rows;
    // Each run with what a campaign's table shows (so a page needs no request per run); the
    // whole record is at its location.
    let headline = crate::rig::metrics::table::headline();
    let runs: Vec<Value> = runs
        .iter()
        .map(|r| {
            let metric = |name: &str| r.metrics.as_ref().and_then(|m| m.get(name)).cloned();
            // The metrics table's headline columns, as the stored record has them.
            let summary: serde_json::Map<String, Value> = (headline.iter())
                .map(|(d, _)| (d.name.to_string(), json!(metric(d.name))))
                .collect();
            json!({
                "id": r.id,
                "label": r.label,
                "status": r.status,
                "passed": r.passed,
                "verdict": r.verdict,
                "invalid": r.invalid,
                "sweep_values": r.sweep_values,
                "mode": r.run_spec.pointer("/timing/mode"),
                "firmware": r.firmware,
                "error": r.error,
                "rig": r.rig,
                "attempts": r.attempts,
                "summary": summary,
                "location": format!("/api/runs/{}", r.id),
            })
        })
        .collect();
    let waiting = super::rigs::waiting_reasons(&state, &runs_rows).await?;
    // A search's progress (its report once done) comes with it, for the page's plots.
    let search = match campaign.kind {
        crate::store::CampaignKind::Search => state.store.search_state(id).await?,
        crate::store::CampaignKind::Runs => None,
    };
    Ok(Json(
        json!({"campaign": campaign, "runs": runs, "waiting": waiting, "search": search}),
    ))
}
