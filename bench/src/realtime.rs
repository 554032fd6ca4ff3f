//! Item 3: real-time loop quality on the `pty` link (the Rust firmware as a process on a
//! pseudo-terminal): 1 kHz for 60 s and 10 kHz for 10 s (`--quick`: 5 s and 2 s). Period jitter
//! p50/p99/max, overruns, round trip p50/p99. The baseline is the bare timer: the same
//! sleep-then-spin wait to absolute deadlines with no work and no link, measured just before,
//! which is what the OS gives any loop on this machine.

use super::{Figure, Options, Target, quantile};
use wiprig_rig::campaign;
// The bare timer and the steal reading are `wiprig check-host`'s (`rig::host`): one
// implementation, so this baseline and the host check measure the same thing. The PTY echo
// waits for its deadlines the same way.
use anyhow::Context;
use std::time::Duration;
pub(super) use wiprig_rig::host::sleep_then_spin;
use wiprig_rig::host::{bare_timer, steal_ms};
use wiprig_rig::link::{LinkKind, SerialDevices};
use wiprig_rig::metrics::TimingMetrics;
use wiprig_rig::os::loop_cpu;
use wiprig_rig::plan::{Limits, Plan};
use wiprig_rig::sink::NoSink;
use wiprig_rig::spec::{CampaignSpec, TimingMode};

/// The bench campaign as a real-time pty run at `rate_hz` for `duration_s`.
pub fn realtime_spec(rate_hz: u32, duration_s: f64) -> CampaignSpec {
    let mut spec = super::paper_b_hfmc_on();
    spec.link = LinkKind::Pty;
    spec.timing.mode = TimingMode::Realtime;
    spec.timing.rate_hz = rate_hz;
    spec.scenarios[0].duration_s = duration_s;
    // Timing is what is measured here; the scenario's physics criteria stay as they are.
    spec
}

/// Runs the real-time pty run; its timing figures and what scheduling it got.
pub fn run_pty(
    rate_hz: u32,
    duration_s: f64,
    idle_poll: bool,
) -> anyhow::Result<(TimingMetrics, String)> {
    let mut spec = realtime_spec(rate_hz, duration_s);
    spec.timing.idle_poll = idle_poll;
    let plan = Plan::build(spec, &Limits::default())?;
    let result = campaign::run(&plan.runs[0], &SerialDevices::Paths, &mut NoSink)
        .with_context(|| format!("real-time pty run at {rate_hz} Hz"))?;
    let setup = result.realtime.map_or("?".into(), |s| {
        format!(
            "SCHED_FIFO {}, memory locked {}, cpu {:?}, firmware process SCHED_FIFO {:?}, \
             CPU wake-up latency limit {:?} us, other threads kept off the loop's core {}",
            s.sched_fifo,
            s.memory_locked,
            s.cpu,
            s.dut_sched_fifo,
            s.cpu_latency_us,
            s.core_isolated
        )
    });
    Ok((result.timing, setup))
}

