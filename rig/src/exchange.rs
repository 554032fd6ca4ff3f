//! What both loops share: the rig side of the handshake, the run's setup (plant, sensors,
//! script) and its recorder (metrics, windows, series), and the result types.

use super::budget::{BudgetReport, OnBudget};
use super::criteria::{self, Verdict};
use super::faults::FaultInjector;
use super::link::{Link, LinkError};
use super::metrics::{
    MetricsAccumulator, MetricsConfig, RunMetrics, Sample, StepWindow, TimingMetrics, torque_nm_cos,
};
use super::series::{Row, Series};
use super::spec::{CampaignSpec, ScenarioSpec};
use super::tap::{RunTap, TapState};
use serde::Serialize;
use std::time::Duration;
use wiprig_plant_emulator::{
    DisturbanceScript, Input, Kinematics, Plant, PlantState, Push, SensorContext, Sensors, SinCos,
};
use wiprig_protocol::{
    ActuatorFrame, Command, Frame, Hello, HelloStatus, Message, PROTOCOL_VERSION, SensorFrame,
    StatusFlags, timing,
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
    /// Its owner stopped it (the server shutting down); the data up to `at_s` is kept.
    Interrupted {
        at_s: f64,
        reason: String,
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
    /// What the real-time loop got from the OS (None for lockstep runs).
    pub realtime: Option<RealtimeSetup>,
    /// The rig's own timing against its budget: stalls and any breach (None for lockstep
    /// runs, which have no clock to keep).
    pub budget: Option<BudgetReport>,
    /// Why the DUT was not judged: the rig broke its timing budget. `passed` is then what the
    /// criteria said, and it counts for nothing.
    pub invalid: Option<String>,
    /// The host facts a real-time run ran under (scheduling rights, kernel, governor).
    pub host: Option<super::host::HostFacts>,
    #[serde(skip)]
    pub series: Series,
}

/// A run's overall verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunVerdict {
    Pass,
    Fail,
    /// The rig broke its own budget: the controller was not judged.
    Invalid,
}

impl RunVerdict {
    pub fn as_str(self) -> &'static str {
        match self {
            RunVerdict::Pass => "pass",
            RunVerdict::Fail => "fail",
            RunVerdict::Invalid => "invalid",
        }
    }
}

impl RunResult {
    pub fn verdict(&self) -> RunVerdict {
        match (&self.invalid, self.passed) {
            (Some(_), _) => RunVerdict::Invalid,
            (None, true) => RunVerdict::Pass,
            (None, false) => RunVerdict::Fail,
        }
    }
}

/// Scheduling the real-time loop asked for and what it got; stored with the run because the
/// timing figures mean little without it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RealtimeSetup {
    pub sched_fifo: bool,
    pub memory_locked: bool,
    pub cpu: Option<usize>,
    pub spin_window_us: u64,
    /// Whether the DUT process the rig started got SCHED_FIFO too (on the other core); `None`
    /// when the DUT is no local process (serial hardware).
    pub dut_sched_fifo: Option<bool>,
    /// The CPU wake-up latency limit (PM QoS, us) held during the run: 0 means idle CPUs polled
    /// instead of halting; `None` when not asked (`timing.idle_poll` false) or refused (see
    /// `rig::cpu_latency`).
    pub cpu_latency_us: Option<u32>,
    /// Whether the process's other threads (HTTP workers, blocking pool, ...) were kept off the
    /// loop's core for the run (see `rig::isolation`).
    pub core_isolated: bool,
}

/// Fault frames a run records from its DUT; past this many only a note says more came. A DUT
/// that sends nothing but faults must not grow the run's record with the line rate.
pub(super) const MAX_FAULTS_RECORDED: usize = 1000;

/// Records a fault frame the DUT sent at rig time `t`, up to [`MAX_FAULTS_RECORDED`].
pub(super) fn record_fault(
    faults: &mut Vec<(f64, String)>,
    t: f64,
    fault: &wiprig_protocol::Fault,
) {
    match faults.len() {
        n if n < MAX_FAULTS_RECORDED => {
            faults.push((t, format!("{:?} (detail {})", fault.code, fault.detail)))
        }
        n if n == MAX_FAULTS_RECORDED => faults.push((
            t,
            format!("more faults followed; only the first {MAX_FAULTS_RECORDED} are recorded"),
        )),
        _ => {}
    }
}

