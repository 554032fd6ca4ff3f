//! The golden-vector text format (SPEC.md, "Golden vectors") and the cases the
//! checked-in files must contain. Shared by `tests/golden.rs` (which compares the
//! files) and `examples/gen_vectors.rs` (which prints them for a human to review
//! and check in; nothing rewrites the files automatically).
//!
//! Fields are the *wire* fields of SPEC.md's tables, in wire order, as decimal
//! integers (enums and bitmasks by their numeric value, absent `Configure` fields
//! as 0), except `firmware_name`, which is its ASCII text.

#![allow(dead_code, unused_imports)] // each includer uses a different subset

use std::collections::BTreeMap;
use std::fmt::Write as _;
use wiprig_protocol::*;

mod cases;
mod rejects;

pub use cases::cases;
pub use rejects::{cobs, decode_naive, invalid_cases, lenient_cases};

/// One line of `vectors.txt` / `lenient.txt`.
pub struct Vector {
    pub name: String,
    pub msg_type: String,
    /// Fields in file order.
    pub fields: Vec<(String, String)>,
    pub bytes: Vec<u8>,
}

/// One line of `invalid.txt`.
pub struct InvalidVector {
    pub name: String,
    pub error: String,
    pub bytes: Vec<u8>,
}

pub fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

pub fn parse_hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).unwrap_or_else(|_| panic!("bad hex octet {h:?}")))
        .collect()
}

fn content_lines(text: &str) -> impl Iterator<Item = &str> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
}

pub fn parse_vectors(text: &str) -> Vec<Vector> {
    content_lines(text)
        .map(|line| {
            let cols: Vec<&str> = line.split('|').map(str::trim).collect();
            assert_eq!(cols.len(), 4, "want 4 columns: {line}");
            let fields = cols[2]
                .split_whitespace()
                .map(|kv| {
                    let (k, v) = kv
                        .split_once('=')
                        .unwrap_or_else(|| panic!("bad field {kv}"));
                    (k.to_string(), v.to_string())
                })
                .collect();
            Vector {
                name: cols[0].to_string(),
                msg_type: cols[1].to_string(),
                fields,
                bytes: parse_hex(cols[3]),
            }
        })
        .collect()
}

pub fn parse_invalid(text: &str) -> Vec<InvalidVector> {
    content_lines(text)
        .map(|line| {
            let cols: Vec<&str> = line.split('|').map(str::trim).collect();
            assert_eq!(cols.len(), 3, "want 3 columns: {line}");
            InvalidVector {
                name: cols[0].to_string(),
                error: cols[1].to_string(),
                bytes: parse_hex(cols[2]),
            }
        })
        .collect()
}

/// The wire fields of a frame, header first, in SPEC order.
pub fn wire_fields(frame: &Frame) -> Vec<(&'static str, String)> {
    let mut f: Vec<(&'static str, String)> = vec![
        ("version", frame.version.to_string()),
        ("seq", frame.seq.to_string()),
    ];
    let mut put = |k: &'static str, v: &dyn ToString| f.push((k, v.to_string()));
    match frame.message {
        Message::Hello(m) => {
            put("protocol_version", &m.protocol_version);
            put("sample_rate_hz", &m.sample_rate_hz);
            put("encoder_counts_per_rev", &m.encoder_counts_per_rev);
            put("gyro_nrad_s_per_lsb", &m.gyro_nrad_s_per_lsb);
            put("accel_nm_s2_per_lsb", &m.accel_nm_s2_per_lsb);
        }
        Message::Configure(m) => {
            let dz = m.dead_zone.unwrap_or_default();
            put("field_mask", &m.fields().bits());
            put("hfmc_enabled", &u8::from(m.hfmc_enabled.unwrap_or(false)));
            put("observer", &m.observer.map_or(0, ObserverKind::to_u8));
            put("h_gain_urad_per_ns", &m.h_gain_urad_per_ns.unwrap_or(0));
            put("dead_zone_lower_mn", &dz.lower_mn);
            put("dead_zone_upper_mn", &dz.upper_mn);
            put("observer_pole_mrad_s", &m.observer_pole_mrad_s.unwrap_or(0));
        }
        Message::Command(m) => {
            put("kind", &m.kind.to_u8());
            put("watchdog_ms", &m.watchdog_ms);
        }
        Message::SensorFrame(m) => {
            put("encoder_left", &m.encoder_left);
            put("encoder_right", &m.encoder_right);
            put("gyro", &m.gyro);
            put("accel_x", &m.accel_x);
            put("accel_z", &m.accel_z);
            put("rig_tick_us", &m.rig_tick_us);
        }
        Message::RigHeartbeat(m) => put("uptime_ms", &m.uptime_ms),
        Message::HelloAck(m) => {
            let name = m.firmware_name.as_str().expect("vector names are ASCII");
            put("protocol_version", &m.protocol_version);
            put("status", &m.status.to_u8());
            put("firmware_name", &name);
            put("firmware_major", &m.firmware_version.major);
            put("firmware_minor", &m.firmware_version.minor);
            put("firmware_patch", &m.firmware_version.patch);
            put("capabilities", &m.capabilities.bits());
        }
        Message::ConfigureAck(m) => put("applied_mask", &m.applied.bits()),
        Message::ConfigureRefused(m) => {
            put("reason", &m.reason.to_u8());
            put(
                "field",
                &m.field
                    .map_or(ConfigureRefused::NO_FIELD, ConfigField::to_u8),
            );
        }
        Message::ActuatorFrame(m) => {
            put("motor_left_mv", &m.motor_left_mv);
            put("motor_right_mv", &m.motor_right_mv);
            put("fd_hat_mn", &m.fd_hat_mn);
            put("theta_hat_urad", &m.theta_hat_urad);
            put("phi_ref_urad", &m.phi_ref_urad);
            put("status", &m.status.bits());
        }
        Message::Fault(m) => {
            put("code", &m.code.to_u8());
            put("detail", &m.detail);
        }
        Message::DutHeartbeat(m) => {
            put("uptime_ms", &m.uptime_ms);
            put("status", &m.status.bits());
        }
    }
    f
}

