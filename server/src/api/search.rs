//! Searches as campaigns: a campaign spec with a `search` section is stored as a search (no
//! runs until its driver asks for them, see [`crate::runner::search`]), its progress and report
//! are served at `/api/campaigns/{id}/search`, and a case it found replays as a new campaign on
//! any link and firmware (`/api/campaigns/{id}/replay`).

use super::openapi::{Created, ErrorBody};
use super::{ApiError, AppState};
use crate::rig::plan::Plan;
use crate::rig::spec::{CampaignSpec, TimingMode};
use crate::runner::record::PlanDocuments;
use crate::store::{CampaignId, CampaignKind};
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::BTreeMap;

/// Stores a planned search campaign. Its batch (how many runs it asks for at once) is the
/// fleet's size now: this server's workers and the agents online, so every core is busy.
pub(super) async fn store_search(
    state: &AppState,
    plan: &Plan,
    preset: Option<&str>,
) -> Result<CampaignId, ApiError> {
    let search =
        plan.spec.search.as_ref().ok_or_else(|| {
            ApiError::bad_request("search", "the campaign has no `search` section")
        })?;
    let offline_after = (state.config.fleet.offline_after_s * 1000.0) as i64;
    let agents = state.store.list_agents().await?;
    let online = agents
        .iter()
        .filter(|a| a.silent_ms <= offline_after)
        .count();
    let batch = (state.runner.workers() + online).max(1);
    let documents = PlanDocuments::of(plan)?;
    let id = state
        .store
        .create_search_campaign(
            &documents.campaign(plan, preset),
            &crate::runner::search::initial_state(search, batch),
        )
        .await?;
    state.runner.take_searches_now();
    Ok(id)
}

async fn search_campaign(state: &AppState, id: &str) -> Result<(CampaignSpec, Value), ApiError> {
    let campaign = super::campaigns::campaign_by_id(state, id).await?;
    if campaign.kind != CampaignKind::Search {
        return Err(ApiError::not_found("search", campaign.id));
    }
    let spec = CampaignSpec::parse(&campaign.spec.to_string())?;
    let report = state
        .store
        .search_state(campaign.id)
        .await?
        .unwrap_or(json!({}));
    Ok((spec, report))
}

/// `GET /api/campaigns/{id}/search`: the search's report (`wiprig search --json`'s) once it is
/// done, its progress before; with the campaign and the scenario, so `wiprig run --from-search`
/// replays a case of a downloaded one.
#[utoipa::path(get, path = "/api/campaigns/{id}/search", tag = "campaigns",
    params(("id" = i64, Path, description = "Campaign id")),
    responses((status = 200, description = "`phase` (queued, running, done, cancelled, failed), `evaluations`, `falsified`, `worst`, `history`, and once done `minimal`, `envelope`, `baseline`, `first_falsified_at`; `campaign` and `scenario`", body = Object),
              (status = 400, description = "A malformed id; `error.field` names it", body = ErrorBody),
              (status = 404, description = "No such campaign, or it is not a search", body = ErrorBody)))]
pub(super) async fn report(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let (spec, mut report) = search_campaign(&state, &id).await?;
    if let Some(search) = &spec.search {
        report["scenario"] = search.scenario_index(&spec).ok().into();
    }
    report["campaign"] = serde_json::to_value(&spec).unwrap_or_default();
    Ok(Json(report))
}

/// Which case of a search to replay, and where.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct Replay {
    /// `worst` (the least robust point found) or `minimal` (the smallest failing value of the
    /// shrunk axis).
    pick: String,
    /// The link to replay on: `in-process`, `wire`, `pty`, or `serial:NAME[@BAUD]` of the
    /// server's allowlist or an agent's devices (default: the search's).
    link: Option<String>,
    /// The firmware build to test (`rust`, `c`; default: the search's).
    firmware: Option<String>,
    /// `lockstep` or `realtime` (default: the search's, lockstep).
    mode: Option<String>,
}

/// `POST /api/campaigns/{id}/replay`: a case the search found, as a new campaign of one run on
/// another link or firmware (the C firmware over the pty link, the board in real time).
#[utoipa::path(post, path = "/api/campaigns/{id}/replay", tag = "campaigns", request_body = Replay,
    params(("id" = i64, Path, description = "Campaign id (a search)")), security((), ("bearer" = [])),
    responses((status = 202, description = "The case queued as a new campaign", body = Created),
              (status = 400, description = "A bad field, or the search found no such case (yet); `error.field` names it", body = ErrorBody),
              (status = 401, description = "A token is configured and the request lacks it", body = ErrorBody),
              (status = 404, description = "No such campaign, or it is not a search", body = ErrorBody)))]
pub(super) async fn replay(
    State(state): State<AppState>,
    Path(id): Path<String>,
    body: Result<Json<Replay>, axum::extract::rejection::JsonRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let Json(req) = body.map_err(|e| ApiError {
        status: match e.status() {
            s @ (StatusCode::PAYLOAD_TOO_LARGE | StatusCode::UNSUPPORTED_MEDIA_TYPE) => s,
            _ => StatusCode::BAD_REQUEST,
        },
        ..ApiError::bad_request("body", e.body_text())
    })?;
    if !matches!(req.pick.as_str(), "worst" | "minimal") {
        return Err(ApiError::bad_request(
            "pick",
            format!("must be `worst` or `minimal`, got `{}`", req.pick),
        ));
    }
    let (spec, report) = search_campaign(&state, &id).await?;
    let search = spec
        .search
        .as_ref()
        .ok_or_else(|| ApiError::bad_request("search", "the campaign has no `search` section"))?;
    let scenario = search.scenario_index(&spec)?;
    let point: BTreeMap<String, f64> = serde_json::from_value(report[&req.pick]["point"].clone())
        .map_err(|_| {
        ApiError::bad_request(
            "pick",
            format!("the search has found no `{}` case (yet)", req.pick),
        )
    })?;
    let mut replay = crate::rig::search::replay_spec(&spec, scenario, &point, &req.pick)?;
    if let Some(link) = &req.link {
        replay.link = link
            .parse()
            .map_err(|e: String| ApiError::bad_request("link", e))?;
    }
    if let Some(firmware) = &req.firmware {
        replay.firmware = Some(firmware.clone());
        for s in &mut replay.scenarios {
            s.firmware = None;
        }
    }
    match req.mode.as_deref() {
        None => {}
        Some("lockstep") => replay.timing.mode = TimingMode::Lockstep,
        Some("realtime") => replay.timing.mode = TimingMode::Realtime,
        Some(other) => {
            return Err(ApiError::bad_request(
                "mode",
                format!("must be `lockstep` or `realtime`, got `{other}`"),
            ));
        }
    }
    super::campaigns::start(&state, replay, None).await
}
