//! The DUT side of a protocol session (protocol/SPEC.md sections 10-12): handshake,
//! configuration, start/stop/reset, the sensor watchdog and the safe state, heartbeats.
//!
//! No clock and no I/O, like the controller: every call gets the current time in microseconds
//! from the caller (a hardware timer on the DSP, `Instant` on a host) and hands replies to a
//! callback, so the same state machine runs in-process, over a PTY or on a UART, and is tested
//! with an injected clock.

use crate::controller::{
    Controller, ControllerConfig, HfmcConfig, ObserverBasis, ObserverChoice, RawSample,
    SensingConfig,
};
use wiprig_protocol::{
    ActuatorFrame, Capabilities, Command, CommandKind, ConfigField, ConfigFields, Configure,
    ConfigureAck, ConfigureRefused, DutHeartbeat, Fault, FaultCode, FirmwareName, FirmwareVersion,
    Frame, Hello, HelloAck, HelloStatus, Message, ObserverKind, PROTOCOL_VERSION, RefuseReason,
    SensorFrame, StatusFlags, timing,
};

/// Where the DUT is in its session (SPEC.md 10.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DutState {
    Unlinked,
    Idle,
    Running,
    Safe,
}

/// LQR gains for a sample rate. The design tools run on the host; a DSP build carries a table
/// from the generated header. Returning `None` refuses the rate in the handshake.
pub trait GainSchedule {
    fn gains_for_rate(&self, rate_hz: u32) -> Option<[f64; 4]>;
}

/// One gain vector, whatever the rate (the continuous design, or a discrete one the rig is known
/// to match).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixedGains(pub [f64; 4]);

impl GainSchedule for FixedGains {
    fn gains_for_rate(&self, _rate_hz: u32) -> Option<[f64; 4]> {
        Some(self.0)
    }
}

/// The settings `Configure` may change; `Reset` restores the firmware's defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub hfmc: HfmcConfig,
    pub observer: ObserverChoice,
    /// Observer pole p > 0 (1/s).
    pub observer_pole: f64,
}

/// What the firmware is, independent of any session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareSpec {
    pub name: FirmwareName,
    pub version: FirmwareVersion,
    pub v_max: f64,
    pub push_height_m: f64,
    /// Unit-pole observer bases, indexed by [`ObserverChoice::index`].
    pub observers: [ObserverBasis; 3],
    /// Filter constants; the scales in it are replaced by the rig's `Hello`.
    pub sensing: SensingConfig,
    pub defaults: Settings,
}

/// Bounds on what `Configure` may set. Outside them the DUT refuses rather than run a
/// controller nobody designed.
const MAX_ABS_H: f64 = 10.0;
const MAX_POLE: f64 = 2000.0;
const MAX_RATE_HZ: u32 = 20_000;

/// The session state machine.
#[derive(Debug, Clone)]
pub struct Session<G: GainSchedule> {
    spec: FirmwareSpec,
    gains: G,
    settings: Settings,
    state: DutState,
    controller: Option<Controller>,
    rate_hz: u32,
    watchdog_us: u64,
    /// Last rig sequence number seen (any message), for the SEQ_GAP flag.
    last_rig_seq: Option<u32>,
    seq_gap: bool,
    fault_latched: bool,
    last_rx_us: u64,
    last_tx_us: u64,
    last_sensor_us: u64,
    last_unlinked_fault_us: Option<u64>,
}

