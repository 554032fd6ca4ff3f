//! The injector's combining rules and the spec's serde shape; each kind's own behaviour is
//! pinned in its file.

use super::*;

fn spec(from_s: f64, to_s: f64, json: &str) -> FaultSpec {
    let fault = serde_json::from_str(json).unwrap();
    FaultSpec {
        from_s,
        to_s,
        fault,
    }
}

#[test]
fn the_serde_shape_is_the_documented_one() {
    let f: FaultSpec = serde_json::from_str(
        r#"{"from_s": 1, "to_s": 2, "fault": {"type": "actuator", "saturation_v": null}}"#,
    )
    .unwrap();
    assert_eq!(
        serde_json::to_string(&f).unwrap(),
        r#"{"from_s":1.0,"to_s":2.0,"fault":{"type":"actuator","gain":1.0,"offset_v":0.0,"dead_band_v":0.0,"saturation_v":null}}"#
    );
    let f = spec(
        0.0,
        1.0,
        r#"{"type": "encoder_count_loss", "channel": "encoder_right", "fraction": 0.5}"#,
    );
    assert_eq!(
        serde_json::to_string(&f.fault).unwrap(),
        r#"{"type":"encoder_count_loss","channel":"encoder_right","fraction":0.5}"#
    );
    assert_eq!(
        serde_json::to_string(&Fault::PowerLoss).unwrap(),
        r#"{"type":"power_loss"}"#
    );
    let unknown =
        serde_json::from_str::<Fault>(r#"{"type": "link", "delay_periods": 1, "volts": 3}"#);
    assert!(
        unknown
            .unwrap_err()
            .to_string()
            .contains("unknown field `volts`")
    );
    let unknown = serde_json::from_str::<FaultSpec>(
        r#"{"from_s": 0, "to_s": 1, "until": 2, "fault": {"type": "power_loss"}}"#,
    );
    assert!(
        unknown
            .unwrap_err()
            .to_string()
            .contains("unknown field `until`")
    );
}

#[test]
fn validation_checks_the_window_then_asks_the_kind() {
    let bad = spec(2.0, 1.0, r#"{"type": "power_loss"}"#);
    assert_eq!(
        bad.validate(&LinkKind::Wire).unwrap_err(),
        "window must have 0 <= from_s < to_s, got [2, 1)"
    );
    let corrupt = spec(
        0.0,
        1.0,
        r#"{"type": "link", "corrupt_byte_probability": 0.01}"#,
    );
    corrupt.validate(&LinkKind::Wire).unwrap();
    assert!(corrupt.validate(&LinkKind::InProcess).is_err());
}

#[test]
fn actuator_faults_chain_in_spec_order_while_active() {
    let faults = [
        spec(
            0.0,
            2.0,
            r#"{"type": "actuator", "gain": 2, "saturation_v": null}"#,
        ),
        spec(
            1.0,
            2.0,
            r#"{"type": "actuator", "offset_v": 1, "saturation_v": 4}"#,
        ),
    ];
    let inj = FaultInjector::new(&faults, 1);
    assert_eq!(inj.actuator(0.5, 3.0), 6.0);
    // Gain first, then the offset and clip of the second: (2 * 3 + 1) clipped at 4.
    assert_eq!(inj.actuator(1.5, 3.0), 4.0);
    assert_eq!(inj.actuator(2.0, 3.0), 3.0);
}

#[test]
fn link_effects_and_power_combine_over_the_active_faults() {
    let faults = [
        spec(
            0.0,
            1.0,
            r#"{"type": "link", "corrupt_byte_probability": 0.2}"#,
        ),
        spec(
            0.5,
            1.5,
            r#"{"type": "link", "corrupt_byte_probability": 0.1, "drop_frame_probability": 0.3}"#,
        ),
        spec(1.2, 1.3, r#"{"type": "power_loss"}"#),
    ];
    let inj = FaultInjector::new(&faults, 1);
    assert_eq!(inj.link(0.2), (0.2, 0.0));
    assert_eq!(inj.link(0.7), (0.2, 0.3));
    assert_eq!(inj.link(1.2), (0.1, 0.3));
    assert_eq!(inj.link(2.0), (0.0, 0.0));
    assert!(!inj.power_lost(1.1) && inj.power_lost(1.2) && !inj.power_lost(1.3));
    assert!(!inj.is_empty() && FaultInjector::new(&[], 1).is_empty());
}

/// The shared stream is drawn from only where a fault needs chance: a drop decision with a
/// drop probability, a reply with jitter. Anything else drawing would shift every later draw
/// and change the results of runs recorded before.
#[test]
fn the_shared_stream_is_drawn_only_when_chance_decides() {
    let faults = [
        spec(0.0, 1.0, r#"{"type": "link", "delay_periods": 2}"#),
        spec(
            0.0,
            1.0,
            r#"{"type": "sensor", "channel": "gyro", "bias_lsb": 3}"#,
        ),
        spec(
            1.0,
            2.0,
            r#"{"type": "link", "drop_frame_probability": 0.5, "jitter_periods": 1}"#,
        ),
    ];
    let mut inj = FaultInjector::new(&faults, 9);
    let mut reference = NoiseRng::new(9, stream::SCRIPTS + 1);
    let mut frame = SensorFrame::default();
    inj.sensors(0.5, &mut frame);
    assert!(!inj.drop_frame(0.5));
    inj.delay(0.5, ActuatorFrame::default());
    assert_eq!(frame.gyro, 3);
    assert_eq!(inj.rng.uniform(), reference.uniform(), "nothing drawn yet");
    let dropped = inj.drop_frame(1.5);
    assert_eq!(dropped, reference.uniform() < 0.5);
    inj.delay(1.5, ActuatorFrame::default());
    reference.uniform();
    assert_eq!(inj.rng.uniform(), reference.uniform(), "one draw each");
}
