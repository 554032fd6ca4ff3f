//! Quick checks of a gain against the reference figures (docs/model.md, "Figures this set
//! gives"): the static response to a weight hung at d, and the nonlinear response to a
//! half-sine push with ideal state feedback. These are design aids for choosing Q and R, not the
//! rig: no sensors, no observer, no HFMC, no protocol.

use super::DesignError;
use serde::Serialize;
use wiprig_plant_emulator::{Input, Params, Plant, PlantConfig, PlantState, Push};

/// Linearized static equilibrium under a constant force F_d at height d with u = -K x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SteadyState {
    /// Wheel angle (rad).
    pub phi: f64,
    /// Pitch (rad).
    pub theta: f64,
    /// Motor voltage (V).
    pub voltage: f64,
}

/// At rest the rates vanish, so the wheel row gives alpha V = F_d r, the pitch row
/// M g l theta = F_d d + alpha V = F_d (d + r), and V = -K x fixes
/// phi = -(V + K_theta theta) / K_phi. Without integral action this phi offset is what a weight
/// costs in position (reference: about -0.70 rad per 0.5 kg at d).
pub fn steady_state_under_push(
    params: &Params,
    k: &[f64; 4],
    f_d: f64,
) -> Result<SteadyState, DesignError> {
    let c = params.coefficients();
    if !(k[0].is_finite() && k[0] != 0.0) {
        return Err(DesignError::InvalidSpec(
            "K_phi = 0: the wheel position has no equilibrium under a push".into(),
        ));
    }
    let voltage = f_d * params.r / c.alpha;
    let theta = f_d * (params.d + params.r) / c.mgl;
    let phi = -(voltage + k[2] * theta) / k[0];
    Ok(SteadyState {
        phi,
        theta,
        voltage,
    })
}

/// What a push did to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PushResponse {
    /// Largest |theta| (rad) and when it happened (s).
    pub peak_pitch_rad: f64,
    pub peak_pitch_deg: f64,
    pub peak_pitch_time_s: f64,
    /// Most negative and most positive phi (rad) and phi at the end.
    pub min_phi_rad: f64,
    pub max_phi_rad: f64,
    pub final_phi_rad: f64,
    pub max_abs_voltage_v: f64,
    /// Fraction of steps whose command was clipped at +-V_max.
    pub saturation_fraction: f64,
    /// The body touched the floor.
    pub fell: bool,
}

/// Closed-loop response of the nonlinear plant to a half-sine push `amplitude_n sin(pi t / D)`
/// (paper convention: positive toward -x) at height d for `duration_s` = D, under
/// u = -K x with the true state, voltage saturated at +-V_max by the plant, control and plant
/// both at period `dt_s` (the command and the push are held over each step). Runs `t_end_s`.
pub fn half_sine_push_response(
    params: &Params,
    k: &[f64; 4],
    amplitude_n: f64,
    duration_s: f64,
    t_end_s: f64,
    dt_s: f64,
) -> Result<PushResponse, DesignError> {
    if !(dt_s.is_finite() && dt_s > 0.0 && t_end_s.is_finite() && t_end_s > 0.0) {
        return Err(DesignError::InvalidSpec(format!(
            "need dt > 0 and t_end > 0, got dt = {dt_s}, t_end = {t_end_s}"
        )));
    }
    let plant = Plant::new(PlantConfig::new(*params));
    let mut s = PlantState::default();
    let steps = (t_end_s / dt_s).round() as usize;
    let mut out = PushResponse {
        peak_pitch_rad: 0.0,
        peak_pitch_deg: 0.0,
        peak_pitch_time_s: 0.0,
        min_phi_rad: 0.0,
        max_phi_rad: 0.0,
        final_phi_rad: 0.0,
        max_abs_voltage_v: 0.0,
        saturation_fraction: 0.0,
        fell: false,
    };
    let mut saturated = 0usize;
    for i in 0..steps {
        let t = i as f64 * dt_s;
        let f = if t < duration_s {
            amplitude_n * (core::f64::consts::PI * t / duration_s).sin()
        } else {
            0.0
        };
        let x = s.x();
        let v = -(0..4).map(|j| k[j] * x[j]).sum::<f64>();
        let input = Input {
            voltage_v: [v, v],
            push: Push::at_height(f, params.d),
            amplifier_enabled: true,
        };
        let step = plant.step(&mut s, dt_s, &input)?;
        saturated += usize::from(step.saturated);
        out.max_abs_voltage_v = out.max_abs_voltage_v.max(step.applied_voltage_v[0].abs());
        if s.theta.abs() > out.peak_pitch_rad {
            out.peak_pitch_rad = s.theta.abs();
            out.peak_pitch_time_s = s.t;
        }
        out.min_phi_rad = out.min_phi_rad.min(s.phi);
        out.max_phi_rad = out.max_phi_rad.max(s.phi);
    }
    out.peak_pitch_deg = out.peak_pitch_rad.to_degrees();
    out.final_phi_rad = s.phi;
    out.saturation_fraction = saturated as f64 / steps.max(1) as f64;
    out.fell = s.fallen;
    Ok(out)
}