/// Rounds to the nearest integer and saturates into `i32` (telemetry must never wrap).
fn to_i32(v: f64) -> i32 {
    if v.is_nan() {
        0
    } else if let Some(r) = round_small(v) {
        r.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
    } else {
        libm::round(v).clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
}

/// `libm::round(v)` (half away from zero) as an integer for |v| < 2^52, without the libm
/// call: the truncation is exact there, and so is the fraction `v - trunc(v)`. `None`
/// beyond (and for NaN), where the caller rounds with libm.
#[inline]
fn round_small(v: f64) -> Option<i64> {
    const LIMIT: f64 = 4_503_599_627_370_496.0; // 2^52
    // NaN fails the comparison too.
    if libm::fabs(v) >= LIMIT || v.is_nan() {
        return None;
    }
    let t = v as i64;
    let frac = v - t as f64;
    Some(t + i64::from(frac >= 0.5) - i64::from(frac <= -0.5))
}

fn to_i16(v: f64) -> i16 {
    if v.is_nan() {
        0
    } else {
        match round_small(v) {
            Some(r) => r.clamp(i64::from(i16::MIN), i64::from(i16::MAX)) as i16,
            None => libm::round(v).clamp(i16::MIN as f64, i16::MAX as f64) as i16,
        }
    }
}

impl<G: GainSchedule> Session<G> {
    pub fn new(spec: FirmwareSpec, gains: G) -> Self {
        Self {
            settings: spec.defaults,
            spec,
            gains,
            state: DutState::Unlinked,
            controller: None,
            rate_hz: 0,
            watchdog_us: u64::from(timing::DEFAULT_WATCHDOG_MS) * 1000,
            last_rig_seq: None,
            seq_gap: false,
            fault_latched: false,
            last_rx_us: 0,
            last_tx_us: 0,
            last_sensor_us: 0,
            last_unlinked_fault_us: None,
        }
    }

    pub fn state(&self) -> DutState {
        self.state
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// What this firmware supports (announced in `HelloAck`).
    pub fn capabilities(&self) -> Capabilities {
        [
            Capabilities::CONFIGURE,
            Capabilities::HFMC,
            Capabilities::OBSERVER_SELECT,
            Capabilities::OBSERVER_POLE,
            Capabilities::H_GAIN,
            Capabilities::DEAD_ZONE,
            Capabilities::TELEMETRY_FD,
            Capabilities::TELEMETRY_TILT,
            Capabilities::TELEMETRY_PHI_REF,
            Capabilities::HEARTBEAT,
            Capabilities::BIAS_CALIBRATION,
        ]
        .into_iter()
        .fold(Capabilities::EMPTY, Capabilities::union)
    }

    fn send(&mut self, now_us: u64, out: &mut impl FnMut(Frame), seq: u32, message: Message) {
        self.last_tx_us = now_us;
        out(Frame::new(seq, message));
    }

    /// Handles one decoded frame received at `now_us`.
    pub fn on_frame(&mut self, frame: &Frame, now_us: u64, out: &mut impl FnMut(Frame)) {
        let seq = frame.seq;
        if !matches!(
            frame.message.msg_type().direction(),
            wiprig_protocol::Direction::RigToDut
        ) {
            // A DUT-to-rig message arriving here is a wiring loop or a confused peer.
            self.fault(
                now_us,
                out,
                FaultCode::Protocol,
                u32::from(frame.message.msg_type().code()),
            );
            return;
        }
        self.last_rx_us = now_us;
        if let Some(prev) = self.last_rig_seq
            && seq != prev.wrapping_add(1)
        {
            self.seq_gap = true;
        }
        self.last_rig_seq = Some(seq);
        match frame.message {
            Message::Hello(hello) => self.on_hello(&hello, seq, now_us, out),
            Message::Configure(cfg) => {
                let reply = self.on_configure(&cfg);
                self.send(now_us, out, seq, reply);
            }
            Message::Command(cmd) => self.on_command(&cmd, now_us),
            Message::SensorFrame(sensors) => self.on_sensors(&sensors, seq, now_us, out),
            // Liveness only (already noted in last_rx_us); never feeds the watchdog.
            Message::RigHeartbeat(_) => {}
            _ => {}
        }
    }

    fn on_hello(&mut self, hello: &Hello, seq: u32, now_us: u64, out: &mut impl FnMut(Frame)) {
        // Any Hello starts over: motors off, Reset semantics.
        self.reset_to_defaults();
        self.state = DutState::Unlinked;
        let status = self.accept_hello(hello);
        if status == HelloStatus::Ok {
            self.state = DutState::Idle;
        }
        let ack = HelloAck {
            protocol_version: PROTOCOL_VERSION,
            status,
            firmware_name: self.spec.name,
            firmware_version: self.spec.version,
            capabilities: self.capabilities(),
        };
        self.send(now_us, out, seq, Message::HelloAck(ack));
    }

    fn accept_hello(&mut self, hello: &Hello) -> HelloStatus {
        if hello.protocol_version != PROTOCOL_VERSION {
            return HelloStatus::VersionUnsupported;
        }
        if hello.sample_rate_hz == 0 || hello.sample_rate_hz > MAX_RATE_HZ {
            return HelloStatus::RateUnsupported;
        }
        let Some(k) = self.gains.gains_for_rate(hello.sample_rate_hz) else {
            return HelloStatus::RateUnsupported;
        };
        if hello.encoder_counts_per_rev == 0
            || hello.gyro_nrad_s_per_lsb == 0
            || hello.accel_nm_s2_per_lsb == 0
        {
            return HelloStatus::ScaleUnsupported;
        }
        let sensing = SensingConfig {
            counts_per_wheel_rev: f64::from(hello.encoder_counts_per_rev),
            gyro_rad_s_per_lsb: f64::from(hello.gyro_nrad_s_per_lsb) / 1e9,
            accel_m_s2_per_lsb: f64::from(hello.accel_nm_s2_per_lsb) / 1e9,
            ..self.spec.sensing
        };
        self.rate_hz = hello.sample_rate_hz;
        self.controller = Some(Controller::new(self.controller_config(k, sensing)));
        HelloStatus::Ok
    }

    fn controller_config(&self, k: [f64; 4], sensing: SensingConfig) -> ControllerConfig {
        let dt = 1.0 / f64::from(self.rate_hz);
        let basis = &self.spec.observers[self.settings.observer.index()];
        ControllerConfig {
            sample_rate_hz: f64::from(self.rate_hz),
            k,
            v_max: self.spec.v_max,
            push_height_m: self.spec.push_height_m,
            sensing,
            observer: basis.coefficients(self.settings.observer_pole, dt),
            hfmc: self.settings.hfmc,
        }
    }

    /// Rebuilds the controller from the current settings (after Configure or Reset).
    fn rebuild(&mut self) {
        if let Some(c) = &self.controller {
            let cfg = *c.config();
            let rebuilt = self.controller_config(cfg.k, cfg.sensing);
            self.controller = Some(Controller::new(rebuilt));
        }
    }

    fn reset_to_defaults(&mut self) {
        self.settings = self.spec.defaults;
        self.fault_latched = false;
        self.seq_gap = false;
        self.rebuild();
        if self.state != DutState::Unlinked {
            self.state = DutState::Idle;
        }
    }

    fn on_configure(&mut self, cfg: &Configure) -> Message {
        let refuse = |reason, field: Option<ConfigField>| {
            Message::ConfigureRefused(ConfigureRefused { reason, field })
        };
        match self.state {
            DutState::Unlinked => return refuse(RefuseReason::NotReady, None),
            DutState::Running | DutState::Safe => return refuse(RefuseReason::Busy, None),
            DutState::Idle => {}
        }
        let mut next = self.settings;
        if let Some(on) = cfg.hfmc_enabled {
            next.hfmc.enabled = on;
        }
        if let Some(kind) = cfg.observer {
            next.observer = match kind {
                ObserverKind::Moment => ObserverChoice::Moment,
                ObserverKind::MinNorm => ObserverChoice::MinNorm,
                ObserverKind::WheelRow => ObserverChoice::WheelRow,
                _ => return refuse(RefuseReason::OutOfRange, Some(ConfigField::Observer)),
            };
        }
        if let Some(h) = cfg.h_gain_urad_per_ns {
            let h = f64::from(h) / 1e6;
            // H must be negative for the robot to yield (F_d is positive toward -x).
            if !(-MAX_ABS_H..=0.0).contains(&h) {
                return refuse(RefuseReason::OutOfRange, Some(ConfigField::HGain));
            }
            next.hfmc.h = h;
        }
        if let Some(dz) = cfg.dead_zone {
            if dz.upper_mn < dz.lower_mn {
                return refuse(RefuseReason::Inconsistent, Some(ConfigField::DeadZone));
            }
            next.hfmc.dead_zone_lower_n = f64::from(dz.lower_mn) / 1e3;
            next.hfmc.dead_zone_upper_n = f64::from(dz.upper_mn) / 1e3;
        }
        if let Some(pole) = cfg.observer_pole_mrad_s {
            // On the wire the pole is the (negative) eigenvalue; internally its magnitude.
            let p = -f64::from(pole) / 1e3;
            if !(p > 0.0 && p <= MAX_POLE) {
                return refuse(RefuseReason::OutOfRange, Some(ConfigField::ObserverPole));
            }
            next.observer_pole = p;
        }
        self.settings = next;
        self.rebuild();
        let applied = cfg.fields().bits() & ConfigFields::ALL_KNOWN.bits();
        Message::ConfigureAck(ConfigureAck {
            applied: ConfigFields(applied),
        })
    }

    fn on_command(&mut self, cmd: &Command, now_us: u64) {
        match (cmd.kind, self.state) {
            (_, DutState::Unlinked) => {}
            (CommandKind::Start, DutState::Idle) => {
                if let Some(c) = &mut self.controller {
                    c.reset();
                }
                self.watchdog_us = u64::from(if cmd.watchdog_ms == 0 {
                    timing::DEFAULT_WATCHDOG_MS
                } else {
                    cmd.watchdog_ms
                }) * 1000;
                self.last_sensor_us = now_us;
                self.state = DutState::Running;
            }
            (CommandKind::Stop, DutState::Running) => self.state = DutState::Idle,
            (CommandKind::Reset, _) => self.reset_to_defaults(),
            _ => {}
        }
    }

    fn on_sensors(&mut self, s: &SensorFrame, seq: u32, now_us: u64, out: &mut impl FnMut(Frame)) {
        if self.state == DutState::Unlinked {
            // SPEC 10.3: no reply; at most one Protocol fault per second.
            let due = self
                .last_unlinked_fault_us
                .is_none_or(|t| now_us.saturating_sub(t) >= 1_000_000);
            if due {
                self.last_unlinked_fault_us = Some(now_us);
                self.fault(now_us, out, FaultCode::Protocol, 0x04);
            }
            return;
        }
        self.last_sensor_us = now_us;
        let raw = RawSample {
            encoder_left: s.encoder_left,
            encoder_right: s.encoder_right,
            gyro: s.gyro,
            accel_x: s.accel_x,
            accel_z: s.accel_z,
        };
        let mut status = StatusFlags::EMPTY;
        status.set(StatusFlags::HFMC_ENABLED, self.settings.hfmc.enabled);
        status.set(StatusFlags::SEQ_GAP, self.seq_gap);
        status.set(StatusFlags::FAULT_LATCHED, self.fault_latched);
        self.seq_gap = false;
        let mut frame = ActuatorFrame {
            status,
            ..ActuatorFrame::default()
        };
        match (self.state, &mut self.controller) {
            (DutState::Running, Some(controller)) => {
                let o = controller.step(&raw);
                // SPEC: motors stay at 0 V while the gyro bias is being estimated.
                let mv = if o.calibrating {
                    0
                } else {
                    to_i16(o.voltage_v * 1000.0)
                };
                frame.motor_left_mv = mv;
                frame.motor_right_mv = mv;
                frame.fd_hat_mn = to_i32(o.fd_hat_n * 1000.0);
                frame.theta_hat_urad = to_i32(o.x_hat[2] * 1e6);
                frame.phi_ref_urad = to_i32(o.phi_ref * 1e6);
                frame.status.set(StatusFlags::RUNNING, true);
                frame
                    .status
                    .set(StatusFlags::SATURATED, o.saturated && !o.calibrating);
                frame
                    .status
                    .set(StatusFlags::BIAS_CALIBRATING, o.calibrating);
                frame.status.set(StatusFlags::HFMC_ACTIVE, o.hfmc_active);
            }
            (DutState::Safe, _) => frame.status.set(StatusFlags::SAFE_STATE, true),
            _ => {}
        }
        self.send(now_us, out, seq, Message::ActuatorFrame(frame));
    }

    fn fault(&mut self, now_us: u64, out: &mut impl FnMut(Frame), code: FaultCode, detail: u32) {
        self.fault_latched = true;
        let seq = self.last_rig_seq.unwrap_or(0);
        self.send(now_us, out, seq, Message::Fault(Fault { code, detail }));
    }

    /// Periodic housekeeping at `now_us`: the sensor watchdog, link timeout and heartbeats.
    /// Call it at least every few milliseconds (the watchdog's resolution is the call rate).
    pub fn poll(&mut self, now_us: u64, out: &mut impl FnMut(Frame)) {
        let since_sensor = now_us.saturating_sub(self.last_sensor_us);
        if self.state == DutState::Running && since_sensor >= self.watchdog_us {
            self.state = DutState::Safe;
            let ms = u32::try_from(since_sensor / 1000).unwrap_or(u32::MAX);
            self.fault(now_us, out, FaultCode::SensorTimeout, ms);
        }
        let link_timeout_us = u64::from(timing::LINK_TIMEOUT_MS) * 1000;
        if matches!(self.state, DutState::Idle | DutState::Safe)
            && now_us.saturating_sub(self.last_rx_us) >= link_timeout_us
        {
            self.state = DutState::Unlinked;
        }
        let heartbeat_us = u64::from(timing::HEARTBEAT_INTERVAL_MS) * 1000;
        if self.state != DutState::Unlinked
            && now_us.saturating_sub(self.last_tx_us) >= heartbeat_us
        {
            let mut status = StatusFlags::EMPTY;
            status.set(StatusFlags::SAFE_STATE, self.state == DutState::Safe);
            status.set(StatusFlags::RUNNING, self.state == DutState::Running);
            status.set(StatusFlags::FAULT_LATCHED, self.fault_latched);
            status.set(StatusFlags::HFMC_ENABLED, self.settings.hfmc.enabled);
            let hb = DutHeartbeat {
                uptime_ms: (now_us / 1000) as u32,
                status,
            };
            let seq = self.last_rig_seq.unwrap_or(0);
            self.send(now_us, out, seq, Message::DutHeartbeat(hb));
        }
    }
}

#[cfg(test)]
mod rounding_tests {
    use super::{to_i16, to_i32};

    fn reference_i32(v: f64) -> i32 {
        if v.is_nan() {
            0
        } else {
            libm::round(v).clamp(i32::MIN as f64, i32::MAX as f64) as i32
        }
    }

    fn reference_i16(v: f64) -> i16 {
        if v.is_nan() {
            0
        } else {
            libm::round(v).clamp(i16::MIN as f64, i16::MAX as f64) as i16
        }
    }

    #[test]
    fn fast_rounding_matches_libm_round() {
        let special = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            -4_503_599_627_370_497.0,
            2_147_483_647.5,
            -2_147_483_648.5,
            32_767.5,
            -32_768.5,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MAX,
            f64::MIN_POSITIVE,
        ];
        for v in special {
            assert_eq!(to_i32(v), reference_i32(v), "{v}");
            assert_eq!(to_i16(v), reference_i16(v), "{v}");
        }
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        for i in 0..500_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = match i % 3 {
                0 => ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e5,
                1 => ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 8.0,
                _ => f64::from_bits(x),
            };
            assert_eq!(to_i32(v), reference_i32(v), "{v}");
            assert_eq!(to_i16(v), reference_i16(v), "{v}");
            let h = (v * 2.0).round() / 2.0;
            assert_eq!(to_i32(h), reference_i32(h), "{h}");
        }
    }
}
