//! Test-only bindings to the C99 protocol library in `protocol/c` (the code
//! that runs on the TMS320F2808), so it can be checked differentially against
//! the Rust reference crate `wiprig-protocol`: same octets, same decoded
//! fields, same rejection classes, same decoder counters.
//!
//! `build.rs` compiles the C sources with `cc`. The raw declarations live in
//! [`sys`], mirroring `wiprig_proto.h` with `#[repr(C)]` types (their layout is
//! checked against the C compiler's `sizeof`/`offsetof` by [`sys::abi_table`]
//! and the crate's tests). Everything else is a safe wrapper speaking the Rust
//! crate's types: [`encode_frame`], [`decode_frame`], [`CDecoder`], the CRC,
//! COBS, size and link-budget functions.
//!
//! The C library is built with its default options: one octet per 16-bit word
//! (`wp_octet = uint_least16_t`, as on the C28x) and 32-bit counters. The
//! wrappers convert between Rust `u8` slices and those words, and check that
//! every word the C code produces has its upper 8 bits clear.

use std::ffi::{CStr, c_int, c_uint, c_void};

use wiprig_protocol::{
    ActuatorFrame, Capabilities, Command, CommandKind, ConfigField, ConfigFields, Configure,
    ConfigureAck, ConfigureRefused, DeadZone, DecodeError, DecoderStats, DutHeartbeat, Fault,
    FaultCode, FirmwareName, FirmwareVersion, Frame, Hello, HelloAck, HelloStatus, Message,
    MsgType, ObserverKind, RefuseReason, RigHeartbeat, SensorFrame, StatusFlags,
};

/// Raw FFI declarations, one-to-one with `protocol/c/include/wiprig_proto.h`
/// (host types: `uint_least8_t` = `u8`, `uint_least16_t` = `u16`,
/// `uint_least32_t` = `u32`, `size_t` = `usize`).
#[allow(missing_docs)]
pub mod sys {
    use std::ffi::{c_char, c_int, c_uint, c_void};

    /// `wp_octet` in the default build.
    pub type WpOctet = u16;
    /// `wp_counter` in the default build.
    pub type WpCounter = u32;

    pub const WP_MAX_FRAME_LEN: usize = 36;
    pub const WP_MAX_ENCODED_LEN: usize = 35;
    pub const WP_MAX_RAW_LEN: usize = 34;
    pub const WP_MAX_PAYLOAD_LEN: usize = 26;
    pub const WP_DECODER_CAPACITY: usize = WP_MAX_ENCODED_LEN;

