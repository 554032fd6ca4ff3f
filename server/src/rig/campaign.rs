//! Running a campaign: one link per run, scenarios in order (lockstep runs of a campaign are
//! independent, so the caller may also run them on several threads).

use super::link::{FirmwareCommand, InProcessLink, Link, LinkKind, PtyLink, SerialLink, WireLink};
use super::lockstep::{self, RigError, RunResult};
use super::spec::{CampaignSpec, TimingMode};
use wiprig_firmware::reference::{self, BuildOptions};
use wiprig_plant_emulator::Params;

/// Opens the campaign's link to a fresh DUT.
///
/// The in-process firmware is designed on the reference parameters, whatever robot the rig
/// emulates: a campaign that varies the plant tests the firmware's robustness to model error,
/// as a real build would meet it.
pub fn open_link(kind: &LinkKind) -> Result<Box<dyn Link>, RigError> {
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
        LinkKind::Pty => Box::new(PtyLink::spawn(&FirmwareCommand::rust_firmware())?),
        LinkKind::Serial { path, baud } => Box::new(SerialLink::open(path, *baud)?),
    })
}

/// Refuses a serial link whose baud rate cannot carry a sensor frame and an actuator frame per
/// period (10 bits per octet, COBS and delimiter included), with the figures.
pub fn check_link_budget(spec: &CampaignSpec) -> Result<(), RigError> {
    let LinkKind::Serial { baud, .. } = &spec.link else {
        return Ok(());
    };
    let budget = wiprig_protocol::control_loop_budget(*baud, spec.timing.rate_hz);
    if budget.fits() {
        return Ok(());
    }
    let need = budget.tightest();
    Err(RigError::Spec(super::spec::SpecError {
        field: "link".into(),
        reason: format!(
            "{} baud cannot carry {} Hz: {} octets per period need {} bit/s in the tightest direction, {:.0} % of the line (use >= {} baud or a lower rate)",
            baud,
            spec.timing.rate_hz,
            need.bytes_per_cycle,
            need.required_bps,
            100.0 * need.utilisation(),
            wiprig_protocol::min_baud(spec.timing.rate_hz, need.bytes_per_cycle),
        ),
    }))
}

/// Runs scenario `index` on a fresh link.
pub fn run_scenario(spec: &CampaignSpec, index: usize) -> Result<RunResult, RigError> {
    spec.validate()?;
    check_link_budget(spec)?;
    let mut link = open_link(&spec.link)?;
    match spec.timing.mode {
        TimingMode::Lockstep => lockstep::run(spec, index, link.as_mut()),
        TimingMode::Realtime => super::realtime::run(spec, index, link.as_mut()),
    }
}

/// Runs every scenario, reporting each result as it completes.
pub fn run_campaign(
    spec: &CampaignSpec,
    mut on_result: impl FnMut(usize, &Result<RunResult, RigError>),
) -> Vec<Result<RunResult, RigError>> {
    (0..spec.scenarios.len())
        .map(|i| {
            let r = run_scenario(spec, i);
            on_result(i, &r);
            r
        })
        .collect()
}
