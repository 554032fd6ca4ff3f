//! Gains of the reduced-order disturbance observer (docs/model.md, "Reduced-order
//! disturbance observer") and their exact discretization for the firmware.
//!
//! The measured part is x_a = y = [phi, phi', theta, theta'], the estimated part x_b = F_d with
//! F_d' = 0 and A_ab = W. The Gopinath observer
//!
//! ```text
//! z'    = -L W z - (L W L + L A) y - L B u
//! F_hat = z + L y
//! ```
//!
//! has error dynamics e' = -L W e, so any 1 x 4 L with L W = p puts the pole at -p. The choice
//! of L among them decides what the estimate is sensitive to.
//!
//! # Sensitivities (exact, from the observer equations)
//!
//! Differentiating F_hat = z + L y_m with a measurement y_m = y + dy (constant bias dy) and an
//! observer input u_m = u + du (constant voltage error du), and using y' = A y + B u + W F_d:
//!
//! ```text
//! F_hat' = -p (F_hat - F_d) - L A dy - L B du
//! =>  steady state:  F_hat - F_d = -(L A dy + L B du) / p,       p = L W
//! ```
//!
//! So the estimate shifts by `-L B / (L W)` newton per volt of voltage error and by
//! `-(L A e_theta) / (L W)` newton per radian of pitch bias. White per-sample measurement noise
//! reaches F_hat unfiltered through the `L y` term, whose standard deviation is
//! `sqrt(sum L_i^2 sigma_i^2)`. These reproduce the reference table's columns and are the
//! independent check that the three L formulas are the table's (see `tests/suite/design.rs`).
//!
//! # The three choices
//!
//! All three are exact, not approximate: with E0 the mass matrix at theta = 0 and the force
//! input column `f = [-r, -d]'` of the linearized equations, the acceleration rows of W are
//! `E0^-1 f`. An L built from a row combination `c' E0` (acting on the rate entries
//! [phi', theta'] of y) therefore gives `L W = c' E0 E0^-1 f = c' f`, independent of every
//! inertia, so the scaling that makes L W = p is known in closed form. The code still divides
//! by the computed L W (a factor 1 to within ~1e-16) so the placed pole is exact to rounding
//! even for a W that came from elsewhere (e.g. finite differences).
//!
//! - `moment` (default): `c = [1, 1]`, `L = -(p / (r + d)) [0, E11 + E12, 0, E12 + E22]`. Adding
//!   the wheel and pitch equations cancels the motor torque `alpha V` and the damping `beta w`
//!   (they act between wheel and body), leaving `(E11 + E12) phi'' + (E12 + E22) theta'' =
//!   M g l theta - (r + d) F_d`: L y is the angular momentum about the wheel contact point.
//!   Hence 0 N per V (K_t, R_m, b_m, back-EMF drop out), but gravity stays: M g l / (r + d)
//!   newton per radian of pitch bias (1.61 N/deg for the reference).
//! - `wheel-row`: `c = [1, 0]`, `L = -(p / r) [0, E11, 0, E12]`, the wheel equation alone
//!   (L proportional to the first row of E0; found by matching the table: it reproduces
//!   [0, -119.8, 0, -133.87] at p = 20 to all printed digits, and its zero pitch-bias column,
//!   since the wheel row has no gravity term). It carries the whole motor model: +130.7 N/V.
//! - `min-norm`: `L = p W' / (W' W)`, the smallest L (2-norm) with L W = p, hence the lowest
//!   noise; W is dominated by its theta'' entry, so this is essentially the pitch row.

use super::DesignError;
use super::discretize::DiscreteLinearization;
use serde::{Deserialize, Serialize};
use wiprig_plant_emulator::{Linearization, Params};

pub use crate::controller::{ObserverBasis, ObserverChoice, ObserverCoefficients};

impl core::str::FromStr for ObserverChoice {
    type Err = DesignError;
    fn from_str(s: &str) -> Result<Self, DesignError> {
        Self::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| {
                DesignError::InvalidSpec(format!(
                    "unknown observer gain `{s}` (known: moment, min-norm, wheel-row)"
                ))
            })
    }
}