    pub const WP_OK: c_int = 0;
    pub const WP_PENDING: c_int = 1;
    pub const WP_ERR_OVERSIZE: c_int = -1;
    pub const WP_ERR_COBS: c_int = -2;
    pub const WP_ERR_RUNT: c_int = -3;
    pub const WP_ERR_CRC: c_int = -4;
    pub const WP_ERR_VERSION_MISMATCH: c_int = -5;
    pub const WP_ERR_UNKNOWN_TYPE: c_int = -6;
    pub const WP_ERR_BAD_LENGTH: c_int = -7;

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpHello {
        pub protocol_version: u8,
        pub sample_rate_hz: u32,
        pub encoder_counts_per_rev: u32,
        pub gyro_nrad_s_per_lsb: u32,
        pub accel_nm_s2_per_lsb: u32,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpConfigure {
        pub field_mask: u16,
        pub hfmc_enabled: u8,
        pub observer: u8,
        pub h_gain_urad_per_ns: i32,
        pub dead_zone_lower_mn: u32,
        pub dead_zone_upper_mn: u32,
        pub observer_pole_mrad_s: i32,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpCommand {
        pub kind: u8,
        pub watchdog_ms: u16,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpSensorFrame {
        pub encoder_left: i32,
        pub encoder_right: i32,
        pub gyro: i16,
        pub accel_x: i16,
        pub accel_z: i16,
        pub rig_tick_us: u32,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpRigHeartbeat {
        pub uptime_ms: u32,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpHelloAck {
        pub protocol_version: u8,
        pub status: u8,
        pub firmware_name: [WpOctet; 16],
        pub firmware_major: u8,
        pub firmware_minor: u8,
        pub firmware_patch: u16,
        pub capabilities: u32,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpConfigureAck {
        pub applied_mask: u16,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpConfigureRefused {
        pub reason: u8,
        pub field: u8,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpActuatorFrame {
        pub motor_left_mv: i16,
        pub motor_right_mv: i16,
        pub fd_hat_mn: i32,
        pub theta_hat_urad: i32,
        pub phi_ref_urad: i32,
        pub status: u16,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpFault {
        pub code: u8,
        pub detail: u32,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default)]
    pub struct WpDutHeartbeat {
        pub uptime_ms: u32,
        pub status: u16,
    }

    /// `wp_message`: which member is valid is given by `WpFrame::msg_type`.
    #[repr(C)]
    #[derive(Clone, Copy)]
    pub union WpMessage {
        pub hello: WpHello,
        pub configure: WpConfigure,
        pub command: WpCommand,
        pub sensor_frame: WpSensorFrame,
        pub rig_heartbeat: WpRigHeartbeat,
        pub hello_ack: WpHelloAck,
        pub configure_ack: WpConfigureAck,
        pub configure_refused: WpConfigureRefused,
        pub actuator_frame: WpActuatorFrame,
        pub fault: WpFault,
        pub dut_heartbeat: WpDutHeartbeat,
    }

    #[repr(C)]
    #[derive(Clone, Copy)]
    pub struct WpFrame {
        pub version: u8,
        pub msg_type: u8,
        pub seq: u32,
        pub msg: WpMessage,
    }

    impl WpFrame {
        /// All zero: every byte initialised (also the union's unused tail and
        /// padding), so reading any member afterwards reads initialised memory.
        pub fn zeroed() -> Self {
            Self {
                version: 0,
                msg_type: 0,
                seq: 0,
                // The largest member (HelloAck) covers the whole union.
                msg: WpMessage {
                    hello_ack: WpHelloAck::default(),
                },
            }
        }
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
    pub struct WpDecoderStats {
        pub bytes: WpCounter,
        pub frames: WpCounter,
        pub empty: WpCounter,
        pub oversize: WpCounter,
        pub cobs_errors: WpCounter,
        pub runts: WpCounter,
        pub crc_errors: WpCounter,
        pub version_mismatch: WpCounter,
        pub unknown_type: WpCounter,
        pub bad_length: WpCounter,
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug)]
    pub struct WpDecoder {
        pub buf: [WpOctet; WP_DECODER_CAPACITY],
        pub len: usize,
        pub overflow: c_int,
        pub stats: WpDecoderStats,
    }

    pub type WpDecoderFn =
        unsafe extern "C" fn(ctx: *mut c_void, result: c_int, frame: *const WpFrame);

    // SAFETY: the signatures match wiprig_proto.h / csrc/abi.c (checked by the
    // ABI test for the struct layouts). Functions taking only values are
    // declared `safe`; the pointer-taking ones stay unsafe and are wrapped in
    // the parent module.
    unsafe extern "C" {
        pub safe fn wp_result_name(result: c_int) -> *const c_char;
        pub safe fn wp_payload_len(msg_type: c_uint) -> usize;
        pub safe fn wp_wire_len(msg_type: c_uint) -> usize;
        pub safe fn wp_wire_len_for_payload(payload_len: usize) -> usize;
        pub safe fn wp_is_frozen(msg_type: c_uint) -> c_int;
        pub safe fn wp_msg_type_name(msg_type: c_uint) -> *const c_char;

        pub fn wp_crc16_update(crc: u16, data: *const WpOctet, len: usize) -> u16;
        pub fn wp_crc16(data: *const WpOctet, len: usize) -> u16;
        pub safe fn wp_crc16_self_test() -> c_int;
        pub safe fn wp_crc16_variant() -> *const c_char;

        pub safe fn wp_cobs_max_encoded_len(raw_len: usize) -> usize;
        pub fn wp_cobs_encode(
            input: *const WpOctet,
            len: usize,
            out: *mut WpOctet,
            cap: usize,
        ) -> usize;
        pub fn wp_cobs_decode(
            input: *const WpOctet,
            len: usize,
            out: *mut WpOctet,
            out_len: *mut usize,
        ) -> c_int;

        pub fn wp_encode(frame: *const WpFrame, out: *mut WpOctet, cap: usize) -> usize;
        pub fn wp_encode_msg(
            msg_type: c_uint,
            seq: u32,
            m: *const WpMessage,
            out: *mut WpOctet,
            cap: usize,
        ) -> usize;
        pub fn wp_decode_raw(raw: *const WpOctet, len: usize, frame: *mut WpFrame) -> c_int;
        pub fn wp_decode_frame(wire: *const WpOctet, len: usize, frame: *mut WpFrame) -> c_int;

        pub fn wp_decoder_init(d: *mut WpDecoder);
        pub fn wp_decoder_feed(d: *mut WpDecoder, octet: WpOctet, out: *mut WpFrame) -> c_int;
        pub fn wp_decoder_push(
            d: *mut WpDecoder,
            data: *const WpOctet,
            len: usize,
            f: Option<WpDecoderFn>,
            ctx: *mut c_void,
        );
        pub fn wp_decoder_clear(d: *mut WpDecoder);
        pub fn wp_decoder_reset_stats(d: *mut WpDecoder);
        pub fn wp_decoder_pending(d: *const WpDecoder) -> usize;
        pub fn wp_stats_errors(s: *const WpDecoderStats) -> WpCounter;
        pub fn wp_stats_delimiters(s: *const WpDecoderStats) -> WpCounter;

        pub safe fn wp_required_bps(loop_rate_hz: u32, octets_per_cycle: u16) -> u64;
        pub safe fn wp_margin_bps(baud: u32, loop_rate_hz: u32, octets_per_cycle: u16) -> i64;
        pub safe fn wp_link_fits(baud: u32, loop_rate_hz: u32, octets_per_cycle: u16) -> c_int;
        pub safe fn wp_control_loop_margin_bps(baud: u32, loop_rate_hz: u32) -> i64;
        pub safe fn wp_control_loop_fits(baud: u32, loop_rate_hz: u32) -> c_int;

        safe fn wp_abi_count() -> usize;
        safe fn wp_abi_name(i: usize) -> *const c_char;
        safe fn wp_abi_value(i: usize) -> usize;
    }

    /// The C compiler's view of the structs: `("wp_frame.seq", offset)`,
    /// `("wp_frame", size)`, ... (from `csrc/abi.c`).
    pub fn abi_table() -> Vec<(String, usize)> {
        (0..wp_abi_count())
            .map(|i| {
                // SAFETY: for i < count, wp_abi_name returns a pointer to a
                // NUL-terminated string literal with static lifetime.
                let name = unsafe { std::ffi::CStr::from_ptr(wp_abi_name(i)) };
                (name.to_string_lossy().into_owned(), wp_abi_value(i))
            })
            .collect()
    }
}

use sys::{WpDecoder, WpFrame, WpMessage, WpOctet};

/// Static C string from the library (names, variants) as `&str`.
fn c_str(p: *const std::ffi::c_char) -> Option<&'static str> {
    if p.is_null() {
        return None;
    }
    // SAFETY: the library only returns pointers to NUL-terminated ASCII string
    // literals, which live for the whole program.
    unsafe { CStr::from_ptr(p) }.to_str().ok()
}

fn to_words(bytes: &[u8]) -> Vec<WpOctet> {
    bytes.iter().map(|&b| WpOctet::from(b)).collect()
}

/// Octets from C words, checking the C code left the upper 8 bits of each clear.
fn from_words(words: &[WpOctet]) -> Vec<u8> {
    words
        .iter()
        .map(|&w| {
            u8::try_from(w)
                .unwrap_or_else(|_| panic!("C wrote a word with upper bits set: {w:#06x}"))
        })
        .collect()
}

/// Why the C library rejected a chunk: the classes of SPEC.md section 13, named
/// as in `vectors/invalid.txt`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Reject {
    /// Longer than the accumulator.
    Oversize,
    /// Invalid COBS.
    Cobs,
    /// Shorter than header + CRC.
    Runt,
    /// CRC mismatch.
    Crc,
    /// Another protocol version (not Hello/HelloAck).
    VersionMismatch,
    /// Undefined message type.
    UnknownType,
    /// Wrong payload length for the type.
    BadLength,
}

impl Reject {
    /// The class of a Rust [`DecodeError`], to compare with the C result.
    pub fn of(e: &DecodeError) -> Self {
        match e {
            DecodeError::Oversize => Self::Oversize,
            DecodeError::Cobs => Self::Cobs,
            DecodeError::Runt { .. } => Self::Runt,
            DecodeError::Crc { .. } => Self::Crc,
            DecodeError::VersionMismatch { .. } => Self::VersionMismatch,
            DecodeError::UnknownType { .. } => Self::UnknownType,
            DecodeError::BadLength { .. } => Self::BadLength,
        }
    }

    fn from_c(code: c_int) -> Self {
        match code {
            sys::WP_ERR_OVERSIZE => Self::Oversize,
            sys::WP_ERR_COBS => Self::Cobs,
            sys::WP_ERR_RUNT => Self::Runt,
            sys::WP_ERR_CRC => Self::Crc,
            sys::WP_ERR_VERSION_MISMATCH => Self::VersionMismatch,
            sys::WP_ERR_UNKNOWN_TYPE => Self::UnknownType,
            sys::WP_ERR_BAD_LENGTH => Self::BadLength,
            other => panic!("unexpected C result code {other}"),
        }
    }

    /// The name used in `vectors/invalid.txt` (and by the C `wp_result_name`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Oversize => "oversize",
            Self::Cobs => "cobs",
            Self::Runt => "runt",
            Self::Crc => "crc",
            Self::VersionMismatch => "version_mismatch",
            Self::UnknownType => "unknown_type",
            Self::BadLength => "bad_length",
        }
    }
}

/// A Rust result reduced to what the C side reports: the frame or the class.
pub fn classify(r: &Result<Frame, DecodeError>) -> Result<Frame, Reject> {
    r.as_ref().map(|f| *f).map_err(Reject::of)
}

/// The C library's name for a result code (`wp_result_name`).
pub fn result_name(code: c_int) -> &'static str {
    c_str(sys::wp_result_name(code)).unwrap_or("?")
}

// ---------------------------------------------------------------------------
// Conversions between the Rust crate's types and the C structs
// ---------------------------------------------------------------------------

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

fn c_result(code: c_int, frame: &WpFrame) -> Result<Frame, Reject> {
    if code == sys::WP_OK {
        Ok(frame_from_c(frame).expect("C accepted a frame of an undefined type"))
    } else {
        Err(Reject::from_c(code))
    }
}

// ---------------------------------------------------------------------------
// Safe wrappers
// ---------------------------------------------------------------------------

/// `wp_crc16`: CRC-16/IBM-3740 of `data`.
pub fn crc16(data: &[u8]) -> u16 {
    let words = to_words(data);
    // SAFETY: `words` holds `words.len()` initialised octets.
    unsafe { sys::wp_crc16(words.as_ptr(), words.len()) }
}

/// `wp_crc16_update`: continues `crc` over `data`.
pub fn crc16_update(crc: u16, data: &[u8]) -> u16 {
    let words = to_words(data);
    // SAFETY: as in `crc16`.
    unsafe { sys::wp_crc16_update(crc, words.as_ptr(), words.len()) }
}

/// `wp_crc16_self_test`.
pub fn crc16_self_test() -> bool {
    sys::wp_crc16_self_test() != 0
}

/// `wp_crc16_variant`: "table", "nibble", "bitwise" or "hook".
pub fn crc16_variant() -> &'static str {
    c_str(sys::wp_crc16_variant()).unwrap_or("?")
}

/// `wp_cobs_encode` into a buffer of `cap` octets, without delimiter; `None`
/// if it does not fit.
pub fn cobs_encode(raw: &[u8], cap: usize) -> Option<Vec<u8>> {
    let words = to_words(raw);
    let mut out = vec![0 as WpOctet; cap];
    // SAFETY: `words` has `len` octets, `out` has `cap` writable words and they
    // do not overlap.
    let n = unsafe { sys::wp_cobs_encode(words.as_ptr(), words.len(), out.as_mut_ptr(), cap) };
    (n != 0).then(|| from_words(&out[..n]))
}

/// `wp_cobs_decode` (in place, as the decoder uses it); `None` if invalid.
pub fn cobs_decode(encoded: &[u8]) -> Option<Vec<u8>> {
    let mut words = to_words(encoded);
    let mut out_len = 0usize;
    // SAFETY: decoding in place is allowed (output needs at most `len` words,
    // which `words` has); `out_len` is a valid pointer.
    let r = unsafe {
        sys::wp_cobs_decode(
            words.as_ptr(),
            words.len(),
            words.as_mut_ptr(),
            &mut out_len,
        )
    };
    (r == sys::WP_OK).then(|| from_words(&words[..out_len]))
}

/// `wp_cobs_max_encoded_len`.
pub fn cobs_max_encoded_len(raw_len: usize) -> usize {
    sys::wp_cobs_max_encoded_len(raw_len)
}

/// `wp_encode` of a Rust frame into a buffer of `cap` octets; `None` when the
/// C library refuses (buffer too small).
pub fn encode_frame_cap(frame: &Frame, cap: usize) -> Option<Vec<u8>> {
    let c = frame_to_c(frame);
    let mut out = vec![0 as WpOctet; cap];
    // SAFETY: `c` is a valid frame, `out` has `cap` writable words.
    let n = unsafe { sys::wp_encode(&c, out.as_mut_ptr(), cap) };
    (n != 0).then(|| from_words(&out[..n]))
}

/// `wp_encode` of a Rust frame (with its header version) into a
/// `WP_MAX_FRAME_LEN` buffer: the complete wire frame, delimiter included.
pub fn encode_frame(frame: &Frame) -> Vec<u8> {
    encode_frame_cap(frame, sys::WP_MAX_FRAME_LEN).expect("WP_MAX_FRAME_LEN always fits")
}

/// `wp_encode_msg`: header version `WP_PROTOCOL_VERSION`.
pub fn encode(msg: &Message, seq: u32) -> Vec<u8> {
    let c = frame_to_c(&Frame::new(seq, *msg));
    let mut out = [0 as WpOctet; sys::WP_MAX_FRAME_LEN];
    // SAFETY: `c.msg` is a valid message, `out` has WP_MAX_FRAME_LEN words.
    let n = unsafe {
        sys::wp_encode_msg(
            c_uint::from(c.msg_type),
            seq,
            &c.msg,
            out.as_mut_ptr(),
            out.len(),
        )
    };
    assert_ne!(n, 0, "wp_encode_msg failed");
    from_words(&out[..n])
}

/// `wp_decode_frame`: one complete wire frame, delimiter optional.
pub fn decode_frame(bytes: &[u8]) -> Result<Frame, Reject> {
    let words = to_words(bytes);
    let mut c = WpFrame::zeroed();
    // SAFETY: `words` has `len` octets, `c` is a writable frame.
    let r = unsafe { sys::wp_decode_frame(words.as_ptr(), words.len(), &mut c) };
    c_result(r, &c)
}

/// `wp_decode_raw`: a COBS-decoded frame (header + payload + CRC).
pub fn decode_raw(raw: &[u8]) -> Result<Frame, Reject> {
    let words = to_words(raw);
    let mut c = WpFrame::zeroed();
    // SAFETY: as in `decode_frame`.
    let r = unsafe { sys::wp_decode_raw(words.as_ptr(), words.len(), &mut c) };
    c_result(r, &c)
}

/// `wp_payload_len` (0 for undefined codes).
pub fn payload_len(code: u8) -> usize {
    sys::wp_payload_len(c_uint::from(code))
}

/// `wp_wire_len` (0 for undefined codes).
pub fn wire_len(code: u8) -> usize {
    sys::wp_wire_len(c_uint::from(code))
}

/// `wp_wire_len_for_payload`.
pub fn wire_len_for_payload(payload_len: usize) -> usize {
    sys::wp_wire_len_for_payload(payload_len)
}

/// `wp_is_frozen`.
pub fn is_frozen(code: u8) -> bool {
    sys::wp_is_frozen(c_uint::from(code)) != 0
}

/// `wp_msg_type_name` (`None` for undefined codes).
pub fn msg_type_name(code: u8) -> Option<&'static str> {
    c_str(sys::wp_msg_type_name(c_uint::from(code)))
}

/// `wp_required_bps`.
pub fn required_bps(loop_rate_hz: u32, octets_per_cycle: u16) -> u64 {
    sys::wp_required_bps(loop_rate_hz, octets_per_cycle)
}

/// `wp_margin_bps`.
pub fn margin_bps(baud: u32, loop_rate_hz: u32, octets_per_cycle: u16) -> i64 {
    sys::wp_margin_bps(baud, loop_rate_hz, octets_per_cycle)
}

/// `wp_link_fits`.
pub fn link_fits(baud: u32, loop_rate_hz: u32, octets_per_cycle: u16) -> bool {
    sys::wp_link_fits(baud, loop_rate_hz, octets_per_cycle) != 0
}

/// `wp_control_loop_margin_bps`.
pub fn control_loop_margin_bps(baud: u32, loop_rate_hz: u32) -> i64 {
    sys::wp_control_loop_margin_bps(baud, loop_rate_hz)
}

/// `wp_control_loop_fits`.
pub fn control_loop_fits(baud: u32, loop_rate_hz: u32) -> bool {
    sys::wp_control_loop_fits(baud, loop_rate_hz) != 0
}

/// The C streaming decoder (`wp_decoder`), owned on the heap so its address is
/// stable across calls.
pub struct CDecoder {
    inner: Box<WpDecoder>,
}

impl Default for CDecoder {
    fn default() -> Self {
        Self::new()
    }
}

/// Collects `wp_decoder_push` results; `ctx` points to it.
unsafe extern "C" fn collect(ctx: *mut c_void, result: c_int, frame: *const WpFrame) {
    // SAFETY: `ctx` is the `&mut Vec` passed by `CDecoder::push` for the
    // duration of the call, and `frame`, when not NULL, points to a frame the
    // C code filled (a stack frame of wp_decoder_push, valid during the call).
    // No panic can unwind out of here: pushing to a Vec only aborts on OOM.
    let out = unsafe { &mut *ctx.cast::<Vec<(c_int, Option<WpFrame>)>>() };
    let frame = if frame.is_null() {
        None
    } else {
        Some(unsafe { *frame })
    };
    out.push((result, frame));
}

impl CDecoder {
    /// `wp_decoder_init`.
    pub fn new() -> Self {
        let mut inner = Box::new(WpDecoder {
            buf: [0; sys::WP_DECODER_CAPACITY],
            len: 0,
            overflow: 0,
            stats: sys::WpDecoderStats::default(),
        });
        // SAFETY: `inner` is a valid, exclusively owned decoder.
        unsafe { sys::wp_decoder_init(&mut *inner) };
        Self { inner }
    }

