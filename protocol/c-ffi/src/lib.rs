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
pub mod sys;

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

mod convert;
use convert::c_result;
pub use convert::{frame_from_c, frame_to_c};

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
