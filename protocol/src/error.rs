//! Error types. Small and `Copy` so they cost nothing on a no_std target and can
//! be counted, logged or sent across threads freely.

use crate::messages::MsgType;
use core::fmt;

/// Why a frame could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EncodeError {
    /// The output buffer is shorter than the frame; `MAX_FRAME_LEN` always fits.
    BufferTooSmall {
        /// Octets the frame needs, delimiter included.
        needed: usize,
        /// Octets the buffer has.
        available: usize,
    },
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BufferTooSmall { needed, available } => write!(
                f,
                "output buffer too small: frame needs {needed} octets, buffer has {available}"
            ),
        }
    }
}

impl core::error::Error for EncodeError {}

/// Why a delimited chunk of octets is not a valid frame. The streaming
/// [`Decoder`](crate::Decoder) counts each kind separately in
/// [`DecoderStats`](crate::DecoderStats); the checks run in the order listed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DecodeError {
    /// More octets than the decoder's buffer before a delimiter (garbage, or a
    /// lost delimiter merging two frames).
    Oversize,
    /// Not valid COBS (a code octet points past the end, or a 0x00 inside the
    /// frame given to [`decode_frame`](crate::decode_frame)).
    Cobs,
    /// Shorter than a header plus CRC (8 octets after COBS decoding).
    Runt {
        /// Octets after COBS decoding.
        len: usize,
    },
    /// CRC mismatch: the octets were corrupted.
    Crc {
        /// CRC carried by the frame.
        received: u16,
        /// CRC computed over header and payload.
        computed: u16,
    },
    /// Header version is not [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION) (and
    /// the type is not one of the frozen handshake types).
    VersionMismatch {
        /// The version octet received.
        version: u8,
    },
    /// Message type code this version does not define.
    UnknownType {
        /// The type octet received.
        code: u8,
    },
    /// Payload length differs from the one the type fixes.
    BadLength {
        /// The message type.
        msg_type: MsgType,
        /// Payload octets received.
        len: usize,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Oversize => f.write_str("frame longer than the decoder buffer"),
            Self::Cobs => f.write_str("invalid COBS encoding"),
            Self::Runt { len } => write!(f, "frame too short: {len} octets after COBS"),
            Self::Crc { received, computed } => write!(
                f,
                "CRC mismatch: frame carries {received:#06x}, computed {computed:#06x}"
            ),
            Self::VersionMismatch { version } => write!(
                f,
                "protocol version {version}, expected {}",
                crate::PROTOCOL_VERSION
            ),
            Self::UnknownType { code } => write!(f, "unknown message type {code:#04x}"),
            Self::BadLength { msg_type, len } => write!(
                f,
                "{msg_type} payload is {len} octets, expected {}",
                msg_type.payload_len()
            ),
        }
    }
}

impl core::error::Error for DecodeError {}

#[cfg(feature = "std")]
impl From<EncodeError> for std::io::Error {
    fn from(e: EncodeError) -> Self {
        std::io::Error::new(std::io::ErrorKind::InvalidInput, e)
    }
}

#[cfg(feature = "std")]
impl From<DecodeError> for std::io::Error {
    fn from(e: DecodeError) -> Self {
        std::io::Error::new(std::io::ErrorKind::InvalidData, e)
    }
}
