//! Conversions between the Rust crate's frames and the C structs.

use super::*;

/// The C form of a Rust frame.
pub fn frame_to_c(frame: &Frame) -> WpFrame {
    let mut c = WpFrame::zeroed();
    c.version = frame.version;
    c.msg_type = frame.message.msg_type().code();
    c.seq = frame.seq;
    c.msg = match frame.message {
        Message::Hello(m) => WpMessage {
            hello: sys::WpHello {
                protocol_version: m.protocol_version,
                sample_rate_hz: m.sample_rate_hz,
                encoder_counts_per_rev: m.encoder_counts_per_rev,
                gyro_nrad_s_per_lsb: m.gyro_nrad_s_per_lsb,
                accel_nm_s2_per_lsb: m.accel_nm_s2_per_lsb,
            },
        },
        Message::Configure(m) => {
            let dz = m.dead_zone.unwrap_or_default();
            WpMessage {
                configure: sys::WpConfigure {
                    field_mask: m.fields().bits(),
                    hfmc_enabled: u8::from(m.hfmc_enabled.unwrap_or(false)),
                    observer: m.observer.map_or(0, ObserverKind::to_u8),
                    h_gain_urad_per_ns: m.h_gain_urad_per_ns.unwrap_or(0),
                    dead_zone_lower_mn: dz.lower_mn,
                    dead_zone_upper_mn: dz.upper_mn,
                    observer_pole_mrad_s: m.observer_pole_mrad_s.unwrap_or(0),
                },
            }
        }
        Message::Command(m) => WpMessage {
            command: sys::WpCommand {
                kind: m.kind.to_u8(),
                watchdog_ms: m.watchdog_ms,
            },
        },
        Message::SensorFrame(m) => WpMessage {
            sensor_frame: sys::WpSensorFrame {
                encoder_left: m.encoder_left,
                encoder_right: m.encoder_right,
                gyro: m.gyro,
                accel_x: m.accel_x,
                accel_z: m.accel_z,
                rig_tick_us: m.rig_tick_us,
            },
        },
        Message::RigHeartbeat(m) => WpMessage {
            rig_heartbeat: sys::WpRigHeartbeat {
                uptime_ms: m.uptime_ms,
            },
        },
        Message::HelloAck(m) => WpMessage {
            hello_ack: sys::WpHelloAck {
                protocol_version: m.protocol_version,
                status: m.status.to_u8(),
                firmware_name: m.firmware_name.0.map(WpOctet::from),
                firmware_major: m.firmware_version.major,
                firmware_minor: m.firmware_version.minor,
                firmware_patch: m.firmware_version.patch,
                capabilities: m.capabilities.bits(),
            },
        },
        Message::ConfigureAck(m) => WpMessage {
            configure_ack: sys::WpConfigureAck {
                applied_mask: m.applied.bits(),
            },
        },
        Message::ConfigureRefused(m) => WpMessage {
            configure_refused: sys::WpConfigureRefused {
                reason: m.reason.to_u8(),
                field: m
                    .field
                    .map_or(ConfigureRefused::NO_FIELD, ConfigField::to_u8),
            },
        },
        Message::ActuatorFrame(m) => WpMessage {
            actuator_frame: sys::WpActuatorFrame {
                motor_left_mv: m.motor_left_mv,
                motor_right_mv: m.motor_right_mv,
                fd_hat_mn: m.fd_hat_mn,
                theta_hat_urad: m.theta_hat_urad,
                phi_ref_urad: m.phi_ref_urad,
                status: m.status.bits(),
            },
        },
        Message::Fault(m) => WpMessage {
            fault: sys::WpFault {
                code: m.code.to_u8(),
                detail: m.detail,
            },
        },
        Message::DutHeartbeat(m) => WpMessage {
            dut_heartbeat: sys::WpDutHeartbeat {
                uptime_ms: m.uptime_ms,
                status: m.status.bits(),
            },
        },
    };
    c
}

