//! Links between the rig and the device under test. All carry the same protocol frames; they
//! differ in what sits between: nothing (`in-process`), the codec (`wire`), a pseudo-terminal
//! and a separate firmware process (`pty`), or a real UART (`serial`).
//!
//! The loops only see [`Link`]: send a frame, receive the next one within a timeout. That keeps
//! the lockstep loop identical whatever the transport, which is what makes the links' results
//! comparable.

mod devices;
mod in_process;
mod noise;
mod pacing;
mod pty;
mod qemu;
mod wire;

pub use devices::SerialDevices;
pub use in_process::InProcessLink;
pub(crate) use noise::LineNoise;
pub use pty::{FirmwareCommand, PtyLink, SerialLink};
pub use wire::WireLink;

use serde::{Deserialize, Serialize};
use std::time::Duration;
use wiprig_protocol::{DecoderStats, Frame};

/// Why a link failed. A lost link ends the run with its data so far.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("link lost: {0}")]
    Lost(String),
    #[error("cannot open the link: {0}")]
    Open(String),
    #[error("link I/O: {0}")]
    Io(#[from] std::io::Error),
}

/// Which link a campaign uses, as written in a spec or on the command line.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum LinkKind {
    InProcess,
    Wire,
    Pty,
    /// A real serial device: path (or, in the server, the allowlist name it opens by) and
    /// baud rate.
    Serial {
        path: String,
        baud: u32,
    },
}

/// Which firmware a link can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FirmwareChoice {
    /// Only the Rust firmware, linked into the rig.
    BuiltIn,
    /// Any firmware build the rig can start as a process (see `spec::FIRMWARES`).
    Process,
    /// None: the board runs what was flashed on it.
    Board,
}

/// What a kind of link can do. One row per kind in [`LINKS`]: validation, the planner, the
/// runner and `GET /api/presets` read these instead of matching on the kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LinkCapabilities {
    /// As written in a spec (`serial` stands for `serial:PATH[@BAUD]`).
    pub name: &'static str,
    /// The DUT runs on the rig's simulated clock: deterministic, no wall time.
    pub simulated: bool,
    /// The link carries octets, so byte corruption can be injected on it.
    pub carries_bytes: bool,
    /// A run needs the rig to itself (one port: no other run beside it).
    pub exclusive: bool,
    pub firmware: FirmwareChoice,
    /// The link has a line rate that must carry the loop's frames (checked at submission). A
    /// link with a line of its own takes no emulated `line`; the others take one in lockstep.
    pub line_budget: bool,
    /// The link paces its octets at an emulated `line`'s rate in real time.
    pub paces_line: bool,
    pub summary: &'static str,
}

/// Every link kind and what it can do.
pub const LINKS: [LinkCapabilities; 4] = [
    LinkCapabilities {
        name: "in-process",
        simulated: true,
        carries_bytes: false,
        exclusive: false,
        firmware: FirmwareChoice::BuiltIn,
        line_budget: false,
        paces_line: false,
        summary: "the Rust firmware called directly, frames passed as values",
    },
    LinkCapabilities {
        name: "wire",
        simulated: true,
        carries_bytes: true,
        exclusive: false,
        firmware: FirmwareChoice::BuiltIn,
        line_budget: false,
        paces_line: false,
        summary: "the Rust firmware in-process behind the full codec (CRC, COBS)",
    },
    LinkCapabilities {
        name: "pty",
        simulated: false,
        carries_bytes: true,
        exclusive: false,
        firmware: FirmwareChoice::Process,
        line_budget: false,
        paces_line: true,
        summary: "a firmware process on a pseudo-terminal",
    },
    LinkCapabilities {
        name: "serial",
        simulated: false,
        carries_bytes: true,
        exclusive: true,
        firmware: FirmwareChoice::Board,
        line_budget: true,
        paces_line: false,
        summary: "a real UART to a board (an allowlisted device)",
    },
];

impl LinkKind {
    pub const DEFAULT_SERIAL_BAUD: u32 = 460_800;

    /// What this kind of link can do.
    pub fn capabilities(&self) -> &'static LinkCapabilities {
        let name = match self {
            LinkKind::InProcess => "in-process",
            LinkKind::Wire => "wire",
            LinkKind::Pty => "pty",
            LinkKind::Serial { .. } => "serial",
        };
        // Every kind has its row (a test walks them).
        LINKS.iter().find(|c| c.name == name).unwrap_or(&LINKS[0])
    }

    /// Whether the link's DUT runs on the rig's simulated clock (deterministic, no wall time).
    pub fn is_simulated(&self) -> bool {
        self.capabilities().simulated
    }

    /// The line rate the loop's frames must fit, for a link that has one.
    pub fn baud(&self) -> Option<u32> {
        match self {
            LinkKind::Serial { baud, .. } => Some(*baud),
            _ => None,
        }
    }
}