/// A rig-side frame counter: the header seq of everything the rig sends.
pub(super) struct Tx<'a> {
    pub(super) link: &'a mut dyn Link,
    pub(super) seq: u32,
}

impl Tx<'_> {
    pub(super) fn send(&mut self, message: Message) -> Result<u32, LinkError> {
        self.seq = self.seq.wrapping_add(1);
        self.link.send(&Frame::new(self.seq, message))?;
        Ok(self.seq)
    }
}

pub(super) fn handshake(tx: &mut Tx<'_>, hello: Hello) -> Result<FirmwareIdentity, RigError> {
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

pub(super) fn configure(tx: &mut Tx<'_>, cfg: wiprig_protocol::Configure) -> Result<(), RigError> {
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
pub(super) const MAX_CALIBRATION_S: f64 = 5.0;

/// The emulated robot and its surroundings for one run.
pub(super) struct Bench<'a> {
    pub(super) scenario: &'a ScenarioSpec,
    pub(super) plant: Plant,
    pub(super) params: wiprig_plant_emulator::Params,
    pub(super) script: DisturbanceScript,
    pub(super) sensors: Sensors,
    pub(super) ctx: SensorContext,
    pub(super) rate_hz: u32,
    pub(super) dt: f64,
    pub(super) steps: usize,
    pub(super) state: PlantState,
    pub(super) kin: Kinematics,
    /// sin/cos of `kin.theta` (= `state.theta`) from the last plant step: the sensors, the
    /// next step's first RK4 stage and the recorded true torque share it.
    pub(super) trig: Option<SinCos>,
    pub(super) faults: FaultInjector,
}

impl<'a> Bench<'a> {
    pub(super) fn new(spec: &'a CampaignSpec, index: usize) -> Result<Self, RigError> {
        let scenario = &spec.scenarios[index];
        let config = spec.plant.config()?;
        let params = config.params;
        let rate_hz = spec.timing.rate_hz;
        let script = scenario
            .disturbance
            .build()
            .map_err(|e| super::spec::SpecError {
                field: format!("scenarios[{index}].disturbance"),
                reason: e.to_string(),
            })?;
        let sensors =
            Sensors::new(spec.plant.sensors, spec.seed).map_err(|e| super::spec::SpecError {
                field: "plant.sensors".into(),
                reason: e.to_string(),
            })?;
        let ctx = SensorContext {
            n_gear: params.n,
            r_m: params.r,
            g_m_s2: params.g,
            sample_rate_hz: f64::from(rate_hz),
        };
        let [phi, phi_dot, theta, theta_dot] = scenario.x0;
        Ok(Self {
            scenario,
            plant: Plant::new(config),
            params,
            script,
            sensors,
            ctx,
            rate_hz,
            dt: 1.0 / f64::from(rate_hz),
            steps: (scenario.duration_s * f64::from(rate_hz)).round() as usize,
            state: PlantState {
                phi,
                phi_dot,
                theta,
                theta_dot,
                ..PlantState::default()
            },
            kin: Kinematics {
                phi,
                phi_dot,
                theta,
                theta_dot,
                ..Kinematics::default()
            },
            trig: None,
            faults: FaultInjector::new(&scenario.faults, spec.seed),
        })
    }

    /// Handshake, controller settings, start. Returns the DUT's identity.
    pub(super) fn start_dut(
        &self,
        spec: &CampaignSpec,
        tx: &mut Tx<'_>,
    ) -> Result<FirmwareIdentity, RigError> {
        let firmware = handshake(
            tx,
            hello_for(&spec.plant.sensors, self.params.n, self.rate_hz),
        )?;
        configure(
            tx,
            spec.controller
                .merged(&self.scenario.controller)
                .to_configure(),
        )?;
        // A long watchdog in lockstep: a slow host may take far longer than a period per step.
        let watchdog_ms = match spec.timing.mode {
            super::spec::TimingMode::Lockstep => u16::MAX,
            super::spec::TimingMode::Realtime => 0,
        };
        tx.send(Message::Command(Command::start(watchdog_ms)))?;
        Ok(firmware)
    }

    /// The sensor frame for the current plant state at run time `t`, sensor faults applied.
    pub(super) fn sensor_frame(&mut self, t: f64, rig_time_us: u64) -> SensorFrame {
        let trig = self.start_trig();
        let raw = self.sensors.sample_with(&self.kin, &self.ctx, Some(trig));
        let mut frame = SensorFrame {
            encoder_left: raw.enc_left,
            encoder_right: raw.enc_right,
            gyro: raw.gyro,
            accel_x: raw.acc_x,
            accel_z: raw.acc_z,
            rig_tick_us: rig_time_us as u32,
        };
        self.faults.sensors(t, &mut frame);
        frame
    }

    /// sin/cos of the current pitch (`kin.theta`), computed at most once per step.
    fn start_trig(&mut self) -> SinCos {
        let theta = self.kin.theta;
        let trig = match self.trig {
            Some(t) => t.for_angle(theta),
            None => SinCos::of(theta),
        };
        self.trig = Some(trig);
        trig
    }

    /// Link faults for run time `t`: sets the line noise and says whether to drop this frame.
    pub(super) fn link_faults(&mut self, t: f64, link: &mut dyn Link) -> bool {
        if self.faults.is_empty() {
            return false;
        }
        link.set_corruption(self.faults.link(t).0);
        self.faults.drop_frame(t)
    }

    /// Applies `held` over one period starting at run time `t`, records the sample.
    pub(super) fn advance(
        &mut self,
        t: f64,
        held: &ActuatorFrame,
        rec: &mut Recorder,
    ) -> Result<(), RigError> {
        let raw = self.script.push_at(t, self.params.d);
        let scale = self.scenario.push_scale;
        let push = Push {
            force_n: raw.force_n * scale,
            moment_nm: raw.moment_nm * scale,
        };
        // Transport delay faults decide which reply is applied now.
        let held = &self.faults.delay(t, *held);
        let volts = [held.motor_left_mv, held.motor_right_mv]
            .map(|mv| self.faults.actuator(t, f64::from(mv) / 1e3));
        let (kin, theta_now) = (self.kin, self.state.theta);
        let start = self.start_trig().for_angle(theta_now);
        // Without power the bridge is off: no torque and no back-EMF braking.
        let powered = !self.faults.power_lost(t);
        let input = Input {
            voltage_v: volts,
            push,
            amplifier_enabled: powered,
        };
        let step = self
            .plant
            .step_with(&mut self.state, self.dt, &input, Some(start))?;
        let theta_hat = f64::from(held.theta_hat_urad) / 1e6;
        let fd_hat = f64::from(held.fd_hat_mn) / 1e3;
        let applied = if powered {
            0.5 * (step.applied_voltage_v[0] + step.applied_voltage_v[1])
        } else {
            0.0
        };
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
            fell: self.state.fallen,
        };
        rec.record(&sample, self.params.d, start.cos);
        self.kin = step.kinematics;
        self.trig = Some(step.trig);
        Ok(())
    }
}

