//! The real-time loop: a fixed-rate loop on a dedicated OS thread with absolute deadlines. The
//! DUT free-runs; each period the rig applies the newest command it holds (zero-order hold),
//! steps the plant, and sends the next sensor frame, whatever the replies do. Replies are
//! matched to the time their sensor frame left, giving round-trip times; late, duplicate and
//! lost replies are counted (SPEC.md section 11).
//!
//! Timing: sleep until just before the deadline, then spin (the OS timer alone wakes up to a
//! millisecond late on a loaded VM). Never the async runtime's timer. Where permitted the thread
//! asks for SCHED_FIFO, locks its memory and pins itself to a core; the run records what it got.

use super::budget::{BudgetWatch, TimingBudget, unstable_pole};
use super::emulation::MAX_CALIBRATION_S;
use super::host::HostFacts;
use super::isolation::CoreIsolation;
use super::link::Link;
use super::metrics::TimingMetrics;
use super::os::{claim_realtime, loop_cpu, release_realtime};
use super::period::{ClockReport, RunLoop, Sent};
use super::result::{RealtimeSetup, RigError, RunEnd, RunResult};
use super::sink::RunSink;
use super::spec::CampaignSpec;
use super::timing::LatencyHistogram;
use std::time::{Duration, Instant};
use wiprig_protocol::{ActuatorFrame, Message, StatusFlags};

/// How long before a deadline the loop stops sleeping and spins (at most; see [`spin_window`]).
const SPIN_WINDOW: Duration = Duration::from_micros(200);

/// The spin window at `period`: [`SPIN_WINDOW`], but never more than a quarter of the period.
///
/// Linux throttles SCHED_FIFO threads that stay runnable for more than
/// `kernel.sched_rt_runtime_us` of every `sched_rt_period_us` (950 ms of 1 s by default): a
/// loop that spins through whole periods is stopped for 50 ms every second. At 10 kHz a 200 us
/// window is longer than the period, so the loop never slept, and that throttling was the 38 ms
/// p99 and 50 ms max jitter the bench measured there (the bare timer showed the same). With a
/// quarter-period window and the reply spin bounded to half a period, the loop is busy at most
/// ~75 % of the time at any rate.
pub fn spin_window(period: Duration) -> Duration {
    SPIN_WINDOW.min(period / 4)
}
/// Send times kept for round-trip matching: replies older than this many frames are "late"
/// without an RTT (at 10 kHz, 0.4 s).
const SEND_RING: usize = 4096;
/// Sleep slice between reply drains while waiting for a deadline.
const DRAIN_SLICE: Duration = Duration::from_micros(50);
/// How long after sending a sensor frame the loop polls for its reply without sleeping.
const REPLY_SPIN: Duration = Duration::from_micros(150);

/// How long before a reply is due the loop stops sleeping and polls for it: more than a
/// slice's usual oversleep, so the reply's arrival is timed to the microsecond.
const WAKE_BEFORE_DUE: Duration = Duration::from_micros(60);

/// Sleeps in short slices until just before `deadline`, calling `between` after each slice (the
/// loop drains replies there, so a reply's arrival time is known to ~a slice, not to a
/// period), then spins to the deadline. `between` also says when the next reply is due (its
/// frame's send time plus the round trip the line allows): from just before then until it
/// comes (or [`REPLY_SPIN`] past due), the loop polls without sleeping, so a reply over a
/// slow line is timed as closely as one over a PTY.
fn wait_until<E>(
    deadline: Instant,
    spin: Duration,
    mut between: impl FnMut() -> Result<Option<Instant>, E>,
) -> Result<(), E> {
    loop {
        let now = Instant::now();
        if now + spin >= deadline {
            break;
        }
        let due = between()?;
        let mut left = deadline.saturating_duration_since(Instant::now() + spin);
        if let Some(due) = due {
            // Bounded by the spin window (a quarter period) either side of the due time, so
            // the loop still sleeps part of every period (see `spin_window`).
            let (early, late) = (WAKE_BEFORE_DUE.min(spin), REPLY_SPIN.min(spin));
            if now + early >= due && now < due + late {
                std::hint::spin_loop();
                continue;
            }
            if due > now {
                left = left.min((due - now).saturating_sub(early));
            }
        }
        std::thread::sleep(left.min(DRAIN_SLICE));
    }
    while Instant::now() < deadline {
        std::hint::spin_loop();
    }
    Ok(())
}

