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
/// Slice-by-16 tables (8 KiB of read-only data, built at compile time): on the
/// rig's host this is ~4x faster than the 512-byte single table for our 24- to
/// 32-octet frames, and the CRC is the largest part of the per-frame cost.
const CRC: crc::Crc<u16, crc::Table<16>> =
    crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_IBM_3740);

/// The frame CRC of `bytes` (CRC-16/IBM-3740).
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC.checksum(bytes)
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
    let mut raw = [0u8; MAX_RAW_LEN];
    raw[0] = frame.version;
    raw[1] = ty.code();
    raw[2..HEADER_LEN].copy_from_slice(&frame.seq.to_le_bytes());
    frame
        .message
        .write_payload(&mut raw[HEADER_LEN..payload_end]);
    let crc = crc16(&raw[..payload_end]);
    raw[payload_end..payload_end + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    // `out` holds at least max_encoded_len(raw len), so encode_buf cannot panic.
    let n = corncobs::encode_buf(&raw[..payload_end + CRC_LEN], out);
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
    let len = corncobs::decode_in_place(chunk).map_err(|_| DecodeError::Cobs)?;
    decode_raw(&chunk[..len])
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
    use super::*;

    #[test]
    fn crc_check_value() {
        // The catalogue check value of CRC-16/IBM-3740.
        assert_eq!(crc16(b"123456789"), 0x29b1);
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
