//! `/api/campaigns`: create (from a preset or a spec; 202, runs in the background), list, get.
//! Lockstep campaigns run on blocking worker threads; the HTTP side only reads the store.

use super::{ApiError, AppState};
use crate::rig::campaign;
use crate::rig::link::LinkKind;
use crate::rig::presets;
use crate::rig::spec::CampaignSpec;
use crate::rig::sweep;
use crate::store::{CampaignFilter, CampaignId, CampaignStatus, NewRun};
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::IntoResponse;
use axum::routing::get;
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::{Value, json};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/campaigns", get(list).post(create))
        .route("/campaigns/{id}", get(get_one))
        .route("/campaigns/{id}/cancel", axum::routing::post(cancel))
        .route("/campaigns/{id}/rerun", axum::routing::post(rerun))
}

/// A request body: a preset by name, or a full spec, optionally with a link override.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CreateCampaign {
    preset: Option<String>,
    spec: Option<Value>,
    link: Option<String>,
}

/// Most runs one campaign may plan (a sweep multiplies scenarios).
const MAX_RUNS_PER_CAMPAIGN: usize = 1000;

async fn create(
    State(state): State<AppState>,
    body: Result<Json<CreateCampaign>, axum::extract::rejection::JsonRejection>,
) -> Result<impl IntoResponse, ApiError> {
    // Keep the rejection's status for an oversized body (413) or a wrong content type (415);
    // JSON that does not parse or does not fit the schema is one kind of mistake: 400.
    let Json(req) = body.map_err(|e| {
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
        (None, Some(spec)) => CampaignSpec::from_json(&spec.to_string())?,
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
async fn start(
    state: &AppState,
    spec: CampaignSpec,
    preset: Option<&str>,
) -> Result<(StatusCode, [(header::HeaderName, String); 1], Json<Value>), ApiError> {
    if matches!(spec.link, LinkKind::Serial { .. }) {
        // A request must never open an arbitrary device path.
        return Err(ApiError::bad_request(
            "link",
            "serial links need a configured device allowlist; none is configured",
        ));
    }
    spec.validate()?;
    let plans = sweep::plan(&spec);
    if plans.len() > MAX_RUNS_PER_CAMPAIGN {
        return Err(ApiError::bad_request(
            "sweep",
            format!(
                "{} runs is more than the {MAX_RUNS_PER_CAMPAIGN} allowed per campaign",
                plans.len()
            ),
        ));
    }
    // Every run's exact spec is validated and stored before anything runs, so a bad sweep
    // point is a 400 now, not a failed run later.
    let singles = plans
        .iter()
        .map(|p| sweep::apply(&spec, p))
        .collect::<Result<Vec<_>, _>>()?;
    let id = state.store.create_campaign(&spec, preset).await?;
    let mut run_ids = Vec::with_capacity(plans.len());
    for (i, (plan, single)) in plans.iter().zip(&singles).enumerate() {
        let link = single.link.to_string();
        let run = NewRun {
            campaign_id: id,
            ordinal: i as u32,
            label: &plan.label,
            sweep_values: &plan.values,
            run_spec: single,
            seed: single.seed,
            link: &link,
        };
        run_ids.push(state.store.create_run(run).await?);
    }
    let workers = campaign::max_workers(&spec);
    tokio::spawn(execute(
        state.clone(),
        id,
        run_ids.into_iter().zip(singles).collect(),
        workers,
    ));
    let location = format!("/api/campaigns/{id}");
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location.clone())],
        Json(json!({"id": id, "location": location})),
    ))
}

/// The campaign a path names: 400 for an id that is not a number, 404 for an unknown one.
async fn campaign_by_id(state: &AppState, id: &str) -> Result<crate::store::CampaignRow, ApiError> {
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
async fn rerun(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let campaign = campaign_by_id(&state, &id).await?;
    let spec = CampaignSpec::from_json(&campaign.spec.to_string())?;
    start(&state, spec, campaign.preset.as_deref()).await
}

/// Runs a campaign's runs on blocking threads (the loops are synchronous) and stores each
/// result as it completes; stops starting runs once the campaign is cancelled.
async fn execute(state: AppState, id: CampaignId, runs: Vec<(i64, CampaignSpec)>, workers: usize) {
    let store = state.store.clone();
    let _ = store
        .set_campaign_status(id, CampaignStatus::Running, None)
        .await;
    let runs = std::sync::Arc::new(std::sync::Mutex::new(runs.into_iter()));
    let mut tasks = Vec::new();
    for _ in 0..workers.max(1) {
        let (state, runs) = (state.clone(), runs.clone());
        tasks.push(tokio::spawn(async move {
            let store = &state.store;
            loop {
                if state.cancelled(id) {
                    break;
                }
                let next = runs.lock().map(|mut it| it.next()).unwrap_or(None);
                let Some((run_id, single)) = next else { break };
                // Fails when the run was cancelled meanwhile: skip it.
                if store.mark_run_running(run_id).await.is_err() {
                    continue;
                }
                let result =
                    tokio::task::spawn_blocking(move || campaign::run_scenario(&single, 0)).await;
                match result {
                    Ok(Ok(r)) => {
                        if let Err(e) = store.finish_run(run_id, &r).await {
                            let _ = store
                                .fail_run(run_id, &format!("cannot store the result: {e}"))
                                .await;
                        }
                    }
                    Ok(Err(e)) => {
                        let _ = store.fail_run(run_id, &e.to_string()).await;
                    }
                    Err(e) => {
                        let _ = store
                            .fail_run(run_id, &format!("the run panicked: {e}"))
                            .await;
                    }
                }
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let end = if state.cancelled(id) {
        CampaignStatus::Cancelled
    } else {
        CampaignStatus::Completed
    };
    if end == CampaignStatus::Cancelled {
        let _ = store.cancel_queued_runs(id).await;
    }
    let _ = store.set_campaign_status(id, end, None).await;
    if let Ok(mut c) = state.cancels.lock() {
        c.remove(&id);
    }
}

/// `POST /api/campaigns/{id}/cancel`: no further run starts; the runs in progress finish
/// (a lockstep run takes well under a second) and are kept.
async fn cancel(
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
    if let Ok(mut c) = state.cancels.lock() {
        c.insert(id);
    }
    let cancelled = state.store.cancel_queued_runs(id).await?;
    Ok((
        StatusCode::ACCEPTED,
        Json(json!({"id": id, "status": "cancelling", "runs_cancelled": cancelled})),
    ))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ListQuery {
    status: Option<String>,
    preset: Option<String>,
    firmware: Option<String>,
    page: Option<u32>,
    per_page: Option<u32>,
}

async fn list(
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

async fn get_one(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let campaign = campaign_by_id(&state, &id).await?;
    let id = campaign.id;
    let runs = state.store.list_runs(id).await?;
    let runs: Vec<Value> = runs
        .iter()
        .map(|r| json!({"id": r.id, "label": r.label, "status": r.status, "passed": r.passed, "location": format!("/api/runs/{}", r.id)}))
        .collect();
    Ok(Json(json!({"campaign": campaign, "runs": runs})))
}
