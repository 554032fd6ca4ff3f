//! `GET /api/compare?a=run:ID|campaign:ID&b=...`: metric-by-metric differences between two runs,
//! or between two campaigns run by run (matched by label), each marked as a regression or an
//! improvement where the metric has a better direction. What a CI job asks of two firmware
//! builds.

use super::openapi::ErrorBody;
use super::{ApiError, AppState};
use crate::rig::metrics::{self, table::Better};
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
    /// Relative change below which a difference is reported as "same" (default 1e-9).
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

/// Which way is better for a metric, from the metrics table. A name it does not know (a row an
/// older version stored under a name since retired) has no direction: its change is `changed`.
fn better(name: &str) -> Better {
    metrics::table::find(name).map_or(Better::None, |d| d.better)
}

fn diff(
    a: &BTreeMap<String, f64>,
    b: &BTreeMap<String, f64>,
    tol: f64,
) -> (Vec<Value>, usize, usize) {
    let (mut rows, mut regressions, mut improvements) = (Vec::new(), 0, 0);
    for (name, va) in a {
        let Some(vb) = b.get(name) else { continue };
        let delta = vb - va;
        let scale = va.abs().max(vb.abs()).max(1e-300);
        let change = if delta.abs() <= tol * scale {
            "same"
        } else {
            match (better(name), delta > 0.0) {
                (Better::None, _) => "changed",
                (Better::Higher, true) | (Better::Lower, false) => "improvement",
                _ => "regression",
            }
        };
        regressions += usize::from(change == "regression");
        improvements += usize::from(change == "improvement");
        rows.push(json!({"metric": name, "a": va, "b": vb, "delta": delta, "change": change}));
    }
    (rows, regressions, improvements)
}

/// One compared run: its label, id, and why it cannot be compared (an invalid run: the rig
/// broke its timing budget, so its metrics say nothing about the DUT).
struct Compared {
    label: String,
    id: RunId,
    invalid: Option<String>,
}

async fn runs_of(state: &AppState, side: Side) -> Result<Vec<Compared>, ApiError> {
    let compared = |r: crate::store::RunRow| Compared {
        label: r.label,
        id: r.id,
        invalid: r.invalid,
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
fn judged(side: &str, runs: Vec<Compared>, excluded: &mut Vec<Value>) -> Vec<(String, RunId)> {
    runs.into_iter()
        .filter_map(|r| match r.invalid {
            Some(why) => {
                excluded.push(json!({"side": side, "run": r.id, "label": r.label, "reason": format!("invalid: {why}")}));
                None
            }
            None => Some((r.label, r.id)),
        })
        .collect()
}

#[utoipa::path(get, path = "/api/compare", tag = "compare", params(CompareQuery),
    responses((status = 200, description = "Metric-by-metric differences of b against a, each `same`, `regression`, `improvement` or `changed`; invalid runs (the rig broke its timing budget) are left out and listed in `excluded`", body = Object),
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
    // An invalid run's metrics are not the DUT's: it is left out, and the answer says so.
    let mut excluded = Vec::new();
    let runs_a = judged("a", runs_a, &mut excluded);
    let runs_b = judged("b", runs_b, &mut excluded);
    // Two single runs compare directly; campaigns pair their runs by label (the first run of
    // b with it, as a label could repeat). By a map: two campaigns of a thousand runs each
    // would otherwise cost a million label comparisons per request.
    let pairs: Vec<(String, RunId, RunId)> = match (a, b) {
        (Side::Run(_), Side::Run(_)) => match (runs_a.first(), runs_b.first()) {
            (Some((label, ra)), Some((_, rb))) => vec![(label.clone(), *ra, *rb)],
            _ => Vec::new(),
        },
        _ => {
            let mut by_label: HashMap<&str, RunId> = HashMap::with_capacity(runs_b.len());
            for (label, rb) in &runs_b {
                by_label.entry(label.as_str()).or_insert(*rb);
            }
            runs_a
                .iter()
                .filter_map(|(label, ra)| {
                    by_label
                        .get(label.as_str())
                        .map(|rb| (label.clone(), *ra, *rb))
                })
                .collect()
        }
    };
    let (mut out, mut total_reg, mut total_imp) = (Vec::new(), 0, 0);
    for (label, ra, rb) in pairs {
        let (ma, mb) = (
            state.store.run_metrics(ra).await?,
            state.store.run_metrics(rb).await?,
        );
        let (rows, reg, imp) = diff(&ma, &mb, tol);
        total_reg += reg;
        total_imp += imp;
        out.push(json!({"label": label, "a": ra, "b": rb, "regressions": reg, "improvements": imp, "metrics": rows}));
    }
    Ok(Json(
        json!({"a": q.a, "b": q.b, "regressions": total_reg, "improvements": total_imp, "pairs": out, "excluded": excluded}),
    ))
}
