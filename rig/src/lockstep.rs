//! The lockstep loop: the rig sends sensor frame k, waits for the reply echoing k, applies it,
//! steps the plant by one period and records. Deterministic for a seed on the simulated links
//! (the DUT runs on the rig's clock), so two runs give bit-identical series. Its clock is the
//! rig's simulated time; the period itself is `period`'s.

pub use super::result::{FirmwareIdentity, RealtimeSetup, RigError, RunEnd, RunResult, RunVerdict};

use super::emulation::MAX_CALIBRATION_S;
use super::line::{LineStats, period_of_arrival};
use super::link::{Link, LinkError};
use super::period::{ClockReport, RunLoop, Sent};
use super::sink::RunSink;
use super::spec::CampaignSpec;
use std::collections::VecDeque;
use std::time::Duration;
use wiprig_protocol::{ActuatorFrame, Command, Message, StatusFlags};

/// How long (wall time) the rig may wait in a row for replies that never come before the run
/// ends as link-lost. Without it a DUT that never answers (or a real link whose every frame is
/// corrupted) would hold a worker for steps x reply timeout: at 600 s and 10 kHz with a 1 s
/// timeout, 69 days. Wall time, not a count of frames: a simulated link reports a lost reply at
/// once, so a scripted stretch of lost frames costs nothing and is never cut short.
pub const MAX_SILENCE: Duration = Duration::from_secs(10);

/// Runs scenario `index` of `spec` over `link` in lockstep, emitting through `sink`.
pub fn run(
    spec: &CampaignSpec,
    index: usize,
    link: &mut dyn Link,
    sink: &mut dyn RunSink,
) -> Result<RunResult, RigError> {
    let mut run = RunLoop::start(spec, index, link, sink)?;
    let period_us = 1e6 / f64::from(spec.timing.rate_hz);
    let period_s = 1.0 / f64::from(spec.timing.rate_hz);
    // With an emulated line, the commands on their way (see `crate::line`).
    let mut in_flight = spec
        .line_of(index)
        .map(|line| InFlight::new(line, spec.timing.rate_hz));
    let reply_timeout = Duration::from_millis(u64::from(spec.timing.reply_timeout_ms));
    let (mut started, mut start_retried) = (false, false);
    let mut calibration_samples = 0usize;
    // The rig's clock: periods elapsed in simulated time (a frame each, sent or not).
    let mut ticks = 0u64;
    let mut end = RunEnd::Completed;
    // Frames in a row whose reply never came, and the wall time spent waiting for them.
    let (mut silent, mut silent_wait) = (0u64, Duration::ZERO);
    while run.k < run.steps() {
        let t = run.t();
        if let Some(stopped) = run.stop_requested(t) {
            end = stopped;
            break;
        }
        // This period's index on the rig's clock: the commands in flight that are in by its
        // start are applied to it.
        let period = ticks;
        if let Some(f) = &mut in_flight {
            f.apply_due(period, &mut run.held);
        }
        let rig_time_us = (ticks as f64 * period_us).round() as u64;
        run.tx.now_s = ticks as f64 * period_s;
        run.tx.link.set_time_us(rig_time_us);
        let waiting = std::time::Instant::now();
        let sent = run.send_sensor_frame(t, rig_time_us);
        let dropped = matches!(sent, Ok(Sent::Dropped));
        let reply = match sent {
            Ok(Sent::PowerOff) => {
                // Silence both ways; the DUT's own clock runs on (a simulated DUT polls its
                // watchdog), and the plant goes on without torque.
                ticks += 1;
                while let Ok(Some(_)) = run.tx.link.recv(Duration::ZERO) {}
                run.advance()?;
                continue;
            }
            Ok(Sent::Dropped) => {
                ticks += 1;
                Ok(None)
            }
            Ok(Sent::Frame(seq)) => {
                ticks += 1;
                await_reply(&mut run, seq, reply_timeout, t)
            }
            Err(e) => Err(e),
        };
        let reply = match reply {
            Ok(r) => r,
            Err(e) => {
                end = RunEnd::LinkLost {
                    at_s: t,
                    message: e.to_string(),
                };
                break;
            }
        };
        if reply.is_some() || dropped {
            (silent, silent_wait) = (0, Duration::ZERO);
        } else {
            silent += 1;
            silent_wait += waiting.elapsed();
            if silent_wait >= MAX_SILENCE {
                end = RunEnd::LinkLost {
                    at_s: t,
                    message: format!(
                        "the DUT answered none of the last {silent} frames ({:.1} s of silence)",
                        silent_wait.as_secs_f64()
                    ),
                };
                break;
            }
        }
        if let Some(a) = reply {
            if !started {
                if !a.status.contains(StatusFlags::RUNNING) {
                    // SPEC 10.4: the Start was lost; send it once more.
                    if start_retried {
                        return Err(RigError::NotStarted);
                    }
                    start_retried = true;
                    run.tx.send(Message::Command(Command::start(u16::MAX)))?;
                    continue;
                }
                started = true;
            }
            if a.status.contains(StatusFlags::BIAS_CALIBRATING) {
                // The robot stands on the rig's stand while the DUT calibrates its gyro.
                calibration_samples += 1;
                if calibration_samples as f64 * run.dt() > MAX_CALIBRATION_S {
                    return Err(RigError::CalibrationTimeout(MAX_CALIBRATION_S));
                }
                continue;
            }
            match (&mut in_flight, run.tx.reply_arrival_s(run.tx.seq, a)) {
                (Some(f), Some(arrival_s)) => f.push(period, period_s, arrival_s, a),
                _ => run.held = a,
            }
            if let Some(f) = &mut in_flight {
                // In within this very period (a fast line): applied to it, as with no line.
                f.apply_due(period, &mut run.held);
            }
        } else {
            // Lost: the previous command stays applied for this period.
            run.timing.frames_lost += 1;
        }
        run.advance()?;
    }
    run.timing.line = in_flight.map(|f| f.stats.report());
    Ok(run.finish(end, ClockReport::default()))
}

