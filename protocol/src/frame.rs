//! Framing: header, CRC-16/IBM-3740, COBS, and the one-shot encode/decode.
//!
//! Raw frame (before COBS), all little-endian:
//!
//! | offset | size | field                                    |
//! |-------:|-----:|------------------------------------------|
//! | 0      | 1    | protocol version                         |
//! | 1      | 1    | message type                             |
//! | 2      | 4    | sequence number, u32                     |
//! | 6      | n    | payload (n fixed by the type)            |
//! | 6+n    | 2    | CRC-16/IBM-3740 over octets 0..6+n, u16  |
//!
//! The raw frame is COBS-encoded and followed by one 0x00 delimiter.

use crate::error::{DecodeError, EncodeError};
use crate::messages::{Message, MsgType};

/// Protocol version this crate speaks (header octet 0). See SPEC.md, "Stability
/// policy", for what needs a bump.
pub const PROTOCOL_VERSION: u8 = 1;

/// Header octets: version, type, sequence number.
pub const HEADER_LEN: usize = 6;

/// CRC octets, appended little-endian after the payload.
pub const CRC_LEN: usize = 2;

/// Largest payload of any message type (`HelloAck`).
pub const MAX_PAYLOAD_LEN: usize = {
    let mut max = 0;
    let mut i = 0;
    while i < MsgType::ALL.len() {
        let len = MsgType::ALL[i].payload_len();
        if len > max {
            max = len;
        }
        i += 1;
    }
    max
};

/// Largest raw frame (header + payload + CRC) before COBS.
pub const MAX_RAW_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;

/// Largest frame on the wire, COBS overhead and 0x00 delimiter included: a
/// buffer this long always suffices for [`encode`].
pub const MAX_FRAME_LEN: usize = corncobs::max_encoded_len(MAX_RAW_LEN);

/// Longest frame on the wire *without* its delimiter: the accumulator a receiver
/// needs. Longer chunks are rejected as [`DecodeError::Oversize`].
pub const MAX_ENCODED_LEN: usize = MAX_FRAME_LEN - 1;

/// Octets on the wire for a payload of `payload_len` octets, COBS overhead and
/// delimiter included (worst case; exact for every message of this protocol).
pub const fn wire_len(payload_len: usize) -> usize {
    corncobs::max_encoded_len(HEADER_LEN + payload_len + CRC_LEN)
}

/// CRC-16/IBM-3740 (a.k.a. CCITT-FALSE): poly 0x1021, init 0xFFFF, no
/// reflection, xorout 0; check value 0x29B1.
///
/// Slice-by-8 over `u64` words (8 tables of 256 entries, 4 KiB of read-only data
/// built at compile time), the tail one octet at a time from the first table. For
/// the protocol's 20- to 32-octet frames this costs about a third of the
/// instructions of the `crc` crate's `Table<16>` (whose generic tail and
/// algorithm-parameter branches dominate at this length); it is checked against
/// that crate in the tests.
const POLY: u16 = 0x1021;

const CRC_TABLES: [[u16; 256]; 8] = {
    let mut t = [[0u16; 256]; 8];
    let mut b = 0;
    while b < 256 {
        let mut crc = (b as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ POLY
            } else {
                crc << 1
            };
            bit += 1;
        }
        t[0][b] = crc;
        b += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut b = 0;
        while b < 256 {
            let prev = t[k - 1][b];
            t[k][b] = (prev << 8) ^ t[0][(prev >> 8) as usize];
            b += 1;
        }
        k += 1;
    }
    t
};

/// The frame CRC of `bytes` (CRC-16/IBM-3740).
#[inline]
pub fn crc16(bytes: &[u8]) -> u16 {
    let t = &CRC_TABLES;
    let mut crc: u16 = 0xFFFF;
    let mut words = bytes.chunks_exact(8);
    for w in &mut words {
        let w = u64::from_be_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]]);
        let head = crc ^ (w >> 48) as u16;
        crc = t[7][usize::from(head >> 8)]
            ^ t[6][usize::from(head & 0xFF)]
            ^ t[5][((w >> 40) & 0xFF) as usize]
            ^ t[4][((w >> 32) & 0xFF) as usize]
            ^ t[3][((w >> 24) & 0xFF) as usize]
            ^ t[2][((w >> 16) & 0xFF) as usize]
            ^ t[1][((w >> 8) & 0xFF) as usize]
            ^ t[0][(w & 0xFF) as usize];
    }
    for &b in words.remainder() {
        crc = (crc << 8) ^ t[0][usize::from((crc >> 8) as u8 ^ b)];
    }
    crc
}

