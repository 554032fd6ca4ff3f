//! The rig's side of the DUT session (protocol SPEC sections 9-10): the frame counter every
//! sent frame takes its sequence number from, the handshake and the controller settings.

use super::line::{LineClock, wire_octets};
use super::link::{Link, LinkError};
use super::result::{FirmwareIdentity, RigError};
use std::time::Duration;
use wiprig_protocol::{
    ActuatorFrame, Frame, Hello, HelloStatus, Message, PROTOCOL_VERSION, timing,
};

/// A rig-side frame counter: the header seq of everything the rig sends.
pub(crate) struct Tx<'a> {
    pub(crate) link: &'a mut dyn Link,
    pub(crate) seq: u32,
    /// The emulated line a lockstep run keeps the clock of (`None`: frames arrive at once).
    pub(crate) line: Option<LineClock>,
    /// The rig's simulated time (s) frames are sent at, with a line.
    pub(crate) now_s: f64,
    /// With a line: when the last frame sent was in at the DUT (s).
    pub(crate) delivered_s: f64,
}

impl<'a> Tx<'a> {
    pub(crate) fn new(link: &'a mut dyn Link, line: Option<LineClock>) -> Self {
        Self {
            link,
            seq: 0,
            line,
            now_s: 0.0,
            delivered_s: 0.0,
        }
    }

    pub(crate) fn send(&mut self, message: Message) -> Result<u32, LinkError> {
        self.seq = self.seq.wrapping_add(1);
        let frame = Frame::new(self.seq, message);
        if let Some(line) = &mut self.line {
            // The DUT (on the rig's clock) gets the frame when its last octet is in.
            self.delivered_s = line.to_dut(self.now_s, wire_octets(&frame));
            self.link
                .set_time_us((self.delivered_s * 1e6).round() as u64);
        }
        self.link.send(&frame)?;
        Ok(self.seq)
    }

    /// With a line: when the reply `a` to the last frame sent is in at the rig (s).
    pub(crate) fn reply_arrival_s(&mut self, seq: u32, a: ActuatorFrame) -> Option<f64> {
        let line = self.line.as_mut()?;
        let octets = wire_octets(&Frame::new(seq, Message::ActuatorFrame(a)));
        Some(line.to_rig(self.delivered_s, octets))
    }
}

pub(crate) fn handshake(tx: &mut Tx<'_>, hello: Hello) -> Result<FirmwareIdentity, RigError> {
    let wait = Duration::from_millis(u64::from(timing::HANDSHAKE_REPLY_TIMEOUT_MS));
    for _ in 0..timing::HANDSHAKE_ATTEMPTS {
        let seq = tx.send(Message::Hello(hello))?;
        while let Some(frame) = tx.link.recv(wait)? {
            let Message::HelloAck(ack) = frame.message else {
                continue;
            };
            if frame.seq != seq {
                continue;
            }
            if ack.protocol_version != PROTOCOL_VERSION {
                return Err(RigError::VersionMismatch {
                    dut: ack.protocol_version,
                    rig: PROTOCOL_VERSION,
                });
            }
            if ack.status != HelloStatus::Ok {
                return Err(RigError::HelloRefused(ack.status));
            }
            let v = ack.firmware_version;
            return Ok(FirmwareIdentity {
                name: String::from_utf8_lossy(ack.firmware_name.as_bytes()).into_owned(),
                version: format!("{}.{}.{}", v.major, v.minor, v.patch),
                protocol_version: ack.protocol_version,
                capabilities: ack.capabilities.bits(),
            });
        }
    }
    Err(RigError::NoDut {
        attempts: timing::HANDSHAKE_ATTEMPTS,
    })
}

pub(crate) fn configure(tx: &mut Tx<'_>, cfg: wiprig_protocol::Configure) -> Result<(), RigError> {
    if cfg.fields().is_empty() {
        return Ok(());
    }
    let wait = Duration::from_millis(u64::from(timing::HANDSHAKE_REPLY_TIMEOUT_MS));
    for _ in 0..timing::HANDSHAKE_ATTEMPTS {
        let seq = tx.send(Message::Configure(cfg))?;
        while let Some(frame) = tx.link.recv(wait)? {
            match frame.message {
                Message::ConfigureAck(_) if frame.seq == seq => return Ok(()),
                Message::ConfigureRefused(r) if frame.seq == seq => {
                    return Err(RigError::ConfigureRefused {
                        reason: r.reason,
                        field: r.field,
                    });
                }
                _ => {}
            }
        }
    }
    Err(RigError::NoDut {
        attempts: timing::HANDSHAKE_ATTEMPTS,
    })
}

/// The Hello for this plant's sensors at `rate_hz`.
pub fn hello_for(
    sensors: &wiprig_plant_emulator::SensorConfig,
    n_gear: f64,
    rate_hz: u32,
) -> Hello {
    let s = sensors.scales(n_gear);
    Hello {
        protocol_version: PROTOCOL_VERSION,
        sample_rate_hz: rate_hz,
        encoder_counts_per_rev: (std::f64::consts::TAU / s.encoder_rad_per_count).round() as u32,
        gyro_nrad_s_per_lsb: (s.gyro_rad_s_per_lsb * 1e9).round() as u32,
        accel_nm_s2_per_lsb: (s.accel_m_s2_per_lsb * 1e9).round() as u32,
    }
}
