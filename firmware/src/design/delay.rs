//! The loop's delay margin: how late the command may take effect, as a pure delay in periods,
//! with the discrete controller `u[k] = -K_d x[k]` still stabilizing the ZOH plant.
//!
//! A delay of `tau = (d + f) T` (whole periods `d`, a fraction `0 <= f < 1`) means that over
//! period `k` the plant holds `u[k-d-1]` for the first `f T` and `u[k-d]` for the rest:
//!
//! ```text
//! x[k+1] = A_d x[k] + e^{A (1-f) T} G(f T) u[k-d-1] + G((1-f) T) u[k-d],  G(t) = int_0^t e^{As} ds B
//! ```
//!
//! With the last `d + 1` commands as extra states this is one linear map; the loop is stable
//! exactly when its spectral radius is below 1. The margin is the smallest delay at which it
//! reaches 1, found on a grid of [`GRID`] periods and then by bisection. [`simulate`] checks it
//! another way: the continuous linear model integrated by RK4 at a hundredth of a period, the
//! command applied `tau` late as a held signal, no ZOH matrices at all.

use super::DesignError;
use super::discretize::zoh;
use super::linalg::{col4, eigenvalues, mat4};
use nalgebra::DMatrix;
use serde::Serialize;
use wiprig_plant_emulator::Linearization;

/// Step of the first scan, in periods.
pub const GRID: f64 = 0.05;
/// Bisection stops at this width, in periods.
pub const RESOLUTION: f64 = 1e-4;

/// What [`delay_margin`] found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DelayMargin {
    /// The largest pure delay (periods) at which the loop is still stable; `None` when it is
    /// stable over the whole range searched (`up_to_periods`).
    pub periods: Option<f64>,
    /// The same in seconds.
    pub seconds: Option<f64>,
    pub up_to_periods: f64,
    /// Spectral radius without delay (the design's own loop).
    pub spectral_radius_at_zero: f64,
}

/// The closed loop's spectral radius with the command `tau` periods late.
pub fn spectral_radius(
    model: &Linearization,
    t: f64,
    k: &[f64; 4],
    tau: f64,
) -> Result<f64, DesignError> {
    if !(tau.is_finite() && tau >= 0.0) {
        return Err(DesignError::InvalidSpec(format!(
            "delay must be finite and >= 0 periods, got {tau}"
        )));
    }
    let d = tau.floor() as usize;
    let f = tau - d as f64;
    let (a, b) = (mat4(&model.a), col4(&model.b));
    let (ad, _) = zoh(&a, &b, t)?;
    // G(s) = int_0^s e^{A r} dr B; at s = 0 it is 0.
    let gamma = |s: f64| -> Result<DMatrix<f64>, DesignError> {
        if s <= 0.0 {
            Ok(DMatrix::zeros(4, 1))
        } else {
            Ok(zoh(&a, &b, s)?.1)
        }
    };
    let late = gamma((1.0 - f) * t)?;
    let early = if f > 0.0 {
        let (e_rest, _) = zoh(&a, &b, (1.0 - f) * t)?;
        e_rest * gamma(f * t)?
    } else {
        DMatrix::zeros(4, 1)
    };
    // State: x (4), then u[k-1], ..., u[k-d-1] (d + 1 slots).
    let n = 4 + d + 1;
    let mut m = DMatrix::zeros(n, n);
    m.view_mut((0, 0), (4, 4)).copy_from(&ad);
    let kx = DMatrix::from_row_slice(1, 4, &k.map(|v| -v));
    // u[k-j] for j = 0 is -K x; for j >= 1 it is slot j (column 4 + j - 1).
    let mut add_input = |j: usize, g: &DMatrix<f64>| {
        if j == 0 {
            let gk = g * &kx;
            let mut block = m.view_mut((0, 0), (4, 4));
            block += gk;
        } else {
            let mut col = m.view_mut((0, 4 + j - 1), (4, 1));
            col += g;
        }
    };
    add_input(d, &late);
    add_input(d + 1, &early);
    // The newest slot takes u[k] = -K x; the others shift.
    m.view_mut((4, 0), (1, 4)).copy_from(&kx);
    for j in 1..=d {
        m[(4 + j, 4 + j - 1)] = 1.0;
    }
    Ok(eigenvalues(&m)?
        .iter()
        .map(|p| p.re.hypot(p.im))
        .fold(0.0, f64::max))
}

