//! The loop's delay margin: how late the command may take effect, as a pure delay in periods,
//! with the discrete controller as the firmware runs it still stabilizing the ZOH plant.
//!
//! The controller is not `u = -K x` on the true state: the firmware estimates the state from
//! its sensors ([`crate::controller::Sensing`]), and two of its filters sit inside the loop.
//! The wheel rate is a difference quotient of the encoders through a first-order low-pass
//! (`rate_filter_tau_s`, 4 ms by default), and the pitch a complementary filter of gyro and
//! accelerometer (`complementary_tau_s`). The rate filter's lag costs most of the margin: with
//! it the reference loop tolerates between 4 and 5 periods at 1 kHz, without it (full state)
//! 38.9. So [`LoopFilters::of`] the firmware's settings is what predicts the rig, and
//! no filters (`None`) give the ideal full-state figure beside it.
//!
//! A delay of `tau = (d + f) T` (whole periods `d`, a fraction `0 <= f < 1`) means that over
//! period `k` the plant holds `u[k-d-1]` for the first `f T` and `u[k-d]` for the rest:
//!
//! ```text
//! x[k+1] = A_d x[k] + e^{A (1-f) T} G(f T) u[k-d-1] + G((1-f) T) u[k-d],  G(t) = int_0^t e^{As} ds B
//! ```
//!
//! With the filters' three states and the last `d + 1` commands as extra states this is one
//! linear map; the loop is stable exactly when its spectral radius is below 1. The margin is
//! the smallest delay at which it reaches 1, found on a grid of [`GRID`] periods and then by
//! bisection. [`simulate`] checks it another way: the continuous linear model integrated by
//! RK4 at a hundredth of a period, the filters run as the firmware's recurrences at each
//! sample, the command applied `tau` late as a held signal, no ZOH matrices at all.
//!
//! Linear and small-angle: the accelerometer is taken to read the pitch (its response to the
//! body's own acceleration enters through the complementary filter's slow branch only), and
//! quantization and the HFMC dead zone are left out (at rest the estimated push is inside the
//! dead zone, so HFMC does not act on the loop).

use super::DesignError;
use super::discretize::zoh;
use super::linalg::{col4, eigenvalues, mat4};
use nalgebra::{DMatrix, RowDVector};
use serde::Serialize;
use wiprig_plant_emulator::Linearization;

/// Step of the first scan, in periods.
pub const GRID: f64 = 0.05;
/// Bisection stops at this width, in periods.
pub const RESOLUTION: f64 = 1e-4;

/// The firmware's estimation filters inside the loop (time constants, s). Where a function
/// takes `Option<&LoopFilters>`, `None` feeds the true state back (the ideal full-state loop).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopFilters {
    /// Low-pass on the encoders' difference quotient (the wheel rate relative to the body).
    pub rate_filter_tau_s: f64,
    /// The complementary filter's time constant (gyro above `1/tau`, accelerometer below).
    pub complementary_tau_s: f64,
}

impl LoopFilters {
    /// The filters of a firmware configured with `sensing`.
    pub fn of(sensing: &crate::controller::SensingConfig) -> Self {
        Self {
            rate_filter_tau_s: sensing.rate_filter_tau_s,
            complementary_tau_s: sensing.complementary_tau_s,
        }
    }

    /// The per-sample gains the firmware computes from the time constants at period `t`:
    /// `(b, a)` with `rate += b (raw - rate)` and `theta = a (theta + T gyro) + (1 - a) acc`
    /// (`SensingCoefficients`: the same expressions).
    fn gains(&self, t: f64) -> (f64, f64) {
        (
            t / (self.rate_filter_tau_s + t),
            self.complementary_tau_s / (self.complementary_tau_s + t),
        )
    }
}

/// What [`delay_margin`] found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DelayMargin {
    /// The largest pure delay (periods) at which the loop is still stable; `None` when it is
    /// stable over the whole range searched (`up_to_periods`).
    pub periods: Option<f64>,
    /// The same in seconds.
    pub seconds: Option<f64>,
    pub up_to_periods: f64,
    /// Spectral radius without delay (the design's own loop, with the filters).
    pub spectral_radius_at_zero: f64,
    /// The filters the loop was modelled with (`None`: the true state fed back).
    pub filters: Option<LoopFilters>,
}

/// Columns of the loop's state before the delayed commands: the plant (4), then the filters'
/// wheel rate, previous relative wheel angle and pitch estimate.
const RATE: usize = 4;
const REL_PREV: usize = 5;
const PITCH: usize = 6;
const COMMANDS: usize = 7;