/// The Rust form of a C frame; `None` if its `msg_type` is undefined.
pub fn frame_from_c(c: &WpFrame) -> Option<Frame> {
    let ty = MsgType::from_u8(c.msg_type)?;
    // SAFETY (every union read below): the member read is the one `msg_type`
    // names, which is the one the C code (wp_decode_raw / wp_unpack_payload) or
    // `frame_to_c` wrote; all members are plain integers and the frame was
    // zero-initialised (`WpFrame::zeroed`), so every byte read is initialised.
    let message = match ty {
        MsgType::Hello => {
            let m = unsafe { c.msg.hello };
            Message::Hello(Hello {
                protocol_version: m.protocol_version,
                sample_rate_hz: m.sample_rate_hz,
                encoder_counts_per_rev: m.encoder_counts_per_rev,
                gyro_nrad_s_per_lsb: m.gyro_nrad_s_per_lsb,
                accel_nm_s2_per_lsb: m.accel_nm_s2_per_lsb,
            })
        }
        MsgType::Configure => {
            let m = unsafe { c.msg.configure };
            check_canonical_configure(&m);
            let mask = ConfigFields(m.field_mask);
            let pick = |bit: ConfigFields| mask.contains(bit);
            Message::Configure(Configure {
                hfmc_enabled: pick(ConfigFields::HFMC_ENABLED).then_some(m.hfmc_enabled != 0),
                observer: pick(ConfigFields::OBSERVER).then_some(ObserverKind::from_u8(m.observer)),
                h_gain_urad_per_ns: pick(ConfigFields::H_GAIN).then_some(m.h_gain_urad_per_ns),
                dead_zone: pick(ConfigFields::DEAD_ZONE).then_some(DeadZone {
                    lower_mn: m.dead_zone_lower_mn,
                    upper_mn: m.dead_zone_upper_mn,
                }),
                observer_pole_mrad_s: pick(ConfigFields::OBSERVER_POLE)
                    .then_some(m.observer_pole_mrad_s),
            })
        }
        MsgType::Command => {
            let m = unsafe { c.msg.command };
            Message::Command(Command {
                kind: CommandKind::from_u8(m.kind),
                watchdog_ms: m.watchdog_ms,
            })
        }
        MsgType::SensorFrame => {
            let m = unsafe { c.msg.sensor_frame };
            Message::SensorFrame(SensorFrame {
                encoder_left: m.encoder_left,
                encoder_right: m.encoder_right,
                gyro: m.gyro,
                accel_x: m.accel_x,
                accel_z: m.accel_z,
                rig_tick_us: m.rig_tick_us,
            })
        }
        MsgType::RigHeartbeat => {
            let m = unsafe { c.msg.rig_heartbeat };
            Message::RigHeartbeat(RigHeartbeat {
                uptime_ms: m.uptime_ms,
            })
        }
        MsgType::HelloAck => {
            let m = unsafe { c.msg.hello_ack };
            let name: [u8; FirmwareName::LEN] =
                from_words(&m.firmware_name).try_into().expect("16 octets");
            Message::HelloAck(HelloAck {
                protocol_version: m.protocol_version,
                status: HelloStatus::from_u8(m.status),
                firmware_name: FirmwareName(name),
                firmware_version: FirmwareVersion {
                    major: m.firmware_major,
                    minor: m.firmware_minor,
                    patch: m.firmware_patch,
                },
                capabilities: Capabilities(m.capabilities),
            })
        }
        MsgType::ConfigureAck => {
            let m = unsafe { c.msg.configure_ack };
            Message::ConfigureAck(ConfigureAck {
                applied: ConfigFields(m.applied_mask),
            })
        }
        MsgType::ConfigureRefused => {
            let m = unsafe { c.msg.configure_refused };
            Message::ConfigureRefused(ConfigureRefused {
                reason: RefuseReason::from_u8(m.reason),
                field: (m.field != ConfigureRefused::NO_FIELD)
                    .then(|| ConfigField::from_u8(m.field)),
            })
        }
        MsgType::ActuatorFrame => {
            let m = unsafe { c.msg.actuator_frame };
            Message::ActuatorFrame(ActuatorFrame {
                motor_left_mv: m.motor_left_mv,
                motor_right_mv: m.motor_right_mv,
                fd_hat_mn: m.fd_hat_mn,
                theta_hat_urad: m.theta_hat_urad,
                phi_ref_urad: m.phi_ref_urad,
                status: StatusFlags(m.status),
            })
        }
        MsgType::Fault => {
            let m = unsafe { c.msg.fault };
            Message::Fault(Fault {
                code: FaultCode::from_u8(m.code),
                detail: m.detail,
            })
        }
        MsgType::DutHeartbeat => {
            let m = unsafe { c.msg.dut_heartbeat };
            Message::DutHeartbeat(DutHeartbeat {
                uptime_ms: m.uptime_ms,
                status: StatusFlags(m.status),
            })
        }
    };
    Some(Frame {
        version: c.version,
        seq: c.seq,
        message,
    })
}

/// The C library's promise for a `wp_configure` it produced (wiprig_proto.h):
/// no reserved mask bits, zero values for unmasked fields, `hfmc_enabled` 0/1.
/// The conversion to the Rust type would hide a violation, so it panics here.
fn check_canonical_configure(m: &sys::WpConfigure) {
    let mask = ConfigFields(m.field_mask);
    assert_eq!(mask.unknown_bits(), 0, "reserved mask bits in {m:?}");
    assert!(m.hfmc_enabled <= 1, "hfmc_enabled not 0/1 in {m:?}");
    let clear = |bit: ConfigFields| !mask.contains(bit);
    assert!(
        !clear(ConfigFields::HFMC_ENABLED) || m.hfmc_enabled == 0,
        "{m:?}"
    );
    assert!(!clear(ConfigFields::OBSERVER) || m.observer == 0, "{m:?}");
    assert!(
        !clear(ConfigFields::H_GAIN) || m.h_gain_urad_per_ns == 0,
        "{m:?}"
    );
    assert!(
        !clear(ConfigFields::DEAD_ZONE) || (m.dead_zone_lower_mn == 0 && m.dead_zone_upper_mn == 0),
        "{m:?}"
    );
    assert!(
        !clear(ConfigFields::OBSERVER_POLE) || m.observer_pole_mrad_s == 0,
        "{m:?}"
    );
}

pub(crate) fn c_result(code: c_int, frame: &WpFrame) -> Result<Frame, Reject> {
    if code == sys::WP_OK {
        Ok(frame_from_c(frame).expect("C accepted a frame of an undefined type"))
    } else {
        Err(Reject::from_c(code))
    }
}