/// The delay margin of `u = -K x` on the ZOH model at period `t`, searched up to `up_to`
/// periods.
pub fn delay_margin(
    model: &Linearization,
    t: f64,
    k: &[f64; 4],
    up_to: f64,
) -> Result<DelayMargin, DesignError> {
    let rho0 = spectral_radius(model, t, k, 0.0)?;
    let stable = |tau: f64| spectral_radius(model, t, k, tau).map(|r| r < 1.0);
    let mut periods = None;
    if rho0 < 1.0 {
        let mut lo = 0.0;
        let mut tau = GRID;
        while tau <= up_to + 1e-12 {
            if !stable(tau)? {
                let mut hi = tau;
                while hi - lo > RESOLUTION {
                    let mid = 0.5 * (lo + hi);
                    if stable(mid)? {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                periods = Some(lo);
                break;
            }
            lo = tau;
            tau += GRID;
        }
    } else {
        periods = Some(0.0);
    }
    Ok(DelayMargin {
        periods,
        seconds: periods.map(|p| p * t),
        up_to_periods: up_to,
        spectral_radius_at_zero: rho0,
    })
}

/// The continuous linear model from `x0` under `u[k] = -K x(kT)`, each command taking effect
/// `tau` periods after its sample, integrated by RK4 at `T / 100` for `periods` periods.
/// Returns the growth of the response: the largest |x| over the last tenth of the run over
/// the largest over its second tenth (past the start's transient). Below 1 when the loop
/// settles, above when it diverges; near the margin the slowest mode is within a hair of the
/// unit circle, so the run must be long (thousands of periods) for the ratio to tell.
pub fn simulate(model: &Linearization, t: f64, k: &[f64; 4], tau: f64, periods: usize) -> f64 {
    const SUB: usize = 100;
    let h = t / SUB as f64;
    let x0 = [0.0, 0.0, 0.02, 0.0];
    let norm = |x: &[f64; 4]| x.iter().map(|v| v * v).sum::<f64>().sqrt();
    debug_assert!(norm(&x0) > 0.0);
    let f = |x: &[f64; 4], u: f64| -> [f64; 4] {
        core::array::from_fn(|i| (0..4).map(|j| model.a[i][j] * x[j]).sum::<f64>() + model.b[i] * u)
    };
    let mut x = x0;
    let mut commands: Vec<f64> = Vec::with_capacity(periods + 1);
    let (mut early, mut tail): (f64, f64) = (0.0, 0.0);
    let delay_sub = (tau * SUB as f64).round() as usize;
    for step in 0..periods * SUB {
        if step % SUB == 0 {
            commands.push(-(0..4).map(|j| k[j] * x[j]).sum::<f64>());
        }
        // The command in effect: the one sampled `tau` earlier (0 before the first arrives).
        let u = step
            .checked_sub(delay_sub)
            .map_or(0.0, |s| commands.get(s / SUB).copied().unwrap_or(0.0));
        let k1 = f(&x, u);
        let k2 = f(&core::array::from_fn(|i| x[i] + 0.5 * h * k1[i]), u);
        let k3 = f(&core::array::from_fn(|i| x[i] + 0.5 * h * k2[i]), u);
        let k4 = f(&core::array::from_fn(|i| x[i] + h * k3[i]), u);
        x = core::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        if !x.iter().all(|v| v.is_finite()) {
            return f64::INFINITY;
        }
        let tenth = step * 10 / (periods * SUB);
        if tenth == 1 {
            early = early.max(norm(&x));
        } else if tenth == 9 {
            tail = tail.max(norm(&x));
        }
    }
    tail / early.max(f64::MIN_POSITIVE)
}