/// Commands crossing an emulated line in lockstep: each is applied from the period its last
/// octet comes in during (`crate::line::period_of_arrival`), the newest due one winning (a
/// zero-order hold, as the real-time loop applies the newest command it holds).
struct InFlight {
    /// (first period it applies to, the command), in arrival order.
    pending: VecDeque<(u64, ActuatorFrame)>,
    stats: LineStats,
}

impl InFlight {
    fn new(line: crate::line::LineSpec, rate_hz: u32) -> Self {
        Self {
            pending: VecDeque::with_capacity(8),
            stats: LineStats::new(line, rate_hz),
        }
    }

    /// The reply to the frame sent at the start of `period`, in at `arrival_s`.
    fn push(&mut self, period: u64, period_s: f64, arrival_s: f64, a: ActuatorFrame) {
        let applies = period_of_arrival(arrival_s, period_s);
        let sent_s = period as f64 * period_s;
        self.stats.book(
            (arrival_s - sent_s) / period_s,
            Some(applies.saturating_sub(period) as f64),
        );
        self.pending.push_back((applies, a));
    }

    /// Holds the newest command that is in by the start of `period`.
    fn apply_due(&mut self, period: u64, held: &mut ActuatorFrame) {
        while let Some(&(applies, a)) = self.pending.front()
            && applies <= period
        {
            *held = a;
            self.pending.pop_front();
        }
    }
}

/// Waits for the `ActuatorFrame` echoing `seq`. Others are counted (late or duplicate replies)
/// or booked (the DUT's fault reports); `None` when the timeout passes first.
fn await_reply(
    run: &mut RunLoop<'_, '_, '_>,
    seq: u32,
    timeout: Duration,
    t: f64,
) -> Result<Option<ActuatorFrame>, LinkError> {
    // One clock read per reply (the simulated links answer at once): the first wait is the
    // whole timeout, later ones what is left of it.
    let start = std::time::Instant::now();
    let mut left = timeout;
    loop {
        let Some(frame) = run.tx.link.recv(left)? else {
            return Ok(None);
        };
        match frame.message {
            Message::ActuatorFrame(a) if frame.seq == seq => return Ok(Some(a)),
            Message::ActuatorFrame(_) => run.timing.late_replies += 1,
            Message::Fault(fault) => run.dut_reported(t, &fault),
            _ => {}
        }
        if left.is_zero() {
            return Ok(None);
        }
        left = timeout.saturating_sub(start.elapsed());
    }
}
