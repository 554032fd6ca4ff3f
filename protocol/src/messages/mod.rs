//! Message types, their codes and the [`Message`] sum type.
//!
//! Type codes carry the direction in their top bit (0x0_ rig -> DUT, 0x8_
//! DUT -> rig) so a capture, or a side that receives its own echo on a
//! loopback, is unambiguous.

mod codes;
mod control;
mod handshake;

pub use codes::{
    Capabilities, CommandKind, ConfigField, ConfigFields, FaultCode, HelloStatus, ObserverKind,
    RefuseReason, StatusFlags,
};
pub use control::{ActuatorFrame, Command, DutHeartbeat, Fault, RigHeartbeat, SensorFrame};
pub use handshake::{
    Configure, ConfigureAck, ConfigureRefused, DeadZone, FirmwareName, FirmwareVersion, Hello,
    HelloAck,
};

use crate::frame::wire_len;
use crate::wire::{Reader, Writer};

/// Who sends a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Sent by the rig, received by the DUT.
    RigToDut,
    /// Sent by the DUT, received by the rig.
    DutToRig,
}

/// Message type code (header octet 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum MsgType {
    /// [`Hello`], frozen layout.
    Hello = 0x01,
    /// [`Configure`].
    Configure = 0x02,
    /// [`Command`].
    Command = 0x03,
    /// [`SensorFrame`].
    SensorFrame = 0x04,
    /// [`RigHeartbeat`].
    RigHeartbeat = 0x05,
    /// [`HelloAck`], frozen layout.
    HelloAck = 0x81,
    /// [`ConfigureAck`].
    ConfigureAck = 0x82,
    /// [`ConfigureRefused`].
    ConfigureRefused = 0x83,
    /// [`ActuatorFrame`].
    ActuatorFrame = 0x84,
    /// [`Fault`].
    Fault = 0x85,
    /// [`DutHeartbeat`].
    DutHeartbeat = 0x86,
}

impl MsgType {
    /// Every message type, in code order.
    pub const ALL: [MsgType; 11] = [
        MsgType::Hello,
        MsgType::Configure,
        MsgType::Command,
        MsgType::SensorFrame,
        MsgType::RigHeartbeat,
        MsgType::HelloAck,
        MsgType::ConfigureAck,
        MsgType::ConfigureRefused,
        MsgType::ActuatorFrame,
        MsgType::Fault,
        MsgType::DutHeartbeat,
    ];

    /// The type for a header octet, or `None` if this version does not define it.
    pub const fn from_u8(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::Hello,
            0x02 => Self::Configure,
            0x03 => Self::Command,
            0x04 => Self::SensorFrame,
            0x05 => Self::RigHeartbeat,
            0x81 => Self::HelloAck,
            0x82 => Self::ConfigureAck,
            0x83 => Self::ConfigureRefused,
            0x84 => Self::ActuatorFrame,
            0x85 => Self::Fault,
            0x86 => Self::DutHeartbeat,
            _ => return None,
        })
    }

    /// The header octet.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// Who sends this type.
    pub const fn direction(self) -> Direction {
        if self.code() & 0x80 == 0 {
            Direction::RigToDut
        } else {
            Direction::DutToRig
        }
    }

    /// Payload octets of this type (fixed: the type determines the length).
    pub const fn payload_len(self) -> usize {
        match self {
            Self::Hello => Hello::PAYLOAD_LEN,
            Self::Configure => Configure::PAYLOAD_LEN,
            Self::Command => Command::PAYLOAD_LEN,
            Self::SensorFrame => SensorFrame::PAYLOAD_LEN,
            Self::RigHeartbeat => RigHeartbeat::PAYLOAD_LEN,
            Self::HelloAck => HelloAck::PAYLOAD_LEN,
            Self::ConfigureAck => ConfigureAck::PAYLOAD_LEN,
            Self::ConfigureRefused => ConfigureRefused::PAYLOAD_LEN,
            Self::ActuatorFrame => ActuatorFrame::PAYLOAD_LEN,
            Self::Fault => Fault::PAYLOAD_LEN,
            Self::DutHeartbeat => DutHeartbeat::PAYLOAD_LEN,
        }
    }

    /// Worst-case octets on the wire for this type, COBS overhead and the 0x00
    /// delimiter included. For every type of this protocol it is also the exact
    /// size: COBS adds exactly one octet to frames shorter than 254 octets.
    pub const fn wire_len(self) -> usize {
        wire_len(self.payload_len())
    }

    /// `true` for the types whose layout is frozen across all protocol versions
    /// (`Hello`, `HelloAck`): decoders accept them whatever the header version.
    pub const fn is_frozen(self) -> bool {
        matches!(self, Self::Hello | Self::HelloAck)
    }

    /// The name used in SPEC.md and the golden vectors.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Hello => "Hello",
            Self::Configure => "Configure",
            Self::Command => "Command",
            Self::SensorFrame => "SensorFrame",
            Self::RigHeartbeat => "RigHeartbeat",
            Self::HelloAck => "HelloAck",
            Self::ConfigureAck => "ConfigureAck",
            Self::ConfigureRefused => "ConfigureRefused",
            Self::ActuatorFrame => "ActuatorFrame",
            Self::Fault => "Fault",
            Self::DutHeartbeat => "DutHeartbeat",
        }
    }
}

