//! Running a campaign: one link per run, scenarios in order (lockstep runs of a campaign are
//! independent, so the caller may also run them on several threads).

use super::link::{FirmwareCommand, InProcessLink, Link, LinkKind, PtyLink, SerialLink, WireLink};
use super::lockstep::{self, RigError, RunResult};
use super::spec::{CampaignSpec, TimingMode};
use super::sweep::{self, RunPlan};
use super::tap::RunTap;
use wiprig_firmware::reference::{self, BuildOptions};
use wiprig_plant_emulator::Params;

/// Opens the campaign's link to a fresh DUT.
///
/// The in-process firmware is designed on the reference parameters, whatever robot the rig
/// emulates: a campaign that varies the plant tests the firmware's robustness to model error,
/// as a real build would meet it.
pub fn open_link(kind: &LinkKind, firmware: &str) -> Result<Box<dyn Link>, RigError> {
    let session = || {
        reference::session(&Params::reference(), &BuildOptions::default()).map_err(|e| {
            RigError::Link(super::link::LinkError::Open(format!(
                "firmware design: {e}"
            )))
        })
    };
    Ok(match kind {
        LinkKind::InProcess => Box::new(InProcessLink::new(session()?)),
        LinkKind::Wire => Box::new(WireLink::new(session()?)),
        LinkKind::Pty => {
            let command = FirmwareCommand::named(firmware).ok_or_else(|| {
                RigError::Link(super::link::LinkError::Open(format!(
                    "unknown firmware `{firmware}`"
                )))
            })?;
            Box::new(PtyLink::spawn(&command)?)
        }
        LinkKind::Serial { path, baud } => Box::new(SerialLink::open(path, *baud)?),
    })
}

/// Refuses a serial link whose baud rate cannot carry the campaign (see
/// [`super::link::budget_refusal`]). Spec validation makes the same check, so a campaign the
/// link cannot carry is refused at submission; this keeps a run from starting on one anyway.
pub fn check_link_budget(spec: &CampaignSpec) -> Result<(), RigError> {
    match super::link::budget_refusal(&spec.link, spec.timing.rate_hz) {
        None => Ok(()),
        Some(reason) => Err(RigError::Spec(super::spec::SpecError {
            field: "link".into(),
            reason,
        })),
    }
}

/// Runs scenario `index` on a fresh link.
pub fn run_scenario(spec: &CampaignSpec, index: usize) -> Result<RunResult, RigError> {
    run_scenario_tapped(spec, index, RunTap::default())
}

/// [`run_scenario`], showing its progress through `tap` (live rows, chunks, a stop request).
pub fn run_scenario_tapped(
    spec: &CampaignSpec,
    index: usize,
    tap: RunTap,
) -> Result<RunResult, RigError> {
    spec.validate()?;
    check_link_budget(spec)?;
    let mut link = open_link(&spec.link, spec.firmware_of(index))?;
    match spec.timing.mode {
        TimingMode::Lockstep => lockstep::run_tapped(spec, index, link.as_mut(), tap),
        TimingMode::Realtime => super::realtime::run(spec, index, link.as_mut(), tap),
    }
}

/// Whether a run of `spec` needs the rig to itself: a real-time run owns the clock (and a core),
/// a serial run the port.
pub fn is_exclusive(spec: &CampaignSpec) -> bool {
    spec.timing.mode == TimingMode::Realtime || matches!(spec.link, LinkKind::Serial { .. })
}

/// How many runs may go at once: lockstep runs are independent (each its own DUT), so they
/// spread over the cores; real-time runs share one clock and serial runs one port: one at a time.
pub fn max_workers(spec: &CampaignSpec) -> usize {
    if is_exclusive(spec) {
        1
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// One run of a campaign and its outcome.
pub type PlannedResult = (RunPlan, Result<RunResult, RigError>);

/// Runs every scenario at every sweep point on up to `workers` threads, reporting each result as
/// it completes; the returned results are in plan order whatever the completion order.
pub fn run_campaign(
    spec: &CampaignSpec,
    workers: usize,
    mut on_result: impl FnMut(usize, usize, &PlannedResult),
) -> Vec<PlannedResult> {
    let plans = sweep::plan(spec);
    let total = plans.len();
    let run_one = |plan: &RunPlan| -> Result<RunResult, RigError> {
        let single = sweep::apply(spec, plan)?;
        run_scenario(&single, 0)
    };
    let workers = workers.clamp(1, max_workers(spec)).min(total.max(1));
    let mut slots: Vec<Option<PlannedResult>> = (0..total).map(|_| None).collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::channel();
        for _ in 0..workers {
            let (tx, next, plans, run_one) = (tx.clone(), &next, &plans, &run_one);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(plan) = plans.get(i) else { break };
                    if tx.send((i, (plan.clone(), run_one(plan)))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (done, (i, result)) in rx.into_iter().enumerate() {
            on_result(done + 1, total, &result);
            slots[i] = Some(result);
        }
    });
    slots.into_iter().flatten().collect()
}