    /// `wp_decoder_feed`: `None` unless the octet ended a non-empty chunk.
    pub fn feed(&mut self, octet: u8) -> Option<Result<Frame, Reject>> {
        let mut c = WpFrame::zeroed();
        // SAFETY: exclusive access to the decoder; `c` is a writable frame.
        let r = unsafe { sys::wp_decoder_feed(&mut *self.inner, WpOctet::from(octet), &mut c) };
        (r != sys::WP_PENDING).then(|| c_result(r, &c))
    }

    /// `wp_decoder_push`: every non-empty chunk ended, in order.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Result<Frame, Reject>> {
        let words = to_words(bytes);
        let mut raw: Vec<(c_int, Option<WpFrame>)> = Vec::new();
        // SAFETY: exclusive access to the decoder; `words` has `len` octets;
        // `collect` matches `wp_decoder_fn` and `ctx` is `&mut raw`, alive for
        // the whole call.
        unsafe {
            sys::wp_decoder_push(
                &mut *self.inner,
                words.as_ptr(),
                words.len(),
                Some(collect),
                (&mut raw as *mut Vec<(c_int, Option<WpFrame>)>).cast::<c_void>(),
            );
        }
        raw.into_iter()
            .map(|(r, f)| {
                let frame = f.unwrap_or_else(WpFrame::zeroed);
                assert_eq!(r == sys::WP_OK, f.is_some(), "frame pointer iff WP_OK");
                c_result(r, &frame)
            })
            .collect()
    }