/// Builds a frame from a vector's fields, requiring exactly the wire fields of
/// its type in SPEC order (so the file documents every field).
pub fn frame_from_vector(v: &Vector) -> Frame {
    let map: BTreeMap<&str, &str> = v
        .fields
        .iter()
        .map(|(k, v)| (k.as_str(), v.as_str()))
        .collect();
    let get = |k: &str| -> &str { map.get(k).unwrap_or_else(|| panic!("{}: no {k}", v.name)) };
    macro_rules! num {
        ($k:literal) => {
            get($k)
                .parse()
                .unwrap_or_else(|e| panic!("{}: {}: {e}", v.name, $k))
        };
    }
    let ty = MsgType::ALL
        .into_iter()
        .find(|t| t.name() == v.msg_type)
        .unwrap_or_else(|| panic!("{}: unknown type {}", v.name, v.msg_type));
    let message = match ty {
        MsgType::Hello => Message::Hello(Hello {
            protocol_version: num!("protocol_version"),
            sample_rate_hz: num!("sample_rate_hz"),
            encoder_counts_per_rev: num!("encoder_counts_per_rev"),
            gyro_nrad_s_per_lsb: num!("gyro_nrad_s_per_lsb"),
            accel_nm_s2_per_lsb: num!("accel_nm_s2_per_lsb"),
        }),
        MsgType::Configure => {
            let mask = ConfigFields(num!("field_mask"));
            let on = |bit| mask.contains(bit);
            let hfmc: u8 = num!("hfmc_enabled");
            let observer: u8 = num!("observer");
            Message::Configure(Configure {
                hfmc_enabled: on(ConfigFields::HFMC_ENABLED).then_some(hfmc != 0),
                observer: on(ConfigFields::OBSERVER).then_some(ObserverKind::from_u8(observer)),
                h_gain_urad_per_ns: on(ConfigFields::H_GAIN).then_some(num!("h_gain_urad_per_ns")),
                dead_zone: on(ConfigFields::DEAD_ZONE).then_some(DeadZone {
                    lower_mn: num!("dead_zone_lower_mn"),
                    upper_mn: num!("dead_zone_upper_mn"),
                }),
                observer_pole_mrad_s: on(ConfigFields::OBSERVER_POLE)
                    .then_some(num!("observer_pole_mrad_s")),
            })
        }
        MsgType::Command => Message::Command(Command {
            kind: CommandKind::from_u8(num!("kind")),
            watchdog_ms: num!("watchdog_ms"),
        }),
        MsgType::SensorFrame => Message::SensorFrame(SensorFrame {
            encoder_left: num!("encoder_left"),
            encoder_right: num!("encoder_right"),
            gyro: num!("gyro"),
            accel_x: num!("accel_x"),
            accel_z: num!("accel_z"),
            rig_tick_us: num!("rig_tick_us"),
        }),
        MsgType::RigHeartbeat => Message::RigHeartbeat(RigHeartbeat {
            uptime_ms: num!("uptime_ms"),
        }),
        MsgType::HelloAck => Message::HelloAck(HelloAck {
            protocol_version: num!("protocol_version"),
            status: HelloStatus::from_u8(num!("status")),
            firmware_name: FirmwareName::new(get("firmware_name").as_bytes()),
            firmware_version: FirmwareVersion {
                major: num!("firmware_major"),
                minor: num!("firmware_minor"),
                patch: num!("firmware_patch"),
            },
            capabilities: Capabilities(num!("capabilities")),
        }),
        MsgType::ConfigureAck => Message::ConfigureAck(ConfigureAck {
            applied: ConfigFields(num!("applied_mask")),
        }),
        MsgType::ConfigureRefused => {
            let field: u8 = num!("field");
            Message::ConfigureRefused(ConfigureRefused {
                reason: RefuseReason::from_u8(num!("reason")),
                field: (field != ConfigureRefused::NO_FIELD).then(|| ConfigField::from_u8(field)),
            })
        }
        MsgType::ActuatorFrame => Message::ActuatorFrame(ActuatorFrame {
            motor_left_mv: num!("motor_left_mv"),
            motor_right_mv: num!("motor_right_mv"),
            fd_hat_mn: num!("fd_hat_mn"),
            theta_hat_urad: num!("theta_hat_urad"),
            phi_ref_urad: num!("phi_ref_urad"),
            status: StatusFlags(num!("status")),
        }),
        MsgType::Fault => Message::Fault(Fault {
            code: FaultCode::from_u8(num!("code")),
            detail: num!("detail"),
        }),
        MsgType::DutHeartbeat => Message::DutHeartbeat(DutHeartbeat {
            uptime_ms: num!("uptime_ms"),
            status: StatusFlags(num!("status")),
        }),
    };
    let frame = Frame {
        version: num!("version"),
        seq: num!("seq"),
        message,
    };
    let want: Vec<&str> = wire_fields(&frame).iter().map(|(k, _)| *k).collect();
    let got: Vec<&str> = v.fields.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(
        got, want,
        "{}: fields must be the wire fields in order",
        v.name
    );
    frame
}

