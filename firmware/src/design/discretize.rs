//! Zero-order-hold discretization: the model the firmware actually controls, because the rig
//! (and the real amplifier) holds the commanded voltage, and the push is treated as held too,
//! over each sample period T.
//!
//! ```text
//! x[k+1] = A_d x[k] + B_d u[k] + W_d F_d[k]
//! exp([[A, B, W], [0, 0, 0]] T) = [[A_d, B_d, W_d], [0, I, 0], [0, 0, 1]]
//! ```
//!
//! One matrix exponential of the augmented (n + m) x (n + m) matrix gives A_d = e^{AT} and
//! B_d = int_0^T e^{As} ds B together, without inverting A (the WIP's A is singular: phi is a
//! pure integrator, so the textbook A^-1 (A_d - I) B is not available). The exponential is
//! nalgebra's `Matrix::exp`, a scaling-and-squaring Pade approximant (Higham 2005, via Eigen's
//! port); `tests/suite/design.rs` checks it against a fine RK4 integration of the continuous system
//! and against the Taylor series.

use super::DesignError;
use super::linalg::{arr44, check_finite, col4, mat4};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use wiprig_plant_emulator::Linearization;

/// ZOH discretization of x' = A x + B u (B may hold several input columns, e.g. [B W]) at period
/// `t` seconds. Returns (A_d, B_d).
pub fn zoh(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    t: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), DesignError> {
    let n = a.nrows();
    let m = b.ncols();
    if !a.is_square() || b.nrows() != n {
        return Err(DesignError::Dimension(format!(
            "zoh: A must be n x n and B n x m, got {}x{} and {}x{}",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols()
        )));
    }
    if !(t.is_finite() && t > 0.0) {
        return Err(DesignError::InvalidSpec(format!(
            "sample period must be finite and > 0, got {t}"
        )));
    }
    check_finite("A", a)?;
    check_finite("B", b)?;
    let mut aug = DMatrix::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * t));
    let e = aug.exp();
    check_finite("matrix exponential", &e)?;
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    ))
}

/// The WIP's linearization discretized with ZOH at period `t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DiscreteLinearization {
    /// Sample period (s).
    pub t: f64,
    #[serde(rename = "A_d")]
    pub a_d: [[f64; 4]; 4],
    #[serde(rename = "B_d")]
    pub b_d: [f64; 4],
    #[serde(rename = "W_d")]
    pub w_d: [f64; 4],
}

impl DiscreteLinearization {
    /// Discretizes x' = A x + B V + W F_d with V and F_d held over each period.
    pub fn new(lin: &Linearization, t: f64) -> Result<Self, DesignError> {
        let mut bw = DMatrix::zeros(4, 2);
        bw.set_column(0, &col4(&lin.b).column(0));
        bw.set_column(1, &col4(&lin.w).column(0));
        let (ad, bwd) = zoh(&mat4(&lin.a), &bw, t)?;
        Ok(Self {
            t,
            a_d: arr44(&ad),
            b_d: core::array::from_fn(|i| bwd[(i, 0)]),
            w_d: core::array::from_fn(|i| bwd[(i, 1)]),
        })
    }

    /// One step of the discrete model.
    pub fn step(&self, x: &[f64; 4], u: f64, f_d: f64) -> [f64; 4] {
        core::array::from_fn(|i| {
            (0..4).map(|j| self.a_d[i][j] * x[j]).sum::<f64>() + self.b_d[i] * u + self.w_d[i] * f_d
        })
    }
}
