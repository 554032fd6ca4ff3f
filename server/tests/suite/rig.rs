//! The rig engine end to end: presets reproduce the paper, lockstep is deterministic, the links
//! agree, and a DUT that dies mid-run ends the run `link_lost` with its data.

use wiprig_server::rig::campaign::{CollectedRun, open_link, run_scenario};
use wiprig_server::rig::link::SerialDevices;
use wiprig_server::rig::link::{FirmwareCommand, LinkKind, PtyLink};
use wiprig_server::rig::lockstep::{self, RunEnd};
use wiprig_server::rig::presets;
use wiprig_server::rig::sink::SeriesCollector;
use wiprig_server::rig::spec::CampaignSpec;

fn paper_b(link: LinkKind) -> CampaignSpec {
    let mut spec = presets::preset("paper-b").unwrap();
    spec.link = link;
    spec
}

/// paper-b's HFMC-on scenario, shortened: the push and the yield happen in the first 6 s.
fn short_hfmc_on(link: LinkKind) -> CampaignSpec {
    let mut spec = paper_b(link);
    spec.scenarios.retain(|s| s.name == "hfmc-on");
    spec.scenarios[0].duration_s = 6.0;
    spec
}

#[test]
fn paper_b_without_hfmc_exceeds_the_bound_and_with_hfmc_yields() {
    let spec = paper_b(LinkKind::Wire);
    let off = run_scenario(&spec, 0).unwrap();
    let on = run_scenario(&spec, 1).unwrap();
    assert!(
        off.passed && on.passed,
        "{:?} {:?}",
        off.criteria,
        on.criteria
    );
    assert!(off.metrics.max_tilt_deg > 20.0 && !off.metrics.tilt_bound_held);
    assert!(
        on.metrics.tilt_bound_held && on.metrics.max_tilt_rad <= 0.35,
        "{}",
        on.metrics.max_tilt_rad
    );
    assert!(
        (-15.0..=-5.0).contains(&on.metrics.final_phi_rad),
        "{}",
        on.metrics.final_phi_rad
    );
    assert_eq!(on.firmware.name, "wiprig-rs");
    assert_eq!(on.timing.frames_lost, 0);
    assert_eq!(on.series.len(), 60_000);
    // The firmware removes the axle's acceleration from the accelerometer, so the tilt
    // estimate holds through the push (uncompensated it was 0.07 rad off).
    let (theta, theta_hat) = (
        on.series.channel("theta").unwrap(),
        on.series.channel("theta_hat").unwrap(),
    );
    let worst = theta
        .iter()
        .zip(theta_hat)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.02, "tilt estimate off by {worst} rad");
}

#[test]
fn paper_a_per_step_estimates_are_within_ten_percent_and_the_bound_holds() {
    let spec = presets::preset("paper-a").unwrap();
    let r = run_scenario(&spec, 0).unwrap();
    assert!(r.passed, "{:?}", r.criteria);
    assert_eq!(r.metrics.steps.len(), 6);
    for (k, step) in r.metrics.steps.iter().enumerate() {
        let weights = (k + 1) as f64;
        assert!((step.true_force_n - weights * 0.5 * 9.81).abs() < 1e-9);
        let mean = step.mean_td_hat_nm.unwrap();
        assert!(
            (mean - step.true_torque_nm).abs() <= 0.1 * step.true_torque_nm,
            "step {k}: {mean} vs {}",
            step.true_torque_nm
        );
    }
    assert!(r.metrics.tilt_bound_held);
}

fn assert_same_series(a: &CollectedRun, b: &CollectedRun) {
    assert_eq!(a.series.len(), b.series.len());
    for ch in ["theta", "phi", "fd_hat", "voltage"] {
        let (x, y) = (a.series.channel(ch).unwrap(), b.series.channel(ch).unwrap());
        assert!(
            x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()),
            "channel {ch} differs"
        );
    }
}

