//! Ids, statuses, rows and the store's error type.

use super::*;

pub type CampaignId = i64;
pub type RunId = i64;

macro_rules! status_enum {
    ($(#[$m:meta])* $name:ident { $($variant:ident => $text:literal),* $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
        pub enum $name {
            $(#[serde(rename = $text)] $variant,)*
        }

        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),*];

            pub fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text,)*
                }
            }
        }

        impl FromStr for $name {
            type Err = StoreError;

            fn from_str(s: &str) -> Result<Self, StoreError> {
                match s {
                    $($text => Ok($name::$variant),)*
                    other => Err(invalid(
                        "status",
                        format!("unknown status {other:?}"),
                    )),
                }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

status_enum!(
    /// Lifecycle of a campaign.
    CampaignStatus {
        Queued => "queued",
        Running => "running",
        Completed => "completed",
        Cancelled => "cancelled",
        Failed => "failed",
    }
);

status_enum!(
    /// Lifecycle of a run.
    RunStatus {
        Queued => "queued",
        Running => "running",
        Completed => "completed",
        Interrupted => "interrupted",
        LinkLost => "link_lost",
        Error => "error",
        Cancelled => "cancelled",
    }
);

status_enum!(
    /// What a campaign is: a plan of runs, or a worst-case search whose runs its driver
    /// creates batch by batch.
    CampaignKind {
        Runs => "runs",
        Search => "search",
    }
);

impl CampaignStatus {
    pub fn is_terminal(self) -> bool {
        matches!(self, Self::Completed | Self::Cancelled | Self::Failed)
    }
}

impl RunStatus {
    pub fn is_terminal(self) -> bool {
        !matches!(self, Self::Queued | Self::Running)
    }
}

/// A campaign as stored, with its progress.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CampaignRow {
    pub id: CampaignId,
    pub name: String,
    pub preset: Option<String>,
    pub spec: Value,
    pub seed: u64,
    pub status: CampaignStatus,
    pub kind: CampaignKind,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub error: Option<String>,
    /// Runs planned so far, runs in a terminal state, completed runs that passed or failed, and
    /// runs that ended without a verdict of their own (error, link lost, interrupted).
    pub runs_total: u64,
    pub runs_finished: u64,
    pub runs_passed: u64,
    pub runs_failed: u64,
    pub runs_errored: u64,
    /// Runs the DUT was not judged in: the rig broke its own timing budget.
    pub runs_invalid: u64,
    /// Runs that never ran (the campaign was cancelled, or the server shut down or crashed).
    pub runs_cancelled: u64,
    /// `name version` of each firmware its runs met (from `HelloAck`), sorted by SQLite.
    pub firmware: Vec<String>,
}

/// Filters of [`Store::list_campaigns`]; `None` matches everything.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CampaignFilter {
    pub status: Option<CampaignStatus>,
    pub preset: Option<String>,
    /// Matches a campaign with a run on this firmware: its name, its version, or `name version`.
    pub firmware: Option<String>,
}

/// One page of a listing and the number of matches over all pages.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Page<T> {
    pub items: Vec<T>,
    pub total: u64,
    pub page: u32,
    pub per_page: u32,
}

/// Largest page [`Store::list_campaigns`] serves.
pub const MAX_PER_PAGE: u32 = 500;

/// A submitted campaign: its name, seed and spec document as given.
#[derive(Debug, Clone, Copy)]
pub struct NewCampaign<'a> {
    pub name: &'a str,
    pub seed: u64,
    pub preset: Option<&'a str>,
    pub spec: &'a Value,
}

/// A planned run: which scenario at which sweep point, and the exact single-run spec and seed
/// that replay it.
#[derive(Debug, Clone, Copy)]
pub struct NewRun<'a> {
    pub campaign_id: CampaignId,
    pub ordinal: u32,
    pub label: &'a str,
    pub sweep_values: &'a [(String, f64)],
    pub run_spec: &'a Value,
    pub seed: u64,
    pub link: &'a str,
    /// Which rigs may run it.
    pub route: &'a RunRoute,
}

/// Which rigs may run a run: the tags they must all have, the serial device they must own,
/// whether it needs a rig to itself (real time, or a serial port), and whether it is lockstep
/// (deterministic, so safe to run again when its rig dies).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RunRoute {
    pub requires: Vec<String>,
    pub device: Option<String>,
    pub exclusive: bool,
    pub lockstep: bool,
}

impl RunRoute {
    /// A lockstep run any rig may take.
    pub fn any_lockstep() -> &'static RunRoute {
        static ANY: RunRoute = RunRoute {
            requires: Vec::new(),
            device: None,
            exclusive: false,
            lockstep: true,
        };
        &ANY
    }
}

/// The DUT of a run as its HelloAck named it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StoredFirmware {
    pub name: String,
    pub version: String,
    pub capabilities: u32,
    pub protocol_version: u8,
}

/// A run as stored; JSON columns parsed. `metrics`, `timing`, `realtime`, `dut_reports`, `end` are
/// `None` until the run finished with a result (`realtime` also for lockstep runs).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RunRow {
    pub id: RunId,
    pub campaign_id: CampaignId,
    pub ordinal: u32,
    pub label: String,
    pub sweep_values: Value,
    pub status: RunStatus,
    /// `Some(true)` pass, `Some(false)` fail, `None` no verdict (not finished, errored, or
    /// invalid).
    pub passed: Option<bool>,
    /// `pass`, `fail` or `invalid`; `None` until the run finished with a result.
    pub verdict: Option<&'static str>,
    /// Why the DUT was not judged (the rig broke its timing budget): the run is `invalid`.
    pub invalid: Option<String>,
    /// The rig's timing against its budget: the budget, the worst stalls, the breach.
    pub budget: Option<Value>,
    /// The host facts a real-time run ran under.
    pub host: Option<Value>,
    pub end: Option<Value>,
    pub run_spec: Value,
    pub seed: u64,
    pub link: String,
    pub firmware: Option<StoredFirmware>,
    pub metrics: Option<Value>,
    pub timing: Option<Value>,
    pub realtime: Option<Value>,
    /// The Fault frames the DUT sent, as `[t_s, "what"]` pairs.
    pub dut_reports: Option<Value>,
    pub error: Option<String>,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// Where it ran (or runs): a rig agent's name, or `local` for a server's own worker.
    pub rig: Option<String>,
    /// How many times it was handed to a rig (a lockstep run whose rig died goes again).
    pub attempts: u32,
    /// The tags a rig must have to run it.
    pub requires: Value,
}

