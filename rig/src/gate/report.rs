//! Reading a `wiprig run --json` report for the gate: `{"campaign": spec, "runs": [...]}`, each
//! run with its label (`scenario`), its sweep values (`sweep`), its `verdict`, and its
//! `metrics` and `timing` as the rig computed them. The figures are taken through the metrics
//! table ([`crate::metrics::table::metric_values`]), exactly as a server stores a run's metric
//! rows, so the gate and the API's compare read the same numbers.

use super::spec::{self, GateSpec};
use super::{Sample, scenario_name};
use crate::error::SpecError;
use crate::metrics::RunMetrics;
use crate::metrics::table::metric_values;
use crate::timing::TimingMetrics;
use serde_json::Value;

/// A report's runs as samples, its campaign's `gate` section, and the runs left out.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub campaign: String,
    pub gate: GateSpec,
    pub samples: Vec<Sample>,
    /// Runs with no figures to compare, each with why: an error (the run was not carried out)
    /// or `invalid` (the rig broke its timing budget, so the figures are not the DUT's).
    pub left_out: Vec<String>,
}

/// Parses a report; every refusal names the field at fault (`runs[3].metrics.samples`,
/// `campaign.gate.max_tilt_deg.p95_worse_by_at_most`).
pub fn parse(text: &str) -> Result<Report, SpecError> {
    let v: Value =
        serde_json::from_str(text).map_err(|e| SpecError::new("report", e.to_string()))?;
    let not_a_report = |field: &str| {
        SpecError::new(
            field,
            "missing: not a report of `wiprig run --json` ({\"campaign\": ..., \"runs\": [...]})",
        )
    };
    let campaign = v
        .get("campaign")
        .filter(|c| c.is_object())
        .ok_or_else(|| not_a_report("campaign"))?;
    let runs = (v.get("runs").and_then(Value::as_array)).ok_or_else(|| not_a_report("runs"))?;
    let gate: GateSpec = match campaign.get("gate") {
        None | Some(Value::Null) => GateSpec::new(),
        Some(g) => serde_path_to_error::deserialize(g).map_err(|e| {
            let path = e.path().to_string();
            let field = if path.is_empty() || path == "." {
                "campaign.gate".to_string()
            } else {
                format!("campaign.gate.{path}")
            };
            SpecError::new(field, e.into_inner().to_string())
        })?,
    };
    spec::validate(&gate).map_err(|e| SpecError::new(format!("campaign.{}", e.field), e.reason))?;
    let name = campaign.get("name").and_then(Value::as_str).unwrap_or("");
    let mut samples = Vec::with_capacity(runs.len());
    let mut left_out = Vec::new();
    for (i, run) in runs.iter().enumerate() {
        let label = (run.get("scenario").and_then(Value::as_str)).ok_or_else(|| {
            SpecError::new(format!("runs[{i}].scenario"), "missing: the run's label")
        })?;
        match run.get("verdict").and_then(Value::as_str) {
            Some("error") => {
                let why = run
                    .get("error")
                    .and_then(Value::as_str)
                    .unwrap_or("no reason given");
                left_out.push(format!("{label}: not carried out: {why}"));
                continue;
            }
            Some("invalid") => {
                let why = run
                    .get("invalid")
                    .and_then(Value::as_str)
                    .unwrap_or("no reason given");
                left_out.push(format!(
                    "{label}: invalid (the rig broke its timing budget): {why}"
                ));
                continue;
            }
            _ => {}
        }
        let metrics: RunMetrics = field(run, i, "metrics")?;
        let timing: TimingMetrics = match run.get("timing") {
            None | Some(Value::Null) => TimingMetrics::default(),
            Some(_) => field(run, i, "timing")?,
        };
        let swept = (run.get("sweep").and_then(Value::as_array)).is_some_and(|s| !s.is_empty());
        samples.push(Sample {
            label: label.to_string(),
            scenario: scenario_name(label, swept).to_string(),
            metrics: (metric_values(&metrics, &timing).into_iter())
                .map(|(n, x)| (n.to_string(), x))
                .collect(),
        });
    }
    Ok(Report {
        campaign: name.to_string(),
        gate,
        samples,
        left_out,
    })
}

/// `runs[i].<key>` as `T`, or an error naming the field inside it.
fn field<T: serde::de::DeserializeOwned>(run: &Value, i: usize, key: &str) -> Result<T, SpecError> {
    let v = run
        .get(key)
        .ok_or_else(|| SpecError::new(format!("runs[{i}].{key}"), "missing"))?;
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let field = if path.is_empty() || path == "." {
            format!("runs[{i}].{key}")
        } else {
            format!("runs[{i}].{key}.{path}")
        };
        SpecError::new(field, e.into_inner().to_string())
    })
}
