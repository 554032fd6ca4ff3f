//! Continuous-time algebraic Riccati equation (CARE) and LQR:
//!
//! ```text
//! A' P + P A - P B R^-1 B' P + Q = 0,     K = R^-1 B' P,     u = -K x
//! ```
//!
//! # Algorithm
//!
//! 1. **Matrix sign function** of the Hamiltonian `H = [[A, -G], [-Q, -A']]`, `G = B R^-1 B'`,
//!    by Newton's iteration `Z <- (c Z + (c Z)^-1) / 2` with determinant scaling
//!    `c = |det Z|^(-1/2n)`. The stable invariant subspace of H is the null space of
//!    `sign(H) + I`, and it is spanned by `[I; P]`, so P solves the overdetermined (2n x n)
//!    system `[W12; W22 + I] P = -[W11 + I; W21]`, solved in least squares (SVD).
//!    Why the sign function rather than a Schur method: it needs only LU inverses (nalgebra has
//!    no ordered real Schur form / QZ to reorder eigenvalues), it is backward-stable enough in
//!    practice for the small, moderately conditioned problems of a robot, and it fails loudly
//!    (no convergence, singular iterate) exactly when H has eigenvalues on the imaginary axis,
//!    i.e. when the problem is not stabilizable/detectable. The determinant scaling equalizes
//!    the spread of |eigenvalues| (the WIP's H has |lambda| from ~0.7 to ~100): unscaled
//!    Newton would spend ~log2(100) iterations just shrinking the large ones. Scaling is
//!    switched off once the iterate changes by less than 1e-2, where the plain iteration
//!    converges quadratically.
//! 2. **Newton-Kleinman refinement**: K = R^-1 B' P, then solve the Lyapunov equation
//!    `(A - B K)' P + P (A - B K) = -(Q + K' R K)` ([`super::linalg::lyapunov`]). From a
//!    stabilizing start this is Newton's method on the CARE itself: a few steps take the
//!    sign-function solution (relative residual typically 1e-12..1e-10) to rounding level. The
//!    iterate with the smallest residual is kept, so refinement can never make it worse.
//! 3. **Refusal**: a solution whose relative residual exceeds `max_residual`, or whose closed
//!    loop `A - B K` has an eigenvalue with real part >= 0, is an error, never a result.
//!
//! # The residual
//!
//! [`care_residual`] reports the Frobenius norm of the left-hand side, absolute and **relative
//! to the sum of the Frobenius norms of the four terms** `||Q|| + ||A'P|| + ||PA|| + ||PGP||`.
//! The relative value says to how many digits the terms cancel; it does not change when Q and R
//! are scaled together (which leaves K unchanged), unlike a residual relative to ||Q|| alone.

use super::DesignError;
use super::linalg::{Pole, check_lqr_problem, eigenvalues, lyapunov, symmetrize, worst_real_part};
use nalgebra::DMatrix;
use serde::Serialize;

/// Tuning of [`care`]. The defaults suit any well-posed problem of a few states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CareOptions {
    /// Stop the sign iteration when ||Z_k+1 - Z_k||_1 <= tol ||Z_k+1||_1.
    pub sign_tol: f64,
    /// A sign iteration that has not converged after this many steps means eigenvalues of H on
    /// (or numerically at) the imaginary axis.
    pub max_sign_iterations: usize,
    /// Newton-Kleinman refinement steps after the sign function (0: none).
    pub newton_steps: usize,
    /// Largest accepted relative residual (see [`care_residual`]).
    pub max_residual: f64,
}

impl Default for CareOptions {
    fn default() -> Self {
        Self {
            sign_tol: 1e-13,
            max_sign_iterations: 100,
            newton_steps: 4,
            max_residual: 1e-8,
        }
    }
}

/// How well a Riccati solution satisfies its equation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Residual {
    /// Frobenius norm of the equation's left-hand side.
    pub absolute: f64,
    /// `absolute` divided by the sum of the Frobenius norms of the equation's terms.
    pub relative: f64,
}

/// A refined, checked CARE solution.
#[derive(Debug, Clone, PartialEq)]
pub struct CareSolution {
    /// The stabilizing solution (symmetric, positive semi-definite).
    pub p: DMatrix<f64>,
    /// The LQR gain R^-1 B' P (m x n), for u = -K x.
    pub k: DMatrix<f64>,
    pub residual: Residual,
    /// Eigenvalues of A - B K, real part descending (all real parts < 0).
    pub closed_loop_poles: Vec<Pole>,
    /// Newton steps of the sign function.
    pub sign_iterations: usize,
    /// Newton-Kleinman steps taken (may stop early once converged).
    pub newton_steps: usize,
}

