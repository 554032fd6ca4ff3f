//! What a run produces: its result, how it ended, its verdict, and why a run could not be
//! carried out at all.

use super::budget::BudgetReport;
use super::criteria::Verdict;
use super::link::LinkError;
use super::metrics::{RunMetrics, TimingMetrics};
use serde::Serialize;
use wiprig_protocol::HelloStatus;

/// Why a run could not be carried out at all (as opposed to ending early with data).
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("{0}")]
    Spec(#[from] super::error::SpecError),
    #[error("no DUT: no HelloAck after {attempts} Hello frames")]
    NoDut { attempts: u32 },
    #[error("DUT refused the handshake: {0:?}")]
    HelloRefused(HelloStatus),
    #[error("DUT speaks protocol version {dut}, the rig {rig}")]
    VersionMismatch { dut: u8, rig: u8 },
    #[error("DUT refused the controller settings: {reason:?} (field {field:?})")]
    ConfigureRefused {
        reason: wiprig_protocol::RefuseReason,
        field: Option<wiprig_protocol::ConfigField>,
    },
    #[error("DUT did not start: no RUNNING flag after two Start commands")]
    NotStarted,
    #[error("DUT stayed in bias calibration for more than {0} s")]
    CalibrationTimeout(f64),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("plant: {0}")]
    Plant(#[from] wiprig_plant_emulator::PlantError),
}

/// The DUT as it introduced itself.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FirmwareIdentity {
    pub name: String,
    pub version: String,
    pub protocol_version: u8,
    pub capabilities: u32,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum RunEnd {
    Completed,
    /// The link failed mid-run; the data up to `at_s` is kept.
    LinkLost {
        at_s: f64,
        message: String,
    },
    /// Its owner stopped it (the server shutting down, its campaign cancelled, ...: `reason`);
    /// the data up to `at_s` is kept.
    Interrupted {
        at_s: f64,
        reason: String,
    },
}

impl RunEnd {
    /// The run's status as stored and shown: `completed`, `link_lost` or `interrupted`. The
    /// one mapping from an end to a status (a run that could not be carried out at all is
    /// `error`, which no `RunEnd` is).
    pub fn status(&self) -> &'static str {
        match self {
            RunEnd::Completed => "completed",
            RunEnd::LinkLost { .. } => "link_lost",
            RunEnd::Interrupted { .. } => "interrupted",
        }
    }

    /// Why the run ended early, if it did.
    pub fn reason(&self) -> Option<&str> {
        match self {
            RunEnd::Completed => None,
            RunEnd::LinkLost { message, .. } => Some(message),
            RunEnd::Interrupted { reason, .. } => Some(reason),
        }
    }
}

/// Everything a run produced.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub scenario: String,
    pub seed: u64,
    pub link: String,
    pub end: RunEnd,
    pub passed: bool,
    pub metrics: RunMetrics,
    pub criteria: Vec<Verdict>,
    pub timing: TimingMetrics,
    pub firmware: FirmwareIdentity,
    /// The Fault frames the DUT itself sent, as (rig time s, what); not the faults the rig
    /// injected, which are in the spec.
    pub dut_reports: Vec<(f64, String)>,
    /// What the real-time loop got from the OS (None for lockstep runs).
    pub realtime: Option<RealtimeSetup>,
    /// The rig's own timing against its budget: stalls and any breach (None for lockstep
    /// runs, which have no clock to keep).
    pub budget: Option<BudgetReport>,
    /// Why the DUT was not judged: the rig broke its timing budget. `passed` is then what the
    /// criteria said, and it counts for nothing.
    pub invalid: Option<String>,
    /// The host facts a real-time run ran under (scheduling rights, kernel, governor).
    pub host: Option<super::host::HostFacts>,
    /// Samples recorded (every channel); the samples themselves went to the run's sink, as
    /// chunks.
    pub samples: usize,
}

/// A run's overall verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunVerdict {
    Pass,
    Fail,
    /// The rig broke its own budget: the controller was not judged.
    Invalid,
}

impl RunVerdict {
    pub fn as_str(self) -> &'static str {
        match self {
            RunVerdict::Pass => "pass",
            RunVerdict::Fail => "fail",
            RunVerdict::Invalid => "invalid",
        }
    }
}

impl RunResult {
    pub fn verdict(&self) -> RunVerdict {
        match (&self.invalid, self.passed) {
            (Some(_), _) => RunVerdict::Invalid,
            (None, true) => RunVerdict::Pass,
            (None, false) => RunVerdict::Fail,
        }
    }
}

/// Scheduling the real-time loop asked for and what it got; stored with the run because the
/// timing figures mean little without it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RealtimeSetup {
    pub sched_fifo: bool,
    pub memory_locked: bool,
    pub cpu: Option<usize>,
    pub spin_window_us: u64,
    /// Whether the DUT process the rig started got SCHED_FIFO too (on the other core); `None`
    /// when the DUT is no local process (serial hardware).
    pub dut_sched_fifo: Option<bool>,
    /// The CPU wake-up latency limit (PM QoS, us) held during the run: 0 means idle CPUs polled
    /// instead of halting; `None` when not asked (`timing.idle_poll` false) or refused (see
    /// `rig::cpu_latency`).
    pub cpu_latency_us: Option<u32>,
    /// Whether the process's other threads (HTTP workers, blocking pool, ...) were kept off the
    /// loop's core for the run (see `rig::isolation`).
    pub core_isolated: bool,
}

/// Fault frames a run records from its DUT; past this many only a note says more came. A DUT
/// that sends nothing but faults must not grow the run's record with the line rate.
pub const MAX_DUT_REPORTS: usize = 1000;

/// Records a fault frame the DUT sent at rig time `t`, up to [`MAX_DUT_REPORTS`].
pub(crate) fn record_dut_report(
    reports: &mut Vec<(f64, String)>,
    t: f64,
    fault: &wiprig_protocol::Fault,
) {
    match reports.len() {
        n if n < MAX_DUT_REPORTS => {
            reports.push((t, format!("{:?} (detail {})", fault.code, fault.detail)))
        }
        n if n == MAX_DUT_REPORTS => reports.push((
            t,
            format!("more faults followed; only the first {MAX_DUT_REPORTS} are recorded"),
        )),
        _ => {}
    }
}
