//! The wire contract between the wiprig hardware-in-the-loop rig and the device
//! under test (DUT): the TMS320F2808 balancing controller, or the Rust build of
//! the same controller.
//!
//! `SPEC.md` next to this crate is the normative description, byte by byte; a C99
//! implementation for the DSP is written from it and from the golden vectors in
//! `vectors/`. This crate is the reference implementation the vectors are checked
//! against.
//!
//! A frame on the wire is
//!
//! ```text
//! COBS( version:u8 | msg_type:u8 | seq:u32 LE | payload | crc:u16 LE ) 0x00
//! ```
//!
//! where the CRC is CRC-16/IBM-3740 over header and payload. Every integer is
//! little-endian and fixed-point with a documented scale: the F2808 has no FPU, so
//! there are no floats on the wire.
//!
//! Why these choices:
//! - *COBS with a 0x00 delimiter*: a receiver that starts mid-stream, or loses a
//!   byte, finds the next frame boundary at the next 0x00 without any timeouts,
//!   and the overhead is exactly one byte for every frame this protocol has.
//! - *CRC-16/IBM-3740*: strong enough for 30-byte frames (Hamming distance 4) and
//!   cheap on a 16-bit DSP (table or hardware).
//! - *Fixed layouts, no length field*: the message type fixes the payload length,
//!   so a wrong length is itself an error signal and the C side needs no parser.
//!
//! The crate is `#![no_std]` and never allocates; the `std` feature (on by
//! default) only adds `From<…> for std::io::Error` conversions.
//!
//! ```
//! use wiprig_protocol::{encode, Decoder, Message, SensorFrame, MAX_FRAME_LEN};
//!
//! let sensor = SensorFrame {
//!     encoder_left: 1024,
//!     encoder_right: -3,
//!     gyro: -120,
//!     accel_x: 15,
//!     accel_z: 16384,
//!     rig_tick_us: 1_000,
//! };
//! let mut wire = [0u8; MAX_FRAME_LEN];
//! let n = encode(&Message::SensorFrame(sensor), 7, &mut wire).unwrap();
//! assert_eq!(n, SensorFrame::WIRE_LEN);
//!
//! // The receiver gets the bytes in arbitrary chunks, as from a UART.
//! let mut decoder: Decoder = Decoder::new();
//! let mut got = None;
//! for chunk in wire[..n].chunks(5) {
//!     decoder.push(chunk, |frame| got = Some(frame));
//! }
//! let frame = got.unwrap();
//! assert_eq!(frame.seq, 7);
//! assert_eq!(frame.message, Message::SensorFrame(sensor));
//! ```

#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

mod budget;
mod decoder;
mod error;
mod frame;
mod messages;
mod wire;

pub use budget::{
    CONTROL_DUT_TO_RIG_BYTES, CONTROL_RIG_TO_DUT_BYTES, DirectionBudget, LinkBudget,
    UART_BITS_PER_BYTE, control_loop_budget, link_budget, min_baud, wire_size,
};
pub use decoder::{Decoder, DecoderStats};
pub use error::{DecodeError, EncodeError};
pub use frame::{
    CRC_LEN, Frame, HEADER_LEN, MAX_ENCODED_LEN, MAX_FRAME_LEN, MAX_PAYLOAD_LEN, MAX_RAW_LEN,
    PROTOCOL_VERSION, crc16, decode_frame, encode, encode_frame, wire_len,
};
pub use messages::{
    ActuatorFrame, Capabilities, Command, CommandKind, ConfigField, ConfigFields, Configure,
    ConfigureAck, ConfigureRefused, DeadZone, Direction, DutHeartbeat, Fault, FaultCode,
    FirmwareName, FirmwareVersion, Hello, HelloAck, HelloStatus, Message, MsgType, ObserverKind,
    RefuseReason, RigHeartbeat, SensorFrame, StatusFlags,
};

/// Timing constants of the exchange (SPEC.md, "Heartbeats and timeouts").
///
/// They live in the crate so the rig and the Rust firmware cannot disagree with
/// each other; the C firmware copies them from SPEC.md.
pub mod timing {
    /// A side that has sent no frame for this long sends a heartbeat.
    pub const HEARTBEAT_INTERVAL_MS: u32 = 100;
    /// A side that has received no valid frame for this long considers the link down.
    pub const LINK_TIMEOUT_MS: u32 = 1_000;
    /// Sensor watchdog a DUT uses when `Command::Start` carries `watchdog_ms = 0`.
    pub const DEFAULT_WATCHDOG_MS: u16 = 100;
    /// How long the rig waits for `HelloAck` / `ConfigureAck` before retrying.
    pub const HANDSHAKE_REPLY_TIMEOUT_MS: u32 = 200;
    /// How many times the rig sends `Hello` before giving up on a DUT.
    pub const HANDSHAKE_ATTEMPTS: u32 = 5;
}
