//! Link budget: does a control loop at a given rate fit a given UART?
//!
//! A UART is full duplex, so each direction is checked on its own:
//!
//! ```text
//! required_bps = bytes_per_cycle * 10 * loop_rate_hz      (8N1: start + 8 + stop)
//! fits         = required_bps <= baud
//! margin_bps   = baud - required_bps                      (negative if it does not fit)
//! margin       = margin_bps / baud                        (fraction of the line left idle)
//! ```
//!
//! `bytes_per_cycle` is the *wire* size: COBS overhead and the 0x00 delimiter
//! included. The rig refuses a run whose budget does not fit, because a loop that
//! outruns its line does not fail loudly: replies just arrive later every cycle.

use crate::messages::{ActuatorFrame, MsgType, SensorFrame};

/// UART bits per octet: 1 start bit, 8 data bits, 1 stop bit (8N1).
pub const UART_BITS_PER_BYTE: u32 = 10;

/// Octets the rig sends per control cycle: one `SensorFrame` on the wire.
pub const CONTROL_RIG_TO_DUT_BYTES: usize = SensorFrame::WIRE_LEN;

/// Octets the DUT sends per control cycle: one `ActuatorFrame` on the wire.
pub const CONTROL_DUT_TO_RIG_BYTES: usize = ActuatorFrame::WIRE_LEN;

/// Worst-case wire size of one message of type `ty` (COBS overhead and delimiter
/// included): what to budget for each message a loop cycle sends.
pub const fn wire_size(ty: MsgType) -> usize {
    ty.wire_len()
}

/// Lowest baud rate that carries `bytes_per_cycle` wire octets at `loop_rate_hz`.
pub const fn min_baud(loop_rate_hz: u32, bytes_per_cycle: usize) -> u64 {
    bytes_per_cycle as u64 * UART_BITS_PER_BYTE as u64 * loop_rate_hz as u64
}

/// The budget of one direction of the link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct DirectionBudget {
    /// Wire octets sent per cycle in this direction.
    pub bytes_per_cycle: usize,
    /// Bits per second they need.
    pub required_bps: u64,
    /// Bits per second the line carries (the baud rate).
    pub capacity_bps: u64,
}

impl DirectionBudget {
    /// `required_bps <= capacity_bps`.
    pub const fn fits(&self) -> bool {
        self.required_bps <= self.capacity_bps
    }

    /// `capacity_bps - required_bps`; negative when it does not fit.
    pub const fn margin_bps(&self) -> i64 {
        self.capacity_bps as i64 - self.required_bps as i64
    }

    /// Fraction of the line left idle, `margin_bps / capacity_bps`: 0.39 means 39 %
    /// spare; negative when it does not fit. With a zero baud rate it is 0 if
    /// nothing is sent and negative infinity otherwise.
    pub fn margin_fraction(&self) -> f64 {
        if self.capacity_bps == 0 {
            return if self.required_bps == 0 {
                0.0
            } else {
                f64::NEG_INFINITY
            };
        }
        self.margin_bps() as f64 / self.capacity_bps as f64
    }

    /// Line utilisation, `required_bps / capacity_bps` (1 - margin fraction).
    pub fn utilisation(&self) -> f64 {
        1.0 - self.margin_fraction()
    }
}

/// The budget of both directions of a full-duplex link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LinkBudget {
    /// UART baud rate.
    pub baud: u32,
    /// Control-loop rate.
    pub loop_rate_hz: u32,
    /// What the rig sends (sensor frames).
    pub rig_to_dut: DirectionBudget,
    /// What the DUT sends (actuator frames).
    pub dut_to_rig: DirectionBudget,
}

impl LinkBudget {
    /// Both directions fit.
    pub const fn fits(&self) -> bool {
        self.rig_to_dut.fits() && self.dut_to_rig.fits()
    }

    /// The direction with the smaller margin (the one that limits the loop rate).
    pub const fn tightest(&self) -> &DirectionBudget {
        if self.rig_to_dut.margin_bps() <= self.dut_to_rig.margin_bps() {
            &self.rig_to_dut
        } else {
            &self.dut_to_rig
        }
    }

    /// Margin of the tightest direction, bits per second.
    pub const fn margin_bps(&self) -> i64 {
        self.tightest().margin_bps()
    }

    /// Margin of the tightest direction, as a fraction of the baud rate.
    pub fn margin_fraction(&self) -> f64 {
        self.tightest().margin_fraction()
    }
}

/// The budget of a loop at `loop_rate_hz` on a `baud` UART sending
/// `rig_to_dut_bytes` and `dut_to_rig_bytes` wire octets per cycle.
pub const fn link_budget(
    baud: u32,
    loop_rate_hz: u32,
    rig_to_dut_bytes: usize,
    dut_to_rig_bytes: usize,
) -> LinkBudget {
    LinkBudget {
        baud,
        loop_rate_hz,
        rig_to_dut: direction(baud, loop_rate_hz, rig_to_dut_bytes),
        dut_to_rig: direction(baud, loop_rate_hz, dut_to_rig_bytes),
    }
}

const fn direction(baud: u32, loop_rate_hz: u32, bytes: usize) -> DirectionBudget {
    DirectionBudget {
        bytes_per_cycle: bytes,
        required_bps: min_baud(loop_rate_hz, bytes),
        capacity_bps: baud as u64,
    }
}

/// The budget of the standard control loop: one `SensorFrame` out and one
/// `ActuatorFrame` back per cycle.
pub const fn control_loop_budget(baud: u32, loop_rate_hz: u32) -> LinkBudget {
    link_budget(
        baud,
        loop_rate_hz,
        CONTROL_RIG_TO_DUT_BYTES,
        CONTROL_DUT_TO_RIG_BYTES,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_khz_at_460800() {
        let b = control_loop_budget(460_800, 1_000);
        assert!(b.fits());
        assert_eq!(b.rig_to_dut.required_bps, 280_000);
        assert_eq!(b.margin_bps(), 180_800);
        assert!((b.margin_fraction() - 180_800.0 / 460_800.0).abs() < 1e-12);
    }

    #[test]
    fn ten_khz_needs_about_3_mbaud() {
        assert!(control_loop_budget(3_000_000, 10_000).fits());
        assert!(!control_loop_budget(2_000_000, 10_000).fits());
        assert!(!control_loop_budget(921_600, 10_000).fits());
        assert_eq!(min_baud(10_000, CONTROL_RIG_TO_DUT_BYTES), 2_800_000);
    }

    #[test]
    fn directions_are_independent() {
        // 40 octets back at 1 kHz: 400 kbit/s, fits 460800 even though the sum
        // of both directions (680 kbit/s) would not: the UART is full duplex.
        let b = link_budget(460_800, 1_000, 28, 40);
        assert!(b.fits());
        assert_eq!(b.tightest().bytes_per_cycle, 40);
        let b = link_budget(460_800, 1_000, 28, 47);
        assert!(!b.fits());
        assert!(b.margin_fraction() < 0.0);
    }

    #[test]
    fn zero_baud() {
        let b = link_budget(0, 1_000, 28, 0);
        assert!(!b.fits());
        assert_eq!(b.rig_to_dut.margin_fraction(), f64::NEG_INFINITY);
        assert_eq!(b.dut_to_rig.margin_fraction(), 0.0);
    }
}