/// Runs scenario `index` in real time on a dedicated thread, emitting through `sink` and ending
/// early when it asks.
pub fn run(
    spec: &CampaignSpec,
    index: usize,
    link: &mut dyn Link,
    sink: &mut dyn RunSink,
) -> Result<RunResult, RigError> {
    // What the host offers a real-time loop, read before the loop claims any of it (reading
    // takes well under a millisecond), so that the run's timing can be read against it.
    let host = super::host::facts();
    let cpu = loop_cpu();
    // A firmware process the rig started goes on the first core, away from the loop's.
    let dut_sched_fifo = link.raise_dut_priority(cpu.map(|_| 0));
    // Everything else of this process leaves the loop's core until the run ends (the loop
    // thread, spawned below, inherits that and then pins itself to it).
    let isolation = cpu.and_then(CoreIsolation::keep_off);
    let core_isolated = isolation.is_some();
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("wiprig-rt".into())
            .spawn_scoped(scope, move || {
                let period = Duration::from_secs_f64(1.0 / f64::from(spec.timing.rate_hz));
                let mut claim = claim_realtime(cpu, spec.timing.idle_poll, period);
                claim.setup.dut_sched_fifo = dut_sched_fifo;
                claim.setup.core_isolated = core_isolated;
                let result = run_loop(spec, index, link, claim.setup, host, sink);
                release_realtime(claim);
                result
            })
            .map_err(|e| RigError::Link(super::link::LinkError::Io(e)))?
            .join()
            .unwrap_or_else(|_| {
                Err(RigError::Link(super::link::LinkError::Lost(
                    "the real-time thread panicked".into(),
                )))
            })
    })
}

/// Rig-side bookkeeping of replies in free-running mode.
struct Replies {
    /// A reply is late when its round trip exceeds this: one period more than the line allows
    /// (`crate::line::expected_round_trip_s`), so a reply that took as long as the line makes it
    /// is on time even when that is more than a period.
    late_after_us: f64,
    /// The round trip the line allows (`crate::line::expected_round_trip_s`).
    round_trip: Duration,
    /// Frames sent and not yet answered, oldest first, while a reply to them may still come
    /// on time: what [`Replies::next_due`] looks at.
    in_flight: std::collections::VecDeque<(u32, Instant)>,
    sent_at: Vec<(u32, Instant)>,
    latest_sent: Option<u32>,
    held_seq: Option<u32>,
    /// The newest sequence number a reply was matched to (its round trip recorded).
    answered_seq: Option<u32>,
    answered: u64,
    rtt: LatencyHistogram,
}

impl Replies {
    fn new(round_trip: Duration, period: Duration) -> Self {
        let never = (u32::MAX, Instant::now());
        Self {
            late_after_us: (round_trip + period).as_secs_f64() * 1e6,
            round_trip,
            in_flight: std::collections::VecDeque::with_capacity(64),
            sent_at: vec![never; SEND_RING],
            latest_sent: None,
            held_seq: None,
            answered_seq: None,
            answered: 0,
            rtt: LatencyHistogram::new(),
        }
    }

    fn sent(&mut self, seq: u32, at: Instant) {
        self.sent_at[seq as usize % SEND_RING] = (seq, at);
        self.latest_sent = Some(seq);
        if self.in_flight.len() >= SEND_RING {
            self.in_flight.pop_front();
        }
        self.in_flight.push_back((seq, at));
    }

    /// When the oldest reply still to come is due (its frame's send time plus the round trip
    /// the line allows); frames answered, or whose reply is already late, are dropped first.
    fn next_due(&mut self) -> Option<Instant> {
        let now = Instant::now();
        while let Some(&(seq, at)) = self.in_flight.front() {
            let answered = self.sent_at[seq as usize % SEND_RING].0 != seq;
            let late = now.duration_since(at).as_secs_f64() * 1e6 > self.late_after_us;
            if !(answered || late) {
                return Some(at + self.round_trip);
            }
            self.in_flight.pop_front();
        }
        None
    }