/// COBS of a raw frame that already sits at `out[1..=len]`, in place: each 0x00
/// becomes the distance to the next one (or to the end), `out[0]` the distance to
/// the first, and `out[len + 1]` the delimiter. Only for `len <= 253`, where COBS
/// has no 254-octet blocks; byte-identical to `corncobs::encode_buf` there (tested).
/// Returns the octets written (`len + 2`).
#[inline]
fn cobs_encode_shifted(out: &mut [u8], len: usize) -> usize {
    debug_assert!(len <= 253 && out.len() >= len + 2);
    let mut last = 0usize;
    // Eight octets at a time: a word's exact zero-octet mask (0x80 in each 0x00 octet),
    // then one step per 0x00. A word is copied out before its zeros are rewritten, and
    // only positions already passed are written.
    const LOW7: u64 = 0x7F7F_7F7F_7F7F_7F7F;
    let mut base = 1usize;
    while base + 8 <= len + 1 {
        let mut w = [0u8; 8];
        w.copy_from_slice(&out[base..base + 8]);
        let x = u64::from_le_bytes(w);
        let mut zeros = !(((x & LOW7).wrapping_add(LOW7)) | x | LOW7);
        while zeros != 0 {
            let i = base + (zeros.trailing_zeros() / 8) as usize;
            out[last] = (i - last) as u8;
            last = i;
            zeros &= zeros - 1;
        }
        base += 8;
    }
    for i in base..len + 1 {
        if out[i] == 0 {
            out[last] = (i - last) as u8;
            last = i;
        }
    }
    out[last] = (len + 1 - last) as u8;
    out[len + 1] = 0;
    len + 2
}

/// A decoded frame: header fields plus the message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Frame {
    /// Header version octet. Always [`PROTOCOL_VERSION`] except for the frozen
    /// `Hello` / `HelloAck`, which decode whatever version sent them.
    pub version: u8,
    /// Header sequence number. rig -> DUT: the rig's own counter, +1 per frame
    /// sent. DUT -> rig: the seq of the rig frame answered (see SPEC.md).
    pub seq: u32,
    /// The message.
    pub message: Message,
}

impl Frame {
    /// A frame of the current protocol version.
    pub const fn new(seq: u32, message: Message) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            seq,
            message,
        }
    }
}

/// Encodes `msg` with sequence number `seq` as a complete wire frame (COBS and
/// the trailing 0x00 delimiter included) into `out`; returns the octets written.
///
/// Never allocates and never panics; `out` of [`MAX_FRAME_LEN`] always fits.
pub fn encode(msg: &Message, seq: u32, out: &mut [u8]) -> Result<usize, EncodeError> {
    encode_frame(&Frame::new(seq, *msg), out)
}

/// Like [`encode`] but with an explicit header version: for tests and tools that
/// need to produce frames of another protocol version.
pub fn encode_frame(frame: &Frame, out: &mut [u8]) -> Result<usize, EncodeError> {
    let ty = frame.message.msg_type();
    let needed = ty.wire_len();
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall {
            needed,
            available: out.len(),
        });
    }
    let payload_end = HEADER_LEN + ty.payload_len();
    let raw_len = payload_end + CRC_LEN;
    // The raw frame is built at out[1..], where COBS leaves it (every message of this
    // protocol is far below 254 octets, so COBS only rewrites its 0x00 octets and puts
    // one code octet in front): no scratch buffer, no copy.
    let raw = &mut out[1..=raw_len];
    raw[0] = frame.version;
    raw[1] = ty.code();
    raw[2..HEADER_LEN].copy_from_slice(&frame.seq.to_le_bytes());
    frame
        .message
        .write_payload(&mut raw[HEADER_LEN..payload_end]);
    let crc = crc16(&raw[..payload_end]);
    raw[payload_end..].copy_from_slice(&crc.to_le_bytes());
    let n = cobs_encode_shifted(out, raw_len);
    debug_assert_eq!(n, needed);
    Ok(n)
}

