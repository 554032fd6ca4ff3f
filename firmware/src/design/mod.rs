//! Controller design tools (host only, `std` feature): LQR gains, ZOH discretization, the
//! disturbance observer's gains, and a C header for the TMS320 build.
//!
//! [`design`] turns a parameter set and a [`DesignSpec`] into a [`Design`]: the continuous LQR
//! gain K (robust CARE solver, [`mod@care`]), the discrete gain K_d on the zero-order-hold model at
//! the firmware's rate ([`mod@dare`], [`discretize`]), and the observer gain L with its sampled
//! coefficients ([`observer`]). [`c_header`] renders a design as C.
//!
//! Every solver checks its own answer (Riccati residual, closed-loop stability) and returns a
//! [`DesignError`] rather than a gain it cannot vouch for: a wrong gain flashed to a robot is
//! worse than no gain. Sign convention: u = -K x, x = [phi, phi', theta, theta'], u = V.
//!
//! The solvers are generic over the state dimension (nalgebra `DMatrix`, these are not in the
//! hot loop); [`lqr4`] and [`dlqr4`] are the 4-state conveniences for the WIP.

pub mod care;
pub mod dare;
pub mod delay;
pub mod discretize;
pub mod evaluate;
pub mod header;
pub mod linalg;
pub mod observer;

pub use care::{
    CareOptions, CareSolution, Residual, care, care_residual, care_sign_function, lqr, matrix_sign,
    newton_kleinman,
};
pub use dare::{DareOptions, DareSolution, dare, dare_residual, dlqr};
pub use discretize::{DiscreteLinearization, zoh};
pub use evaluate::{PushResponse, SteadyState, half_sine_push_response, steady_state_under_push};
pub use header::{QFormat, c_header, c_header_with};
pub use linalg::{DiscretePole, Pole};
pub use observer::{
    ObserverBasis, ObserverChoice, ObserverCoefficients, ObserverDesign, Sensitivities,
    observer_basis, observer_gain,
};

use linalg::{arr44, col4, diag, mat4, row4};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use wiprig_plant_emulator::{Linearization, ParamError, Params, PlantError};

/// Why a design was refused. Never a panic: bad inputs and unsolvable problems come back here.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    #[error("{0} contains NaN or infinity")]
    NonFinite(&'static str),
    #[error("{0} must be symmetric")]
    NotSymmetric(&'static str),
    #[error("R must be symmetric positive definite")]
    RNotPositive,
    #[error("singular matrix: {0}")]
    Singular(&'static str),
    #[error("no convergence: {0}")]
    NoConvergence(&'static str),
    #[error("Riccati residual {relative:.3e} (relative) exceeds the limit {limit:.1e}")]
    Residual { relative: f64, limit: f64 },
    #[error(
        "closed loop A - B K is not strictly stable (largest real part {worst:.3e}): the system is not stabilizable or the weights are not detectable"
    )]
    ClosedLoopUnstable { worst: f64 },
    #[error("discrete closed loop A_d - B_d K_d is not stable (largest |z| = {worst:.6})")]
    DiscreteClosedLoopUnstable { worst: f64 },
    #[error("invalid design spec: {0}")]
    InvalidSpec(String),
    #[error(transparent)]
    Params(#[from] ParamError),
    #[error(transparent)]
    Plant(#[from] PlantError),
}

/// What to design. JSON/TOML keys are the field names; missing ones take the defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DesignSpec {
    /// Diagonal of the state weight Q for [phi, phi', theta, theta'].
    pub q: [f64; 4],
    /// Input weight R (1/V^2).
    pub r: f64,
    /// Firmware control rate (Hz): the period of the discrete design.
    pub rate_hz: f64,
    /// Observer error pole p (rad/s): the estimate settles like exp(-p t).
    pub observer_pole: f64,
    pub observer_gain: ObserverChoice,
}

impl DesignSpec {
    /// The default weights: R = 1 (the paper's), Q = diag(100, 7.3, 1, 1).
    ///
    /// Why these: the paper chose "high weighting factors of phi, phi'" by trial and error. For
    /// this plant K_phi = -sqrt(q_phi / R) exactly (phi is a pure integrator, so the (1,1)
    /// entry of the CARE reads (B'P e1)^2 / R = q_phi), and the static response to a force F
    /// at d is V = F r / alpha, theta = F (d + r) / (M g l), phi = -(V + K_theta theta) / K_phi.
    /// The reference figure of -0.70 rad of phi per 0.5 kg weight thus pins K_theta / K_phi
    /// (about 13.2), which for q_phi = 100 takes q_phi' = 7.3 (-0.6995 rad per weight); q_theta
    /// and q_theta' barely matter (the fast pendulum mode is set by the plant's own dynamics).
    /// With these, a 1 s, 50 N half-sine push at d peaks at 31.8 deg of pitch in the nonlinear
    /// plant at 1 kHz (reference: ~31 deg). Larger q_phi with the matching q_phi' gets closer
    /// (q_phi = 1000, q_phi' = 96: 31.4 deg) but triples the gains and the fast pole (-342
    /// rad/s), i.e. triples the encoder and gyro noise reaching the motors; not worth 0.4 deg.
    pub const DEFAULT_Q: [f64; 4] = [100.0, 7.3, 1.0, 1.0];
    pub const DEFAULT_R: f64 = 1.0;
    pub const DEFAULT_RATE_HZ: f64 = 1000.0;
    pub const DEFAULT_OBSERVER_POLE: f64 = 20.0;

    /// Sample period (s).
    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Refuses weights and rates the solvers cannot mean anything with.
    pub fn validate(&self) -> Result<(), DesignError> {
        let bad = |what: String| Err(DesignError::InvalidSpec(what));
        if !self.q.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return bad(format!("q must be finite and >= 0, got {:?}", self.q));
        }
        if !(self.r.is_finite() && self.r > 0.0) {
            return bad(format!("r must be finite and > 0, got {}", self.r));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return bad(format!(
                "rate_hz must be finite and > 0, got {}",
                self.rate_hz
            ));
        }
        if !(self.observer_pole.is_finite() && self.observer_pole > 0.0) {
            return bad(format!(
                "observer_pole must be finite and > 0 rad/s, got {}",
                self.observer_pole
            ));
        }
        Ok(())
    }
}

impl Default for DesignSpec {
    fn default() -> Self {
        Self {
            q: Self::DEFAULT_Q,
            r: Self::DEFAULT_R,
            rate_hz: Self::DEFAULT_RATE_HZ,
            observer_pole: Self::DEFAULT_OBSERVER_POLE,
            observer_gain: ObserverChoice::default(),
        }
    }
}

/// A complete, checked controller design.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Design {
    pub spec: DesignSpec,
    pub params: Params,
    /// The continuous linearization the design is based on.
    pub model: Linearization,
    /// Continuous LQR gain, u = -K x.
    #[serde(rename = "K")]
    pub k: [f64; 4],
    /// Stabilizing CARE solution.
    #[serde(rename = "P")]
    pub p: [[f64; 4]; 4],
    /// Eigenvalues of A - B K, real part descending.
    pub closed_loop_poles: Vec<Pole>,
    /// CARE residual relative to the sum of its terms' norms (see [`mod@care`]).
    pub residual: f64,
    /// The same, absolute (Frobenius norm).
    pub residual_absolute: f64,
    /// The ZOH model at the firmware's period.
    pub discrete: DiscreteLinearization,
    /// Discrete LQR gain at the firmware's rate, `u[k] = -K_d x[k]`.
    #[serde(rename = "K_d")]
    pub k_d: [f64; 4],
    /// Eigenvalues of A_d - B_d K_d with magnitudes, slowest first.
    pub discrete_closed_loop_poles: Vec<DiscretePole>,
    /// DARE residual, relative (see [`mod@dare`]).
    pub dare_residual: f64,
    pub observer: ObserverDesign,
}

