//! The lockstep loop: the rig sends sensor frame k, waits for the reply echoing k, applies it,
//! steps the plant by one period and records. Deterministic for a seed on the simulated links
//! (the DUT runs on the rig's clock), so two runs give bit-identical series.

use super::criteria::{self, Verdict};
use super::link::{Link, LinkError};
use super::metrics::{
    MetricsAccumulator, MetricsConfig, RunMetrics, Sample, StepWindow, TimingMetrics, torque_nm,
};
use super::series::{Row, Series};
use super::spec::{CampaignSpec, ScenarioSpec};
use serde::Serialize;
use std::time::Duration;
use wiprig_plant_emulator::{
    DisturbanceScript, Input, Kinematics, Plant, PlantState, SensorContext, Sensors,
};
use wiprig_protocol::{
    ActuatorFrame, Command, Fault, Frame, Hello, HelloStatus, Message, PROTOCOL_VERSION,
    SensorFrame, StatusFlags, timing,
};

/// Why a run could not be carried out at all (as opposed to ending early with data).
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("{0}")]
    Spec(#[from] super::spec::SpecError),
    #[error("no DUT: no HelloAck after {attempts} Hello frames")]
    NoDut { attempts: u32 },
    #[error("DUT refused the handshake: {0:?}")]
    HelloRefused(HelloStatus),
    #[error("DUT speaks protocol version {dut}, the rig {rig}")]
    VersionMismatch { dut: u8, rig: u8 },
    #[error("DUT refused the controller settings: {reason:?} (field {field:?})")]
    ConfigureRefused {
        reason: wiprig_protocol::RefuseReason,
        field: Option<wiprig_protocol::ConfigField>,
    },
    #[error("DUT did not start: no RUNNING flag after two Start commands")]
    NotStarted,
    #[error("DUT stayed in bias calibration for more than {0} s")]
    CalibrationTimeout(f64),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("plant: {0}")]
    Plant(#[from] wiprig_plant_emulator::PlantError),
}

/// The DUT as it introduced itself.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FirmwareIdentity {
    pub name: String,
    pub version: String,
    pub protocol_version: u8,
    pub capabilities: u32,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum RunEnd {
    Completed,
    /// The link failed mid-run; the data up to `at_s` is kept.
    LinkLost {
        at_s: f64,
        message: String,
    },
}

/// Everything a run produced.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub scenario: String,
    pub seed: u64,
    pub link: String,
    pub end: RunEnd,
    pub passed: bool,
    pub metrics: RunMetrics,
    pub criteria: Vec<Verdict>,
    pub timing: TimingMetrics,
    pub firmware: FirmwareIdentity,
    pub faults: Vec<(f64, String)>,
    #[serde(skip)]
    pub series: Series,
}

/// A rig-side frame counter: the header seq of everything the rig sends.
struct Tx<'a> {
    link: &'a mut dyn Link,
    seq: u32,
}

impl Tx<'_> {
    fn send(&mut self, message: Message) -> Result<u32, LinkError> {
        self.seq = self.seq.wrapping_add(1);
        self.link.send(&Frame::new(self.seq, message))?;
        Ok(self.seq)
    }
}

