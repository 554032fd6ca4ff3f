//! Carrying out planned runs: one fresh link (and DUT) per run, in the loop its timing mode
//! asks for. Lockstep runs of a campaign are independent, so [`run_all`] spreads them over
//! threads; exclusive runs (real time, a serial port) go one at a time.

use super::link::{
    FirmwareCommand, InProcessLink, Link, LinkError, LinkKind, PtyLink, SerialDevices, SerialLink,
    WireLink,
};
use super::plan::{Limits, Plan, PlannedRun};
use super::result::{RigError, RunResult};
use super::series::Series;
use super::sink::{RunSink, SeriesCollector};
use super::spec::{CampaignSpec, TimingMode};
use wiprig_firmware::reference::{self, BuildOptions};
use wiprig_plant_emulator::Params;

/// Opens a link of `kind` to a fresh DUT running `firmware`; a serial device is read as
/// `devices` says (a path, or a name of an allowlist).
///
/// The in-process firmware is designed on the reference parameters, whatever robot the rig
/// emulates: a campaign that varies the plant tests the firmware's robustness to model error,
/// as a real build would meet it.
pub fn open_link(
    kind: &LinkKind,
    firmware: &str,
    devices: &SerialDevices,
) -> Result<Box<dyn Link>, RigError> {
    let session = || {
        reference::session(&Params::reference(), &BuildOptions::default())
            .map_err(|e| RigError::Link(LinkError::Open(format!("firmware design: {e}"))))
    };
    Ok(match kind {
        LinkKind::InProcess => Box::new(InProcessLink::new(session()?)),
        LinkKind::Wire => Box::new(WireLink::new(session()?)),
        LinkKind::Pty => {
            let command = FirmwareCommand::named(firmware).ok_or_else(|| {
                RigError::Link(LinkError::Open(format!("unknown firmware `{firmware}`")))
            })?;
            Box::new(PtyLink::spawn(&command)?)
        }
        LinkKind::Serial { path, baud } => Box::new(SerialLink::open(path, *baud, devices)?),
    })
}

/// Carries out `run` on a fresh link, emitting its rows, chunks and end through `sink`. The
/// run's spec was validated by the planner; nothing here looks at it again.
pub fn run(
    run: &PlannedRun,
    devices: &SerialDevices,
    sink: &mut dyn RunSink,
) -> Result<RunResult, RigError> {
    let spec = run.spec();
    let mut link = open_link(&spec.link, spec.firmware_of(0), devices)?;
    match spec.timing.mode {
        TimingMode::Lockstep => super::lockstep::run(spec, 0, link.as_mut(), sink),
        TimingMode::Realtime => super::realtime::run(spec, 0, link.as_mut(), sink),
    }
}

/// A run's result with its whole series, for tools and tests (a server stores the series
/// chunk by chunk instead). Reads as its result.
#[derive(Debug)]
pub struct CollectedRun {
    pub result: RunResult,
    pub series: Series,
}

impl std::ops::Deref for CollectedRun {
    type Target = RunResult;
    fn deref(&self) -> &RunResult {
        &self.result
    }
}

/// [`run`] keeping the whole series (serial devices read as paths).
pub fn run_collected(planned: &PlannedRun) -> Result<CollectedRun, RigError> {
    let mut collector = SeriesCollector::default();
    let result = run(planned, &SerialDevices::Paths, &mut collector)?;
    Ok(CollectedRun {
        result,
        series: collector.series(),
    })
}

/// Plans `spec` (the rig's own limits) and runs the first planned run of its scenario `index`
/// alone, keeping the series: a tool's or a test's shortcut through the planner.
pub fn run_scenario(spec: &CampaignSpec, index: usize) -> Result<CollectedRun, RigError> {
    let plan = Plan::build(spec.clone(), &Limits::default())?;
    let planned = plan
        .runs
        .iter()
        .find(|r| r.scenario == index)
        .ok_or_else(|| {
            RigError::Spec(super::error::SpecError::new(
                "scenarios",
                format!("the campaign has no scenario {index}"),
            ))
        })?;
    run_collected(planned)
}

/// One finished run of [`run_all`]: which run of the plan, its outcome, and its sink.
#[derive(Debug)]
pub struct Finished<S> {
    /// Index into `plan.runs`.
    pub run: usize,
    pub result: Result<RunResult, RigError>,
    pub sink: S,
}

/// Carries out every run of `plan` on up to `workers` threads (at most the plan allows, see
/// [`Plan::max_workers`]), each with its own sink from `make_sink`, calling `on_result` as
/// each completes (with how many are done and how many there are). Returns them in plan
/// order, whatever the completion order.
pub fn run_all<S: RunSink>(
    plan: &Plan,
    workers: usize,
    devices: &SerialDevices,
    make_sink: impl Fn(&PlannedRun) -> S + Sync,
    mut on_result: impl FnMut(usize, usize, &PlannedRun, &Result<RunResult, RigError>),
) -> Vec<Finished<S>> {
    let total = plan.runs.len();
    let workers = workers.clamp(1, plan.max_workers()).min(total.max(1));
    let mut slots: Vec<Option<Finished<S>>> = (0..total).map(|_| None).collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::channel();
        for _ in 0..workers {
            let (tx, next, make_sink) = (tx.clone(), &next, &make_sink);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(planned) = plan.runs.get(i) else {
                        break;
                    };
                    let mut sink = make_sink(planned);
                    let result = run(planned, devices, &mut sink);
                    let finished = Finished {
                        run: i,
                        result,
                        sink,
                    };
                    if tx.send(finished).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (done, finished) in rx.into_iter().enumerate() {
            on_result(done + 1, total, &plan.runs[finished.run], &finished.result);
            let i = finished.run;
            slots[i] = Some(finished);
        }
    });
    slots.into_iter().flatten().collect()
}