/// The observer gain L (1 x 4, acting on y = [phi, phi', theta, theta']) placing the error pole
/// at -`pole` (rad/s, > 0). `lin` must be the linearization of `params`.
pub fn observer_gain(
    params: &Params,
    lin: &Linearization,
    choice: ObserverChoice,
    pole: f64,
) -> Result<[f64; 4], DesignError> {
    if !(pole.is_finite() && pole > 0.0) {
        return Err(DesignError::InvalidSpec(format!(
            "observer pole must be finite and > 0 rad/s, got {pole}"
        )));
    }
    let c = params.coefficients();
    let w = lin.w;
    let raw = match choice {
        ObserverChoice::Moment => {
            let s = -pole / (params.r + params.d);
            [0.0, s * (c.e11 + c.e12_0), 0.0, s * (c.e12_0 + c.e22)]
        }
        ObserverChoice::WheelRow => {
            let s = -pole / params.r;
            [0.0, s * c.e11, 0.0, s * c.e12_0]
        }
        ObserverChoice::MinNorm => {
            let ww: f64 = w.iter().map(|v| v * v).sum();
            if ww == 0.0 || !ww.is_finite() {
                return Err(DesignError::InvalidSpec(
                    "W is zero: the push is not observable".into(),
                ));
            }
            core::array::from_fn(|i| pole * w[i] / ww)
        }
    };
    let lw = dot(&raw, &w);
    if !(lw.is_finite() && lw.abs() > 1e-300) {
        return Err(DesignError::InvalidSpec(format!(
            "observer gain has L W = {lw}: the push is not observable through this choice"
        )));
    }
    // Exact by construction (module docs); this only removes rounding.
    let scale = pole / lw;
    Ok(core::array::from_fn(|i| raw[i] * scale))
}

/// How the estimate responds to sensor noise and model errors (module docs for the formulas).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sensitivities {
    /// Standard deviation (N) of the `L y` term for white per-sample noise of the standard
    /// deviations in `noise_sigma` on y.
    pub noise_std_n: f64,
    /// The noise assumed for `noise_std_n`: standard deviations of [phi, phi', theta, theta'].
    pub noise_sigma: [f64; 4],
    /// Steady shift of the estimate (N) per volt of error in the voltage fed to the observer.
    pub n_per_volt: f64,
    /// Steady shift of the estimate (N) per degree of pitch-measurement bias.
    pub n_per_deg_pitch_bias: f64,
}

impl Sensitivities {
    /// The reference table's noise: sigma(phi') = 0.1 rad/s, sigma(theta') = 0.02 rad/s.
    pub const TABLE_SIGMA: [f64; 4] = [0.0, 0.1, 0.0, 0.02];

    pub fn new(lin: &Linearization, l: &[f64; 4], noise_sigma: [f64; 4]) -> Self {
        let lw = dot(l, &lin.w);
        let la_theta: f64 = (0..4).map(|i| l[i] * lin.a[i][2]).sum();
        Self {
            noise_std_n: (0..4)
                .map(|i| (l[i] * noise_sigma[i]).powi(2))
                .sum::<f64>()
                .sqrt(),
            noise_sigma,
            n_per_volt: -cancelled_dot(l, &lin.b) / lw,
            n_per_deg_pitch_bias: -la_theta / lw * core::f64::consts::PI / 180.0,
        }
    }
}

// Design-side constructors of the firmware's coefficients. The sampled form:
// The observer as the firmware runs it: only multiply-adds per sample.
//
// ```text
// z[k+1]   = a_z z[k] + g_y . y[k] + g_u u[k]
// F_hat[k] = z[k] + l . y[k]
// ```
//
// The scalar z dynamics z' = -p z + v(t), v = -(L W L + L A) y - L B u, are discretized
// exactly for y and u held over the period (ZOH, as the DSP samples them):
// `a_z = exp(-p T)`, `g_y = (1 - a_z) / p * (-(p L + L A))`, `g_u = (1 - a_z) / p * (-L B)`.
// So the estimation error decays by exactly `a_z` per step whenever y is constant over each
// period (at rest, or in steady state). In a transient y moves within the period, which the
// hold ignores: O(T^2) per step, O(T) accumulated over the observer's ~1/(pT)-step memory. For
// a 10 N step push at 1 kHz the error departs from `a_z^k` by at most 0.08 N (moment), 0.29 N
// (min-norm) and 0.32 N (wheel-row), ten times less at 10 kHz (`tests/suite/design.rs`).
//
// [`ObserverCoefficients::exact_for_zoh_plant`] is the alternative that is exact for the
// sampled plant instead (same firmware arithmetic, error exactly `a_z^k` for held inputs).
// [`super::design`] uses [`ObserverCoefficients::new`]: it keeps `g_u = -(1 - a_z)/p L B`
// exactly 0 for the moment gain, the property that gain is chosen for (the alternative leaves
// ~2e-4 N/V at 1 kHz: negligible, but not zero). `u` must be the *applied* (saturated) voltage.
impl ObserverCoefficients {
    /// Discretizes the observer with gain `l` (L W must be `pole`) at period `t`.
    pub fn new(
        lin: &Linearization,
        l: [f64; 4],
        pole: f64,
        choice: ObserverChoice,
        t: f64,
    ) -> Result<Self, DesignError> {
        if !(t.is_finite() && t > 0.0) {
            return Err(DesignError::InvalidSpec(format!(
                "sample period must be finite and > 0, got {t}"
            )));
        }
        let lw = dot(&l, &lin.w);
        let off = (lw - pole).abs();
        if off.is_nan() || off > 1e-9 * pole {
            return Err(DesignError::InvalidSpec(format!(
                "observer gain has L W = {lw}, not the pole {pole}"
            )));
        }
        let a_z = (-pole * t).exp();
        // (1 - e^{-pT}) / p without cancellation for small p T.
        let h = -(-pole * t).exp_m1() / pole;
        let la: [f64; 4] = core::array::from_fn(|j| (0..4).map(|i| l[i] * lin.a[i][j]).sum());
        Ok(Self {
            l,
            a_z,
            g_y: core::array::from_fn(|j| 0.0 - h * (pole * l[j] + la[j])),
            g_u: 0.0 - h * cancelled_dot(&l, &lin.b),
            pole,
            choice,
            t,
        })
    }