fn handshake(tx: &mut Tx<'_>, hello: Hello) -> Result<FirmwareIdentity, RigError> {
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

fn configure(tx: &mut Tx<'_>, cfg: wiprig_protocol::Configure) -> Result<(), RigError> {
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

/// Samples the DUT may spend calibrating before the rig gives up.
const MAX_CALIBRATION_S: f64 = 5.0;

/// Runs scenario `index` of `spec` over `link` in lockstep.
pub fn run(spec: &CampaignSpec, index: usize, link: &mut dyn Link) -> Result<RunResult, RigError> {
    let scenario: &ScenarioSpec = &spec.scenarios[index];
    let config = spec.plant.config()?;
    let params = config.params;
    let plant = Plant::new(config);
    let rate = spec.timing.rate_hz;
    let dt = 1.0 / f64::from(rate);
    let period_us = 1e6 / f64::from(rate);
    let script = scenario
        .disturbance
        .build()
        .map_err(|e| super::spec::SpecError {
            field: format!("scenarios[{index}].disturbance"),
            reason: e.to_string(),
        })?;
    let mut sensors =
        Sensors::new(spec.plant.sensors, spec.seed).map_err(|e| super::spec::SpecError {
            field: "plant.sensors".into(),
            reason: e.to_string(),
        })?;
    let ctx = SensorContext {
        n_gear: params.n,
        r_m: params.r,
        g_m_s2: params.g,
        sample_rate_hz: f64::from(rate),
    };

    let mut tx = Tx { link, seq: 0 };
    let firmware = handshake(&mut tx, hello_for(&spec.plant.sensors, params.n, rate))?;
    configure(
        &mut tx,
        spec.controller.merged(&scenario.controller).to_configure(),
    )?;
    // A long watchdog: lockstep on a slow host may take far longer than a period per step.
    tx.send(Message::Command(Command::start(u16::MAX)))?;

    let steps = (scenario.duration_s * f64::from(rate)).round() as usize;
    let metrics_config = MetricsConfig {
        tilt_limit_deg: scenario.tilt_limit_deg,
        push_height_m: params.d,
        sample_period_s: dt,
        v_max: params.V_max,
        staircase_steps: staircase_windows(&script, scenario.duration_s),
        ..MetricsConfig::default()
    };
    let mut whole = MetricsAccumulator::new(metrics_config.clone());
    let windows = criteria::windows(&scenario.criteria);
    let mut windowed: Vec<_> = windows
        .iter()
        .map(|w| {
            (
                *w,
                MetricsAccumulator::with_window(metrics_config.clone(), *w),
            )
        })
        .collect();
    let mut series = Series::with_capacity(steps);
    let mut timing = TimingMetrics::default();
    let mut faults = Vec::new();

    let [phi, phi_dot, theta, theta_dot] = scenario.x0;
    let mut state = PlantState {
        phi,
        phi_dot,
        theta,
        theta_dot,
        ..PlantState::default()
    };
    let mut kin = Kinematics {
        phi,
        phi_dot,
        theta,
        theta_dot,
        ..Kinematics::default()
    };
    let reply_timeout = Duration::from_millis(u64::from(spec.timing.reply_timeout_ms));
    let mut held = ActuatorFrame::default();
    let mut started = false;
    let mut start_retried = false;
    let mut calibration_samples = 0usize;
    let mut sent = 0u64;
    let mut end = RunEnd::Completed;
    let mut k = 0usize;
    while k < steps {
        let t = k as f64 * dt;
        let raw = sensors.sample(&kin, &ctx);
        let rig_time_us = (sent as f64 * period_us).round() as u64;
        tx.link.set_time_us(rig_time_us);
        let frame = SensorFrame {
            encoder_left: raw.enc_left,
            encoder_right: raw.enc_right,
            gyro: raw.gyro,
            accel_x: raw.acc_x,
            accel_z: raw.acc_z,
            rig_tick_us: rig_time_us as u32,
        };
        let reply = tx.send(Message::SensorFrame(frame)).and_then(|seq| {
            sent += 1;
            await_reply(tx.link, seq, reply_timeout, &mut timing, &mut faults, t)
        });
        let reply = match reply {
            Ok(r) => r,
            Err(e) => {
                end = RunEnd::LinkLost {
                    at_s: t,
                    message: e.to_string(),
                };
                break;
            }
        };
        if let Some(a) = reply {
            if !started {
                if !a.status.contains(StatusFlags::RUNNING) {
                    // SPEC 10.4: the Start was lost; send it once more.
                    if start_retried {
                        return Err(RigError::NotStarted);
                    }
                    start_retried = true;
                    tx.send(Message::Command(Command::start(u16::MAX)))?;
                    continue;
                }
                started = true;
            }
            if a.status.contains(StatusFlags::BIAS_CALIBRATING) {
                // The robot stands on the rig's stand while the DUT calibrates its gyro.
                calibration_samples += 1;
                if calibration_samples as f64 * dt > MAX_CALIBRATION_S {
                    return Err(RigError::CalibrationTimeout(MAX_CALIBRATION_S));
                }
                continue;
            }
            held = a;
        } else {
            timing.frames_lost += 1;
        }
        let push = script.push_at(t, params.d);
        let volts = [
            f64::from(held.motor_left_mv) / 1e3,
            f64::from(held.motor_right_mv) / 1e3,
        ];
        let (theta_now, theta_hat) = (state.theta, f64::from(held.theta_hat_urad) / 1e6);
        let fd_hat = f64::from(held.fd_hat_mn) / 1e3;
        let step = plant.step(
            &mut state,
            dt,
            &Input {
                voltage_v: volts,
                push,
                amplifier_enabled: true,
            },
        )?;
        let applied = 0.5 * (step.applied_voltage_v[0] + step.applied_voltage_v[1]);
        let sample = Sample {
            t,
            phi: kin.phi,
            phi_dot: kin.phi_dot,
            theta: theta_now,
            theta_dot: kin.theta_dot,
            theta_hat,
            fd_true: push.force_n,
            fd_hat,
            voltage: applied,
            phi_ref: f64::from(held.phi_ref_urad) / 1e6,
            saturated: step.saturated || held.status.contains(StatusFlags::SATURATED),
            fell: state.fallen,
        };
        whole.push(&sample);
        for (_, acc) in &mut windowed {
            acc.push(&sample);
        }
        series.push(&Row([
            t,
            sample.phi,
            sample.phi_dot,
            sample.theta,
            sample.theta_dot,
            theta_hat,
            push.force_n,
            fd_hat,
            torque_nm(push.force_n, params.d, theta_now),
            torque_nm(fd_hat, params.d, theta_hat),
            applied,
            sample.phi_ref,
        ]));
        kin = step.kinematics;
        k += 1;
    }
    if matches!(end, RunEnd::Completed) {
        // Best effort: a DUT that misses the Stop still stops on its watchdog.
        let _ = tx.send(Message::Command(Command::stop()));
    }
    timing.crc_errors = tx.link.decoder_stats().crc_errors;
    let metrics = whole.finish();
    let window_metrics: Vec<_> = windowed
        .into_iter()
        .map(|(w, acc)| (w, acc.finish()))
        .collect();
    let verdicts = criteria::evaluate(&scenario.criteria, &metrics, &window_metrics, Some(&timing));
    let passed = matches!(end, RunEnd::Completed) && verdicts.iter().all(|v| v.passed);
    Ok(RunResult {
        scenario: scenario.name.clone(),
        seed: spec.seed,
        link: spec.link.to_string(),
        end,
        passed,
        metrics,
        criteria: verdicts,
        timing,
        firmware,
        faults,
        series,
    })
}

/// Waits for the `ActuatorFrame` echoing `seq`. Others are counted (late or duplicate replies)
/// or recorded (faults); `None` when the timeout passes first.
fn await_reply(
    link: &mut dyn Link,
    seq: u32,
    timeout: Duration,
    timing: &mut TimingMetrics,
    faults: &mut Vec<(f64, String)>,
    t: f64,
) -> Result<Option<ActuatorFrame>, LinkError> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let Some(frame) = link.recv(left)? else {
            return Ok(None);
        };
        match frame.message {
            Message::ActuatorFrame(a) if frame.seq == seq => return Ok(Some(a)),
            Message::ActuatorFrame(_) => timing.late_replies += 1,
            Message::Fault(Fault { code, detail }) => {
                faults.push((t, format!("{code:?} (detail {detail})")))
            }
            _ => {}
        }
        if left.is_zero() {
            return Ok(None);
        }
    }
}

/// The staircase steps of a script as metric windows, clipped to the run.
fn staircase_windows(script: &DisturbanceScript, duration_s: f64) -> Vec<StepWindow> {
    script
        .staircase_steps()
        .into_iter()
        .filter(|s| s.start_s < duration_s)
        .map(|s| StepWindow {
            start_s: s.start_s,
            end_s: Some(s.end_s.unwrap_or(duration_s).min(duration_s)),
            true_force_n: s.force_n,
        })
        .collect()
}