/// Decodes one complete wire frame: the COBS octets, optionally followed by the
/// single 0x00 delimiter. For streams use [`Decoder`](crate::Decoder).
pub fn decode_frame(bytes: &[u8]) -> Result<Frame, DecodeError> {
    let body = match bytes.split_last() {
        Some((0, body)) => body,
        _ => bytes,
    };
    if body.len() > MAX_ENCODED_LEN {
        return Err(DecodeError::Oversize);
    }
    if body.contains(&0) {
        return Err(DecodeError::Cobs);
    }
    let mut buf = [0u8; MAX_ENCODED_LEN];
    buf[..body.len()].copy_from_slice(body);
    decode_cobs_in_place(&mut buf[..body.len()])
}

/// COBS-decodes a delimiter-free chunk in place and checks the raw frame. Shared
/// by [`decode_frame`] and the streaming decoder so both classify alike.
pub(crate) fn decode_cobs_in_place(chunk: &mut [u8]) -> Result<Frame, DecodeError> {
    let len = chunk.len();
    if len > 254 || len == 0 {
        // Long chunks (only with a large decoder buffer) may hold 254-octet blocks; the
        // general decoder handles them (and the empty chunk, which is a runt).
        let len = corncobs::decode_in_place(chunk).map_err(|_| DecodeError::Cobs)?;
        return decode_raw(&chunk[..len]);
    }
    let raw = cobs_decode_shifted(chunk).ok_or(DecodeError::Cobs)?;
    decode_raw(&chunk[raw])
}

/// COBS-decodes a delimiter-free chunk of 1..=254 octets in place without moving it:
/// such a chunk cannot hold a 254-octet block (code 0xFF needs 255 octets), so every
/// code stands for a 0x00, written back where the code was; the raw frame is then
/// `chunk[1..]`. `None` where `corncobs::decode_in_place` fails (a code jumping past
/// the end); the same Ok/Err and octets as corncobs on such input (tested).
#[inline]
fn cobs_decode_shifted(chunk: &mut [u8]) -> Option<core::ops::Range<usize>> {
    let len = chunk.len();
    debug_assert!((1..=254).contains(&len));
    let mut pos = usize::from(*chunk.first()?);
    while pos < len {
        let code = usize::from(chunk[pos]);
        chunk[pos] = 0;
        pos += code;
    }
    (pos == len).then_some(1..len)
}

/// Checks and parses a raw (COBS-decoded) frame: length, CRC, version, type,
/// payload length, in that order.
pub(crate) fn decode_raw(raw: &[u8]) -> Result<Frame, DecodeError> {
    if raw.len() < HEADER_LEN + CRC_LEN {
        return Err(DecodeError::Runt { len: raw.len() });
    }
    let (body, crc_bytes) = raw.split_at(raw.len() - CRC_LEN);
    let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
    let computed = crc16(body);
    if received != computed {
        return Err(DecodeError::Crc { received, computed });
    }
    let version = body[0];
    let ty = MsgType::from_u8(body[1]);
    // The frozen handshake types decode whatever their version so that a version
    // mismatch is reported by the handshake instead of ending in a timeout.
    let frozen = matches!(ty, Some(t) if t.is_frozen());
    if version != PROTOCOL_VERSION && !frozen {
        return Err(DecodeError::VersionMismatch { version });
    }
    let ty = ty.ok_or(DecodeError::UnknownType { code: body[1] })?;
    let payload = &body[HEADER_LEN..];
    if payload.len() != ty.payload_len() {
        return Err(DecodeError::BadLength {
            msg_type: ty,
            len: payload.len(),
        });
    }
    let seq = u32::from_le_bytes([body[2], body[3], body[4], body[5]]);
    Ok(Frame {
        version,
        seq,
        message: Message::read_payload(ty, payload),
    })
}

#[cfg(test)]
mod tests {
    extern crate alloc;
    use super::*;
    use alloc::borrow::ToOwned;

    #[test]
    fn crc_check_value() {
        // The catalogue check value of CRC-16/IBM-3740.
        assert_eq!(crc16(b"123456789"), 0x29b1);
    }

