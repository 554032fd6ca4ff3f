//! The golden cases of `vectors/vectors.txt`: every message type, with edge
//! values (min/max, negative numbers, unknown codes, frames full of 0x00 and
//! frames without any).

use wiprig_protocol::*;

/// The golden cases: every message type, with edge values.
pub fn cases() -> Vec<(&'static str, Frame)> {
    let v1 = |seq, m: Message| Frame::new(seq, m);
    let hello = Hello {
        protocol_version: 1,
        sample_rate_hz: 1_000,
        // 1024-line quadrature encoder on the motor, 14:1 belt: 1024*4*14.
        encoder_counts_per_rev: 57_344,
        // 131 LSB per deg/s (a +-250 deg/s MEMS gyro).
        gyro_nrad_s_per_lsb: 133_231,
        // 16384 LSB per g (a +-2 g accelerometer).
        accel_nm_s2_per_lsb: 598_550,
    };
    let all_caps = Capabilities::ALL_KNOWN;
    let sensor_max = SensorFrame {
        encoder_left: i32::MAX,
        encoder_right: i32::MAX,
        gyro: i16::MAX,
        accel_x: i16::MAX,
        accel_z: i16::MAX,
        rig_tick_us: u32::MAX,
    };
    vec![
        ("hello_reference", v1(0, hello.into())),
        (
            "hello_10khz_max_scales",
            v1(
                u32::MAX,
                Hello {
                    sample_rate_hz: 10_000,
                    encoder_counts_per_rev: u32::MAX,
                    gyro_nrad_s_per_lsb: u32::MAX,
                    accel_nm_s2_per_lsb: 1,
                    ..hello
                }
                .into(),
            ),
        ),
        (
            // Frozen layout: decodes although the header says version 2.
            "hello_future_version",
            Frame {
                version: 2,
                seq: 0,
                message: Hello {
                    protocol_version: 2,
                    ..hello
                }
                .into(),
            },
        ),
        (
            "configure_reference",
            v1(
                1,
                Configure {
                    hfmc_enabled: Some(true),
                    observer: Some(ObserverKind::Moment),
                    h_gain_urad_per_ns: Some(-400_000),
                    dead_zone: Some(DeadZone {
                        lower_mn: 5_000,
                        upper_mn: 15_000,
                    }),
                    observer_pole_mrad_s: Some(-20_000),
                }
                .into(),
            ),
        ),
        ("configure_nothing", v1(2, Configure::default().into())),
        (
            "configure_hfmc_off_min_norm",
            v1(
                3,
                Configure {
                    hfmc_enabled: Some(false),
                    observer: Some(ObserverKind::MinNorm),
                    ..Configure::default()
                }
                .into(),
            ),
        ),
        (
            "configure_extremes_unknown_observer",
            v1(
                4,
                Configure {
                    hfmc_enabled: None,
                    observer: Some(ObserverKind::from_u8(0xfe)),
                    h_gain_urad_per_ns: Some(i32::MIN),
                    dead_zone: Some(DeadZone {
                        lower_mn: 0,
                        upper_mn: u32::MAX,
                    }),
                    observer_pole_mrad_s: Some(i32::MAX),
                }
                .into(),
            ),
        ),
        (
            "command_start_default_watchdog",
            v1(5, Command::start(0).into()),
        ),
        (
            "command_start_max_watchdog",
            v1(6, Command::start(u16::MAX).into()),
        ),
        ("command_stop", v1(7, Command::stop().into())),
        ("command_reset", v1(8, Command::reset().into())),
        (
            "command_unknown_kind",
            v1(
                9,
                Command {
                    kind: CommandKind::from_u8(0x09),
                    watchdog_ms: 0,
                }
                .into(),
            ),
        ),
        ("sensor_zero", v1(0, SensorFrame::default().into())),
        (
            "sensor_typical",
            v1(
                10,
                SensorFrame {
                    encoder_left: 123_456,
                    encoder_right: -654_321,
                    gyro: -1_500,
                    accel_x: -2_840,
                    accel_z: 16_135,
                    rig_tick_us: 10_000,
                }
                .into(),
            ),
        ),
        (
            "sensor_min",
            v1(
                0x8000_0000,
                SensorFrame {
                    encoder_left: i32::MIN,
                    encoder_right: i32::MIN,
                    gyro: i16::MIN,
                    accel_x: i16::MIN,
                    accel_z: i16::MIN,
                    rig_tick_us: 0,
                }
                .into(),
            ),
        ),
        ("sensor_max", v1(u32::MAX, sensor_max.into())),
        (
            // No 0x00 anywhere in the raw frame: COBS emits a single code octet.
            "sensor_no_zero_octet",
            v1(
                0x0101_0101,
                SensorFrame {
                    encoder_left: -1,
                    encoder_right: 0x0102_0304,
                    gyro: 0x0505,
                    accel_x: -0x0102,
                    accel_z: 0x7f7f,
                    rig_tick_us: 0xfefd_fcfb,
                }
                .into(),
            ),
        ),
        (
            "rig_heartbeat_zero",
            v1(11, RigHeartbeat { uptime_ms: 0 }.into()),
        ),
        (
            "rig_heartbeat_max",
            v1(
                12,
                RigHeartbeat {
                    uptime_ms: u32::MAX,
                }
                .into(),
            ),
        ),
        (
            "hello_ack_reference",
            v1(
                0,
                HelloAck {
                    protocol_version: 1,
                    status: HelloStatus::Ok,
                    firmware_name: FirmwareName::new(b"wiprig-fw"),
                    firmware_version: FirmwareVersion {
                        major: 0,
                        minor: 1,
                        patch: 0,
                    },
                    capabilities: all_caps,
                }
                .into(),
            ),
        ),
        (
            // A name of exactly 16 characters has no terminating 0x00.
            "hello_ack_full_name_unknown_caps",
            v1(
                u32::MAX,
                HelloAck {
                    protocol_version: 1,
                    status: HelloStatus::Ok,
                    firmware_name: FirmwareName::new(b"TMS320F2808-wip1"),
                    firmware_version: FirmwareVersion {
                        major: 255,
                        minor: 255,
                        patch: u16::MAX,
                    },
                    capabilities: Capabilities(0x8000_0000) | Capabilities::CONFIGURE,
                }
                .into(),
            ),
        ),
        (
            "hello_ack_version_unsupported",
            Frame {
                version: 2,
                seq: 0,
                message: HelloAck {
                    protocol_version: 2,
                    status: HelloStatus::VersionUnsupported,
                    firmware_name: FirmwareName::new(b"fw-v2"),
                    firmware_version: FirmwareVersion {
                        major: 2,
                        minor: 0,
                        patch: 7,
                    },
                    capabilities: Capabilities::EMPTY,
                }
                .into(),
            },
        ),
        (
            "configure_ack_all",
            v1(
                1,
                ConfigureAck {
                    applied: ConfigFields::ALL_KNOWN,
                }
                .into(),
            ),
        ),
        (
            "configure_ack_unknown_bits",
            v1(
                2,
                ConfigureAck {
                    applied: ConfigFields(0xffff),
                }
                .into(),
            ),
        ),
        (
            "configure_refused_busy",
            v1(
                1,
                ConfigureRefused {
                    reason: RefuseReason::Busy,
                    field: None,
                }
                .into(),
            ),
        ),
        (
            "configure_refused_h_gain_range",
            v1(
                4,
                ConfigureRefused {
                    reason: RefuseReason::OutOfRange,
                    field: Some(ConfigField::HGain),
                }
                .into(),
            ),
        ),
        (
            "configure_refused_unknown_codes",
            v1(
                5,
                ConfigureRefused {
                    reason: RefuseReason::from_u8(200),
                    field: Some(ConfigField::from_u8(9)),
                }
                .into(),
            ),
        ),
        ("actuator_zero", v1(0, ActuatorFrame::default().into())),
        (
            "actuator_typical_hfmc",
            v1(
                10,
                ActuatorFrame {
                    motor_left_mv: 12_000,
                    motor_right_mv: 11_950,
                    fd_hat_mn: -50_000,
                    theta_hat_urad: 261_799,
                    phi_ref_urad: -10_000_000,
                    status: StatusFlags::RUNNING
                        | StatusFlags::HFMC_ACTIVE
                        | StatusFlags::HFMC_ENABLED,
                }
                .into(),
            ),
        ),
        (
            "actuator_saturated",
            v1(
                1_000_000,
                ActuatorFrame {
                    motor_left_mv: 24_000,
                    motor_right_mv: -24_000,
                    fd_hat_mn: 4_905,
                    theta_hat_urad: -53_058,
                    phi_ref_urad: 0,
                    status: StatusFlags::RUNNING | StatusFlags::SATURATED,
                }
                .into(),
            ),
        ),
        (
            "actuator_min",
            v1(
                0x8000_0000,
                ActuatorFrame {
                    motor_left_mv: i16::MIN,
                    motor_right_mv: i16::MIN,
                    fd_hat_mn: i32::MIN,
                    theta_hat_urad: i32::MIN,
                    phi_ref_urad: i32::MIN,
                    status: StatusFlags(0),
                }
                .into(),
            ),
        ),
        (
            "actuator_max",
            v1(
                u32::MAX,
                ActuatorFrame {
                    motor_left_mv: i16::MAX,
                    motor_right_mv: i16::MAX,
                    fd_hat_mn: i32::MAX,
                    theta_hat_urad: i32::MAX,
                    phi_ref_urad: i32::MAX,
                    status: StatusFlags(0xffff),
                }
                .into(),
            ),
        ),
        (
            "fault_sensor_timeout",
            v1(
                4_242,
                Fault {
                    code: FaultCode::SensorTimeout,
                    detail: 150,
                }
                .into(),
            ),
        ),
        (
            "fault_tilt_limit",
            v1(
                77,
                Fault {
                    code: FaultCode::TiltLimit,
                    detail: 349_066,
                }
                .into(),
            ),
        ),
        (
            "fault_unknown_code",
            v1(
                u32::MAX,
                Fault {
                    code: FaultCode::from_u8(0xc8),
                    detail: u32::MAX,
                }
                .into(),
            ),
        ),
        (
            "dut_heartbeat_safe_state",
            v1(
                4_243,
                DutHeartbeat {
                    uptime_ms: 12_345,
                    status: StatusFlags::SAFE_STATE | StatusFlags::FAULT_LATCHED,
                }
                .into(),
            ),
        ),
        ("dut_heartbeat_zero", v1(0, DutHeartbeat::default().into())),
    ]
}