    /// The counters, widened to the Rust [`DecoderStats`].
    pub fn stats(&self) -> DecoderStats {
        let s = &self.inner.stats;
        DecoderStats {
            bytes: u64::from(s.bytes),
            frames: u64::from(s.frames),
            empty: u64::from(s.empty),
            oversize: u64::from(s.oversize),
            cobs_errors: u64::from(s.cobs_errors),
            runts: u64::from(s.runts),
            crc_errors: u64::from(s.crc_errors),
            version_mismatch: u64::from(s.version_mismatch),
            unknown_type: u64::from(s.unknown_type),
            bad_length: u64::from(s.bad_length),
        }
    }

    /// `wp_stats_errors`.
    pub fn errors(&self) -> u64 {
        // SAFETY: pointer to the decoder's own stats.
        u64::from(unsafe { sys::wp_stats_errors(&self.inner.stats) })
    }

    /// `wp_stats_delimiters`.
    pub fn delimiters(&self) -> u64 {
        // SAFETY: as in `errors`.
        u64::from(unsafe { sys::wp_stats_delimiters(&self.inner.stats) })
    }

    /// `wp_decoder_pending`.
    pub fn pending(&self) -> usize {
        // SAFETY: valid decoder.
        unsafe { sys::wp_decoder_pending(&*self.inner) }
    }

