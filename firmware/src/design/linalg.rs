//! Small dense linear-algebra helpers shared by the Riccati solvers: validation, eigenvalues,
//! the Lyapunov solve by Kronecker products, and conversions between nalgebra and fixed arrays.
//!
//! Everything here works on heap matrices ([`DMatrix`]): the design tools run once on the host,
//! not in the control loop, so clarity and generality over n beat speed.

use super::DesignError;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// One eigenvalue (continuous-time pole). Same shape as the emulator's
/// `wiprig_plant_emulator::Pole`, so JSON from both reads alike.
pub use wiprig_plant_emulator::Pole;

/// One eigenvalue of a discrete-time closed loop with its magnitude (stable iff `abs < 1`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DiscretePole {
    pub re: f64,
    pub im: f64,
    /// |z|; the per-step decay factor of the mode.
    pub abs: f64,
}

/// Eigenvalues of a real square matrix from its real Schur form, sorted by real part then
/// imaginary part, both descending (the emulator's order).
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Pole>, DesignError> {
    if !m.is_square() {
        return Err(DesignError::Dimension(format!(
            "eigenvalues of a non-square {}x{} matrix",
            m.nrows(),
            m.ncols()
        )));
    }
    check_finite("matrix", m)?;
    let schur = nalgebra::linalg::Schur::try_new(m.clone(), f64::EPSILON, 100_000).ok_or(
        DesignError::NoConvergence("Schur (eigenvalue) QR iteration"),
    )?;
    let mut poles: Vec<Pole> = schur
        .complex_eigenvalues()
        .iter()
        .map(|z| Pole { re: z.re, im: z.im })
        .collect();
    poles.sort_by(|x, y| y.re.total_cmp(&x.re).then(y.im.total_cmp(&x.im)));
    Ok(poles)
}

/// The largest real part (the stability margin's sign); NaN if any pole is NaN.
pub fn worst_real_part(poles: &[Pole]) -> f64 {
    poles.iter().map(|p| p.re).fold(f64::NEG_INFINITY, |m, v| {
        if v.is_nan() || m.is_nan() {
            f64::NAN
        } else {
            m.max(v)
        }
    })
}

/// Eigenvalues with their magnitudes, sorted by magnitude, descending (the slowest mode first).
pub fn discrete_eigenvalues(m: &DMatrix<f64>) -> Result<Vec<DiscretePole>, DesignError> {
    let mut poles: Vec<DiscretePole> = eigenvalues(m)?
        .into_iter()
        .map(|p| DiscretePole {
            re: p.re,
            im: p.im,
            abs: p.re.hypot(p.im),
        })
        .collect();
    poles.sort_by(|x, y| {
        y.abs
            .total_cmp(&x.abs)
            .then(y.re.total_cmp(&x.re))
            .then(y.im.total_cmp(&x.im))
    });
    Ok(poles)
}

/// Refuses NaN and infinities up front: a NaN that reached a Riccati iteration would come back as
/// a "did not converge", which hides the real cause.
pub fn check_finite(name: &'static str, m: &DMatrix<f64>) -> Result<(), DesignError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(DesignError::NonFinite(name))
    }
}

/// (M + M') / 2. The Riccati solutions are symmetric in exact arithmetic; rounding makes the
/// iterates drift from symmetry, which would otherwise feed back into the next iterate.
pub fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Checks the shapes of an LQR problem (A n x n, B n x m, Q n x n, R m x m), finiteness, the
/// symmetry of Q and R, and that R is positive definite. Returns R^-1 (by Cholesky, which is
/// also the positive-definiteness test).
pub fn check_lqr_problem(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let n = a.nrows();
    let m = b.ncols();
    if n == 0 || !a.is_square() {
        return Err(DesignError::Dimension(format!(
            "A must be square and non-empty, got {}x{}",
            a.nrows(),
            a.ncols()
        )));
    }
    if b.nrows() != n || m == 0 {
        return Err(DesignError::Dimension(format!(
            "B must be {n}xm with m >= 1, got {}x{}",
            b.nrows(),
            b.ncols()
        )));
    }
    if q.shape() != (n, n) {
        return Err(DesignError::Dimension(format!(
            "Q must be {n}x{n}, got {}x{}",
            q.nrows(),
            q.ncols()
        )));
    }
    if r.shape() != (m, m) {
        return Err(DesignError::Dimension(format!(
            "R must be {m}x{m}, got {}x{}",
            r.nrows(),
            r.ncols()
        )));
    }
    check_finite("A", a)?;
    check_finite("B", b)?;
    check_finite("Q", q)?;
    check_finite("R", r)?;
    for (name, s) in [("Q", q), ("R", r)] {
        let asym = (s - s.transpose()).norm();
        if asym > 1e-12 * s.norm().max(f64::MIN_POSITIVE) {
            return Err(DesignError::NotSymmetric(name));
        }
    }
    let chol = nalgebra::linalg::Cholesky::new(symmetrize(r)).ok_or(DesignError::RNotPositive)?;
    Ok(chol.inverse())
}

/// Solves the continuous Lyapunov equation A' X + X A = -C for X.
///
/// By vectorization: vec(A' X) = (I kron A') vec X and vec(X A) = (A' kron I) vec X, so one dense
/// n^2 x n^2 LU solve (16 x 16 for the WIP, 36 x 36 for n = 6). That is O(n^6) and would be the
/// wrong tool for large n, but for the handful of states here it is exact to rounding, has no
/// convergence question, and needs no Schur-form (Bartels-Stewart) machinery. The system is
/// singular exactly when two eigenvalues of A sum to zero, which for a stabilizing A - B K
/// cannot happen; a singular solve is reported as [`DesignError::Singular`].
pub fn lyapunov(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, DesignError> {
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let at = a.transpose();
    let big = eye.kronecker(&at) + at.kronecker(&eye);
    // Column-major storage: the n x n matrix's data *is* vec(.) already.
    let rhs = DMatrix::from_column_slice(n * n, 1, (-c).as_slice());
    let x = big
        .lu()
        .solve(&rhs)
        .ok_or(DesignError::Singular("Lyapunov (Kronecker) system"))?;
    let x = DMatrix::from_column_slice(n, n, x.as_slice());
    check_finite("Lyapunov solution", &x)?;
    Ok(symmetrize(&x))
}

/// `[[f64; 4]; 4]` (row-major, as the emulator stores A) to a matrix.
pub fn mat4(a: &[[f64; 4]; 4]) -> DMatrix<f64> {
    DMatrix::from_fn(4, 4, |i, j| a[i][j])
}

/// A 4-vector as a 4 x 1 column.
pub fn col4(v: &[f64; 4]) -> DMatrix<f64> {
    DMatrix::from_column_slice(4, 1, v)
}

/// The diagonal matrix of `d`.
pub fn diag(d: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(d))
}

/// The first row of a 1 x 4 (or longer) matrix as an array.
pub fn row4(m: &DMatrix<f64>) -> [f64; 4] {
    core::array::from_fn(|j| m[(0, j)])
}

/// A 4 x 4 matrix as row-major arrays.
pub fn arr44(m: &DMatrix<f64>) -> [[f64; 4]; 4] {
    core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)]))
}