impl core::fmt::Display for MsgType {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Any message of either direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[allow(missing_docs)] // each variant is its payload type, documented there
pub enum Message {
    Hello(Hello),
    Configure(Configure),
    Command(Command),
    SensorFrame(SensorFrame),
    RigHeartbeat(RigHeartbeat),
    HelloAck(HelloAck),
    ConfigureAck(ConfigureAck),
    ConfigureRefused(ConfigureRefused),
    ActuatorFrame(ActuatorFrame),
    Fault(Fault),
    DutHeartbeat(DutHeartbeat),
}

impl Message {
    /// The type code this message is sent with.
    pub const fn msg_type(&self) -> MsgType {
        match self {
            Self::Hello(_) => MsgType::Hello,
            Self::Configure(_) => MsgType::Configure,
            Self::Command(_) => MsgType::Command,
            Self::SensorFrame(_) => MsgType::SensorFrame,
            Self::RigHeartbeat(_) => MsgType::RigHeartbeat,
            Self::HelloAck(_) => MsgType::HelloAck,
            Self::ConfigureAck(_) => MsgType::ConfigureAck,
            Self::ConfigureRefused(_) => MsgType::ConfigureRefused,
            Self::ActuatorFrame(_) => MsgType::ActuatorFrame,
            Self::Fault(_) => MsgType::Fault,
            Self::DutHeartbeat(_) => MsgType::DutHeartbeat,
        }
    }

    /// Writes the payload; `out` must be exactly `msg_type().payload_len()` long.
    pub(crate) fn write_payload(&self, out: &mut [u8]) {
        let mut w = Writer::new(out);
        match self {
            Self::Hello(m) => m.write(&mut w),
            Self::Configure(m) => m.write(&mut w),
            Self::Command(m) => m.write(&mut w),
            Self::SensorFrame(m) => m.write(&mut w),
            Self::RigHeartbeat(m) => m.write(&mut w),
            Self::HelloAck(m) => m.write(&mut w),
            Self::ConfigureAck(m) => m.write(&mut w),
            Self::ConfigureRefused(m) => m.write(&mut w),
            Self::ActuatorFrame(m) => m.write(&mut w),
            Self::Fault(m) => m.write(&mut w),
            Self::DutHeartbeat(m) => m.write(&mut w),
        }
        debug_assert_eq!(w.written(), self.msg_type().payload_len());
    }

    /// Reads a payload; `payload` must be exactly `ty.payload_len()` long.
    pub(crate) fn read_payload(ty: MsgType, payload: &[u8]) -> Self {
        let mut r = Reader::new(payload);
        match ty {
            MsgType::Hello => Self::Hello(Hello::read(&mut r)),
            MsgType::Configure => Self::Configure(Configure::read(&mut r)),
            MsgType::Command => Self::Command(Command::read(&mut r)),
            MsgType::SensorFrame => Self::SensorFrame(SensorFrame::read(&mut r)),
            MsgType::RigHeartbeat => Self::RigHeartbeat(RigHeartbeat::read(&mut r)),
            MsgType::HelloAck => Self::HelloAck(HelloAck::read(&mut r)),
            MsgType::ConfigureAck => Self::ConfigureAck(ConfigureAck::read(&mut r)),
            MsgType::ConfigureRefused => Self::ConfigureRefused(ConfigureRefused::read(&mut r)),
            MsgType::ActuatorFrame => Self::ActuatorFrame(ActuatorFrame::read(&mut r)),
            MsgType::Fault => Self::Fault(Fault::read(&mut r)),
            MsgType::DutHeartbeat => Self::DutHeartbeat(DutHeartbeat::read(&mut r)),
        }
    }
}

macro_rules! impl_from_payload {
    ($($ty:ident),*) => {
        $(
            impl From<$ty> for Message {
                fn from(m: $ty) -> Self {
                    Self::$ty(m)
                }
            }
        )*
    };
}

impl_from_payload!(
    Hello,
    Configure,
    Command,
    SensorFrame,
    RigHeartbeat,
    HelloAck,
    ConfigureAck,
    ConfigureRefused,
    ActuatorFrame,
    Fault,
    DutHeartbeat
);