/// What a loop hands over at the end, besides the recorded samples.
pub(super) struct Outcome {
    pub(super) end: RunEnd,
    pub(super) timing: TimingMetrics,
    pub(super) firmware: FirmwareIdentity,
    pub(super) faults: Vec<(f64, String)>,
    pub(super) realtime: Option<RealtimeSetup>,
    pub(super) budget: Option<BudgetReport>,
}

/// Metrics (whole run and per criterion window) and the series, fed once per sample.
pub(super) struct Recorder {
    whole: MetricsAccumulator,
    windowed: Vec<(super::metrics::Window, MetricsAccumulator)>,
    series: Series,
    tap: TapState,
}

impl Recorder {
    pub(super) fn new(bench: &Bench<'_>, tap: RunTap) -> Self {
        let scenario = bench.scenario;
        let config = MetricsConfig {
            tilt_limit_deg: scenario.tilt_limit_deg,
            push_height_m: bench.params.d,
            sample_period_s: bench.dt,
            v_max: bench.params.V_max,
            staircase_steps: staircase_windows(&bench.script, scenario.duration_s),
            ..MetricsConfig::default()
        };
        let windowed = criteria::windows(&scenario.criteria)
            .into_iter()
            .map(|w| (w, MetricsAccumulator::with_window(config.clone(), w)))
            .collect();
        Self {
            whole: MetricsAccumulator::new(config),
            windowed,
            series: Series::with_capacity(bench.steps),
            tap: TapState::new(tap, bench.rate_hz),
        }
    }

