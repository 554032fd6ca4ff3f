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

pub type WpDecoderFn = unsafe extern "C" fn(ctx: *mut c_void, result: c_int, frame: *const WpFrame);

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