pub fn measure(opts: &Options) -> anyhow::Result<Vec<Figure>> {
    let plans: [(u32, f64, bool); 2] = if opts.quick {
        [(1000, 5.0, true), (10_000, 2.0, false)]
    } else {
        [(1000, 60.0, true), (10_000, 10.0, false)]
    };
    let mut figures = Vec::new();
    for (rate_hz, duration_s, judged) in plans {
        let label = format!("{} kHz, {duration_s} s", rate_hz / 1000);
        // The bare timer runs as long as the run: a VM's rare long stalls are what the max and
        // the overruns count, and a shorter baseline would see fewer of them.
        let cpu = loop_cpu().unwrap_or(0);
        opts.say(format!("realtime: bare timer at {label}"));
        let steal_before = steal_ms(cpu);
        let bare = bare_timer(rate_hz, Duration::from_secs_f64(duration_s)).late_us;
        let steal_bare = steal_ms(cpu).zip(steal_before).map(|(b, a)| b - a);
        opts.say(format!("realtime: pty run at {label}"));
        let steal_before = steal_ms(cpu);
        let (t, setup) = run_pty(rate_hz, duration_s, true)?;
        let steal_run = steal_ms(cpu).zip(steal_before).map(|(b, a)| b - a);
        // The round trip's baselines, at the judged rate only (where idle gaps are long), each
        // a third as long as the run: the same run with idle CPUs free to halt (no PM QoS
        // request), and the bare PTY echo (the kernel path with nothing behind it).
        let baselines = if judged {
            let seconds = duration_s / 3.0;
            opts.say(format!(
                "realtime: pty run at {} kHz, {seconds:.1} s, idle CPUs halting",
                rate_hz / 1000
            ));
            let halting = run_pty(rate_hz, seconds, false)?.0;
            opts.say(format!(
                "realtime: bare PTY echo at {} kHz, {seconds:.1} s",
                rate_hz / 1000
            ));
            let echo = super::pty_echo::measure(rate_hz, Duration::from_secs_f64(seconds))?;
            Some((halting, echo, seconds))
        } else {
            None
        };
        let v = |x: Option<f64>| x.unwrap_or(f64::NAN);
        let tgt = |f: Figure, target: Target| if judged { f.target(target) } else { f };
        let bare_label = "bare timer, us";
        figures.push(
            Figure::new(
                3,
                format!("jitter p50, {label}"),
                v(t.period_jitter_p50_us),
                "us",
            )
            .vs(bare_label, quantile(&bare, 0.5)),
        );
        figures.push(tgt(
            Figure::new(
                3,
                format!("jitter p99, {label}"),
                v(t.period_jitter_p99_us),
                "us",
            )
            .vs(bare_label, quantile(&bare, 0.99)),
            Target::AtMost(20.0),
        ));
        figures.push(tgt(
            Figure::new(
                3,
                format!("jitter max, {label}"),
                v(t.period_jitter_max_us),
                "us",
            )
            .vs(bare_label, bare.last().copied().unwrap_or(f64::NAN)),
            Target::AtMost(200.0),
        ));
        let overruns = t.overruns.map_or(f64::NAN, |o| o as f64);
        let bare_overruns = bare
            .iter()
            .filter(|&&j| j >= 1e6 / f64::from(rate_hz))
            .count();
        figures.push(tgt(
            Figure::new(3, format!("overruns, {label}"), overruns, "")
                .vs("bare timer", bare_overruns as f64)
                .note(format!(
                    "frames lost {}, late replies {}, crc errors {}; {setup}",
                    t.frames_lost, t.late_replies, t.crc_errors
                )),
            Target::AtMost(0.0),
        ));
        let echo_label = |seconds: f64| format!("bare PTY echo, {seconds:.0} s, us");
        let rtt_p50 = Figure::new(3, format!("round trip p50, {label}"), v(t.rtt_p50_us), "us");
        let rtt_p99 = Figure::new(3, format!("round trip p99, {label}"), v(t.rtt_p99_us), "us");
        match &baselines {
            Some((halting, echo, seconds)) => {
                figures.push(rtt_p50.vs(echo_label(*seconds), quantile(&echo.rtt_us, 0.5)));
                figures.push(tgt(
                    rtt_p99
                        .vs(echo_label(*seconds), quantile(&echo.rtt_us, 0.99))
                        .note(format!(
                            "the echo: the same PTY path and scheduling, no codec, controller or \
                             rig work, waiting as the loop does; {} echoes, max {:.0} us, {} lost",
                            echo.rtt_us.len(),
                            echo.rtt_us.last().copied().unwrap_or(f64::NAN),
                            echo.lost
                        )),
                    Target::AtMost(100.0),
                ));
                figures.push(
                    Figure::new(
                        3,
                        format!("round trip p99, idle CPUs halting, {seconds:.0} s"),
                        v(halting.rtt_p99_us),
                        "us",
                    )
                    .vs("idle CPUs polling (the run above), us", v(t.rtt_p99_us))
                    .note(format!(
                        "the same run without the PM QoS request (timing.idle_poll false); p50 \
                         {:.0} us",
                        v(halting.rtt_p50_us)
                    )),
                );
            }
            None => {
                figures.push(rtt_p50);
                figures.push(tgt(rtt_p99, Target::AtMost(100.0)));
            }
        }
        figures.push(
            Figure::new(
                3,
                format!("CPU {cpu} stolen by the hypervisor, {label}"),
                steal_run.unwrap_or(f64::NAN),
                "ms",
            )
            .vs("during the bare timer, ms", steal_bare.unwrap_or(f64::NAN))
            .note(
                "/proc/stat steal of the loop's CPU over the run (10 ms ticks): time the VM was \
                 not running this vCPU at all, which no code in the loop can win back",
            ),
        );
    }
    Ok(figures)
}
