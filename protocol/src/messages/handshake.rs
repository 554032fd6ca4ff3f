//! Handshake and configuration messages: `Hello`, `HelloAck`, `Configure`,
//! `ConfigureAck`, `ConfigureRefused`.
//!
//! `Hello` and `HelloAck` are *frozen*: their type codes and layouts never change
//! in any protocol version, so two peers of different versions can still tell each
//! other which version they speak instead of timing out.

use super::MsgType;
use super::codes::{
    Capabilities, ConfigField, ConfigFields, HelloStatus, ObserverKind, RefuseReason,
};
use crate::frame::wire_len;
use crate::wire::{Reader, Writer};

/// rig -> DUT, first message of a session: the protocol version and the sampling
/// setup the DUT must assume. The sensor scales are sent rather than compiled into
/// the firmware so the rig can emulate different sensor hardware and the DUT can
/// refuse what it was not built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Hello {
    /// The protocol version the rig speaks (also in the frame header).
    pub protocol_version: u8,
    /// `SensorFrame`s per second in real-time mode, and the sample period the
    /// rig's plant integrates per frame in lockstep. Must be > 0.
    pub sample_rate_hz: u32,
    /// Encoder counts per *wheel* revolution (gearing and quadrature included).
    pub encoder_counts_per_rev: u32,
    /// Gyro scale: pitch rate in nrad/s per LSB of `SensorFrame.gyro`.
    pub gyro_nrad_s_per_lsb: u32,
    /// Accelerometer scale: specific force in nm/s^2 (nano-metre per second
    /// squared) per LSB of `SensorFrame.accel_x` / `accel_z`.
    pub accel_nm_s2_per_lsb: u32,
}

impl Hello {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::Hello;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 18;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u8(self.protocol_version);
        w.reserved();
        w.u32(self.sample_rate_hz);
        w.u32(self.encoder_counts_per_rev);
        w.u32(self.gyro_nrad_s_per_lsb);
        w.u32(self.accel_nm_s2_per_lsb);
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        let protocol_version = r.u8();
        r.reserved();
        Self {
            protocol_version,
            sample_rate_hz: r.u32(),
            encoder_counts_per_rev: r.u32(),
            gyro_nrad_s_per_lsb: r.u32(),
            accel_nm_s2_per_lsb: r.u32(),
        }
    }
}

/// Firmware name: 16 octets of printable ASCII, padded with 0x00 after the name.
///
/// Fixed length because the C side has no allocator and a fixed layout needs no
/// length field. Receivers must tolerate non-ASCII octets (display them escaped).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct FirmwareName(pub [u8; FirmwareName::LEN]);

impl FirmwareName {
    /// Octets of the field.
    pub const LEN: usize = 16;

    /// Builds a name from `name`, truncated to 16 octets and zero-padded.
    pub const fn new(name: &[u8]) -> Self {
        let mut out = [0u8; Self::LEN];
        let mut i = 0;
        while i < name.len() && i < Self::LEN {
            out[i] = name[i];
            i += 1;
        }
        Self(out)
    }

    /// The name without its zero padding (everything before the first 0x00).
    pub fn as_bytes(&self) -> &[u8] {
        let end = self.0.iter().position(|&b| b == 0).unwrap_or(Self::LEN);
        &self.0[..end]
    }

    /// The name as text, or `None` if it is not printable ASCII.
    pub fn as_str(&self) -> Option<&str> {
        let bytes = self.as_bytes();
        if bytes.iter().all(|b| (0x20..=0x7e).contains(b)) {
            core::str::from_utf8(bytes).ok()
        } else {
            None
        }
    }
}

/// Firmware version, semantic-versioning style.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FirmwareVersion {
    /// Incompatible changes.
    pub major: u8,
    /// Compatible additions.
    pub minor: u8,
    /// Fixes.
    pub patch: u16,
}

/// DUT -> rig, the reply to `Hello` (its header `seq` echoes the `Hello`'s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct HelloAck {
    /// The protocol version the DUT speaks (also in the frame header).
    pub protocol_version: u8,
    /// Whether the DUT accepts the session; anything but `Ok` leaves it idle.
    pub status: HelloStatus,
    /// Which firmware this is, for the run record.
    pub firmware_name: FirmwareName,
    /// Firmware version, for the run record and regressions between builds.
    pub firmware_version: FirmwareVersion,
    /// What the DUT supports; the rig only sends what is announced here.
    pub capabilities: Capabilities,
}

impl HelloAck {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::HelloAck;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 26;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u8(self.protocol_version);
        w.u8(self.status.to_u8());
        w.bytes(&self.firmware_name.0);
        w.u8(self.firmware_version.major);
        w.u8(self.firmware_version.minor);
        w.u16(self.firmware_version.patch);
        w.u32(self.capabilities.bits());
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        Self {
            protocol_version: r.u8(),
            status: HelloStatus::from_u8(r.u8()),
            firmware_name: FirmwareName(r.array()),
            firmware_version: FirmwareVersion {
                major: r.u8(),
                minor: r.u8(),
                patch: r.u16(),
            },
            capabilities: Capabilities(r.u32()),
        }
    }
}

