//! A campaign's `gate` section: per metric, how much worse its median or p95 may get before
//! `wiprig gate` calls it a regression, where the metrics table's tolerance is not what this
//! campaign needs (a noisier link, a stricter customer).
//!
//! ```json
//! "gate": {"max_tilt_deg": {"p95_worse_by_at_most": 0.5, "median_worse_by_at_most": 0.3}}
//! ```

use crate::error::SpecError;
use crate::metrics::table::{self, Better};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One metric's limits, absolute, in the metric's unit. Unset: the table's
/// [`gate_tolerance`](crate::metrics::table::MetricDef::gate_tolerance).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateRule {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub median_worse_by_at_most: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p95_worse_by_at_most: Option<f64>,
}

/// The `gate` section: metric name to its limits.
pub type GateSpec = BTreeMap<String, GateRule>;

/// Which statistic of a metric a tolerance is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    Median,
    P95,
    /// One run a side: the run's value is its median and its p95 at once.
    Single,
}

/// A tolerance and where it came from (`table` or `campaign`), for the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tolerance {
    pub value: f64,
    pub source: &'static str,
}

/// Refuses a metric the table does not have, one without a better direction (it is never
/// gated, so a limit on it would silently do nothing), and a limit that is negative or not
/// finite; each refusal names `gate.<metric>[.<key>]`.
pub fn validate(gate: &GateSpec) -> Result<(), SpecError> {
    for (name, rule) in gate {
        let Some(def) = table::find(name) else {
            return Err(SpecError::new(
                format!("gate.{name}"),
                "unknown metric (GET /api/metrics lists them)",
            ));
        };
        if def.better == Better::None {
            return Err(SpecError::new(
                format!("gate.{name}"),
                "has no better direction, so it is reported but never gated",
            ));
        }
        for (key, v) in [
            ("median_worse_by_at_most", rule.median_worse_by_at_most),
            ("p95_worse_by_at_most", rule.p95_worse_by_at_most),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v >= 0.0)
            {
                return Err(SpecError::new(
                    format!("gate.{name}.{key}"),
                    format!("must be a finite number >= 0 ({}), got {v}", def.unit),
                ));
            }
        }
    }
    Ok(())
}

/// The tolerance of `metric`'s `stat`: the campaign's limit where it sets one, else the table's.
/// A single run is held to the stricter of the campaign's two limits, as its value is both its
/// median and its p95.
pub fn tolerance(gate: &GateSpec, metric: &str, stat: Statistic) -> Option<Tolerance> {
    let rule = gate.get(metric).copied().unwrap_or_default();
    let campaign = match stat {
        Statistic::Median => rule.median_worse_by_at_most,
        Statistic::P95 => rule.p95_worse_by_at_most,
        Statistic::Single => match (rule.median_worse_by_at_most, rule.p95_worse_by_at_most) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        },
    };
    match campaign {
        Some(value) => Some(Tolerance {
            value,
            source: "campaign",
        }),
        None => table::find(metric)
            .and_then(|d| d.gate_tolerance)
            .map(|value| Tolerance {
                value,
                source: "table",
            }),
    }
}
