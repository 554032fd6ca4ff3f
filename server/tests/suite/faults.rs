//! Fault injection: each fault has the effect it claims, is reproducible, and is refused where
//! the link cannot apply it.

use wiprig_server::rig::campaign::{CollectedRun, run_scenario};
use wiprig_server::rig::link::LinkKind;
use wiprig_server::rig::lockstep::RunEnd;
use wiprig_server::rig::spec::CampaignSpec;

fn campaign(link: &str, faults: &str, disturbance: &str) -> CampaignSpec {
    let text = format!(
        r#"{{
  "name": "faults", "link": "{link}", "seed": 7,
  "scenarios": [{{"name": "stand", "duration_s": 4.0, "faults": {faults}, "disturbance": {disturbance}}}]
}}"#
    );
    CampaignSpec::from_json(&text).unwrap()
}

fn run(link: &str, faults: &str) -> CollectedRun {
    run_scenario(&campaign(link, faults, "[]"), 0).unwrap()
}

fn mean(r: &CollectedRun, channel: &str, from: f64, to: f64) -> f64 {
    let t = r.series.channel("t").unwrap();
    let x = r.series.channel(channel).unwrap();
    let v: Vec<f64> = t
        .iter()
        .zip(x)
        .filter(|(t, _)| **t >= from && **t < to)
        .map(|(_, x)| *x)
        .collect();
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn byte_corruption_is_counted_as_crc_errors_and_the_run_completes() {
    let clean = run("wire", "[]");
    assert_eq!((clean.timing.crc_errors, clean.timing.frames_lost), (0, 0));
    let noisy = run(
        "wire",
        r#"[{"from_s": 1.0, "to_s": 3.0, "fault": {"type": "link", "corrupt_byte_probability": 0.01}}]"#,
    );
    assert!(matches!(noisy.end, RunEnd::Completed));
    assert!(
        noisy.timing.crc_errors > 50,
        "crc errors {}",
        noisy.timing.crc_errors
    );
    // A corrupted sensor frame gets no reply: it is lost and the last command is held.
    assert!(
        noisy.timing.frames_lost > 50,
        "lost {}",
        noisy.timing.frames_lost
    );
    assert!(
        !noisy.metrics.fell,
        "a 1 % bit-error line must not topple the robot"
    );
    // Reproducible: the line noise has its own seeded stream.
    let again = run(
        "wire",
        r#"[{"from_s": 1.0, "to_s": 3.0, "fault": {"type": "link", "corrupt_byte_probability": 0.01}}]"#,
    );
    assert_eq!(noisy.timing.crc_errors, again.timing.crc_errors);
    assert_eq!(noisy.series.channel("theta"), again.series.channel("theta"));
}

#[test]
fn dropped_frames_hold_the_last_command() {
    let r = run(
        "in-process",
        r#"[{"from_s": 1.0, "to_s": 2.0, "fault": {"type": "link", "drop_frame_probability": 0.2}}]"#,
    );
    let lost = r.timing.frames_lost;
    assert!(
        (120..=280).contains(&lost),
        "about 200 of 1000 frames dropped, got {lost}"
    );
    assert!(!r.metrics.fell);
}

#[test]
fn an_accelerometer_bias_tilts_the_robot_by_the_false_angle() {
    let clean = run("in-process", "[]");
    // +100 LSB on accel_x = +1 m/s^2, which reads as about -0.1 rad of tilt: the complementary
    // filter drifts toward it (time constant 2 s), and the controller, levelling what it
    // believes, leans the body the other way.
    let biased = run(
        "in-process",
        r#"[{"from_s": 1.0, "to_s": 4.0, "fault": {"type": "sensor", "channel": "accel_x", "bias_lsb": 100}}]"#,
    );
    let shift = mean(&biased, "theta", 3.0, 4.0) - mean(&clean, "theta", 3.0, 4.0);
    let believed = mean(&biased, "theta_hat", 3.0, 4.0) - mean(&clean, "theta_hat", 3.0, 4.0);
    let estimate_error = believed - shift;
    assert!(
        estimate_error < -0.03,
        "the tilt estimate is biased negative: {estimate_error} rad"
    );
    assert!(shift > 0.005, "the body leans forward: {shift} rad");
}

#[test]
fn a_dead_amplifier_lets_the_robot_tip() {
    // Upright and undisturbed the robot sits on an (unstable) equilibrium; a light 10 N lean
    // shows what the missing torque means.
    let lean = r#"[{"type": "step", "start_s": 1.0, "force_n": 10.0}]"#;
    let dead = r#"[{"from_s": 1.0, "to_s": 4.0, "fault": {"type": "actuator", "gain": 0.0}}]"#;
    let r = run_scenario(&campaign("in-process", dead, lean), 0).unwrap();
    let healthy = run_scenario(&campaign("in-process", "[]", lean), 0).unwrap();
    let (dead_deg, ok_deg) = (r.metrics.max_tilt_deg, healthy.metrics.max_tilt_deg);
    assert!(
        dead_deg > 5.0 && dead_deg > 3.0 * ok_deg,
        "dead {dead_deg} deg vs healthy {ok_deg} deg"
    );
    assert!(
        r.metrics.fell,
        "without torque the leaning robot falls: max {dead_deg} deg"
    );
    assert!(!healthy.metrics.fell);
    let weak = run(
        "in-process",
        r#"[{"from_s": 1.0, "to_s": 4.0, "fault": {"type": "actuator", "gain": 0.8, "dead_band_v": 0.2}}]"#,
    );
    assert!(
        !weak.metrics.fell,
        "a 20 % weaker bridge with a dead band still balances"
    );
}

#[test]
fn a_stuck_gyro_is_applied_only_inside_its_window() {
    let clean = run("in-process", "[]");
    let stuck = run(
        "in-process",
        r#"[{"from_s": 2.0, "to_s": 2.5, "fault": {"type": "sensor", "channel": "gyro", "stuck": true}}]"#,
    );
    let t = clean.series.channel("t").unwrap();
    let before = t.iter().position(|&x| x >= 1.99).unwrap();
    let (a, b) = (
        clean.series.channel("theta").unwrap(),
        stuck.series.channel("theta").unwrap(),
    );
    assert_eq!(a[..before], b[..before], "identical before the window");
    assert_ne!(a[before + 600..], b[before + 600..], "different after it");
}

#[test]
fn faults_that_cannot_apply_or_make_no_sense_are_refused_naming_the_fault() {
    let text = |link: &str, fault: &str| {
        format!(
            r#"{{"name": "f", "link": "{link}", "scenarios": [{{"name": "s", "duration_s": 1, "faults": [{fault}]}}]}}"#
        )
    };
    let cases = [
        (
            "in-process",
            r#"{"from_s": 0, "to_s": 1, "fault": {"type": "link", "corrupt_byte_probability": 0.01}}"#,
            "carries bytes",
        ),
        (
            "wire",
            r#"{"from_s": 1, "to_s": 0.5, "fault": {"type": "actuator", "gain": 0.5}}"#,
            "from_s < to_s",
        ),
        (
            "wire",
            r#"{"from_s": 0, "to_s": 1, "fault": {"type": "link", "drop_frame_probability": 2}}"#,
            "[0, 1]",
        ),
        (
            "wire",
            r#"{"from_s": 0, "to_s": 1, "fault": {"type": "sensor", "channel": "gyro"}}"#,
            "must set",
        ),
        (
            "wire",
            r#"{"from_s": 0, "to_s": 1, "fault": {"type": "sensor", "channel": "compass", "stuck": true}}"#,
            "compass",
        ),
        (
            "wire",
            r#"{"from_s": 0, "to_s": 1, "fault": {"type": "brownout"}}"#,
            "brownout",
        ),
    ];
    for (link, fault, needle) in cases {
        let err = CampaignSpec::from_json(&text(link, fault))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("scenarios[0].faults[0]") && err.contains(needle),
            "{needle}: {err}"
        );
    }
    assert!(CampaignSpec::from_json(&text("wire", r#"{"from_s": 0, "to_s": 1, "fault": {"type": "link", "corrupt_byte_probability": 0.01}}"#)).is_ok());
    let _ = LinkKind::Wire;
}

#[test]
fn a_reply_delay_holds_the_previous_command_and_a_long_one_destabilises() {
    let clean = run("in-process", "[]");
    let one = run(
        "in-process",
        r#"[{"from_s": 1.0, "to_s": 4.0, "fault": {"type": "link", "delay_periods": 1}}]"#,
    );
    let (vc, vd) = (
        clean.series.channel("voltage").unwrap(),
        one.series.channel("voltage").unwrap(),
    );
    let k0 = 1000; // t = 1.0 s: the first delayed sample applies the command of the sample before
    assert_eq!(vc[..k0], vd[..k0]);
    assert_eq!(vd[k0], vd[k0 - 1]);
    assert!(!one.metrics.fell, "one period of latency is harmless");
    let lean = r#"[{"type": "step", "start_s": 1.0, "force_n": 10.0}]"#;
    let long = r#"[{"from_s": 0.5, "to_s": 4.0, "fault": {"type": "link", "delay_periods": 200, "jitter_periods": 10}}]"#;
    let slow = run_scenario(&campaign("in-process", long, lean), 0).unwrap();
    assert!(
        !slow.metrics.tilt_bound_held,
        "0.2 s of latency breaks the loop: max {} deg",
        slow.metrics.max_tilt_deg
    );
}

#[test]
fn power_loss_silences_the_link_and_removes_the_torque() {
    let lean = r#"[{"type": "step", "start_s": 0.5, "force_n": 10.0}]"#;
    let clean = run_scenario(&campaign("wire", "[]", lean), 0).unwrap();
    let cut = r#"[{"from_s": 2.0, "to_s": 2.4, "fault": {"type": "power_loss"}}]"#;
    let r = run_scenario(&campaign("wire", cut, lean), 0).unwrap();
    assert!(matches!(r.end, RunEnd::Completed));
    let t = r.series.channel("t").unwrap();
    let theta = r.series.channel("theta").unwrap();
    let at = |x: f64| t.iter().position(|&s| s >= x).unwrap();
    let clean_theta = clean.series.channel("theta").unwrap();
    assert_eq!(
        theta[..at(2.0)],
        clean_theta[..at(2.0)],
        "identical until the power goes"
    );
    let gap = (theta[at(2.39)] - clean_theta[at(2.39)]).abs();
    assert!(
        gap > 1e-3,
        "without torque the body departs from the powered run: {gap} rad"
    );
    let volts = r.series.channel("voltage").unwrap();
    assert!(
        volts[at(2.0)..at(2.4)].iter().all(|&v| v == 0.0),
        "no voltage reaches the motors"
    );
    assert!(volts[at(2.5)..].iter().any(|&v| v != 0.0), "power returns");
    // No telemetry while unpowered: the estimate channel holds its last value.
    let fd_hat = r.series.channel("fd_hat").unwrap();
    assert!(fd_hat[at(2.05)..at(2.39)].windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn encoder_count_loss_leaves_a_lasting_offset_the_wheel_loop_follows() {
    // While driving back under a lean, half the left encoder's counts are missed: the DUT's wheel
    // angle (the mean of both encoders) falls behind, so it drives further than it thinks.
    let lean = r#"[{"type": "step", "start_s": 0.5, "force_n": 10.0}]"#;
    let clean = run_scenario(&campaign("in-process", "[]", lean), 0).unwrap();
    let loss = r#"[{"from_s": 0.5, "to_s": 2.5, "fault": {"type": "encoder_count_loss", "channel": "encoder_left", "fraction": 0.5}}]"#;
    let r = run_scenario(&campaign("in-process", loss, lean), 0).unwrap();
    let (phi_clean, phi_loss) = (clean.metrics.final_phi_rad, r.metrics.final_phi_rad);
    assert!(
        phi_clean < -0.5,
        "the lean moves the robot back: {phi_clean}"
    );
    assert!(
        phi_loss < phi_clean - 0.1,
        "lost counts make it travel further: {phi_loss} vs {phi_clean}"
    );
    let bad = CampaignSpec::from_json(
        r#"{"name": "f", "link": "wire", "scenarios": [{"name": "s", "duration_s": 1,
        "faults": [{"from_s": 0, "to_s": 1, "fault": {"type": "encoder_count_loss", "channel": "gyro", "fraction": 0.1}}]}]}"#,
    );
    assert!(bad.unwrap_err().to_string().contains("encoder channel"));
}
