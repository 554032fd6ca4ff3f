//! The UART between the rig and the DUT, emulated: how long a frame takes on a line at a baud
//! rate, and when the reply to a sensor frame can first be applied.
//!
//! On the real robot the DSP reads its sensors directly; on the rig every sensor frame and
//! every command crosses a UART. At 446429 baud (what a 100 MHz F2808 makes) a 28-octet frame
//! takes 28 x 10 / 446429 = 0.63 ms each way, so the round trip is longer than a 1 kHz period.
//! A `line` in a spec makes a link that has no line rate of its own (in-process, wire, pty)
//! carry that delay:
//!
//! - in lockstep the loop keeps the line's clock here ([`LineClock`]): a frame occupies its
//!   direction of the line for `octets x 10 / baud` (8N1: a start bit, eight data bits, a stop
//!   bit; COBS overhead and the delimiter are in the frame's octets), the DUT answers
//!   `dut_compute_us` after the sensor frame is in, and the reply is applied from the first
//!   period that starts after its last octet is in. Deterministic: the same arithmetic on the
//!   same frames every run;
//! - in real time on the pty link, the link paces the octets both ways at the line rate
//!   (`link::pacing`), so the round trip is physically that long.
//!
//! Frames queue behind each other on a busy direction exactly as on a UART: a frame that is
//! ready while the previous one is still going out starts when it is done.

use super::spec::SpecError;
use serde::{Deserialize, Serialize};
use wiprig_protocol::{Frame, MAX_FRAME_LEN, UART_BITS_PER_BYTE, encode_frame};

/// The lowest and highest baud rates a line may have.
pub const BAUD_RANGE: std::ops::RangeInclusive<u32> = 300..=20_000_000;
/// The longest compute time a DUT may be given (us): a tenth of a second is already a hundred
/// 1 kHz periods.
pub const MAX_DUT_COMPUTE_US: f64 = 100_000.0;

/// An emulated UART: `{"baud": 446429, "dut_compute_us": 150}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineSpec {
    /// Bits per second, 8N1 (10 bits per octet).
    pub baud: u32,
    /// How long the DUT takes from the last octet of a sensor frame to the first octet of its
    /// reply (us): its control step and its UART driver.
    #[serde(default)]
    pub dut_compute_us: f64,
}

impl LineSpec {
    /// Checks the values; errors name `path.baud` or `path.dut_compute_us`.
    pub fn validate(&self, path: &str) -> Result<(), SpecError> {
        if !BAUD_RANGE.contains(&self.baud) {
            return Err(SpecError::new(
                format!("{path}.baud"),
                format!(
                    "must be in {}..={} bit/s, got {}",
                    BAUD_RANGE.start(),
                    BAUD_RANGE.end(),
                    self.baud
                ),
            ));
        }
        if !(self.dut_compute_us.is_finite()
            && (0.0..=MAX_DUT_COMPUTE_US).contains(&self.dut_compute_us))
        {
            return Err(SpecError::new(
                format!("{path}.dut_compute_us"),
                format!(
                    "must be in [0, {MAX_DUT_COMPUTE_US}] us, got {}",
                    self.dut_compute_us
                ),
            ));
        }
        Ok(())
    }

    /// One octet on the line (s): 10 bits.
    pub fn octet_s(&self) -> f64 {
        f64::from(UART_BITS_PER_BYTE) / f64::from(self.baud)
    }

    /// `octets` on the line back to back (s).
    pub fn serialization_s(&self, octets: usize) -> f64 {
        octets as f64 * self.octet_s()
    }

    /// The DUT's compute time (s).
    pub fn dut_compute_s(&self) -> f64 {
        self.dut_compute_us * 1e-6
    }

    /// The shortest round trip of the control loop: a sensor frame out, the DUT's compute, an
    /// actuator frame back (s).
    pub fn min_round_trip_s(&self) -> f64 {
        self.serialization_s(wiprig_protocol::CONTROL_RIG_TO_DUT_BYTES)
            + self.dut_compute_s()
            + self.serialization_s(wiprig_protocol::CONTROL_DUT_TO_RIG_BYTES)
    }
}