    /// The observer that is exact for the ZOH model `disc` (`x[k+1] = A_d x + B_d u + W_d F_d`):
    /// with `l_d = l (1 - a_z) / (l W_d)` (the direction of `l`, rescaled by ~1 - pT/2),
    /// `g_y = l_d (a_z I - A_d)` and `g_u = -l_d B_d`, the update reads
    /// `F_hat[k+1] = a_z F_hat[k] + l_d (y[k+1] - A_d y[k] - B_d u[k])`, so the error is exactly
    /// `e[k+1] = a_z e[k]` whenever u and F_d are held over the period, in transients too.
    pub fn exact_for_zoh_plant(
        disc: &DiscreteLinearization,
        l: [f64; 4],
        pole: f64,
        choice: ObserverChoice,
    ) -> Result<Self, DesignError> {
        if !(pole.is_finite() && pole > 0.0) {
            return Err(DesignError::InvalidSpec(format!(
                "observer pole must be finite and > 0 rad/s, got {pole}"
            )));
        }
        let a_z = (-pole * disc.t).exp();
        let lw = dot(&l, &disc.w_d);
        if !(lw.is_finite() && lw.abs() > 1e-300) {
            return Err(DesignError::InvalidSpec(format!(
                "observer gain has L W_d = {lw}: the push is not observable"
            )));
        }
        let s = -(-pole * disc.t).exp_m1() / lw;
        let l_d = l.map(|v| v * s);
        let la: [f64; 4] = core::array::from_fn(|j| (0..4).map(|i| l_d[i] * disc.a_d[i][j]).sum());
        Ok(Self {
            l: l_d,
            a_z,
            g_y: core::array::from_fn(|j| a_z * l_d[j] - la[j] + 0.0),
            g_u: 0.0 - dot(&l_d, &disc.b_d),
            pole,
            choice,
            t: disc.t,
        })
    }
}

/// The unit-pole basis of one choice, for firmware that places the pole itself
/// ([`ObserverBasis::coefficients`] then equals [`ObserverCoefficients::new`] for any pole).
pub fn observer_basis(
    params: &Params,
    lin: &Linearization,
    choice: ObserverChoice,
) -> Result<ObserverBasis, DesignError> {
    let l1 = observer_gain(params, lin, choice, 1.0)?;
    Ok(ObserverBasis {
        choice,
        l1,
        l1_a: core::array::from_fn(|j| (0..4).map(|i| l1[i] * lin.a[i][j]).sum()),
        l1_b: cancelled_dot(&l1, &lin.b),
    })
}

/// Everything about the observer that a design reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObserverDesign {
    #[serde(rename = "L")]
    pub l: [f64; 4],
    pub pole: f64,
    pub choice: ObserverChoice,
    pub sensitivities: Sensitivities,
    /// The sampled form for the firmware.
    pub discrete: ObserverCoefficients,
}

impl ObserverDesign {
    pub fn new(
        params: &Params,
        lin: &Linearization,
        choice: ObserverChoice,
        pole: f64,
        t: f64,
    ) -> Result<Self, DesignError> {
        let l = observer_gain(params, lin, choice, pole)?;
        Ok(Self {
            l,
            pole,
            choice,
            sensitivities: Sensitivities::new(lin, &l, Sensitivities::TABLE_SIGMA),
            discrete: ObserverCoefficients::new(lin, l, pole, choice, t)?,
        })
    }
}

fn dot(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// a . b, but exactly 0 when the terms cancel to rounding (|a . b| <= 64 eps sum |a_i b_i|).
/// For the moment gain L B is zero by construction (the motor torque cancels between the rows);
/// computed, it is ~1e-16 of its terms, which would otherwise show up as a meaningless
/// 2e-16 N/V in g_u and in the C header's fixed-point formats.
fn cancelled_dot(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let v = dot(a, b);
    let terms: f64 = a.iter().zip(b).map(|(x, y)| (x * y).abs()).sum();
    if v.abs() <= 64.0 * f64::EPSILON * terms {
        0.0
    } else {
        v
    }
}
