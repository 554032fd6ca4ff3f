//! The DUT session state machine against protocol/SPEC.md sections 10-12, with an injected
//! clock.

use wiprig_firmware::controller::ObserverChoice;
use wiprig_firmware::design::{DesignSpec, ObserverCoefficients, observer_basis, observer_gain};
use wiprig_firmware::reference::{self, BuildOptions, DesignedGains};
use wiprig_firmware::session::{DutState, Session};
use wiprig_plant_emulator::{Linearization, Params};
use wiprig_protocol::{
    Capabilities, Command, ConfigField, Configure, DeadZone, FaultCode, Frame, Hello, HelloStatus,
    Message, ObserverKind, PROTOCOL_VERSION, RefuseReason, SensorFrame, StatusFlags,
};

struct Dut {
    session: Session<DesignedGains>,
    seq: u32,
}

impl Dut {
    fn new() -> Self {
        Self {
            session: reference::session(&Params::reference(), &BuildOptions::default()).unwrap(),
            seq: 0,
        }
    }

    fn send(&mut self, msg: Message, now_us: u64) -> Vec<Frame> {
        self.seq += 1;
        let mut out = Vec::new();
        self.session
            .on_frame(&Frame::new(self.seq, msg), now_us, &mut |f| out.push(f));
        out
    }

    fn poll(&mut self, now_us: u64) -> Vec<Frame> {
        let mut out = Vec::new();
        self.session.poll(now_us, &mut |f| out.push(f));
        out
    }

    fn link(&mut self) {
        let replies = self.send(Message::Hello(hello(1000)), 0);
        assert!(matches!(replies[0].message, Message::HelloAck(a) if a.status == HelloStatus::Ok));
    }
}

fn hello(rate: u32) -> Hello {
    Hello {
        protocol_version: PROTOCOL_VERSION,
        sample_rate_hz: rate,
        encoder_counts_per_rev: 57_344,
        gyro_nrad_s_per_lsb: 133_231,
        accel_nm_s2_per_lsb: 10_000_000,
    }
}

fn sensors() -> Message {
    Message::SensorFrame(SensorFrame {
        accel_z: 981,
        ..SensorFrame::default()
    })
}