/// Checks every `line` of `spec` (the campaign's and each scenario's): its values, that the
/// link can emulate one in the spec's timing mode, and that it carries the loop at the rate.
pub(crate) fn validate_in(spec: &super::spec::CampaignSpec) -> Result<(), SpecError> {
    let lines = std::iter::once(("line".to_string(), spec.line)).chain(
        (spec.scenarios.iter().enumerate()).map(|(i, s)| (format!("scenarios[{i}].line"), s.line)),
    );
    let caps = spec.link.capabilities();
    let realtime = spec.timing.mode == super::spec::TimingMode::Realtime;
    for (path, line) in lines {
        let Some(line) = line else { continue };
        line.validate(&path)?;
        if caps.line_budget {
            return Err(SpecError::new(
                path,
                format!(
                    "the {} link is a real line at its own baud: an emulated line is for the in-process, wire and pty links",
                    caps.name
                ),
            ));
        }
        if realtime && !caps.paces_line {
            return Err(SpecError::new(
                path,
                format!(
                    "in real time only the pty link paces its octets at a line rate, not {}: use the pty link, or lockstep",
                    caps.name
                ),
            ));
        }
        if !wiprig_protocol::control_loop_budget(line.baud, spec.timing.rate_hz).fits() {
            return Err(SpecError::new(
                format!("{path}.baud"),
                super::link::refusal_words(line.baud, spec.timing.rate_hz),
            ));
        }
    }
    Ok(())
}

/// The round trip the line of scenario `index` allows at the least (s): its emulated line's,
/// else a real serial line's at its baud (the DUT's compute unknown, so none), else 0.
pub fn expected_round_trip_s(spec: &super::spec::CampaignSpec, index: usize) -> f64 {
    spec.line_of(index)
        .or_else(|| {
            spec.link.baud().map(|baud| LineSpec {
                baud,
                dut_compute_us: 0.0,
            })
        })
        .map_or(0.0, |line| line.min_round_trip_s())
}

/// A line as a command line gives it: `BAUD` or `BAUD:COMPUTE_US` (`446429:150`), or `none`
/// for no line at all (`Ok(None)`). The values are checked as a spec's are.
pub fn parse_flag(text: &str) -> Result<Option<LineSpec>, String> {
    if text == "none" {
        return Ok(None);
    }
    let (baud, compute) = text.split_once(':').unwrap_or((text, "0"));
    let line = LineSpec {
        baud: baud.parse().map_err(|_| {
            format!("`{text}`: the baud `{baud}` is not a whole number (BAUD[:COMPUTE_US] or none)")
        })?,
        dut_compute_us: compute
            .parse()
            .map_err(|_| format!("`{text}`: the compute time `{compute}` is not a number of us"))?,
    };
    line.validate("line")
        .map_err(|e| format!("`{text}`: {}", e.reason))?;
    Ok(Some(line))
}

/// Octets `frame` takes on the wire (COBS overhead and the delimiter included).
pub fn wire_octets(frame: &Frame) -> usize {
    let mut wire = [0u8; MAX_FRAME_LEN];
    encode_frame(frame, &mut wire).unwrap_or(MAX_FRAME_LEN)
}

/// The line budget of the control loop at `rate_hz`, in words: the margin per direction and
/// the round trip the line allows, e.g. "446429 baud at 1 kHz: 37 % margin per direction;
/// round trip >= 1.25 ms = 1.3 periods". `dut_compute_us` is added to the round trip.
pub fn budget_words(baud: u32, rate_hz: u32, dut_compute_us: f64) -> String {
    let budget = wiprig_protocol::control_loop_budget(baud, rate_hz);
    let line = LineSpec {
        baud,
        dut_compute_us,
    };
    let rtt = line.min_round_trip_s();
    let periods = rtt * f64::from(rate_hz);
    let (to_dut, to_rig) = (
        budget.rig_to_dut.margin_fraction(),
        budget.dut_to_rig.margin_fraction(),
    );
    let margin = if (to_dut - to_rig).abs() < 0.005 {
        format!("{:.0} % margin per direction", 100.0 * to_dut)
    } else {
        format!(
            "{:.0} % margin to the DUT, {:.0} % back",
            100.0 * to_dut,
            100.0 * to_rig
        )
    };
    let compute = if dut_compute_us > 0.0 {
        format!(" with {dut_compute_us:.0} us of DUT compute")
    } else {
        String::new()
    };
    format!(
        "{baud} baud at {}: {margin}; round trip >= {:.2} ms{compute} = {periods:.1} periods",
        rate_words(rate_hz),
        rtt * 1e3,
    )
}