/// HFMC dead-zone band on the force estimate, in mN.
///
/// |F_hat| below `lower_mn` is ignored (no reference motion from estimation noise),
/// above `upper_mn` it passes in full; in between the controller's own transition
/// applies (the reference firmware ramps linearly). `lower_mn == upper_mn` is a
/// hard threshold.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct DeadZone {
    /// Lower threshold, mN (the reference uses 5000).
    pub lower_mn: u32,
    /// Upper threshold, mN (the reference uses 15000); must be >= `lower_mn`.
    pub upper_mn: u32,
}

/// rig -> DUT, optional controller settings, sent only while stopped.
///
/// Every field is optional (`None` = keep the DUT's current value) so a campaign
/// can vary one knob without knowing the firmware's defaults. A DUT applies all
/// fields or none: it answers `ConfigureAck` or `ConfigureRefused`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Configure {
    /// Human-friendly motion control on or off.
    pub hfmc_enabled: Option<bool>,
    /// Disturbance-observer gain choice.
    pub observer: Option<ObserverKind>,
    /// HFMC gain H in phi_ref = H * integral(F_d') dt, in urad per N*s. Negative
    /// in the project's sign convention (reference: -400000 = -0.4 rad/(N*s)).
    pub h_gain_urad_per_ns: Option<i32>,
    /// HFMC dead zone.
    pub dead_zone: Option<DeadZone>,
    /// Continuous-time observer pole in mrad/s (= 0.001 s^-1); negative for a
    /// stable observer (reference: -20000, the pole at -20 s^-1).
    pub observer_pole_mrad_s: Option<i32>,
}

impl Configure {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::Configure;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 20;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    /// The `field_mask` this message is sent with.
    pub const fn fields(&self) -> ConfigFields {
        let mut bits = 0;
        if self.hfmc_enabled.is_some() {
            bits |= ConfigFields::HFMC_ENABLED.0;
        }
        if self.observer.is_some() {
            bits |= ConfigFields::OBSERVER.0;
        }
        if self.h_gain_urad_per_ns.is_some() {
            bits |= ConfigFields::H_GAIN.0;
        }
        if self.dead_zone.is_some() {
            bits |= ConfigFields::DEAD_ZONE.0;
        }
        if self.observer_pole_mrad_s.is_some() {
            bits |= ConfigFields::OBSERVER_POLE.0;
        }
        ConfigFields(bits)
    }

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        // Absent fields are sent as zero so a frame has exactly one encoding.
        let dz = self.dead_zone.unwrap_or_default();
        w.u16(self.fields().bits());
        w.bool(self.hfmc_enabled.unwrap_or(false));
        w.u8(self.observer.map_or(0, ObserverKind::to_u8));
        w.i32(self.h_gain_urad_per_ns.unwrap_or(0));
        w.u32(dz.lower_mn);
        w.u32(dz.upper_mn);
        w.i32(self.observer_pole_mrad_s.unwrap_or(0));
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        let mask = ConfigFields(r.u16());
        // Values of fields whose bit is clear are ignored, whatever they hold;
        // unknown mask bits are ignored too (stability policy).
        let hfmc_enabled = r.bool();
        let observer = ObserverKind::from_u8(r.u8());
        let h_gain = r.i32();
        let dead_zone = DeadZone {
            lower_mn: r.u32(),
            upper_mn: r.u32(),
        };
        let pole = r.i32();
        let pick = |bit: ConfigFields| mask.contains(bit);
        Self {
            hfmc_enabled: pick(ConfigFields::HFMC_ENABLED).then_some(hfmc_enabled),
            observer: pick(ConfigFields::OBSERVER).then_some(observer),
            h_gain_urad_per_ns: pick(ConfigFields::H_GAIN).then_some(h_gain),
            dead_zone: pick(ConfigFields::DEAD_ZONE).then_some(dead_zone),
            observer_pole_mrad_s: pick(ConfigFields::OBSERVER_POLE).then_some(pole),
        }
    }
}

/// DUT -> rig: the whole `Configure` was applied (header `seq` echoes it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ConfigureAck {
    /// The fields applied: equal to the request's `field_mask`, because a DUT
    /// applies all or nothing. Sent so a rig can check it without bookkeeping.
    pub applied: ConfigFields,
}

impl ConfigureAck {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::ConfigureAck;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 2;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u16(self.applied.bits());
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        Self {
            applied: ConfigFields(r.u16()),
        }
    }
}

/// DUT -> rig: nothing of the `Configure` was applied (header `seq` echoes it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ConfigureRefused {
    /// Why.
    pub reason: RefuseReason,
    /// The offending field, or `None` (0xFF on the wire) if the refusal is about
    /// the message as a whole (e.g. `Busy`).
    pub field: Option<ConfigField>,
}

impl ConfigureRefused {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::ConfigureRefused;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 2;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);
    /// Wire value of `field` when no single field is to blame.
    pub const NO_FIELD: u8 = 0xff;

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u8(self.reason.to_u8());
        w.u8(self.field.map_or(Self::NO_FIELD, ConfigField::to_u8));
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        let reason = RefuseReason::from_u8(r.u8());
        let field = match r.u8() {
            Self::NO_FIELD => None,
            code => Some(ConfigField::from_u8(code)),
        };
        Self { reason, field }
    }
}