/// The continuous LQR with default options: `care(a, b, q, r, &CareOptions::default())`.
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<CareSolution, DesignError> {
    care(a, b, q, r, &CareOptions::default())
}

/// Solves the CARE (sign function + Newton-Kleinman), checks it and refuses bad results.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    opts: &CareOptions,
) -> Result<CareSolution, DesignError> {
    let (p0, sign_iterations) = care_sign_function(a, b, q, r, opts)?;
    let r_inv = check_lqr_problem(a, b, q, r)?;
    let mut best = p0;
    let mut best_res = care_residual(a, b, q, r, &best)?;
    let mut steps = 0;
    if opts.newton_steps > 0 && is_stabilizing(a, b, &r_inv, &best)? {
        let mut p = best.clone();
        for _ in 0..opts.newton_steps {
            let next = newton_kleinman_step(a, b, q, r, &r_inv, &p)?;
            steps += 1;
            let res = care_residual(a, b, q, r, &next)?;
            let change = (&next - &p).norm() / next.norm().max(f64::MIN_POSITIVE);
            p = next;
            if res.relative < best_res.relative {
                best = p.clone();
                best_res = res;
            }
            if change < 4.0 * f64::EPSILON {
                break;
            }
        }
    }
    let k = &r_inv * b.transpose() * &best;
    let closed_loop_poles = check(a, b, &k, &best_res, opts.max_residual)?;
    Ok(CareSolution {
        p: best,
        k,
        residual: best_res,
        closed_loop_poles,
        sign_iterations,
        newton_steps: steps,
    })
}

/// Applies the refusal rules: residual and strict closed-loop stability. Returns the poles.
fn check(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    k: &DMatrix<f64>,
    residual: &Residual,
    max_residual: f64,
) -> Result<Vec<Pole>, DesignError> {
    // Written so that a NaN residual is refused too.
    if residual.relative.is_nan() || residual.relative > max_residual {
        return Err(DesignError::Residual {
            relative: residual.relative,
            limit: max_residual,
        });
    }
    let poles = eigenvalues(&(a - b * k))?;
    let worst = worst_real_part(&poles);
    if worst.is_nan() || worst >= 0.0 {
        return Err(DesignError::ClosedLoopUnstable { worst });
    }
    Ok(poles)
}

/// Whether K = R^-1 B' P makes A - B K strictly stable.
fn is_stabilizing(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r_inv: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<bool, DesignError> {
    let k = r_inv * b.transpose() * p;
    Ok(eigenvalues(&(a - b * k))?.iter().all(|p| p.re < 0.0))
}

/// The matrix sign function by scaled Newton iteration. Returns sign(h) and the number of steps.
///
/// Refuses (as [`DesignError::Singular`] or [`DesignError::NoConvergence`]) a matrix with an
/// eigenvalue on the imaginary axis, where the sign is undefined.
pub fn matrix_sign(
    h: &DMatrix<f64>,
    tol: f64,
    max_iterations: usize,
) -> Result<(DMatrix<f64>, usize), DesignError> {
    let n = h.nrows();
    let mut z = h.clone();
    let mut scaling = true;
    let mut last_change = f64::INFINITY;
    for it in 1..=max_iterations {
        let lu = z.clone().lu();
        // log |det Z| from the LU diagonal: det itself over/underflows easily for 2n = 12.
        let u = lu.u();
        let mut log_det = 0.0;
        for i in 0..n {
            let d = u[(i, i)].abs();
            if d == 0.0 || !d.is_finite() {
                return Err(DesignError::Singular(
                    "sign-function iterate (eigenvalue on the imaginary axis)",
                ));
            }
            log_det += d.ln();
        }
        let inv = lu.try_inverse().ok_or(DesignError::Singular(
            "sign-function iterate (eigenvalue on the imaginary axis)",
        ))?;
        let c = if scaling {
            (-log_det / n as f64).exp()
        } else {
            1.0
        };
        let next = (&z * c + inv / c) * 0.5;
        if !next.iter().all(|v| v.is_finite()) {
            return Err(DesignError::NonFinite("sign-function iterate"));
        }
        let change = one_norm(&(&next - &z));
        let size = one_norm(&next);
        z = next;
        // Converged; or stagnating at rounding level (an ill-conditioned H cannot get below
        // ~cond * eps, and once the change stops halving, more steps only add noise).
        if change <= tol * size || (change < 1e-8 * size && change > 0.5 * last_change) {
            return Ok((z, it));
        }
        if change < 1e-2 * size {
            scaling = false;
        }
        last_change = change;
    }
    Err(DesignError::NoConvergence(
        "matrix sign function (Hamiltonian has eigenvalues on or near the imaginary axis: not stabilizable or not detectable)",
    ))
}

/// Max absolute column sum.
fn one_norm(m: &DMatrix<f64>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// The Hamiltonian [[A, -B R^-1 B'], [-Q, -A']].
pub fn hamiltonian(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let r_inv = check_lqr_problem(a, b, q, r)?;
    let n = a.nrows();
    let g = b * r_inv * b.transpose();
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    Ok(h)
}

/// P from the sign function of the Hamiltonian alone (no refinement, no refusal): the first
/// half of [`care`], exposed so tests can compare it with Newton-Kleinman. Returns (P, steps).
pub fn care_sign_function(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    opts: &CareOptions,
) -> Result<(DMatrix<f64>, usize), DesignError> {
    let n = a.nrows();
    let h = hamiltonian(a, b, q, r)?;
    let (w, iterations) = matrix_sign(&h, opts.sign_tol, opts.max_sign_iterations)?;
    let eye = DMatrix::<f64>::identity(n, n);
    // [W12; W22 + I] P = -[W11 + I; W21]
    let mut lhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&w.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(w.view((n, n), (n, n)) + &eye));
    let mut rhs = DMatrix::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(w.view((0, 0), (n, n)) + &eye)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-w.view((n, 0), (n, n))));
    let svd = lhs.svd(true, true);
    // Singular values below this are treated as zero (an unstabilizable problem makes the
    // system rank deficient; the min-norm answer is then refused by the residual check).
    let eps = 1e-12 * svd.singular_values.max().max(f64::MIN_POSITIVE);
    let p = svd
        .solve(&rhs, eps)
        .map_err(|_| DesignError::Singular("stable-subspace least-squares system"))?;
    Ok((symmetrize(&p), iterations))
}

