//! The controller core: what the DSP does once per sample, stepped with the decoded sensor
//! frame. No allocation, no clock (the sample period is configuration), no I/O: the session
//! layer feeds it and ships its output.
//!
//! Order within a sample k (lockstep or free-running alike):
//! 1. sensing: raw counts -> x_hat[k] = [phi, phi', theta, theta'];
//! 2. observer: F_hat[k] = z[k] + L x_hat[k];
//! 3. HFMC: phi_ref[k] = phi_ref[k-1] + H deadzone(F_hat[k]) T;
//! 4. LQR: u[k] = sat(-K (x_hat[k] - [phi_ref[k], 0, 0, 0]));
//! 5. observer advance with the *applied* u[k] (saturation included: feeding the unsaturated
//!    command would read the missing torque as a push).

pub mod hfmc;
pub mod observer;
pub mod sensing;

pub use hfmc::{Hfmc, HfmcConfig, dead_zone};
pub use observer::{Observer, ObserverBasis, ObserverChoice, ObserverCoefficients};
pub use sensing::{RawSample, Sensing, SensingCoefficients, SensingConfig, StateEstimate};

/// Everything the controller needs; built by the design tools (host) or from a generated C
/// header's values (DSP).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Sample rate (Hz); the period T = 1 / rate is used by every filter.
    pub sample_rate_hz: f64,
    /// State feedback gain on [phi - phi_ref, phi', theta, theta'] (V per rad, V s per rad).
    pub k: [f64; 4],
    /// Battery voltage: the command saturates at +-v_max.
    pub v_max: f64,
    /// Height of the push point above the axle (m), for T_d_hat = F_hat d cos(theta_hat).
    pub push_height_m: f64,
    pub sensing: SensingConfig,
    pub observer: ObserverCoefficients,
    pub hfmc: HfmcConfig,
}

/// What one sample produced: the command and the telemetry the rig records.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlOutput {
    /// Voltage to apply (both motors), saturated.
    pub voltage_v: f64,
    /// The unsaturated command exceeded +-v_max.
    pub saturated: bool,
    /// Estimated push F_hat (N, positive toward -x).
    pub fd_hat_n: f64,
    /// Estimated disturbance torque about the axle, F_hat d cos(theta_hat) (N m).
    pub td_hat_nm: f64,
    /// The state estimate.
    pub x_hat: [f64; 4],
    pub phi_ref: f64,
    pub calibrating: bool,
    pub hfmc_active: bool,
}

/// The controller with its filter states.
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    /// Sample period and sensing constants of `config`, computed once.
    dt: f64,
    sensing_k: SensingCoefficients,
    sensing: Sensing,
    observer: Observer,
    hfmc: Hfmc,
}

impl Controller {
    pub fn new(config: ControllerConfig) -> Self {
        let dt = 1.0 / config.sample_rate_hz;
        Self {
            dt,
            sensing_k: SensingCoefficients::new(&config.sensing, dt),
            config,
            sensing: Sensing::default(),
            observer: Observer::default(),
            hfmc: Hfmc::default(),
        }
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Replaces the configuration (only between runs: the filter states are reset).
    pub fn set_config(&mut self, config: ControllerConfig) {
        self.config = config;
        self.dt = 1.0 / config.sample_rate_hz;
        self.sensing_k = SensingCoefficients::new(&config.sensing, self.dt);
        self.reset();
    }

    /// Back to the state at power-up: filters, observer, reference and bias estimate.
    pub fn reset(&mut self) {
        self.sensing.reset();
        self.observer.reset();
        self.hfmc.reset();
    }

    /// One sample.
    pub fn step(&mut self, raw: &RawSample) -> ControlOutput {
        let cfg = &self.config;
        let dt = self.dt;
        let est = self.sensing.update_with(&cfg.sensing, &self.sensing_k, raw);
        let y = est.x;
        let fd_hat = self.observer.estimate(&cfg.observer, &y);
        let phi_ref = self.hfmc.update(&cfg.hfmc, fd_hat, dt);
        let e = [y[0] - phi_ref, y[1], y[2], y[3]];
        let u = -(cfg.k[0] * e[0] + cfg.k[1] * e[1] + cfg.k[2] * e[2] + cfg.k[3] * e[3]);
        let voltage = if u.is_nan() {
            0.0
        } else {
            u.clamp(-cfg.v_max, cfg.v_max)
        };
        self.observer.advance(&cfg.observer, &y, voltage);
        ControlOutput {
            voltage_v: voltage,
            saturated: voltage != u,
            fd_hat_n: fd_hat,
            // y[2] is the sensing's theta: its cos is cached for the next sample's use.
            td_hat_nm: fd_hat * cfg.push_height_m * self.sensing.sin_cos_theta().1,
            x_hat: y,
            phi_ref,
            calibrating: est.calibrating,
            hfmc_active: Hfmc::active(&cfg.hfmc, fd_hat),
        }
    }
}
