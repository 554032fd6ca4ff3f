//! The cases of `vectors/invalid.txt` (frames a receiver must reject) and
//! `vectors/lenient.txt` (frames it must accept although they are not in
//! canonical form). They are built with a naive COBS of their own so they do
//! not depend on the code under test.

use super::{cases, encode_to_vec};
use wiprig_protocol::*;

/// COBS-encodes an arbitrary raw frame (header + payload + CRC) with delimiter.
pub fn cobs(raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; raw.len() + raw.len() / 254 + 2];
    let n = corncobs_encode(raw, &mut out);
    out.truncate(n);
    out
}

/// Builds a raw frame with a correct CRC (for invalid-vector construction).
pub fn raw_with_crc(version: u8, ty: u8, seq: u32, payload: &[u8]) -> Vec<u8> {
    let mut raw = vec![version, ty];
    raw.extend_from_slice(&seq.to_le_bytes());
    raw.extend_from_slice(payload);
    let crc = crc16(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    raw
}

/// COBS encoding for test construction only. Deliberately a separate, naive
/// implementation (the crate itself uses `corncobs`), so invalid vectors do not
/// depend on the code under test.
fn corncobs_encode(raw: &[u8], out: &mut [u8]) -> usize {
    let mut o = 0;
    for block in raw.split(|&b| b == 0) {
        assert!(block.len() < 254, "test frames are short");
        out[o] = block.len() as u8 + 1;
        out[o + 1..o + 1 + block.len()].copy_from_slice(block);
        o += 1 + block.len();
    }
    out[o] = 0;
    o + 1
}

/// The rejected-frame cases: `(name, error kind, wire octets)`. Error kinds are
/// the `DecoderStats` field names: oversize, cobs, runt, crc, version_mismatch,
/// unknown_type, bad_length.
pub fn invalid_cases() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    let sensor = |payload: &[u8]| raw_with_crc(1, 0x04, 10, payload);
    let typical = SensorFrame {
        encoder_left: 123_456,
        encoder_right: -654_321,
        gyro: -1_500,
        accel_x: -2_840,
        accel_z: 16_135,
        rig_tick_us: 10_000,
    };
    let good = encode_to_vec(&Frame::new(10, typical.into()));
    let mut raw = decode_naive(&good);
    let mut flipped = raw.clone();
    flipped[8] ^= 0x01; // one bit of encoder_left
    let mut crc_swapped = raw.clone();
    let n = crc_swapped.len();
    crc_swapped.swap(n - 2, n - 1); // CRC sent big-endian by mistake
    let mut bad_cobs = good.clone();
    bad_cobs[0] = 0x30; // first code octet points past the end of the frame
    raw.truncate(7);
    vec![
        ("crc_payload_bit_flip", "crc", cobs(&flipped)),
        ("crc_sent_big_endian", "crc", cobs(&crc_swapped)),
        ("cobs_code_past_end", "cobs", bad_cobs),
        ("runt_7_octets", "runt", cobs(&raw)),
        ("runt_single_octet", "runt", vec![0x02, 0x01, 0x00]),
        (
            "version_2_heartbeat",
            "version_mismatch",
            cobs(&raw_with_crc(2, 0x05, 1, &[0, 0, 0, 0])),
        ),
        (
            // Version is checked before the type: a newer peer's new type is a
            // version mismatch, not an unknown type.
            "version_0_unknown_type",
            "version_mismatch",
            cobs(&raw_with_crc(0, 0x42, 1, &[1, 2, 3, 4])),
        ),
        (
            "unknown_type_0x42",
            "unknown_type",
            cobs(&raw_with_crc(1, 0x42, 1, &[1, 2, 3, 4])),
        ),
        (
            "unknown_type_0x00",
            "unknown_type",
            cobs(&raw_with_crc(1, 0x00, 1, &[])),
        ),
        ("sensor_17_octets", "bad_length", cobs(&sensor(&[0x11; 17]))),
        ("sensor_19_octets", "bad_length", cobs(&sensor(&[0x11; 19]))),
        (
            // Frozen types still have a fixed length.
            "hello_v2_longer",
            "bad_length",
            cobs(&raw_with_crc(2, 0x01, 0, &[2; 22])),
        ),
        ("oversize_40_octets", "oversize", {
            let mut v = vec![0x11; 40];
            v.push(0);
            v
        }),
    ]
}

/// Naive COBS decode of one delimited frame (test construction only).
pub fn decode_naive(wire: &[u8]) -> Vec<u8> {
    let body = &wire[..wire.len() - 1];
    let mut out = Vec::new();
    let mut i = 0;
    while i < body.len() {
        let code = body[i] as usize;
        out.extend_from_slice(&body[i + 1..i + code]);
        i += code;
        if i < body.len() {
            out.push(0);
        }
    }
    out
}

/// Decode-only cases: `(name, fields that must match, wire octets)`. Receivers
/// must ignore reserved octets and the values of `Configure` fields whose mask
/// bit is clear, so these do not re-encode to the same octets.
pub fn lenient_cases() -> Vec<(&'static str, Frame, Vec<&'static str>, Vec<u8>)> {
    let mut out = Vec::new();
    let hello = cases()[0].1;
    let mut raw = decode_naive(&encode_to_vec(&hello));
    raw[HEADER_LEN + 1] = 0x5a; // Hello reserved octet
    fix_crc(&mut raw);
    out.push(("hello_reserved_nonzero", hello, vec![], cobs(&raw)));

    let cmd = Frame::new(5, Command::start(250).into());
    let mut raw = decode_naive(&encode_to_vec(&cmd));
    raw[HEADER_LEN + 1] = 0xff; // Command reserved octet
    fix_crc(&mut raw);
    out.push(("command_reserved_nonzero", cmd, vec![], cobs(&raw)));

    let fault = Frame::new(
        9,
        Fault {
            code: FaultCode::Overrun,
            detail: 130,
        }
        .into(),
    );
    let mut raw = decode_naive(&encode_to_vec(&fault));
    raw[HEADER_LEN + 1] = 0x01; // Fault reserved octet
    fix_crc(&mut raw);
    out.push(("fault_reserved_nonzero", fault, vec![], cobs(&raw)));

    let cfg = Frame::new(
        3,
        Configure {
            h_gain_urad_per_ns: Some(-250_000),
            ..Configure::default()
        }
        .into(),
    );
    let mut raw = decode_naive(&encode_to_vec(&cfg));
    let p = HEADER_LEN;
    raw[p + 2] = 1; // hfmc_enabled, mask bit clear
    raw[p + 3] = 2; // observer, mask bit clear
    raw[p + 8..p + 20].fill(0x77); // dead zone and pole, mask bits clear
    raw[p + 1] = 0x80; // unknown mask bit 15
    fix_crc(&mut raw);
    out.push((
        "configure_unmasked_values_ignored",
        cfg,
        // field_mask is not compared: bit 15 is set on the wire but ignored.
        vec!["version", "seq", "h_gain_urad_per_ns"],
        cobs(&raw),
    ));
    out
}

fn fix_crc(raw: &mut [u8]) {
    let n = raw.len();
    let crc = crc16(&raw[..n - CRC_LEN]);
    raw[n - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
}
