//! The lockstep loop: the rig sends sensor frame k, waits for the reply echoing k, applies it,
//! steps the plant by one period and records. Deterministic for a seed on the simulated links
//! (the DUT runs on the rig's clock), so two runs give bit-identical series.

pub use super::exchange::{
    FirmwareIdentity, RealtimeSetup, RigError, RunEnd, RunResult, RunVerdict,
};

use super::exchange::{Bench, MAX_CALIBRATION_S, Outcome, Recorder, Tx, record_fault};
use super::link::{Link, LinkError};
use super::metrics::TimingMetrics;
use super::spec::CampaignSpec;
use super::tap::RunTap;
use std::time::Duration;
use wiprig_protocol::{ActuatorFrame, Command, Message, StatusFlags};

/// How long (wall time) the rig may wait in a row for replies that never come before the run
/// ends as link-lost. Without it a DUT that never answers (or a real link whose every frame is
/// corrupted) would hold a worker for steps x reply timeout: at 600 s and 10 kHz with a 1 s
/// timeout, 69 days. Wall time, not a count of frames: a simulated link reports a lost reply at
/// once, so a scripted stretch of lost frames costs nothing and is never cut short.
pub const MAX_SILENCE: Duration = Duration::from_secs(10);

/// Runs scenario `index` of `spec` over `link` in lockstep.
pub fn run(spec: &CampaignSpec, index: usize, link: &mut dyn Link) -> Result<RunResult, RigError> {
    run_tapped(spec, index, link, RunTap::default())
}

/// [`run`], showing its progress through `tap` and ending early when the tap asks.
pub fn run_tapped(
    spec: &CampaignSpec,
    index: usize,
    link: &mut dyn Link,
    tap: RunTap,
) -> Result<RunResult, RigError> {
    let mut bench = Bench::new(spec, index)?;
    let mut rec = Recorder::new(&bench, tap);
    let mut tx = Tx { link, seq: 0 };
    let firmware = bench.start_dut(spec, &mut tx)?;
    let period_us = 1e6 / f64::from(bench.rate_hz);
    let reply_timeout = Duration::from_millis(u64::from(spec.timing.reply_timeout_ms));
    let mut timing = TimingMetrics::default();
    let mut faults = Vec::new();
    let mut held = ActuatorFrame::default();
    let (mut started, mut start_retried) = (false, false);
    let mut calibration_samples = 0usize;
    let mut sent = 0u64;
    let mut end = RunEnd::Completed;
    let mut k = 0usize;
    // Frames in a row whose reply never came, and the wall time spent waiting for them.
    let (mut silent, mut silent_wait) = (0u64, Duration::ZERO);
    while k < bench.steps {
        let t = k as f64 * bench.dt;
        if rec.stop_requested() {
            end = RunEnd::Interrupted {
                at_s: t,
                reason: "stopped by the server (shutting down)".into(),
            };
            break;
        }
        let rig_time_us = (sent as f64 * period_us).round() as u64;
        tx.link.set_time_us(rig_time_us);
        if bench.faults.power_lost(t) {
            // Silence both ways; the DUT's own clock runs on (a simulated DUT polls its
            // watchdog), and the plant goes on without torque.
            sent += 1;
            while let Ok(Some(_)) = tx.link.recv(Duration::ZERO) {}
            bench.advance(t, &held, &mut rec)?;
            k += 1;
            continue;
        }
        let frame = bench.sensor_frame(t, rig_time_us);
        let dropped = bench.link_faults(t, tx.link);
        let waiting = std::time::Instant::now();
        let reply = if dropped {
            // The frame never reaches the DUT; its seq is used up, as a lost frame's would be.
            tx.seq = tx.seq.wrapping_add(1);
            sent += 1;
            Ok(None)
        } else {
            tx.send(Message::SensorFrame(frame)).and_then(|seq| {
                sent += 1;
                await_reply(tx.link, seq, reply_timeout, &mut timing, &mut faults, t)
            })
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
                    tx.send(Message::Command(Command::start(u16::MAX)))?;
                    continue;
                }
                started = true;
            }
            if a.status.contains(StatusFlags::BIAS_CALIBRATING) {
                // The robot stands on the rig's stand while the DUT calibrates its gyro.
                calibration_samples += 1;
                if calibration_samples as f64 * bench.dt > MAX_CALIBRATION_S {
                    return Err(RigError::CalibrationTimeout(MAX_CALIBRATION_S));
                }
                continue;
            }
            held = a;
        } else {
            // Lost: the previous command stays applied for this period.
            timing.frames_lost += 1;
        }
        bench.advance(t, &held, &mut rec)?;
        k += 1;
    }
    if !matches!(end, RunEnd::LinkLost { .. }) {
        // Best effort: a DUT that misses the Stop still stops on its watchdog.
        let _ = tx.send(Message::Command(Command::stop()));
    }
    timing.crc_errors = tx.link.decoder_stats().crc_errors;
    Ok(rec.finish(
        spec,
        &bench,
        Outcome {
            end,
            timing,
            firmware,
            faults,
            realtime: None,
            budget: None,
        },
    ))
}

/// Waits for the `ActuatorFrame` echoing `seq`. Others are counted (late or duplicate replies)
/// or recorded (faults); `None` when the timeout passes first.
fn await_reply(
    link: &mut dyn Link,
    seq: u32,
    timeout: Duration,
    timing: &mut TimingMetrics,
    faults: &mut Vec<(f64, String)>,
    t: f64,
) -> Result<Option<ActuatorFrame>, LinkError> {
    // One clock read per reply (the simulated links answer at once): the first wait is the
    // whole timeout, later ones what is left of it.
    let start = std::time::Instant::now();
    let mut left = timeout;
    loop {
        let Some(frame) = link.recv(left)? else {
            return Ok(None);
        };
        match frame.message {
            Message::ActuatorFrame(a) if frame.seq == seq => return Ok(Some(a)),
            Message::ActuatorFrame(_) => timing.late_replies += 1,
            Message::Fault(fault) => record_fault(faults, t, &fault),
            _ => {}
        }
        if left.is_zero() {
            return Ok(None);
        }
        left = timeout.saturating_sub(start.elapsed());
    }
}