    #[test]
    fn crc_matches_the_crc_crate() {
        const REF: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);
        let mut data = [0u8; 80];
        let mut x: u32 = 0x1234_5678;
        for b in data.iter_mut() {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *b = (x >> 24) as u8;
        }
        for start in 0..8 {
            for end in start..data.len() {
                let bytes = &data[start..end];
                assert_eq!(crc16(bytes), REF.checksum(bytes), "{start}..{end}");
            }
        }
        for b in 0..=255u8 {
            assert_eq!(crc16(&[b]), REF.checksum(&[b]));
            assert_eq!(crc16(&[b; 9]), REF.checksum(&[b; 9]));
        }
    }

    /// Pseudo-random octets with many zeros (the hard case for COBS), length `len`.
    fn sparse(seed: u32, len: usize) -> [u8; 253] {
        let mut out = [0u8; 253];
        let mut x = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        for b in out.iter_mut().take(len) {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *b = if (x >> 29) < 3 { 0 } else { (x >> 16) as u8 };
        }
        out
    }

    #[test]
    fn cobs_fast_paths_match_corncobs() {
        for len in 0..=253usize {
            for seed in 0..40u32 {
                let raw = sparse(seed * 256 + len as u32, len);
                let raw = &raw[..len];
                let mut want = [0u8; 256];
                let n_want = corncobs::encode_buf(raw, &mut want);
                let mut got = [0u8; 256];
                got[1..=len].copy_from_slice(raw);
                let n_got = cobs_encode_shifted(&mut got, len);
                assert_eq!(&got[..n_got], &want[..n_want], "len {len} seed {seed}");

                // Decoding: the valid encoding, and corrupted (zero-free) variants of it.
                let body = &want[..n_want - 1];
                for flip in 0..body.len().min(6) {
                    let mut chunk = [0u8; 256];
                    chunk[..body.len()].copy_from_slice(body);
                    if flip > 0 {
                        let i = (seed as usize * 7 + flip * 13) % body.len();
                        chunk[i] = chunk[i].wrapping_add(flip as u8);
                        if chunk[i] == 0 {
                            chunk[i] = 1;
                        }
                    }
                    let chunk = &chunk[..body.len()];
                    let mut a = [0u8; 256];
                    a[..chunk.len()].copy_from_slice(chunk);
                    let want = corncobs::decode_in_place(&mut a[..chunk.len()])
                        .ok()
                        .map(|n| a[..n].to_owned());
                    let mut b = [0u8; 256];
                    b[..chunk.len()].copy_from_slice(chunk);
                    let got = cobs_decode_shifted(&mut b[..chunk.len()]).map(|r| b[r].to_owned());
                    assert_eq!(got, want, "len {len} seed {seed} flip {flip}");
                }
            }
        }
    }

    #[test]
    fn sizes() {
        assert_eq!(MAX_PAYLOAD_LEN, 26);
        assert_eq!(MAX_RAW_LEN, 34);
        assert_eq!(MAX_FRAME_LEN, 36);
        assert_eq!(MAX_ENCODED_LEN, 35);
        for ty in MsgType::ALL {
            // COBS adds exactly one octet below 254 octets, plus the delimiter.
            assert_eq!(ty.wire_len(), HEADER_LEN + ty.payload_len() + CRC_LEN + 2);
        }
    }

    #[test]
    fn buffer_too_small() {
        let msg = Message::RigHeartbeat(crate::RigHeartbeat { uptime_ms: 1 });
        let mut out = [0u8; 13];
        assert_eq!(
            encode(&msg, 0, &mut out),
            Err(EncodeError::BufferTooSmall {
                needed: 14,
                available: 13
            })
        );
        let mut out = [0u8; 14];
        assert_eq!(encode(&msg, 0, &mut out), Ok(14));
        assert_eq!(out[13], 0);
    }

    #[test]
    fn decode_frame_delimiter_optional() {
        let msg = Message::RigHeartbeat(crate::RigHeartbeat { uptime_ms: 0 });
        let mut out = [0u8; MAX_FRAME_LEN];
        let n = encode(&msg, 3, &mut out).unwrap();
        let want = Ok(Frame::new(3, msg));
        assert_eq!(decode_frame(&out[..n]), want);
        assert_eq!(decode_frame(&out[..n - 1]), want);
        assert_eq!(decode_frame(&[]), Err(DecodeError::Runt { len: 0 }));
        assert_eq!(decode_frame(&[0]), Err(DecodeError::Runt { len: 0 }));
        let mut two = [0u8; 2 * MAX_FRAME_LEN];
        two[..n].copy_from_slice(&out[..n]);
        two[n..2 * n].copy_from_slice(&out[..n]);
        assert_eq!(decode_frame(&two[..2 * n]), Err(DecodeError::Cobs));
    }
}