#[test]
fn lockstep_is_deterministic_for_a_seed() {
    let spec = short_hfmc_on(LinkKind::Wire);
    let a = run_scenario(&spec, 0).unwrap();
    let b = run_scenario(&spec, 0).unwrap();
    assert_same_series(&a, &b);
    let mut other_seed = spec.clone();
    other_seed.seed += 1;
    let c = run_scenario(&other_seed, 0).unwrap();
    let differs = a.series.channel("fd_hat").unwrap() != c.series.channel("fd_hat").unwrap();
    assert!(differs, "another seed gives other sensor noise");
}

#[test]
fn in_process_wire_and_pty_links_give_the_same_run() {
    let in_process = run_scenario(&short_hfmc_on(LinkKind::InProcess), 0).unwrap();
    let wire = run_scenario(&short_hfmc_on(LinkKind::Wire), 0).unwrap();
    let pty = run_scenario(&short_hfmc_on(LinkKind::Pty), 0).unwrap();
    // Same frames in, same firmware, same arithmetic: the transports must not change a bit.
    assert_same_series(&in_process, &wire);
    assert_same_series(&wire, &pty);
    assert!(matches!(pty.end, RunEnd::Completed));
    assert_eq!(pty.timing.crc_errors, 0);
}

#[test]
fn a_firmware_killed_mid_run_ends_the_run_link_lost_with_its_data() {
    let firmware = FirmwareCommand::rust_firmware();
    // `timeout -s KILL` starts the firmware (which announces its port) and kills it 0.5 s later.
    let doomed = FirmwareCommand {
        program: "timeout".into(),
        args: vec![
            "-s".into(),
            "KILL".into(),
            "0.5".into(),
            firmware.program.to_string_lossy().into_owned(),
        ],
    };
    let spec = paper_b(LinkKind::Pty);
    let mut link = PtyLink::spawn(&doomed).expect("spawn firmware under timeout");
    let r = lockstep_collected(&spec, 1, &mut link);
    let RunEnd::LinkLost { at_s, message } = &r.end else {
        panic!("expected link_lost, got {:?}", r.end)
    };
    assert!(!r.passed);
    assert!(*at_s > 0.0 && *at_s < 60.0, "lost at {at_s}: {message}");
    // The data so far is kept, up to the period before the loss.
    let t = r.series.channel("t").unwrap();
    let last = *t.last().expect("samples before the loss");
    assert!(
        at_s - last <= 3.0e-3 + 1e-9,
        "last sample {last} s, lost at {at_s} s"
    );
}

#[test]
fn campaign_specs_reject_bad_values_naming_the_field() {
    let base = presets::preset_json("paper-b").unwrap();
    let cases = [
        (
            base.replace("\"duration_s\": 10.0", "\"duration_s\": -1"),
            "scenarios[0].duration_s",
        ),
        (base.replace("\"h\": -0.4", "\"h\": 0.4"), "controller.h"),
        (
            base.replace(
                "\"metric\": \"tilt_bound_held\", \"op\": \"==\", \"limit\": 0",
                "\"metric\": \"tilt_held\", \"op\": \"==\", \"limit\": 0",
            ),
            "tilt_held",
        ),
        (
            base.replace("\"seed\": 2", "\"seed\": 2, \"sede\": 3"),
            "sede",
        ),
        (
            base.replace(
                "\"peak_n\": 50.0}]},\n      \"criteria\": [{\"metric\": \"tilt_bound_held\"",
                "\"peak_n\": \"big\"}]},\n      \"criteria\": [{\"metric\": \"tilt_bound_held\"",
            ),
            "peak_n",
        ),
    ];
    for (text, needle) in cases {
        assert_ne!(text, base, "the test case must change the spec ({needle})");
        let err = CampaignSpec::from_json(&text).unwrap_err().to_string();
        assert!(err.contains(needle), "{needle}: {err}");
    }
    let mut link = "serial:".parse::<LinkKind>();
    assert!(link.is_err());
    link = "serial:/dev/ttyUSB0@446429".parse();
    assert_eq!(
        link.unwrap(),
        LinkKind::Serial {
            path: "/dev/ttyUSB0".into(),
            baud: 446_429
        }
    );
    assert!(
        open_link(
            &LinkKind::Serial {
                path: "/nonexistent/tty".into(),
                baud: 9600
            },
            "rust",
            &SerialDevices::Paths
        )
        .is_err()
    );
}