/// One Newton-Kleinman step: K = R^-1 B' P, then the P that makes K's cost exact.
fn newton_kleinman_step(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    r_inv: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let k = r_inv * b.transpose() * p;
    lyapunov_for_gain(a, b, q, r, &k)
}

/// The cost matrix of a fixed gain: solves (A - B K)' P + P (A - B K) = -(Q + K' R K).
fn lyapunov_for_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let acl = a - b * k;
    let c = q + k.transpose() * r * k;
    lyapunov(&acl, &c)
}

/// Newton-Kleinman iteration from a stabilizing gain `k0` (m x n), independent of the sign
/// function: each step solves a Lyapunov equation for the current gain's cost and takes
/// K = R^-1 B' P. Converges (monotonically in P) to the stabilizing CARE solution for any
/// stabilizing start. Stops when P changes by less than `tol` (relative) or after
/// `max_steps`. Returns (P, K, steps). Refuses a non-stabilizing `k0`.
pub fn newton_kleinman(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k0: &DMatrix<f64>,
    max_steps: usize,
    tol: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>, usize), DesignError> {
    let r_inv = check_lqr_problem(a, b, q, r)?;
    if k0.shape() != (b.ncols(), a.nrows()) {
        return Err(DesignError::Dimension(format!(
            "K0 must be {}x{}, got {}x{}",
            b.ncols(),
            a.nrows(),
            k0.nrows(),
            k0.ncols()
        )));
    }
    let worst = worst_real_part(&eigenvalues(&(a - b * k0))?);
    if worst.is_nan() || worst >= 0.0 {
        return Err(DesignError::ClosedLoopUnstable { worst });
    }
    let mut p = lyapunov_for_gain(a, b, q, r, k0)?;
    let mut steps = 1;
    while steps < max_steps {
        let next = newton_kleinman_step(a, b, q, r, &r_inv, &p)?;
        steps += 1;
        let change = (&next - &p).norm() / next.norm().max(f64::MIN_POSITIVE);
        p = next;
        if change <= tol {
            break;
        }
    }
    let k = &r_inv * b.transpose() * &p;
    Ok((p, k, steps))
}

/// The CARE residual of a candidate P (see the module docs for what `relative` is relative to).
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<Residual, DesignError> {
    let r_inv = check_lqr_problem(a, b, q, r)?;
    let g = b * r_inv * b.transpose();
    let atp = a.transpose() * p;
    let pa = p * a;
    let pgp = p * g * p;
    let lhs = &atp + &pa - &pgp + q;
    let absolute = lhs.norm();
    let scale = q.norm() + atp.norm() + pa.norm() + pgp.norm();
    let relative = if scale > 0.0 { absolute / scale } else { 0.0 };
    Ok(Residual { absolute, relative })
}
