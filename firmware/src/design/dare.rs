//! Discrete-time algebraic Riccati equation (DARE) and discrete LQR:
//!
//! ```text
//! P = A' P A - A' P B (R + B' P B)^-1 B' P A + Q,     K = (R + B' P B)^-1 B' P A,   u = -K x
//! ```
//!
//! # Algorithm: structure-preserving doubling (SDA)
//!
//! With `A_0 = A`, `G_0 = B R^-1 B'`, `H_0 = Q`:
//!
//! ```text
//! W       = I + G_k H_k
//! A_k+1   = A_k W^-1 A_k
//! G_k+1   = G_k + A_k W^-1 G_k A_k'
//! H_k+1   = H_k + A_k' H_k W^-1 A_k          ->  P
//! ```
//!
//! Each step doubles the horizon of the underlying Riccati recursion, so the error falls like
//! `rho(A - B K)^(2^k)`: quadratic convergence with no initial stabilizing gain, no eigenvalue
//! reordering and only n x n solves. Why not the discrete sign function / a Cayley transform to
//! the CARE: at the firmware's 1 kHz the closed-loop poles sit at |z| ~ 0.997, right next to the
//! unit circle, where Cayley transforms lose digits; SDA's rate depends on rho^(2^k) and needs
//! only ~log2(1 / (1 - rho)) + 6 steps there (14 at 1 kHz, 17 at T = 1e-4 s for the WIP).
//!
//! # The residual and refusal
//!
//! [`dare_residual`] is the Frobenius norm of `A'PA - P - A'PB(R + B'PB)^-1 B'PA + Q`, absolute
//! and relative to the sum of the norms of those four terms (as for the CARE). Caveat: at small
//! T, `A'PA` and `P` nearly cancel and carry O(T) information, so a relative residual of 1e-12
//! then certifies about 12 - log10(1/T) digits of the *T-order* content. A solution whose
//! relative residual exceeds `max_residual`, or whose closed loop has a pole with |z| >= 1, is
//! refused.

use super::DesignError;
use super::care::Residual;
use super::linalg::{DiscretePole, check_lqr_problem, discrete_eigenvalues, symmetrize};
use nalgebra::DMatrix;

/// Tuning of [`dare`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DareOptions {
    /// Stop when ||H_k+1 - H_k||_F <= tol ||H_k+1||_F.
    pub tol: f64,
    /// Doubling steps before giving up (each doubles the horizon: 60 is astronomically many).
    pub max_iterations: usize,
    /// Largest accepted relative residual (see [`dare_residual`]).
    pub max_residual: f64,
}

impl Default for DareOptions {
    fn default() -> Self {
        Self {
            tol: 1e-14,
            max_iterations: 60,
            max_residual: 1e-8,
        }
    }
}

/// A checked DARE solution.
#[derive(Debug, Clone, PartialEq)]
pub struct DareSolution {
    /// The stabilizing solution (symmetric, positive semi-definite).
    pub p: DMatrix<f64>,
    /// (R + B'PB)^-1 B'PA (m x n), for `u[k] = -K x[k]`.
    pub k: DMatrix<f64>,
    pub residual: Residual,
    /// Eigenvalues of A - B K with magnitudes, slowest (largest |z|) first; all |z| < 1.
    pub closed_loop_poles: Vec<DiscretePole>,
    /// Doubling steps taken.
    pub iterations: usize,
}

/// The discrete LQR with default options.
pub fn dlqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DareSolution, DesignError> {
    dare(a, b, q, r, &DareOptions::default())
}

/// Solves the DARE by SDA, checks it and refuses bad results.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    opts: &DareOptions,
) -> Result<DareSolution, DesignError> {
    let r_inv = check_lqr_problem(a, b, q, r)?;
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut ak = a.clone();
    let mut gk = symmetrize(&(b * &r_inv * b.transpose()));
    let mut hk = q.clone();
    let mut converged = None;
    for it in 1..=opts.max_iterations {
        let w = (&eye + &gk * &hk).lu();
        // W^-1 A_k and W^-1 G_k, by one LU.
        let wa = w
            .solve(&ak)
            .ok_or(DesignError::Singular("SDA step matrix I + G H"))?;
        let wg = w
            .solve(&gk)
            .ok_or(DesignError::Singular("SDA step matrix I + G H"))?;
        let a_next = &ak * &wa;
        let g_next = symmetrize(&(&gk + &ak * &wg * ak.transpose()));
        let h_next = symmetrize(&(&hk + ak.transpose() * &hk * &wa));
        if !(a_next.iter().chain(g_next.iter()).chain(h_next.iter())).all(|v| v.is_finite()) {
            return Err(DesignError::NonFinite("SDA iterate"));
        }
        let change = (&h_next - &hk).norm();
        let size = h_next.norm();
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if change <= opts.tol * size {
            converged = Some(it);
            break;
        }
    }
    let iterations = converged.ok_or(DesignError::NoConvergence(
        "structured doubling (SDA) for the DARE (not stabilizable or not detectable)",
    ))?;
    let p = hk;
    let k = discrete_gain(a, b, r, &p)?;
    let residual = dare_residual(a, b, q, r, &p)?;
    if residual.relative.is_nan() || residual.relative > opts.max_residual {
        return Err(DesignError::Residual {
            relative: residual.relative,
            limit: opts.max_residual,
        });
    }
    let poles = discrete_eigenvalues(&(a - b * &k))?;
    let worst = poles
        .iter()
        .map(|p| p.abs)
        .fold(0.0, |m: f64, v| if v.is_nan() { v } else { m.max(v) });
    if worst.is_nan() || worst >= 1.0 {
        return Err(DesignError::DiscreteClosedLoopUnstable { worst });
    }
    Ok(DareSolution {
        p,
        k,
        residual,
        closed_loop_poles: poles,
        iterations,
    })
}

/// K = (R + B'PB)^-1 B'PA.
pub fn discrete_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let btp = b.transpose() * p;
    let s = r + &btp * b;
    nalgebra::linalg::Cholesky::new(symmetrize(&s))
        .map(|c| c.solve(&(&btp * a)))
        .ok_or(DesignError::Singular("R + B'PB is not positive definite"))
}

/// The DARE residual of a candidate P (see the module docs).
pub fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<Residual, DesignError> {
    check_lqr_problem(a, b, q, r)?;
    let k = discrete_gain(a, b, r, p)?;
    let atpa = a.transpose() * p * a;
    // A'PB (R + B'PB)^-1 B'PA = (B'PA)' K
    let corr = (b.transpose() * p * a).transpose() * &k;
    let lhs = &atpa - p - &corr + q;
    let absolute = lhs.norm();
    let scale = atpa.norm() + p.norm() + corr.norm() + q.norm();
    let relative = if scale > 0.0 { absolute / scale } else { 0.0 };
    Ok(Residual { absolute, relative })
}