fn rate_words(rate_hz: u32) -> String {
    if rate_hz >= 1000 && rate_hz.is_multiple_of(100) {
        let khz = f64::from(rate_hz) / 1000.0;
        if rate_hz.is_multiple_of(1000) {
            format!("{khz:.0} kHz")
        } else {
            format!("{khz:.1} kHz")
        }
    } else {
        format!("{rate_hz} Hz")
    }
}

/// The line's two directions in the rig's simulated time (s from the run's start).
#[derive(Debug, Clone)]
pub struct LineClock {
    line: LineSpec,
    /// When the rig's direction is free again.
    to_dut_free_s: f64,
    /// When the DUT's direction is free again.
    to_rig_free_s: f64,
}

impl LineClock {
    pub fn new(line: LineSpec) -> Self {
        Self {
            line,
            to_dut_free_s: 0.0,
            to_rig_free_s: 0.0,
        }
    }

    /// The rig starts sending `octets` at `at_s`: when their last octet is in at the DUT.
    pub fn to_dut(&mut self, at_s: f64, octets: usize) -> f64 {
        let start = at_s.max(self.to_dut_free_s);
        self.to_dut_free_s = start + self.line.serialization_s(octets);
        self.to_dut_free_s
    }

    /// The DUT's reply of `octets` to a frame that was in at `received_s`: when its last octet
    /// is in at the rig (after the DUT's compute, behind what the DUT is still sending).
    pub fn to_rig(&mut self, received_s: f64, octets: usize) -> f64 {
        let start = (received_s + self.line.dut_compute_s()).max(self.to_rig_free_s);
        self.to_rig_free_s = start + self.line.serialization_s(octets);
        self.to_rig_free_s
    }
}

/// The period (by index, periods `dt_s` long from t = 0) in which `arrival_s` falls: the one a
/// command that arrives then is first applied to.
///
/// Why that one and not the next: the real-time loop steps the plant over a period at its
/// start and sends the resulting state at once, so its plant runs one period ahead of the wall
/// clock, and a reply that comes in during a wall-clock period is applied to the plant's next
/// one, which is the period its arrival falls in on the plant's clock. Lockstep applies it to
/// the same period, so a lockstep run with a line predicts what the real-time rig does with
/// that line (and with no line, or a line fast enough that the reply is in within its own
/// period, both apply the reply to its own frame's period, as before). A nanosecond of slack
/// puts an arrival on a boundary (up to rounding) in the period that starts there.
pub fn period_of_arrival(arrival_s: f64, dt_s: f64) -> u64 {
    ((arrival_s + 1e-9) / dt_s).floor().max(0.0) as u64
}

/// What a run records of the line it emulated: the delay each applied command had.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineReport {
    pub baud: u32,
    pub dut_compute_us: f64,
    /// The budget in words ([`budget_words`]).
    pub budget: String,
    /// Sensor frame sent to the reply's last octet in, as the line implies (lockstep: the
    /// model's; real time: what the pacing was set to give), in periods.
    pub transport_delay_mean_periods: f64,
    pub transport_delay_max_periods: f64,
    /// The frame's period to the period its command was first applied to, in whole periods
    /// (lockstep; see [`period_of_arrival`]). `None` in real time, where the loop applies
    /// what has come in by each period's start.
    pub applied_delay_mean_periods: Option<f64>,
    pub applied_delay_max_periods: Option<f64>,
    /// The replies these figures are over.
    pub replies: u64,
}

/// Accumulates a [`LineReport`] as a run goes.
#[derive(Debug, Clone)]
pub struct LineStats {
    line: LineSpec,
    rate_hz: u32,
    transport_sum: f64,
    transport_max: f64,
    applied_sum: f64,
    applied_max: f64,
    applied: bool,
    replies: u64,
}

impl LineStats {
    pub fn new(line: LineSpec, rate_hz: u32) -> Self {
        Self {
            line,
            rate_hz,
            transport_sum: 0.0,
            transport_max: 0.0,
            applied_sum: 0.0,
            applied_max: 0.0,
            applied: false,
            replies: 0,
        }
    }

