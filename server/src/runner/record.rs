//! The one place a rig result becomes a store record: the run's status from its end, its
//! verdict, its documents as JSON, its metric values from the rig's metric table, and its
//! chunks as named columns. The store knows none of the rig's types; the rig none of the
//! store's.

use crate::rig::link::LinkKind;
use crate::rig::lockstep::RunResult;
use crate::rig::plan::{Plan, PlannedRun};
use crate::rig::series::CHANNELS;
use crate::rig::sink::SeriesChunk;
use crate::rig::spec::TimingMode;
use crate::store::{
    ChunkRecord, NewCampaign, NewRun, RunRecord, RunRoute, RunStatus, StoreError, StoredFirmware,
    VerdictRecord,
};
use serde_json::Value;

/// A run's result as the store keeps it.
pub fn run_record(result: &RunResult) -> Result<RunRecord, StoreError> {
    let status: RunStatus = result
        .end
        .status()
        .parse()
        .map_err(|_| StoreError::Corrupt(format!("run end {:?}", result.end.status())))?;
    let verdicts = result
        .criteria
        .iter()
        .map(|v| {
            Ok(VerdictRecord {
                metric: v.metric.clone(),
                op: v.op.symbol().to_string(),
                limit: v.limit,
                value: v.value,
                passed: v.passed,
                robustness: Some(v.robustness),
                window: v.window.as_ref().map(serde_json::to_value).transpose()?,
                message: v.message.clone(),
            })
        })
        .collect::<Result<Vec<_>, serde_json::Error>>()?;
    Ok(RunRecord {
        status,
        passed: result.passed,
        end: serde_json::to_value(&result.end)?,
        error: result.end.reason().map(str::to_string),
        link: result.link.clone(),
        firmware: StoredFirmware {
            name: result.firmware.name.clone(),
            version: result.firmware.version.clone(),
            capabilities: result.firmware.capabilities,
            protocol_version: result.firmware.protocol_version,
        },
        metrics: serde_json::to_value(&result.metrics)?,
        timing: serde_json::to_value(&result.timing)?,
        realtime: result
            .realtime
            .as_ref()
            .map(serde_json::to_value)
            .transpose()?,
        dut_reports: serde_json::to_value(&result.dut_reports)?,
        invalid: result.invalid.clone(),
        budget: result
            .budget
            .as_ref()
            .map(serde_json::to_value)
            .transpose()?,
        host: result.host.as_ref().map(serde_json::to_value).transpose()?,
        metric_values: crate::rig::metrics::metric_values(&result.metrics, &result.timing)
            .into_iter()
            .map(|(name, value)| (name.to_string(), value))
            .collect(),
        verdicts,
    })
}

/// A chunk of the rig's series as the store keeps it.
pub fn chunk_record(chunk: SeriesChunk) -> ChunkRecord {
    ChunkRecord {
        index: chunk.index,
        first_sample: chunk.first_sample,
        channels: &CHANNELS,
        columns: chunk.columns,
    }
}

/// A plan's documents for the store: the campaign and each run's exact spec.
pub struct PlanDocuments {
    campaign: Value,
    runs: Vec<(Value, String)>,
    routes: Vec<RunRoute>,
}

/// Which rigs may run `run` (see [`RunRoute`]).
pub fn route_of(run: &PlannedRun) -> RunRoute {
    let spec = run.spec();
    RunRoute {
        requires: spec.requires_of(0),
        device: match &spec.link {
            LinkKind::Serial { path, .. } => Some(path.clone()),
            _ => None,
        },
        exclusive: run.is_exclusive(),
        lockstep: spec.timing.mode == TimingMode::Lockstep,
    }
}

impl PlanDocuments {
    pub fn of(plan: &Plan) -> Result<Self, StoreError> {
        Ok(Self {
            campaign: serde_json::to_value(&plan.spec)?,
            runs: plan
                .runs
                .iter()
                .map(|r| Ok((serde_json::to_value(r.spec())?, r.spec().link.to_string())))
                .collect::<Result<_, serde_json::Error>>()?,
            routes: plan.runs.iter().map(route_of).collect(),
        })
    }

    /// The campaign row to insert.
    pub fn campaign<'a>(&'a self, plan: &'a Plan, preset: Option<&'a str>) -> NewCampaign<'a> {
        NewCampaign {
            name: &plan.spec.name,
            seed: plan.spec.seed,
            preset,
            spec: &self.campaign,
        }
    }

    /// The run rows to insert, in plan order.
    pub fn runs<'a>(&'a self, plan: &'a Plan) -> Vec<NewRun<'a>> {
        plan.runs
            .iter()
            .zip(&self.runs)
            .zip(&self.routes)
            .map(|((run, (spec, link)), route)| NewRun {
                campaign_id: 0,
                ordinal: run.ordinal,
                label: &run.label,
                sweep_values: &run.values,
                run_spec: spec,
                seed: run.spec().seed,
                link,
                route,
            })
            .collect()
    }
}