/// The closed loop's spectral radius with the command `tau` periods late.
pub fn spectral_radius(
    model: &Linearization,
    t: f64,
    k: &[f64; 4],
    filters: Option<&LoopFilters>,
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
    // State: x (4), the filters (3), then u[k-1], ..., u[k-d-1] (d + 1 slots).
    let n = COMMANDS + d + 1;
    let e = |i: usize| {
        let mut r = RowDVector::zeros(n);
        r[i] = 1.0;
        r
    };
    // The firmware's sample k, as linear functions of the state (`Sensing::update_with`); the
    // filter rows stay zero (a pole at 0, which no radius notices) without filters.
    let rel = e(0) - e(2);
    let (rate, pitch, y) = match filters {
        Some(filters) => {
            let (gain_rate, gain_pitch) = filters.gains(t);
            let rate = e(RATE) * (1.0 - gain_rate) + (&rel - e(REL_PREV)) * (gain_rate / t);
            let pitch = (e(PITCH) + e(3) * t) * gain_pitch + e(2) * (1.0 - gain_pitch);
            let y = [&rel + &pitch, &rate + e(3), pitch.clone(), e(3)];
            (rate, pitch, y)
        }
        None => (
            RowDVector::zeros(n),
            RowDVector::zeros(n),
            [e(0), e(1), e(2), e(3)],
        ),
    };
    let u: RowDVector<f64> = -(0..4).fold(RowDVector::zeros(n), |acc, i| acc + &y[i] * k[i]);
    // u[k-j]: for j = 0 the command just computed, for j >= 1 slot j.
    let command = |j: usize| {
        if j == 0 {
            u.clone()
        } else {
            e(COMMANDS + j - 1)
        }
    };
    let mut m = DMatrix::zeros(n, n);
    for i in 0..4 {
        let row = (0..4).fold(RowDVector::zeros(n), |acc, j| acc + e(j) * ad[(i, j)])
            + command(d) * late[(i, 0)]
            + command(d + 1) * early[(i, 0)];
        m.set_row(i, &row);
    }
    m.set_row(RATE, &rate);
    if filters.is_some() {
        m.set_row(REL_PREV, &rel);
    }
    m.set_row(PITCH, &pitch);
    // The newest slot takes u[k]; the others shift.
    m.set_row(COMMANDS, &u);
    for j in 1..=d {
        m.set_row(COMMANDS + j, &e(COMMANDS + j - 1));
    }
    Ok(eigenvalues(&m)?
        .iter()
        .map(|p| p.re.hypot(p.im))
        .fold(0.0, f64::max))
}

/// The delay margin of the gain `k` on the state `filters` estimate, on the ZOH model at
/// period `t`, searched up to `up_to` periods.
pub fn delay_margin(
    model: &Linearization,
    t: f64,
    k: &[f64; 4],
    filters: Option<&LoopFilters>,
    up_to: f64,
) -> Result<DelayMargin, DesignError> {
    let rho0 = spectral_radius(model, t, k, filters, 0.0)?;
    let stable = |tau: f64| spectral_radius(model, t, k, filters, tau).map(|r| r < 1.0);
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
        filters: filters.copied(),
    })
}

/// The continuous linear model from `x0` under `u[k] = -K y[k]`, `y` the state as `filters`
/// estimate it from samples of `x(kT)` (the firmware's recurrences, written out here), each
/// command taking effect `tau` periods after its sample, integrated by RK4 at `T / 100` for
/// `periods` periods.
/// Returns the growth of the response: the largest |x| over the last tenth of the run over
/// the largest over its second tenth (past the start's transient). Below 1 when the loop
/// settles, above when it diverges; near the margin the slowest mode is within a hair of the
/// unit circle, so the run must be long (thousands of periods) for the ratio to tell.
pub fn simulate(
    model: &Linearization,
    t: f64,
    k: &[f64; 4],
    filters: Option<&LoopFilters>,
    tau: f64,
    periods: usize,
) -> f64 {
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
    // The filters start where the true state is, as the firmware's do on a still robot.
    let (mut rate, mut rel_prev, mut pitch) = (x[1] - x[3], x[0] - x[2], x[2]);
    for step in 0..periods * SUB {
        if step % SUB == 0 {
            let y = match filters {
                Some(filters) => {
                    let (gain_rate, gain_pitch) = filters.gains(t);
                    let rel = x[0] - x[2];
                    rate += gain_rate * ((rel - rel_prev) / t - rate);
                    rel_prev = rel;
                    pitch = gain_pitch * (pitch + t * x[3]) + (1.0 - gain_pitch) * x[2];
                    [rel + pitch, rate + x[3], pitch, x[3]]
                }
                None => x,
            };
            commands.push(-(0..4).map(|j| k[j] * y[j]).sum::<f64>());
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
