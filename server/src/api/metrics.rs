//! `GET /api/metrics`: the rig's metrics table ([`crate::rig::metrics::METRICS`]), so the
//! dashboard and scripts learn each metric's unit, better direction and headline column from the
//! server that computes and stores the figures, instead of keeping a copy of the list that
//! drifts when a metric is added.

use crate::rig::metrics::{METRICS, MetricDef};
use axum::Json;
use serde::Serialize;
use utoipa::ToSchema;

/// One metric: what criteria may name, what a run stores, and how to show it.
#[derive(Debug, Serialize, ToSchema)]
pub(super) struct MetricInfo {
    /// The name criteria use and a run's metrics are stored under.
    name: &'static str,
    /// `run` (per run or per criterion window) or `timing` (whole run only).
    group: &'static str,
    /// The unit symbol; a dimensionless figure says what it is: `(count)`, `(0/1)`, `(ratio)`,
    /// `(fraction)`.
    unit: &'static str,
    /// Which way a change is an improvement in comparisons: `lower`, `higher` or `none`.
    better: &'static str,
    /// The practical tolerance of a comparison, absolute, in `unit`: a change no larger is
    /// `same` in `GET /api/compare` and never fails `wiprig gate` (a campaign's `gate` section
    /// may override it); `null` for a metric that is reported but never gated.
    gate_tolerance: Option<f64>,
    /// One of the columns of a run summary (a campaign's run rows, `wiprig run`'s table).
    headline: bool,
    /// A headline column's position, left to right from 0; absent for the others.
    #[serde(skip_serializing_if = "Option::is_none")]
    headline_order: Option<u8>,
    /// A headline column's heading; absent for the others.
    #[serde(skip_serializing_if = "Option::is_none")]
    title: Option<&'static str>,
    description: &'static str,
}

impl From<&MetricDef> for MetricInfo {
    fn from(d: &MetricDef) -> Self {
        MetricInfo {
            name: d.name,
            group: d.group().as_str(),
            unit: d.unit,
            better: d.better.as_str(),
            gate_tolerance: d.gate_tolerance,
            headline: d.headline.is_some(),
            headline_order: d.headline.map(|h| h.order),
            title: d.headline.map(|h| h.title),
            description: d.description,
        }
    }
}

#[utoipa::path(get, path = "/api/metrics", tag = "metrics", operation_id = "list_metrics",
    responses((status = 200, description = "Every metric criteria may name and a run stores, run metrics then timing metrics, with unit, better direction, gate tolerance and headline column", body = [MetricInfo])))]
pub(super) async fn list() -> Json<Vec<MetricInfo>> {
    Json(METRICS.iter().map(MetricInfo::from).collect())
}