#[derive(FromRow)]
pub(super) struct CampaignRaw {
    id: i64,
    name: String,
    preset: Option<String>,
    spec: String,
    seed: i64,
    status: String,
    kind: String,
    created_at: String,
    started_at: Option<String>,
    finished_at: Option<String>,
    error: Option<String>,
    runs_total: i64,
    runs_finished: i64,
    runs_passed: i64,
    runs_failed: i64,
    runs_errored: i64,
    runs_invalid: i64,
    runs_cancelled: i64,
    firmware: Option<String>,
}

impl CampaignRaw {
    pub(super) fn into_row(self) -> Result<CampaignRow, StoreError> {
        Ok(CampaignRow {
            id: self.id,
            name: self.name,
            preset: self.preset,
            spec: serde_json::from_str(&self.spec)?,
            seed: self.seed as u64,
            status: self
                .status
                .parse()
                .map_err(|_| corrupt_status(&self.status))?,
            kind: self.kind.parse().map_err(|_| corrupt_status(&self.kind))?,
            created_at: self.created_at,
            started_at: self.started_at,
            finished_at: self.finished_at,
            error: self.error,
            runs_total: self.runs_total as u64,
            runs_finished: self.runs_finished as u64,
            runs_passed: self.runs_passed as u64,
            runs_failed: self.runs_failed as u64,
            runs_errored: self.runs_errored as u64,
            runs_invalid: self.runs_invalid as u64,
            runs_cancelled: self.runs_cancelled as u64,
            firmware: self
                .firmware
                .map(|f| f.split(',').map(str::to_string).collect())
                .unwrap_or_default(),
        })
    }
}

#[derive(FromRow)]
pub(super) struct RunRaw {
    id: i64,
    campaign_id: i64,
    ordinal: i64,
    label: String,
    sweep_values: String,
    status: String,
    verdict: Option<String>,
    end: Option<String>,
    run_spec: String,
    seed: i64,
    link: String,
    firmware_name: Option<String>,
    firmware_version: Option<String>,
    firmware_capabilities: Option<i64>,
    protocol_version: Option<i64>,
    metrics: Option<String>,
    timing: Option<String>,
    realtime: Option<String>,
    dut_reports: Option<String>,
    error: Option<String>,
    started_at: Option<String>,
    finished_at: Option<String>,
    invalid: Option<String>,
    budget: Option<String>,
    host: Option<String>,
    rig: Option<String>,
    attempts: i64,
    requires: String,
}

pub(super) fn corrupt_status(s: &str) -> StoreError {
    StoreError::Corrupt(format!("unknown status {s:?}"))
}

pub(super) fn json_opt(s: Option<String>) -> Result<Option<Value>, StoreError> {
    Ok(match s {
        Some(s) => Some(serde_json::from_str(&s)?),
        None => None,
    })
}

impl RunRaw {
    pub(super) fn into_row(self) -> Result<RunRow, StoreError> {
        let firmware = match (self.firmware_name, self.firmware_version) {
            (Some(name), Some(version)) => Some(StoredFirmware {
                name,
                version,
                capabilities: self.firmware_capabilities.unwrap_or(0) as u32,
                protocol_version: self.protocol_version.unwrap_or(0) as u8,
            }),
            _ => None,
        };
        Ok(RunRow {
            id: self.id,
            campaign_id: self.campaign_id,
            ordinal: self.ordinal as u32,
            label: self.label,
            sweep_values: serde_json::from_str(&self.sweep_values)?,
            status: self
                .status
                .parse()
                .map_err(|_| corrupt_status(&self.status))?,
            // An invalid run's criteria verdict counts for nothing: it is neither.
            passed: match (self.verdict.as_deref(), &self.invalid) {
                (Some(_), Some(_)) | (None, _) => None,
                (Some("pass"), None) => Some(true),
                (Some("fail"), None) => Some(false),
                (Some(other), None) => {
                    return Err(StoreError::Corrupt(format!("verdict {other:?}")));
                }
            },
            verdict: match (self.verdict.as_deref(), &self.invalid) {
                (_, Some(_)) => Some("invalid"),
                (Some("pass"), None) => Some("pass"),
                (Some(_), None) => Some("fail"),
                (None, None) => None,
            },
            invalid: self.invalid,
            budget: json_opt(self.budget)?,
            host: json_opt(self.host)?,
            end: json_opt(self.end)?,
            run_spec: serde_json::from_str(&self.run_spec)?,
            seed: self.seed as u64,
            link: self.link,
            firmware,
            metrics: json_opt(self.metrics)?,
            timing: json_opt(self.timing)?,
            realtime: json_opt(self.realtime)?,
            dut_reports: json_opt(self.dut_reports)?,
            error: self.error,
            started_at: self.started_at,
            finished_at: self.finished_at,
            rig: self.rig,
            attempts: self.attempts as u32,
            requires: serde_json::from_str(&self.requires)?,
        })
    }
}