impl Design {
    /// As pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a design always serializes")
    }
}

/// Designs the controller for `params` as `spec` says, or says why it cannot.
///
/// The discrete design minimizes `sum (x' Q x + u' R u) T` over the ZOH model, the rectangle
/// rule of the continuous cost, so that K_d -> K as T -> 0 (the difference is O(T); at 1 kHz
/// about 3 % on K_theta, the discrete gain's compensation for the half-period delay of the hold).
pub fn design(params: &Params, spec: &DesignSpec) -> Result<Design, DesignError> {
    params.validate()?;
    spec.validate()?;
    let model = Linearization::analytic(params);
    let cont = lqr4(&model, spec.q, spec.r)?;
    let t = spec.period();
    let discrete = DiscreteLinearization::new(&model, t)?;
    let disc = dlqr4(&discrete, spec.q.map(|q| q * t), spec.r * t)?;
    let observer = ObserverDesign::new(params, &model, spec.observer_gain, spec.observer_pole, t)?;
    Ok(Design {
        spec: *spec,
        params: *params,
        model,
        k: cont.k,
        p: cont.p,
        closed_loop_poles: cont.closed_loop_poles,
        residual: cont.residual.relative,
        residual_absolute: cont.residual.absolute,
        discrete,
        k_d: disc.k,
        discrete_closed_loop_poles: disc.closed_loop_poles,
        dare_residual: disc.residual.relative,
        observer,
    })
}

/// The 4-state continuous LQR of the WIP.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Lqr4 {
    #[serde(rename = "K")]
    pub k: [f64; 4],
    #[serde(rename = "P")]
    pub p: [[f64; 4]; 4],
    pub residual: Residual,
    pub closed_loop_poles: Vec<Pole>,
}

/// Continuous LQR for x' = A x + B u with Q = diag(q), scalar R = r.
pub fn lqr4(lin: &Linearization, q: [f64; 4], r: f64) -> Result<Lqr4, DesignError> {
    let sol = lqr(
        &mat4(&lin.a),
        &col4(&lin.b),
        &diag(&q),
        &DMatrix::from_element(1, 1, r),
    )?;
    Ok(Lqr4 {
        k: row4(&sol.k),
        p: arr44(&sol.p),
        residual: sol.residual,
        closed_loop_poles: sol.closed_loop_poles,
    })
}

/// The 4-state discrete LQR of the WIP.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dlqr4 {
    #[serde(rename = "K_d")]
    pub k: [f64; 4],
    #[serde(rename = "P_d")]
    pub p: [[f64; 4]; 4],
    pub residual: Residual,
    pub closed_loop_poles: Vec<DiscretePole>,
}

/// Discrete LQR for the ZOH model with Q_d = diag(q_d), scalar R_d = r_d (per-step weights).
pub fn dlqr4(disc: &DiscreteLinearization, q_d: [f64; 4], r_d: f64) -> Result<Dlqr4, DesignError> {
    let sol = dlqr(
        &mat4(&disc.a_d),
        &col4(&disc.b_d),
        &diag(&q_d),
        &DMatrix::from_element(1, 1, r_d),
    )?;
    Ok(Dlqr4 {
        k: row4(&sol.k),
        p: arr44(&sol.p),
        residual: sol.residual,
        closed_loop_poles: sol.closed_loop_poles,
    })
}
