//! `GET /api/compare?a=run:ID|campaign:ID&b=...`: metric-by-metric differences between two runs,
//! or between two campaigns run by run (matched by label), each marked as a regression or an
//! improvement where the metric has a better direction and the change is beyond its tolerance.
//! The judging is `wiprig gate`'s ([`crate::rig::gate`]): the metrics table's tolerances, the
//! candidate campaign's `gate` section, and for campaigns the gate's comparison scenario by
//! scenario (`groups`: a sweep as distributions, with bootstrap intervals), whose counts are
//! the answer's `regressions` and `improvements`. Runs of different lengths are compared with
//! a warning.

use super::openapi::ErrorBody;
use super::{ApiError, AppState};
use crate::rig::gate::{self, GateSpec, Options, Sample};
use crate::store::RunId;
use axum::Json;
use axum::extract::{Query, State};
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(super) struct CompareQuery {
    /// `run:ID` or `campaign:ID` (the baseline).
    a: String,
    /// `run:ID` or `campaign:ID` (the candidate).
    b: String,
    /// Relative change below which a difference is reported as "same" (default 1e-9), on top of
    /// each metric's absolute tolerance (`GET /api/metrics`' `gate_tolerance`).
    tolerance: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Side {
    Run(i64),
    Campaign(i64),
}

fn parse_side(field: &str, s: &str) -> Result<Side, ApiError> {
    let bad = || ApiError::bad_request(field, format!("`{s}` is neither run:ID nor campaign:ID"));
    let (kind, id) = s.split_once(':').ok_or_else(bad)?;
    let id: i64 = id.parse().map_err(|_| bad())?;
    match kind {
        "run" => Ok(Side::Run(id)),
        "campaign" => Ok(Side::Campaign(id)),
        _ => Err(bad()),
    }
}

/// One pair's metric rows, judged as the gate judges two single runs: within the metric's
/// tolerance (or `tol` relative) is `same`, whatever the sign.
fn diff(
    label: &str,
    a: &BTreeMap<String, f64>,
    b: &BTreeMap<String, f64>,
    gate_spec: &GateSpec,
    opts: &Options,
) -> (Vec<Value>, usize, usize, Vec<String>) {
    let (sa, sb) = (sample(label, a), sample(label, b));
    let g = gate::compare_group(label, &[&sa], &[&sb], gate_spec, opts);
    let rows = (g.metrics.iter())
        .map(|m| {
            json!({"metric": m.metric, "unit": m.unit, "a": m.baseline.median, "b": m.candidate.median,
                "delta": m.median.delta, "change": m.verdict.as_str(),
                "tolerance": m.median.tolerance.map(|t| t.value), "gated": m.gated})
        })
        .collect();
    (rows, g.regressions, g.improvements, g.warnings)
}

fn sample(scenario: &str, metrics: &BTreeMap<String, f64>) -> Sample {
    Sample {
        label: scenario.to_string(),
        scenario: scenario.to_string(),
        metrics: metrics.clone(),
    }
}

/// One compared run: its label, id, and why it cannot be compared (an invalid run: the rig
/// broke its timing budget, so its metrics say nothing about the DUT).
struct Compared {
    label: String,
    id: RunId,
    invalid: Option<String>,
    /// Its scenario: the label without its sweep point (see [`gate`]).
    scenario: String,
    campaign: i64,
}

async fn runs_of(state: &AppState, side: Side) -> Result<Vec<Compared>, ApiError> {
    let compared = |r: crate::store::RunRow| {
        let swept = r.sweep_values.as_array().is_some_and(|v| !v.is_empty());
        Compared {
            scenario: gate::scenario_name(&r.label, swept).to_string(),
            label: r.label,
            id: r.id,
            invalid: r.invalid,
            campaign: r.campaign_id,
        }
    };
    match side {
        Side::Run(id) => {
            let run = state
                .store
                .get_run(id)
                .await?
                .ok_or_else(|| ApiError::not_found("run", id))?;
            Ok(vec![compared(run)])
        }
        Side::Campaign(id) => {
            state
                .store
                .get_campaign(id)
                .await?
                .ok_or_else(|| ApiError::not_found("campaign", id))?;
            Ok(state
                .store
                .list_runs(id)
                .await?
                .into_iter()
                .map(compared)
                .collect())
        }
    }
}

/// Leaves out the invalid runs of one side, saying which and why.
fn judged(side: &str, runs: Vec<Compared>, excluded: &mut Vec<Value>) -> Vec<Compared> {
    runs.into_iter()
        .filter_map(|r| match &r.invalid {
            Some(why) => {
                excluded.push(json!({"side": side, "run": r.id, "label": r.label, "reason": format!("invalid: {why}")}));
                None
            }
            None => Some(r),
        })
        .collect()
}

/// The candidate campaign's `gate` section (validated when it was submitted; a spec stored by
/// a version without one has none).
async fn gate_spec(state: &AppState, campaign: Option<i64>) -> Result<GateSpec, ApiError> {
    let Some(id) = campaign else {
        return Ok(GateSpec::new());
    };
    let spec = state.store.get_campaign(id).await?.map(|c| c.spec);
    Ok((spec.as_ref().and_then(|s| s.get("gate")))
        .and_then(|g| serde_json::from_value(g.clone()).ok())
        .unwrap_or_default())
}

#[utoipa::path(get, path = "/api/compare", tag = "compare", params(CompareQuery),
    responses((status = 200, description = "Metric-by-metric differences of b against a, each `same` (within the metric's tolerance), `regression`, `improvement` or `changed` (no direction); per scenario the gate's comparison (`groups`); `warnings` for runs of different lengths; invalid runs (the rig broke its timing budget) are left out and listed in `excluded`", body = Object),
              (status = 400, description = "A malformed id or parameter; `error.field` names it", body = ErrorBody), (status = 404, description = "No such id", body = ErrorBody)))]
