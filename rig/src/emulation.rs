//! The emulated robot and its surroundings for one run: plant, sensors, disturbance script and
//! injected faults, stepped by one period at a time with explicit time (the loops own the
//! clock).

use super::dut::{Tx, configure, handshake, hello_for};
use super::faults::FaultInjector;
use super::link::Link;
use super::metrics::Sample;
use super::recorder::Recorder;
use super::result::{FirmwareIdentity, RigError};
use super::spec::{CampaignSpec, ScenarioSpec};
use wiprig_plant_emulator::{
    DisturbanceScript, Input, Kinematics, Plant, PlantState, Push, SensorContext, Sensors, SinCos,
};
use wiprig_protocol::{ActuatorFrame, Command, Message, SensorFrame, StatusFlags};

/// Samples the DUT may spend calibrating before the rig gives up.
pub(crate) const MAX_CALIBRATION_S: f64 = 5.0;

/// The emulated robot and its surroundings for one run.
pub(crate) struct Emulation<'a> {
    pub(crate) scenario: &'a ScenarioSpec,
    pub(crate) plant: Plant,
    pub(crate) params: wiprig_plant_emulator::Params,
    pub(crate) script: DisturbanceScript,
    pub(crate) sensors: Sensors,
    pub(crate) ctx: SensorContext,
    pub(crate) rate_hz: u32,
    pub(crate) dt: f64,
    pub(crate) steps: usize,
    pub(crate) state: PlantState,
    pub(crate) kin: Kinematics,
    /// sin/cos of `kin.theta` (= `state.theta`) from the last plant step: the sensors, the
    /// next step's first RK4 stage and the recorded true torque share it.
    pub(crate) trig: Option<SinCos>,
    pub(crate) faults: FaultInjector,
}

impl<'a> Emulation<'a> {
    pub(crate) fn new(spec: &'a CampaignSpec, index: usize) -> Result<Self, RigError> {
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
    pub(crate) fn start_dut(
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
    pub(crate) fn sensor_frame(&mut self, t: f64, rig_time_us: u64) -> SensorFrame {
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
    pub(crate) fn link_faults(&mut self, t: f64, link: &mut dyn Link) -> bool {
        if self.faults.is_empty() {
            return false;
        }
        link.set_corruption(self.faults.link(t).0);
        self.faults.drop_frame(t)
    }

    /// Applies `held` over one period starting at run time `t`, records the sample.
    pub(crate) fn advance(
        &mut self,
        t: f64,
        held: &ActuatorFrame,
        rec: &mut Recorder<'_>,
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