/// Why a serial link at its baud rate cannot carry a sensor frame and an actuator frame per
/// period at `rate_hz` (10 bits per octet, COBS and delimiter included), with the figures;
/// `None` when it can, or when the link carries no octets at a line rate.
pub fn budget_refusal(link: &LinkKind, rate_hz: u32) -> Option<String> {
    let baud = link.baud().filter(|_| link.capabilities().line_budget)?;
    if wiprig_protocol::control_loop_budget(baud, rate_hz).fits() {
        return None;
    }
    Some(refusal_words(baud, rate_hz))
}

/// Why `baud` cannot carry the control loop at `rate_hz`, with the figures.
pub(crate) fn refusal_words(baud: u32, rate_hz: u32) -> String {
    let budget = wiprig_protocol::control_loop_budget(baud, rate_hz);
    let need = budget.tightest();
    format!(
        "{baud} baud cannot carry {rate_hz} Hz: {} octets per period need {} bit/s in the tightest direction, {:.0} % of the line (use >= {} baud or a lower rate)",
        need.bytes_per_cycle,
        need.required_bps,
        100.0 * need.utilisation(),
        wiprig_protocol::min_baud(rate_hz, need.bytes_per_cycle),
    )
}

impl std::str::FromStr for LinkKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "in-process" => Ok(LinkKind::InProcess),
            "wire" => Ok(LinkKind::Wire),
            "pty" => Ok(LinkKind::Pty),
            _ => {
                let Some(rest) = s.strip_prefix("serial:") else {
                    return Err(format!(
                        "unknown link `{s}` (expected in-process, wire, pty or serial:PATH[@BAUD])"
                    ));
                };
                let (path, baud) = match rest.rsplit_once('@') {
                    Some((p, b)) => (
                        p,
                        b.parse::<u32>()
                            .map_err(|_| format!("link `{s}`: baud `{b}` is not a number"))?,
                    ),
                    None => (rest, Self::DEFAULT_SERIAL_BAUD),
                };
                if path.is_empty() || baud == 0 {
                    return Err(format!(
                        "link `{s}`: needs a device path and a non-zero baud"
                    ));
                }
                Ok(LinkKind::Serial {
                    path: path.to_string(),
                    baud,
                })
            }
        }
    }
}

impl TryFrom<String> for LinkKind {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<LinkKind> for String {
    fn from(k: LinkKind) -> String {
        k.to_string()
    }
}

impl std::fmt::Display for LinkKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LinkKind::InProcess => f.write_str("in-process"),
            LinkKind::Wire => f.write_str("wire"),
            LinkKind::Pty => f.write_str("pty"),
            LinkKind::Serial { path, baud } => write!(f, "serial:{path}@{baud}"),
        }
    }
}

/// One transport to a DUT. `Send` so the real-time loop can own it on its own thread.
pub trait Link: Send {
    /// Sends one rig -> DUT frame.
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError>;
    /// The next DUT -> rig frame, waiting at most `timeout` (simulated links answer at once or
    /// not at all). `Ok(None)` on timeout.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError>;
    /// The rig's simulated time, for DUTs that run on it (in-process links); others ignore it.
    fn set_time_us(&mut self, _now_us: u64) {}
    /// Octets the rig sends and receives get a random bit flipped with probability `p` from now
    /// on (0 stops it). Links that carry no octets ignore it; validation refuses the fault there.
    fn set_corruption(&mut self, _p: f64) {}
    /// Counters of the rig-side decoder (CRC errors and the like); zero where nothing is decoded.
    fn decoder_stats(&self) -> DecoderStats {
        DecoderStats::default()
    }
    /// For a real-time run: gives the DUT process this rig started (the emulated DSP) real-time
    /// scheduling, pinned to `cpu` when given. `None` when the DUT is no local process (real
    /// hardware, in-process links); else whether SCHED_FIFO was granted.
    fn raise_dut_priority(&mut self, _cpu: Option<usize>) -> Option<bool> {
        None
    }
    /// For a real-time run with an emulated line: from now on, every octet either way takes
    /// its time on a UART at `line`'s baud, and the DUT's replies start `line.dut_compute_us`
    /// after its sensor frame is in at the earliest (`super::line`). Whether this link paces
    /// (validation refuses a real-time `line` on links that do not).
    fn pace(&mut self, _line: &crate::line::LineSpec) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_link_kind_has_its_row_and_round_trips_its_name() {
        for (text, kind) in [
            ("in-process", LinkKind::InProcess),
            ("wire", LinkKind::Wire),
            ("pty", LinkKind::Pty),
            (
                "serial:/dev/ttyUSB0@460800",
                LinkKind::Serial {
                    path: "/dev/ttyUSB0".into(),
                    baud: 460_800,
                },
            ),
        ] {
            assert_eq!(text.parse::<LinkKind>().unwrap(), kind);
            let name = text.split(':').next().unwrap();
            assert_eq!(kind.capabilities().name, name);
        }
        let names: Vec<_> = LINKS.iter().map(|c| c.name).collect();
        assert_eq!(names.len(), 4);
        assert!(
            names
                .iter()
                .all(|n| names.iter().filter(|m| *m == n).count() == 1)
        );
    }
}