    /// Whether the run's owner asked it to end now (checked once per period).
    pub(super) fn stop_requested(&self) -> bool {
        self.tap.stop_requested()
    }

    /// `cos_theta` is `cos(s.theta)`.
    fn record(&mut self, s: &Sample, d: f64, cos_theta: f64) {
        // The true and estimated torques once, for the series and every accumulator (whose
        // push height is `d`, see `new`).
        let td_true = torque_nm_cos(s.fd_true, d, cos_theta);
        let td_hat = torque_nm_cos(s.fd_hat, d, s.theta_hat.cos());
        self.whole.push_with_torques(s, td_true, td_hat);
        for (_, acc) in &mut self.windowed {
            acc.push_with_torques(s, td_true, td_hat);
        }
        let row = Row([
            s.t,
            s.phi,
            s.phi_dot,
            s.theta,
            s.theta_dot,
            s.theta_hat,
            s.fd_true,
            s.fd_hat,
            td_true,
            td_hat,
            s.voltage,
            s.phi_ref,
        ]);
        self.series.push(&row);
        self.tap.recorded(&row, self.series.columns());
    }

    /// Judges the run and assembles its result.
    pub(super) fn finish(
        self,
        spec: &CampaignSpec,
        bench: &Bench<'_>,
        outcome: Outcome,
    ) -> RunResult {
        let Outcome {
            end,
            timing,
            firmware,
            faults,
            realtime,
            budget,
        } = outcome;
        if self.tap.live_dropped > 0 || self.tap.chunks_deferred > 0 {
            // Nothing waited for a slow receiver; say what it cost (the stored series is whole
            // either way: a deferred chunk is written with the result).
            eprintln!(
                "wiprig: run of {}: {} live row(s) dropped, {} chunk(s) stored with the result instead of during the run",
                bench.scenario.name, self.tap.live_dropped, self.tap.chunks_deferred
            );
        }
        let metrics = self.whole.finish();
        let windows: Vec<_> = self
            .windowed
            .into_iter()
            .map(|(w, acc)| (w, acc.finish()))
            .collect();
        let verdicts =
            criteria::evaluate(&bench.scenario.criteria, &metrics, &windows, Some(&timing));
        let passed = matches!(end, RunEnd::Completed) && verdicts.iter().all(|v| v.passed);
        let invalid = budget.as_ref().and_then(|b| {
            let judged_anyway = b.budget.on_budget == OnBudget::Continue;
            b.breach
                .as_ref()
                .filter(|_| !judged_anyway)
                .map(|x| x.to_string())
        });
        RunResult {
            scenario: bench.scenario.name.clone(),
            seed: spec.seed,
            link: spec.link.to_string(),
            end,
            passed,
            metrics,
            criteria: verdicts,
            timing,
            firmware,
            faults,
            realtime,
            budget,
            invalid,
            host: None,
            series: self.series,
        }
    }
}

/// The staircase steps of a script as metric windows, clipped to the run: only the steps that
/// start within it are built (validation bounds how many, `spec::MAX_STEP_STATS`).
fn staircase_windows(script: &DisturbanceScript, duration_s: f64) -> Vec<StepWindow> {
    script
        .staircase_steps(duration_s)
        .into_iter()
        .map(|s| StepWindow {
            start_s: s.start_s,
            end_s: Some(s.end_s.unwrap_or(duration_s).min(duration_s)),
            true_force_n: s.force_n,
        })
        .collect()
}