pub fn encode_to_vec(frame: &Frame) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = encode_frame(frame, &mut out).expect("MAX_FRAME_LEN fits every frame");
    out[..n].to_vec()
}

/// Formats one `vectors.txt` line.
pub fn vector_line(name: &str, frame: &Frame, bytes: &[u8]) -> String {
    let fields: Vec<String> = wire_fields(frame)
        .into_iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect();
    format!(
        "{name} | {} | {} | {}",
        frame.message.msg_type().name(),
        fields.join(" "),
        hex(bytes)
    )
}

/// The lenient line: only the listed fields (all wire fields if empty).
pub fn lenient_line(name: &str, frame: &Frame, keep: &[&str], bytes: &[u8]) -> String {
    let mut fields = String::new();
    for (k, v) in wire_fields(frame) {
        if keep.is_empty() || keep.contains(&k) {
            let _ = write!(
                fields,
                "{}{k}={v}",
                if fields.is_empty() { "" } else { " " }
            );
        }
    }
    format!(
        "{name} | {} | {fields} | {}",
        frame.message.msg_type().name(),
        hex(bytes)
    )
}

pub const VECTORS_HEADER: &str = "\
# wiprig-protocol golden vectors, protocol version 1. Normative: SPEC.md.
# One vector per line:  name | MessageType | field=value ... | wire octets (hex)
# Fields are the wire fields of SPEC.md's table for the type, in wire order,
# header first (version, seq). Values are decimal; enums and bitmasks by their
# numeric value; absent Configure fields are 0; firmware_name is its ASCII text
# (zero-padded to 16 octets on the wire). Octets are the complete frame as sent:
# COBS-encoded, ending with the 0x00 delimiter.
# A conforming implementation encodes the fields to exactly these octets and
# decodes the octets to exactly these fields.
";

pub const INVALID_HEADER: &str = "\
# wiprig-protocol rejected frames, protocol version 1. Normative: SPEC.md.
# One vector per line:  name | error | wire octets (hex), ending with 0x00
# A conforming receiver rejects each frame and classifies it as `error`, one of
# oversize, cobs, runt, crc, version_mismatch, unknown_type, bad_length
# (checks in that order). `oversize` assumes the standard 35-octet accumulator.
";

pub const LENIENT_HEADER: &str = "\
# wiprig-protocol decode-only vectors, protocol version 1. Normative: SPEC.md.
# Same format as vectors.txt, but only the listed fields are compared: the
# octets carry non-zero reserved octets or values of Configure fields whose mask
# bit is clear, which receivers must ignore. They do not re-encode to the same
# octets (a sender always sends those as zero).
";

/// The full text of `vectors/vectors.txt`.
pub fn vectors_file() -> String {
    let mut s = String::from(VECTORS_HEADER);
    for (name, frame) in cases() {
        s.push_str(&vector_line(name, &frame, &encode_to_vec(&frame)));
        s.push('\n');
    }
    s
}

/// The full text of `vectors/invalid.txt`.
pub fn invalid_file() -> String {
    let mut s = String::from(INVALID_HEADER);
    for (name, error, bytes) in invalid_cases() {
        let _ = writeln!(s, "{name} | {error} | {}", hex(&bytes));
    }
    s
}

/// The full text of `vectors/lenient.txt`.
pub fn lenient_file() -> String {
    let mut s = String::from(LENIENT_HEADER);
    for (name, frame, keep, bytes) in lenient_cases() {
        s.push_str(&lenient_line(name, &frame, &keep, &bytes));
        s.push('\n');
    }
    s
}