#[test]
fn a_serial_link_too_slow_for_the_rate_is_refused_with_the_figures() {
    let mut spec = short_hfmc_on(LinkKind::Serial {
        path: "/dev/null".into(),
        baud: 115_200,
    });
    let err = run_scenario(&spec, 0).unwrap_err().to_string();
    assert!(
        err.contains("115200 baud cannot carry 1000 Hz") && err.contains("280000 bit/s"),
        "{err}"
    );
    // 446429 baud (the F2808's nearest to 460800) fits 1 kHz: the refusal is then the device.
    spec.link = LinkKind::Serial {
        path: "/nonexistent/tty".into(),
        baud: 446_429,
    };
    let err = run_scenario(&spec, 0).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/tty"), "{err}");
}

/// Timing thresholds belong in benchmarks (this machine is noisy): the test asserts that a
/// real-time run completes, keeps the robot up and reports every timing figure.
#[test]
fn a_realtime_run_on_the_pty_link_completes_and_reports_its_timing() {
    let mut spec = short_hfmc_on(LinkKind::Pty);
    spec.timing.mode = wiprig_server::rig::spec::TimingMode::Realtime;
    spec.scenarios[0].duration_s = 3.0;
    let r = run_scenario(&spec, 0).unwrap();
    assert!(matches!(r.end, RunEnd::Completed), "{:?}", r.end);
    assert_eq!(r.series.len(), 3000);
    // The controller holds the bound unless the host stalled the rig past its budget: then
    // the run is invalid, naming the stall, and never a controller failure.
    match r.verdict() {
        wiprig_server::rig::lockstep::RunVerdict::Invalid => {
            let why = r.invalid.as_deref().unwrap();
            assert!(
                why.contains("late at t =") || why.contains("overran"),
                "{why}"
            );
            eprintln!("note: the host stalled the rig: {why}");
        }
        _ => assert!(
            r.metrics.tilt_bound_held,
            "max tilt {}",
            r.metrics.max_tilt_rad
        ),
    }
    let t = &r.timing;
    for (name, v) in [
        ("period_jitter_p50_us", t.period_jitter_p50_us),
        ("period_jitter_p99_us", t.period_jitter_p99_us),
        ("period_jitter_max_us", t.period_jitter_max_us),
        ("rtt_p50_us", t.rtt_p50_us),
        ("rtt_p99_us", t.rtt_p99_us),
    ] {
        let v = v.unwrap_or_else(|| panic!("{name} missing"));
        assert!(v.is_finite() && v >= 0.0, "{name} = {v}");
    }
    assert!(t.overruns.is_some());
    assert!(!t.jitter_histogram.is_empty());
    let setup = r.realtime.expect("the run records the scheduling it got");
    // The firmware process the rig started was asked for SCHED_FIFO too; whether it got it
    // depends on the privileges here, but the rig always tries, and says so, for a pty DUT.
    assert!(setup.dut_sched_fifo.is_some(), "{setup:?}");
    // With a core to spare, the process's other threads were kept off the loop's.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    assert_eq!(setup.core_isolated, cores >= 2, "{setup:?}");
    // Where the PM QoS device can be written, the run held idle CPUs at wake-up latency 0.
    let pm_qos_writable = std::fs::File::options()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_ok();
    assert_eq!(
        setup.cpu_latency_us,
        pm_qos_writable.then_some(0),
        "{setup:?}"
    );
    // Most frames are answered; a noisy host may lose a few at the very end.
    assert!(t.frames_lost < 30, "{} frames lost", t.frames_lost);
}

/// `timing.idle_poll` is on unless the spec says otherwise; off, the run asks for no PM QoS
/// limit and records that it held none.
#[test]
fn a_realtime_run_without_idle_polling_records_no_latency_limit() {
    let spec: wiprig_server::rig::spec::CampaignSpec = serde_json::from_str(
        r#"{"name": "x", "timing": {"mode": "realtime"}, "scenarios": [{"name": "s", "duration_s": 1}]}"#,
    )
    .unwrap();
    assert!(spec.timing.idle_poll, "on by default");
    let mut spec = short_hfmc_on(LinkKind::InProcess);
    spec.timing.mode = wiprig_server::rig::spec::TimingMode::Realtime;
    spec.timing.idle_poll = false;
    spec.scenarios[0].duration_s = 0.5;
    let r = run_scenario(&spec, 0).unwrap();
    assert!(matches!(r.end, RunEnd::Completed), "{:?}", r.end);
    let setup = r.realtime.expect("the run records the scheduling it got");
    assert_eq!(setup.cpu_latency_us, None, "{setup:?}");
}