pub(super) async fn compare(
    State(state): State<AppState>,
    query: Result<Query<CompareQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<Value>, ApiError> {
    let Query(q) = query.map_err(|e| ApiError::bad_request("query", e.body_text()))?;
    let (a, b) = (parse_side("a", &q.a)?, parse_side("b", &q.b)?);
    let tol = q.tolerance.unwrap_or(1e-9);
    if !(tol.is_finite() && tol >= 0.0) {
        return Err(ApiError::bad_request(
            "tolerance",
            "must be a finite number >= 0",
        ));
    }
    let (runs_a, runs_b) = (runs_of(&state, a).await?, runs_of(&state, b).await?);
    // The candidate's campaign sets the gate's limits, as in `wiprig gate`.
    let candidate_campaign = match b {
        Side::Campaign(id) => Some(id),
        Side::Run(_) => runs_b.first().map(|r| r.campaign),
    };
    let gate_spec = gate_spec(&state, candidate_campaign).await?;
    let opts = Options {
        relative_floor: tol,
        ..Options::default()
    };
    // An invalid run's metrics are not the DUT's: it is left out, and the answer says so.
    let mut excluded = Vec::new();
    let runs_a = judged("a", runs_a, &mut excluded);
    let runs_b = judged("b", runs_b, &mut excluded);
    let mut metrics_of: HashMap<RunId, BTreeMap<String, f64>> = HashMap::new();
    for r in runs_a.iter().chain(&runs_b) {
        if let std::collections::hash_map::Entry::Vacant(e) = metrics_of.entry(r.id) {
            e.insert(state.store.run_metrics(r.id).await?);
        }
    }
    // Two single runs compare directly; campaigns pair their runs by label (the first run of
    // b with it, as a label could repeat). By a map: two campaigns of a thousand runs each
    // would otherwise cost a million label comparisons per request.
    let pairs: Vec<(String, RunId, RunId)> = match (a, b) {
        (Side::Run(_), Side::Run(_)) => match (runs_a.first(), runs_b.first()) {
            (Some(ra), Some(rb)) => vec![(ra.label.clone(), ra.id, rb.id)],
            _ => Vec::new(),
        },
        _ => {
            let mut by_label: HashMap<&str, RunId> = HashMap::with_capacity(runs_b.len());
            for r in &runs_b {
                by_label.entry(r.label.as_str()).or_insert(r.id);
            }
            runs_a
                .iter()
                .filter_map(|ra| {
                    (by_label.get(ra.label.as_str())).map(|rb| (ra.label.clone(), ra.id, *rb))
                })
                .collect()
        }
    };
    let mut out = Vec::new();
    for (label, ra, rb) in &pairs {
        let (rows, reg, imp, warnings) =
            diff(label, &metrics_of[ra], &metrics_of[rb], &gate_spec, &opts);
        out.push(json!({"label": label, "a": ra, "b": rb, "regressions": reg, "improvements": imp, "warnings": warnings, "metrics": rows}));
    }
    // The gate's view: two runs as one pair, whatever their labels; campaigns scenario by
    // scenario, a sweep as the distribution of each metric (medians, p95s, bootstrap CIs).
    let samples = |runs: &[Compared]| -> Vec<Sample> {
        (runs.iter())
            .map(|r| Sample {
                label: r.label.clone(),
                scenario: r.scenario.clone(),
                metrics: metrics_of[&r.id].clone(),
            })
            .collect()
    };
    let (sa, sb) = (samples(&runs_a), samples(&runs_b));
    let both_runs = matches!((a, b), (Side::Run(_), Side::Run(_)));
    // The bootstrap of two large campaigns is CPU work: off the async workers.
    let comparison = tokio::task::spawn_blocking(move || match (sa.first(), sb.first()) {
        (Some(x), Some(y)) if both_runs => {
            let group = gate::compare_group(&x.label, &[x], &[y], &gate_spec, &opts);
            gate::finish(vec![group], vec![], vec![], &opts)
        }
        _ => gate::compare(&sa, &sb, &gate_spec, &opts),
    })
    .await
    .map_err(|e| ApiError {
        // Only a panic of the statistics could get here: the server's fault, not the query's.
        status: axum::http::StatusCode::INTERNAL_SERVER_ERROR,
        code: "compare",
        message: format!("the comparison failed: {e}"),
        field: None,
    })?;
    let mut warnings = comparison.warnings.clone();
    for (side, names) in [
        ("a", &comparison.only_in_baseline),
        ("b", &comparison.only_in_candidate),
    ] {
        for n in names {
            warnings.push(format!("{n}: only in {side}, not compared"));
        }
    }
    Ok(Json(json!({
        "a": q.a, "b": q.b,
        "regressions": comparison.regressions, "improvements": comparison.improvements,
        "pairs": out, "groups": comparison.groups, "warnings": warnings,
        "confidence": comparison.confidence, "resamples": comparison.resamples,
        "excluded": excluded,
    })))
}
