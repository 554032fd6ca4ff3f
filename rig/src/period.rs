//! What one period of a run is, whichever loop keeps its clock: the lockstep loop (the rig's
//! simulated time, waiting for each reply) and the real-time loop (wall-clock deadlines, the
//! DUT free-running) both start a run, send each period's sensor frame, step the emulation by
//! a period with the command held, and end the run, here. Each loop owns only its clock: when
//! a period starts, how long it waits for a reply, and what a late one means.

use super::budget::BudgetReport;
use super::dut::Tx;
use super::emulation::Emulation;
use super::host::HostFacts;
use super::line::LineClock;
use super::link::{Link, LinkError};
use super::metrics::TimingMetrics;
use super::recorder::{Outcome, Recorder};
use super::result::{
    FirmwareIdentity, RealtimeSetup, RigError, RunEnd, RunResult, record_dut_report,
};
use super::sink::RunSink;
use super::spec::{CampaignSpec, TimingMode};
use wiprig_protocol::{ActuatorFrame, Command, Message};

/// What became of a period's sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Sent {
    /// The DUT is without power (a fault): no frame either way.
    PowerOff,
    /// A link fault dropped it on the way; its sequence number is used up, as a lost frame's.
    Dropped,
    /// Sent with this sequence number.
    Frame(u32),
}

/// What the real-time loop adds to a result; a lockstep run has none of it.
#[derive(Debug, Default)]
pub(crate) struct ClockReport {
    pub(crate) realtime: Option<RealtimeSetup>,
    pub(crate) budget: Option<BudgetReport>,
    pub(crate) host: Option<HostFacts>,
}

/// A run in progress: the emulation, the recorder, the DUT session and the command held.
pub(crate) struct RunLoop<'a, 'l, 's> {
    spec: &'a CampaignSpec,
    pub(crate) emulation: Emulation<'a>,
    pub(crate) rec: Recorder<'s>,
    pub(crate) tx: Tx<'l>,
    firmware: FirmwareIdentity,
    pub(crate) timing: TimingMetrics,
    dut_reports: Vec<(f64, String)>,
    /// The command applied each period until a newer one comes (zero-order hold).
    pub(crate) held: ActuatorFrame,
    /// Periods stepped so far.
    pub(crate) k: usize,
}

impl<'a, 'l, 's> RunLoop<'a, 'l, 's> {
    /// Sets up scenario `index` of `spec` and starts its DUT (handshake, settings, Start).
    pub(crate) fn start(
        spec: &'a CampaignSpec,
        index: usize,
        link: &'l mut dyn Link,
        sink: &'s mut dyn RunSink,
    ) -> Result<Self, RigError> {
        let emulation = Emulation::new(spec, index)?;
        let rec = Recorder::new(&emulation, sink);
        // Lockstep keeps an emulated line's clock itself; in real time the link paces it.
        let line = (spec.timing.mode == TimingMode::Lockstep)
            .then(|| spec.line_of(index).map(LineClock::new))
            .flatten();
        let mut tx = Tx::new(link, line);
        let firmware = emulation.start_dut(spec, &mut tx)?;
        Ok(Self {
            spec,
            emulation,
            rec,
            tx,
            firmware,
            timing: TimingMetrics::default(),
            dut_reports: Vec::new(),
            held: ActuatorFrame::default(),
            k: 0,
        })
    }

    /// Periods the run has.
    pub(crate) fn steps(&self) -> usize {
        self.emulation.steps
    }

    /// The period length (s).
    pub(crate) fn dt(&self) -> f64 {
        self.emulation.dt
    }

    /// Run time at the start of the next period to step.
    pub(crate) fn t(&self) -> f64 {
        self.k as f64 * self.emulation.dt
    }

    /// The end the run's owner asked for, if it asked (checked once per period).
    pub(crate) fn stop_requested(&self, t: f64) -> Option<RunEnd> {
        self.rec.stop_requested().map(|why| RunEnd::Interrupted {
            at_s: t,
            reason: why.into(),
        })
    }

    /// Sends the sensor frame for the current plant state at run time `t` (sensor and link
    /// faults applied), stamped `rig_time_us`.
    pub(crate) fn send_sensor_frame(
        &mut self,
        t: f64,
        rig_time_us: u64,
    ) -> Result<Sent, LinkError> {
        if self.emulation.faults.power_lost(t) {
            return Ok(Sent::PowerOff);
        }
        let frame = self.emulation.sensor_frame(t, rig_time_us);
        if self.emulation.link_faults(t, self.tx.link) {
            self.tx.seq = self.tx.seq.wrapping_add(1);
            return Ok(Sent::Dropped);
        }
        self.tx.send(Message::SensorFrame(frame)).map(Sent::Frame)
    }

    /// Steps the emulation by one period with the command held, and records the sample.
    pub(crate) fn advance(&mut self) -> Result<(), RigError> {
        let t = self.t();
        self.emulation.advance(t, &self.held, &mut self.rec)?;
        self.k += 1;
        Ok(())
    }

    /// Books a Fault frame the DUT sent at run time `t`.
    pub(crate) fn dut_reported(&mut self, t: f64, fault: &wiprig_protocol::Fault) {
        record_dut_report(&mut self.dut_reports, t, fault);
    }

    /// Ends the run: stops the DUT (unless the link is gone), reads the decoder's counters,
    /// judges the run and hands its sink the rest.
    pub(crate) fn finish(mut self, end: RunEnd, clock: ClockReport) -> RunResult {
        if !matches!(end, RunEnd::LinkLost { .. }) {
            // Best effort: a DUT that misses the Stop still stops on its watchdog.
            let _ = self.tx.send(Message::Command(Command::stop()));
        }
        self.timing.crc_errors = self.tx.link.decoder_stats().crc_errors;
        self.rec.finish(
            self.spec,
            &self.emulation,
            Outcome {
                end,
                timing: self.timing,
                firmware: self.firmware,
                dut_reports: self.dut_reports,
                realtime: clock.realtime,
                budget: clock.budget,
                host: clock.host,
            },
        )
    }
}