    /// One reply: its transport delay and (lockstep) its applied delay, both in periods.
    pub fn book(&mut self, transport_periods: f64, applied_periods: Option<f64>) {
        self.transport_sum += transport_periods;
        self.transport_max = self.transport_max.max(transport_periods);
        if let Some(applied) = applied_periods {
            self.applied = true;
            self.applied_sum += applied;
            self.applied_max = self.applied_max.max(applied);
        }
        self.replies += 1;
    }

    /// `replies` replies with the same transport delay and no applied delay (real time).
    pub fn book_each(&mut self, transport_periods: f64, replies: u64) {
        if replies > 0 {
            self.transport_sum += transport_periods * replies as f64;
            self.transport_max = self.transport_max.max(transport_periods);
            self.replies += replies;
        }
    }

    pub fn report(&self) -> LineReport {
        let n = self.replies.max(1) as f64;
        LineReport {
            baud: self.line.baud,
            dut_compute_us: self.line.dut_compute_us,
            budget: budget_words(self.line.baud, self.rate_hz, self.line.dut_compute_us),
            transport_delay_mean_periods: self.transport_sum / n,
            transport_delay_max_periods: self.transport_max,
            applied_delay_mean_periods: self.applied.then(|| self.applied_sum / n),
            applied_delay_max_periods: self.applied.then_some(self.applied_max),
            replies: self.replies,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_words_give_the_margin_and_the_round_trip() {
        let words = budget_words(446_429, 1000, 0.0);
        assert!(
            words.starts_with(
                "446429 baud at 1 kHz: 37 % margin per direction; round trip >= 1.25 ms"
            ),
            "{words}"
        );
        assert!(words.ends_with("= 1.3 periods"), "{words}");
        let with_compute = budget_words(446_429, 1000, 150.0);
        assert!(with_compute.contains("1.40 ms with 150 us of DUT compute = 1.4 periods"));
        assert!(budget_words(115_200, 250, 0.0).contains("at 250 Hz"));
    }

    #[test]
    fn a_busy_direction_queues_the_next_frame() {
        let line = LineSpec {
            baud: 100_000,
            dut_compute_us: 50.0,
        };
        let mut clock = LineClock::new(line);
        // 10 octets at 100 kbaud: 1 ms each.
        let a = clock.to_dut(0.0, 10);
        assert!((a - 1e-3).abs() < 1e-15);
        let b = clock.to_dut(0.5e-3, 10);
        assert!((b - 2e-3).abs() < 1e-15, "queued behind the first: {b}");
        let ra = clock.to_rig(a, 10);
        assert!((ra - 2.05e-3).abs() < 1e-12);
        let rb = clock.to_rig(b, 10);
        assert!((rb - 3.05e-3).abs() < 1e-12, "{rb}");
    }

    #[test]
    fn an_arrival_is_applied_from_the_period_it_falls_in() {
        assert_eq!(period_of_arrival(0.002, 0.001), 2);
        assert_eq!(period_of_arrival(0.002 - 1e-7, 0.001), 1);
        assert_eq!(period_of_arrival(0.002 + 1e-7, 0.001), 2);
        assert_eq!(period_of_arrival(0.0, 0.001), 0);
    }

    #[test]
    fn the_flag_reads_baud_and_compute_or_none() {
        let line = parse_flag("446429:150").unwrap().unwrap();
        assert_eq!((line.baud, line.dut_compute_us), (446_429, 150.0));
        assert_eq!(parse_flag("230400").unwrap().unwrap().dut_compute_us, 0.0);
        assert_eq!(parse_flag("none").unwrap(), None);
        assert!(parse_flag("fast").unwrap_err().contains("baud `fast`"));
        assert!(parse_flag("9600:-3").unwrap_err().contains("[0, 100000]"));
        assert!(parse_flag("1:0").unwrap_err().contains("300..="));
    }

    #[test]
    fn bad_values_are_named() {
        let e = LineSpec {
            baud: 0,
            dut_compute_us: 0.0,
        }
        .validate("line")
        .unwrap_err();
        assert_eq!(e.field, "line.baud");
        let e = LineSpec {
            baud: 9600,
            dut_compute_us: f64::NAN,
        }
        .validate("scenarios[1].line")
        .unwrap_err();
        assert_eq!(e.field, "scenarios[1].line.dut_compute_us");
    }
}