    /// `wp_decoder_clear`.
    pub fn clear(&mut self) {
        // SAFETY: exclusive access to a valid decoder.
        unsafe { sys::wp_decoder_clear(&mut *self.inner) }
    }

    /// `wp_decoder_reset_stats`.
    pub fn reset_stats(&mut self) {
        // SAFETY: exclusive access to a valid decoder.
        unsafe { sys::wp_decoder_reset_stats(&mut *self.inner) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::mem::{offset_of, size_of};
    use sys::*;

    macro_rules! layout {
        ($map:ident, $cname:literal, $ty:ty { $($field:ident),* $(,)? }) => {
            $map.insert($cname.to_string(), size_of::<$ty>());
            $( $map.insert(format!("{}.{}", $cname, stringify!($field)), offset_of!($ty, $field)); )*
        };
    }

    /// The Rust mirrors have the C compiler's sizes and offsets.
    #[test]
    fn abi_matches_c() {
        let mut rust = BTreeMap::new();
        rust.insert("wp_octet".to_string(), size_of::<WpOctet>());
        rust.insert("wp_counter".to_string(), size_of::<WpCounter>());
        layout!(
            rust,
            "wp_hello",
            WpHello {
                protocol_version,
                sample_rate_hz,
                encoder_counts_per_rev,
                gyro_nrad_s_per_lsb,
                accel_nm_s2_per_lsb
            }
        );
        layout!(
            rust,
            "wp_configure",
            WpConfigure {
                field_mask,
                hfmc_enabled,
                observer,
                h_gain_urad_per_ns,
                dead_zone_lower_mn,
                dead_zone_upper_mn,
                observer_pole_mrad_s
            }
        );
        layout!(rust, "wp_command", WpCommand { kind, watchdog_ms });
        layout!(
            rust,
            "wp_sensor_frame",
            WpSensorFrame {
                encoder_left,
                encoder_right,
                gyro,
                accel_x,
                accel_z,
                rig_tick_us
            }
        );
        layout!(rust, "wp_rig_heartbeat", WpRigHeartbeat { uptime_ms });
        layout!(
            rust,
            "wp_hello_ack",
            WpHelloAck {
                protocol_version,
                status,
                firmware_name,
                firmware_major,
                firmware_minor,
                firmware_patch,
                capabilities
            }
        );
        layout!(rust, "wp_configure_ack", WpConfigureAck { applied_mask });
        layout!(
            rust,
            "wp_configure_refused",
            WpConfigureRefused { reason, field }
        );
        layout!(
            rust,
            "wp_actuator_frame",
            WpActuatorFrame {
                motor_left_mv,
                motor_right_mv,
                fd_hat_mn,
                theta_hat_urad,
                phi_ref_urad,
                status
            }
        );
        layout!(rust, "wp_fault", WpFault { code, detail });
        layout!(
            rust,
            "wp_dut_heartbeat",
            WpDutHeartbeat { uptime_ms, status }
        );
        rust.insert("wp_message".to_string(), size_of::<WpMessage>());
        layout!(
            rust,
            "wp_frame",
            WpFrame {
                version,
                msg_type,
                seq,
                msg
            }
        );
        layout!(
            rust,
            "wp_decoder_stats",
            WpDecoderStats {
                bytes,
                frames,
                empty,
                oversize,
                cobs_errors,
                runts,
                crc_errors,
                version_mismatch,
                unknown_type,
                bad_length
            }
        );
        layout!(
            rust,
            "wp_decoder",
            WpDecoder {
                buf,
                len,
                overflow,
                stats
            }
        );

        let c: BTreeMap<String, usize> = abi_table().into_iter().collect();
        assert_eq!(c, rust, "C layout (left) vs Rust mirror (right)");
    }

    #[test]
    fn self_test_and_variant() {
        assert!(crc16_self_test());
        let want = if cfg!(feature = "crc-bitwise") {
            "bitwise"
        } else if cfg!(feature = "crc-nibble") {
            "nibble"
        } else {
            "table"
        };
        assert_eq!(crc16_variant(), want);
        assert_eq!(crc16(b"123456789"), 0x29b1);
    }
}