/// A link whose DUT stops answering after `answered` replies, waiting out each timeout as a
/// real link does.
struct FallsSilent {
    inner: Box<dyn wiprig_server::rig::link::Link>,
    answered: u32,
}

impl wiprig_server::rig::link::Link for FallsSilent {
    fn send(
        &mut self,
        frame: &wiprig_protocol::Frame,
    ) -> Result<(), wiprig_server::rig::link::LinkError> {
        self.inner.send(frame)
    }

    fn recv(
        &mut self,
        timeout: std::time::Duration,
    ) -> Result<Option<wiprig_protocol::Frame>, wiprig_server::rig::link::LinkError> {
        if self.answered == 0 {
            std::thread::sleep(timeout);
            return Ok(None);
        }
        let frame = self.inner.recv(timeout)?;
        if frame.is_some() {
            self.answered -= 1;
        }
        Ok(frame)
    }

    fn set_time_us(&mut self, now_us: u64) {
        self.inner.set_time_us(now_us)
    }
}

#[test]
fn a_lockstep_dut_that_falls_silent_ends_the_run_as_link_lost_after_the_silence_limit() {
    use wiprig_server::rig::lockstep::{MAX_SILENCE, RunEnd};
    let spec = CampaignSpec::from_json(
        r#"{"name": "x", "link": "in-process", "timing": {"reply_timeout_ms": 250},
            "scenarios": [{"name": "s", "duration_s": 600}]}"#,
    )
    .unwrap();
    let inner =
        wiprig_server::rig::campaign::open_link(&spec.link, "rust", &SerialDevices::Paths).unwrap();
    let mut link = FallsSilent {
        inner,
        answered: 2000,
    };
    let started = std::time::Instant::now();
    let r = lockstep_collected(&spec, 0, &mut link);
    let took = started.elapsed();
    let RunEnd::LinkLost { at_s, message } = &r.end else {
        panic!("ended {:?}", r.end);
    };
    assert!(message.contains("answered none"), "{message}");
    // It ran while the DUT answered, then waited out the silence limit, not 600 s x 250 ms.
    assert!(*at_s > 1.0 && *at_s < 3.0, "{at_s}");
    assert!(took >= MAX_SILENCE && took < MAX_SILENCE * 2, "{took:?}");
}

/// FNV-1a over every sample's bit pattern, channel by channel.
fn series_digest(r: &CollectedRun) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for channel in wiprig_server::rig::series::CHANNELS {
        for v in r.series.channel(channel).unwrap() {
            for b in v.to_bits().to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x100_0000_01b3);
            }
        }
    }
    h
}

#[test]
fn lockstep_series_are_bit_for_bit_those_of_the_recorded_digest() {
    // Recorded from the lockstep loop before real-time runs got a timing budget and stall
    // handling: those changes must not move a single bit of a lockstep run.
    let spec = short_hfmc_on(LinkKind::Wire);
    let r = run_scenario(&spec, 0).unwrap();
    assert_eq!(r.series.len(), 6000);
    assert_eq!(series_digest(&r), GOLDEN_DIGEST, "{:#x}", series_digest(&r));
}

const GOLDEN_DIGEST: u64 = 0x1f72_88d5_fcad_6000;

/// Scenario `index` of `spec` in lockstep over `link`, keeping the series.
fn lockstep_collected(
    spec: &CampaignSpec,
    index: usize,
    link: &mut dyn wiprig_server::rig::link::Link,
) -> CollectedRun {
    let mut sink = SeriesCollector::default();
    let result = lockstep::run(spec, index, link, &mut sink).unwrap();
    CollectedRun {
        result,
        series: sink.series(),
    }
}
