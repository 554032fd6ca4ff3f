//! The reference Rust firmware build: the design tools' gains wired into a [`Session`]. This is
//! what the `wiprig-firmware` binary and the rig's in-process links run.

use crate::controller::{HfmcConfig, ObserverChoice, SensingConfig};
use crate::design::{DesignError, DesignSpec, design, observer_basis};
use crate::session::{FirmwareSpec, GainSchedule, Session, Settings};
use wiprig_plant_emulator::{Linearization, Params};
use wiprig_protocol::{FirmwareName, FirmwareVersion};

/// The name this build reports in `HelloAck`.
pub const FIRMWARE_NAME: &[u8] = b"wiprig-rs";

/// The version this build reports, from Cargo.
pub fn firmware_version() -> FirmwareVersion {
    let num = |s: &str| s.parse::<u16>().unwrap_or(0);
    FirmwareVersion {
        major: num(env!("CARGO_PKG_VERSION_MAJOR")) as u8,
        minor: num(env!("CARGO_PKG_VERSION_MINOR")) as u8,
        patch: num(env!("CARGO_PKG_VERSION_PATCH")),
    }
}

/// Discrete LQR designed at whatever rate the rig announces (the design takes milliseconds,
/// once per handshake), so the gain always matches the sample period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignedGains {
    pub params: Params,
    pub spec: DesignSpec,
}

impl GainSchedule for DesignedGains {
    fn gains_for_rate(&self, rate_hz: u32) -> Option<[f64; 4]> {
        let spec = DesignSpec {
            rate_hz: f64::from(rate_hz),
            ..self.spec
        };
        design(&self.params, &spec).ok().map(|d| d.k_d)
    }
}

/// Firmware options a build (or the binary's command line) chooses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BuildOptions {
    pub design: DesignSpec,
    pub hfmc: HfmcConfig,
    pub sensing: SensingConfig,
}

/// The firmware description for `params` (the model the controller was designed on; the rig
/// may emulate another robot to test robustness).
pub fn firmware_spec(params: &Params, opts: &BuildOptions) -> Result<FirmwareSpec, DesignError> {
    // Fails early on a bad design instead of at the first handshake.
    design(params, &opts.design)?;
    let lin = Linearization::analytic(params);
    let basis = |c| observer_basis(params, &lin, c);
    Ok(FirmwareSpec {
        name: FirmwareName::new(FIRMWARE_NAME),
        version: firmware_version(),
        v_max: params.V_max,
        push_height_m: params.d,
        observers: [
            basis(ObserverChoice::Moment)?,
            basis(ObserverChoice::MinNorm)?,
            basis(ObserverChoice::WheelRow)?,
        ],
        sensing: SensingConfig {
            wheel_radius_m: params.r,
            ..opts.sensing
        },
        defaults: Settings {
            hfmc: opts.hfmc,
            observer: opts.design.observer_gain,
            observer_pole: opts.design.observer_pole,
        },
    })
}

/// A ready session of the reference firmware.
pub fn session(
    params: &Params,
    opts: &BuildOptions,
) -> Result<Session<DesignedGains>, DesignError> {
    let spec = firmware_spec(params, opts)?;
    Ok(Session::new(
        spec,
        DesignedGains {
            params: *params,
            spec: opts.design,
        },
    ))
}
