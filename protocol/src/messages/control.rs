//! The control-loop messages (`SensorFrame`, `ActuatorFrame`) and the session
//! housekeeping (`Command`, `Fault`, heartbeats).
//!
//! The two loop messages are kept at 18 payload octets (28 on the wire) because
//! they set the link budget: 28 * 10 bit * 10 kHz = 2.8 Mbit/s still fits a
//! 3 Mbaud UART, and 1 kHz leaves 39 % of 460800 baud free.

use super::MsgType;
use super::codes::{CommandKind, FaultCode, StatusFlags};
use crate::frame::wire_len;
use crate::wire::{Reader, Writer};

/// rig -> DUT, one sample of the emulated sensors, raw as the DSP's peripherals
/// would read them (scales in `Hello`). Sign conventions: SPEC.md, "Sign
/// conventions".
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct SensorFrame {
    /// Left wheel encoder, counts: a cumulative counter with an arbitrary origin,
    /// like the hardware's; the DUT takes its reference at `Start`. Wraps (two's
    /// complement), so take differences with wrapping subtraction.
    pub encoder_left: i32,
    /// Right wheel encoder, counts, same convention.
    pub encoder_right: i32,
    /// Pitch-rate gyro, raw LSB (bias and noise included, as the rig emulates them).
    pub gyro: i16,
    /// Accelerometer along the body's forward axis, raw LSB.
    pub accel_x: i16,
    /// Accelerometer along the body's up axis, raw LSB.
    pub accel_z: i16,
    /// Rig time of the sample in us since the run started, mod 2^32 (wraps after
    /// 71.6 min). Simulated time in lockstep, so a DUT can use it for dt either way.
    pub rig_tick_us: u32,
}

impl SensorFrame {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::SensorFrame;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 18;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.i32(self.encoder_left);
        w.i32(self.encoder_right);
        w.i16(self.gyro);
        w.i16(self.accel_x);
        w.i16(self.accel_z);
        w.u32(self.rig_tick_us);
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        Self {
            encoder_left: r.i32(),
            encoder_right: r.i32(),
            gyro: r.i16(),
            accel_x: r.i16(),
            accel_z: r.i16(),
            rig_tick_us: r.u32(),
        }
    }
}

/// DUT -> rig, the reply to one `SensorFrame`: its header `seq` echoes the sensor
/// frame's, which is how the rig measures round-trip time and finds lost, late and
/// duplicate replies. The telemetry rides along so the rig can score the DUT's
/// estimates against the plant's truth without a second channel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ActuatorFrame {
    /// Left motor voltage command, mV (+-24000 is the battery; the rig clips to
    /// its configured V_max).
    pub motor_left_mv: i16,
    /// Right motor voltage command, mV.
    pub motor_right_mv: i16,
    /// The DUT's estimate of the push force F_d, mN (paper's sign: positive
    /// backward). 0 unless `Capabilities::TELEMETRY_FD`.
    pub fd_hat_mn: i32,
    /// The DUT's pitch estimate theta_hat, urad. 0 unless `TELEMETRY_TILT`.
    pub theta_hat_urad: i32,
    /// The HFMC wheel-angle reference phi_ref, urad. 0 unless `TELEMETRY_PHI_REF`.
    pub phi_ref_urad: i32,
    /// DUT status after this cycle.
    pub status: StatusFlags,
}

impl ActuatorFrame {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::ActuatorFrame;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 18;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.i16(self.motor_left_mv);
        w.i16(self.motor_right_mv);
        w.i32(self.fd_hat_mn);
        w.i32(self.theta_hat_urad);
        w.i32(self.phi_ref_urad);
        w.u16(self.status.bits());
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        Self {
            motor_left_mv: r.i16(),
            motor_right_mv: r.i16(),
            fd_hat_mn: r.i32(),
            theta_hat_urad: r.i32(),
            phi_ref_urad: r.i32(),
            status: StatusFlags(r.u16()),
        }
    }
}

/// rig -> DUT, session control. There is no acknowledgement: the `RUNNING` bit of
/// the next reply shows the effect, and the byte stream is ordered, so a `Start`
/// always takes effect before the `SensorFrame` sent after it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Command {
    /// What to do.
    pub kind: CommandKind,
    /// `Start` only: enter the safe state if no `SensorFrame` arrives for this
    /// many ms while running; 0 = the DUT's default (SPEC: 100 ms). Must be 0 for
    /// other commands. Set by the rig because only it knows how slow a lockstep
    /// run may be.
    pub watchdog_ms: u16,
}

impl Command {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::Command;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 4;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    /// `Start` with the given watchdog (0 = DUT default).
    pub const fn start(watchdog_ms: u16) -> Self {
        Self {
            kind: CommandKind::Start,
            watchdog_ms,
        }
    }

    /// `Stop`.
    pub const fn stop() -> Self {
        Self {
            kind: CommandKind::Stop,
            watchdog_ms: 0,
        }
    }

    /// `Reset`.
    pub const fn reset() -> Self {
        Self {
            kind: CommandKind::Reset,
            watchdog_ms: 0,
        }
    }

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u8(self.kind.to_u8());
        w.reserved();
        w.u16(self.watchdog_ms);
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        let kind = CommandKind::from_u8(r.u8());
        r.reserved();
        Self {
            kind,
            watchdog_ms: r.u16(),
        }
    }
}

/// DUT -> rig, something went wrong on the DUT. Unsolicited: its header `seq` is
/// the seq of the last valid frame the DUT received (0 if none).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Fault {
    /// What.
    pub code: FaultCode,
    /// Code-specific detail (see [`FaultCode`]).
    pub detail: u32,
}

impl Fault {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::Fault;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 6;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u8(self.code.to_u8());
        w.reserved();
        w.u32(self.detail);
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        let code = FaultCode::from_u8(r.u8());
        r.reserved();
        Self {
            code,
            detail: r.u32(),
        }
    }
}

/// rig -> DUT liveness while no other frame is due. It does *not* feed the DUT's
/// sensor watchdog: only sensor data may keep motors powered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct RigHeartbeat {
    /// Rig uptime in ms, mod 2^32; for logs only.
    pub uptime_ms: u32,
}

impl RigHeartbeat {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::RigHeartbeat;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 4;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.uptime_ms);
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        Self { uptime_ms: r.u32() }
    }
}

/// DUT -> rig liveness while idle, with the status the rig would otherwise only
/// see in `ActuatorFrame`s (e.g. `SAFE_STATE` after a watchdog trip).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct DutHeartbeat {
    /// DUT uptime in ms, mod 2^32; a jump back means the DUT rebooted.
    pub uptime_ms: u32,
    /// Current DUT status.
    pub status: StatusFlags,
}

impl DutHeartbeat {
    /// Message type code.
    pub const MSG_TYPE: MsgType = MsgType::DutHeartbeat;
    /// Payload octets.
    pub const PAYLOAD_LEN: usize = 6;
    /// Octets on the wire, COBS overhead and delimiter included.
    pub const WIRE_LEN: usize = wire_len(Self::PAYLOAD_LEN);

    pub(crate) fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.uptime_ms);
        w.u16(self.status.bits());
    }

    pub(crate) fn read(r: &mut Reader<'_>) -> Self {
        Self {
            uptime_ms: r.u32(),
            status: StatusFlags(r.u16()),
        }
    }
}