fn refused(frames: &[Frame]) -> (RefuseReason, Option<ConfigField>) {
    match frames {
        [
            Frame {
                message: Message::ConfigureRefused(r),
                ..
            },
        ] => (r.reason, r.field),
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn handshake_echoes_the_seq_and_announces_identity_and_capabilities() {
    let mut dut = Dut::new();
    let replies = dut.send(Message::Hello(hello(1000)), 0);
    assert_eq!(replies.len(), 1);
    assert_eq!(replies[0].seq, 1);
    let Message::HelloAck(ack) = replies[0].message else {
        panic!()
    };
    assert_eq!(ack.status, HelloStatus::Ok);
    assert_eq!(ack.firmware_name.as_str(), Some("wiprig-rs"));
    assert!(ack.capabilities.contains(Capabilities::CONFIGURE));
    assert!(ack.capabilities.contains(Capabilities::OBSERVER_POLE));
    assert_eq!(dut.session.state(), DutState::Idle);
}

#[test]
fn handshake_refuses_bad_versions_rates_and_scales() {
    let cases = [
        (
            Hello {
                protocol_version: 9,
                ..hello(1000)
            },
            HelloStatus::VersionUnsupported,
        ),
        (hello(0), HelloStatus::RateUnsupported),
        (hello(1_000_000), HelloStatus::RateUnsupported),
        (
            Hello {
                gyro_nrad_s_per_lsb: 0,
                ..hello(1000)
            },
            HelloStatus::ScaleUnsupported,
        ),
    ];
    for (h, want) in cases {
        let mut dut = Dut::new();
        let replies = dut.send(Message::Hello(h), 0);
        assert!(
            matches!(replies[0].message, Message::HelloAck(a) if a.status == want),
            "{h:?}"
        );
        assert_eq!(dut.session.state(), DutState::Unlinked);
        // Unlinked: sensor frames get no ActuatorFrame (at most a Protocol fault).
        let r = dut.send(sensors(), 10);
        assert!(
            r.iter()
                .all(|f| matches!(f.message, Message::Fault(x) if x.code == FaultCode::Protocol))
        );
    }
}

#[test]
fn configure_applies_when_idle_and_refuses_with_reasons() {
    let mut dut = Dut::new();
    assert_eq!(
        refused(&dut.send(Message::Configure(Configure::default()), 0)).0,
        RefuseReason::NotReady
    );
    dut.link();
    let cfg = Configure {
        hfmc_enabled: Some(false),
        observer: Some(ObserverKind::MinNorm),
        h_gain_urad_per_ns: Some(-200_000),
        dead_zone: Some(DeadZone {
            lower_mn: 3000,
            upper_mn: 9000,
        }),
        observer_pole_mrad_s: Some(-30_000),
    };
    let replies = dut.send(Message::Configure(cfg), 0);
    assert!(matches!(replies[0].message, Message::ConfigureAck(a) if a.applied == cfg.fields()));
    let s = dut.session.settings();
    assert!(!s.hfmc.enabled && s.hfmc.h == -0.2 && s.observer == ObserverChoice::MinNorm);
    assert_eq!(
        (
            s.hfmc.dead_zone_lower_n,
            s.hfmc.dead_zone_upper_n,
            s.observer_pole
        ),
        (3.0, 9.0, 30.0)
    );

    let bad = |c: Configure| Message::Configure(c);
    let dz = DeadZone {
        lower_mn: 9000,
        upper_mn: 3000,
    };
    assert_eq!(
        refused(&dut.send(
            bad(Configure {
                dead_zone: Some(dz),
                ..Default::default()
            }),
            0
        )),
        (RefuseReason::Inconsistent, Some(ConfigField::DeadZone))
    );
    assert_eq!(
        refused(&dut.send(
            bad(Configure {
                h_gain_urad_per_ns: Some(400_000),
                ..Default::default()
            }),
            0
        )),
        (RefuseReason::OutOfRange, Some(ConfigField::HGain))
    );
    assert_eq!(
        refused(&dut.send(
            bad(Configure {
                observer_pole_mrad_s: Some(5_000),
                ..Default::default()
            }),
            0
        )),
        (RefuseReason::OutOfRange, Some(ConfigField::ObserverPole))
    );
    assert_eq!(
        refused(&dut.send(
            bad(Configure {
                observer: Some(ObserverKind::Unknown(7)),
                ..Default::default()
            }),
            0
        )),
        (RefuseReason::OutOfRange, Some(ConfigField::Observer))
    );
    // All or nothing: the refused frames changed nothing.
    assert_eq!(dut.session.settings().observer_pole, 30.0);
    dut.send(Message::Command(Command::start(0)), 0);
    assert_eq!(
        refused(&dut.send(bad(Configure::default()), 0)).0,
        RefuseReason::Busy
    );
    // Reset restores the firmware's defaults.
    dut.send(Message::Command(Command::reset()), 0);
    assert_eq!(dut.session.state(), DutState::Idle);
    assert!(dut.session.settings().hfmc.enabled);
    assert_eq!(dut.session.settings().observer, ObserverChoice::Moment);
}

#[test]
fn sensor_frames_are_answered_in_every_linked_state_with_the_right_flags() {
    let mut dut = Dut::new();
    dut.link();
    let idle = dut.send(sensors(), 1000);
    let Message::ActuatorFrame(a) = idle[0].message else {
        panic!()
    };
    assert!(!a.status.contains(StatusFlags::RUNNING));
    assert_eq!((a.motor_left_mv, a.motor_right_mv), (0, 0));
    assert_eq!(
        idle[0].seq, dut.seq,
        "the reply echoes the sensor frame's seq"
    );

    dut.send(Message::Command(Command::start(50)), 2000);
    let run = dut.send(sensors(), 3000);
    let Message::ActuatorFrame(a) = run[0].message else {
        panic!()
    };
    assert!(
        a.status
            .contains(StatusFlags::RUNNING | StatusFlags::BIAS_CALIBRATING)
    );
    assert_eq!(a.motor_left_mv, 0, "motors stay off while calibrating");

    // A skipped rig seq is reported once.
    dut.seq += 3;
    let gap = dut.send(sensors(), 4000);
    let Message::ActuatorFrame(a) = gap[0].message else {
        panic!()
    };
    assert!(a.status.contains(StatusFlags::SEQ_GAP));
    let next = dut.send(sensors(), 5000);
    let Message::ActuatorFrame(a) = next[0].message else {
        panic!()
    };
    assert!(!a.status.contains(StatusFlags::SEQ_GAP));

    dut.send(Message::Command(Command::stop()), 6000);
    assert_eq!(dut.session.state(), DutState::Idle);
}

#[test]
fn the_watchdog_enters_the_safe_state_and_only_reset_leaves_it() {
    let mut dut = Dut::new();
    dut.link();
    dut.send(Message::Command(Command::start(20)), 0);
    dut.send(sensors(), 1_000);
    assert!(dut.poll(15_000).is_empty(), "within the watchdog");
    // Heartbeats do not feed the watchdog.
    dut.send(
        Message::RigHeartbeat(wiprig_protocol::RigHeartbeat { uptime_ms: 15 }),
        16_000,
    );
    let fault = dut.poll(21_000);
    assert!(
        matches!(fault.as_slice(), [Frame { message: Message::Fault(f), .. }] if f.code == FaultCode::SensorTimeout && f.detail == 20),
        "{fault:?}"
    );
    assert_eq!(dut.session.state(), DutState::Safe);
    let r = dut.send(sensors(), 22_000);
    let Message::ActuatorFrame(a) = r[0].message else {
        panic!()
    };
    assert!(
        a.status
            .contains(StatusFlags::SAFE_STATE | StatusFlags::FAULT_LATCHED)
    );
    assert!(!a.status.contains(StatusFlags::RUNNING));
    dut.send(Message::Command(Command::start(0)), 23_000);
    assert_eq!(
        dut.session.state(),
        DutState::Safe,
        "Start does not leave Safe"
    );
    dut.send(Message::Command(Command::reset()), 24_000);
    assert_eq!(dut.session.state(), DutState::Idle);
}

#[test]
fn heartbeats_when_quiet_and_unlinked_after_a_second_of_silence() {
    let mut dut = Dut::new();
    dut.link();
    let hb = dut.poll(150_000);
    assert!(
        matches!(
            hb.as_slice(),
            [Frame {
                message: Message::DutHeartbeat(_),
                ..
            }]
        ),
        "{hb:?}"
    );
    assert!(dut.poll(200_000).is_empty(), "not again before 100 ms more");
    dut.poll(1_100_000);
    assert_eq!(dut.session.state(), DutState::Unlinked);
}

/// The firmware places the observer pole itself from the unit-pole basis; that must equal the
/// design tools' discretization for any pole and rate.
#[test]
fn firmware_observer_coefficients_equal_the_design_tools() {
    let params = Params::reference();
    let lin = Linearization::analytic(&params);
    for choice in ObserverChoice::ALL {
        let basis = observer_basis(&params, &lin, choice).unwrap();
        for (pole, rate) in [(20.0, 1000.0), (5.0, 200.0), (80.0, 10_000.0)] {
            let t = 1.0 / rate;
            let l = observer_gain(&params, &lin, choice, pole).unwrap();
            let want = ObserverCoefficients::new(&lin, l, pole, choice, t).unwrap();
            let got = basis.coefficients(pole, t);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
            assert!(
                close(got.a_z, want.a_z) && close(got.g_u, want.g_u),
                "{choice} {pole}"
            );
            for i in 0..4 {
                assert!(
                    close(got.l[i], want.l[i]) && close(got.g_y[i], want.g_y[i]),
                    "{choice} {pole} {i}"
                );
            }
        }
    }
    let _ = DesignSpec::default();
}