    /// Books a reply; returns it when it is newer than the command held.
    fn received(
        &mut self,
        seq: u32,
        a: ActuatorFrame,
        now: Instant,
        timing: &mut TimingMetrics,
    ) -> Option<ActuatorFrame> {
        let (sent_seq, at) = self.sent_at[seq as usize % SEND_RING];
        if sent_seq == seq {
            let rtt_us = now.duration_since(at).as_secs_f64() * 1e6;
            self.rtt.record(rtt_us);
            // Matched once: a second reply to the same frame is a duplicate.
            self.sent_at[seq as usize % SEND_RING].0 = u32::MAX;
            self.answered += 1;
            self.answered_seq = Some(seq);
            if rtt_us > self.late_after_us {
                timing.late_replies += 1;
            }
        } else if self.latest_sent.is_some_and(|l| seq < l) {
            // A duplicate, or a reply to a frame too old to be matched.
            timing.late_replies += 1;
        }
        // A late reply is still applied if it is newer than the command held (SPEC 11).
        if self.held_seq.is_none_or(|h| seq > h) && sent_seq == seq {
            self.held_seq = Some(seq);
            return Some(a);
        }
        None
    }
}

fn run_loop(
    spec: &CampaignSpec,
    index: usize,
    link: &mut dyn Link,
    setup: RealtimeSetup,
    host: HostFacts,
    sink: &mut dyn RunSink,
) -> Result<RunResult, RigError> {
    // An emulated line is paced by the link from the handshake on.
    let line = spec.line_of(index);
    if let Some(l) = &line
        && !link.pace(l)
    {
        return Err(RigError::Spec(super::error::SpecError::new(
            "line",
            "this link cannot pace an emulated line in real time (use the pty link)",
        )));
    }
    let mut run = RunLoop::start(spec, index, link, sink)?;
    let period = Duration::from_secs_f64(run.dt());
    let spin = spin_window(period);
    debug_assert_eq!(setup.spin_window_us, spin.as_micros() as u64);
    let mut jitter = LatencyHistogram::new();
    let round_trip_s = super::line::expected_round_trip_s(spec, index);
    let mut replies = Replies::new(Duration::from_secs_f64(round_trip_s), period);
    // Spin for the reply only when it can come within the spin (not over a slow line).
    let reply_spin = if round_trip_s * 1e6 < REPLY_SPIN.as_micros() as f64 {
        REPLY_SPIN
    } else {
        Duration::ZERO
    };
    let mut started = false;
    let mut overruns = 0u64;
    let budget = TimingBudget::resolve(
        spec.timing.max_stall_ms,
        spec.timing.max_overrun_rate,
        spec.timing.on_budget,
        unstable_pole(&run.emulation.params),
    );
    let mut watch = BudgetWatch::new(budget, run.steps() as u64);
    // Frames sent (or dropped on the way by a fault): what `frames_lost` counts against.
    let mut sent = 0u64;
    let mut end = RunEnd::Completed;
    let epoch = Instant::now() + period;
    let give_up = epoch + Duration::from_secs_f64(MAX_CALIBRATION_S + 1.0);
    let mut tick: u32 = 0;
    while run.k < run.steps() {
        let deadline = epoch + period * tick;
        let t = run.t();
        if let Some(stopped) = run.stop_requested(t) {
            end = stopped;
            break;
        }
        if let Err(e) = wait_until(deadline, spin, || {
            drain(&mut run, &mut replies, t)?;
            Ok::<_, super::link::LinkError>(replies.next_due())
        }) {
            end = RunEnd::LinkLost {
                at_s: t,
                message: e.to_string(),
            };
            break;
        }
        let now = Instant::now();
        let late = now.duration_since(deadline);
        jitter.record(late.as_secs_f64() * 1e6);
        // Woken after the next deadline: the loop was away (a stall) for `missed` whole
        // periods. Those periods are not run late, back to back, as a burst of stale frames
        // the DUT would take for compressed time: the plant moves through them with the held
        // command (below), and only the current period sends a frame.
        let missed = (late.as_nanos() / period.as_nanos()) as u64;
        overruns += missed;
        tick += 1 + missed as u32;
        let deadline = deadline + period * missed as u32;
        if started && watch.woke(t, late.as_secs_f64(), missed) && watch.must_abort() {
            end = RunEnd::Interrupted {
                at_s: t,
                reason: format!(
                    "aborted: the rig broke its timing budget: {}",
                    watch.report_breach()
                ),
            };
            break;
        }
        run.tx
            .link
            .set_time_us(now.duration_since(epoch).as_micros() as u64);
        if let Err(e) = drain(&mut run, &mut replies, t) {
            end = RunEnd::LinkLost {
                at_s: t,
                message: e.to_string(),
            };
            break;
        }
        if !started {
            // The robot stays on the stand until the DUT runs and has calibrated.
            started = run.held.status.contains(StatusFlags::RUNNING)
                && !run.held.status.contains(StatusFlags::BIAS_CALIBRATING);
            if !started && now > give_up {
                return Err(RigError::NotStarted);
            }
        }
        let t = if started {
            // The stall's periods first, with the command the DUT last gave (it had no chance
            // to give another), then this one's.
            for _ in 0..(missed as usize).min(run.steps() - run.k - 1) {
                run.advance()?;
            }
            let t = run.t();
            run.advance()?;
            t
        } else {
            t
        };
        let rig_time_us = now.duration_since(epoch).as_micros() as u64;
        let seq = match run.send_sensor_frame(t, rig_time_us) {
            // No frames while the DUT is without power.
            Ok(Sent::PowerOff) => continue,
            // Dropped on the way: it will count as lost.
            Ok(Sent::Dropped) => {
                sent += 1;
                continue;
            }
            Ok(Sent::Frame(seq)) => seq,
            Err(e) => {
                end = RunEnd::LinkLost {
                    at_s: t,
                    message: e.to_string(),
                };
                break;
            }
        };
        replies.sent(seq, Instant::now());
        sent += 1;
        // A healthy DUT answers within tens of microseconds: poll for it without sleeping for
        // a short while, so its arrival is timed to the microsecond (the sleep slices below
        // would round it up to ~50-100 us) and the command is held as early as possible.
        // Bounded to half the period (see `spin_window`).
        let until = (Instant::now() + reply_spin).min(deadline + period / 2);
        while replies.answered_seq != Some(seq) && Instant::now() < until {
            if let Err(e) = drain(&mut run, &mut replies, t) {
                end = RunEnd::LinkLost {
                    at_s: t,
                    message: e.to_string(),
                };
                break;
            }
            std::hint::spin_loop();
        }
        if matches!(end, RunEnd::LinkLost { .. }) {
            break;
        }
    }
    if !matches!(end, RunEnd::LinkLost { .. }) {
        // Collect the replies still in flight before counting losses.
        let until = Instant::now()
            + Duration::from_millis(u64::from(spec.timing.reply_timeout_ms).min(200));
        let t = run.steps() as f64 * run.dt();
        while Instant::now() < until {
            if drain(&mut run, &mut replies, t).is_err() {
                break;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    run.timing.frames_lost = sent.saturating_sub(replies.answered);
    run.timing.set_jitter(&jitter, overruns);
    debug_assert!(overruns >= watch.overruns());
    run.timing.set_rtt(&replies.rtt);
    run.timing.line = line.map(|l| {
        // What the pacing was set to give each reply (the measured round trip is beside it).
        let mut stats = super::line::LineStats::new(l, spec.timing.rate_hz);
        stats.book_each(round_trip_s / run.dt(), replies.answered);
        stats.report()
    });
    let clock = ClockReport {
        realtime: Some(setup),
        budget: Some(watch.report()),
        host: Some(host),
    };
    Ok(run.finish(end, clock))
}

/// Takes every reply that has arrived, without waiting: the newest is held, the DUT's fault
/// reports are booked at run time `t`.
fn drain(
    run: &mut RunLoop<'_, '_, '_>,
    replies: &mut Replies,
    t: f64,
) -> Result<(), super::link::LinkError> {
    while let Some(frame) = run.tx.link.recv(Duration::ZERO)? {
        match frame.message {
            Message::ActuatorFrame(a) => {
                let now = Instant::now();
                if let Some(newer) = replies.received(frame.seq, a, now, &mut run.timing) {
                    run.held = newer;
                }
            }
            Message::Fault(fault) => run.dut_reported(t, &fault),
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_sleeps_part_of_every_period_at_any_rate() {
        assert_eq!(
            spin_window(Duration::from_millis(1)),
            Duration::from_micros(200)
        );
        assert_eq!(
            spin_window(Duration::from_micros(100)),
            Duration::from_micros(25)
        );
        // Spinning for the reply (at most half a period) plus spinning to the deadline stays
        // under the kernel's default real-time budget of 95 %, or the loop gets throttled for
        // 50 ms every second.
        for rate_hz in [100u32, 1000, 2000, 5000, 10_000, 20_000] {
            let period = Duration::from_secs_f64(1.0 / f64::from(rate_hz));
            let busy = (period / 2 + spin_window(period)).as_secs_f64() / period.as_secs_f64();
            assert!(busy <= 0.75 + 1e-9, "{rate_hz} Hz: busy {busy}");
        }
    }
}
