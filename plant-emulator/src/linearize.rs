//! Linearization at the upright equilibrium: the paper's eq. (3), x' = A x + B u + W F_d.
//!
//! Two independent computations: [`Linearization::analytic`], the closed form obtained by
//! inverting the mass matrix at theta = 0, and [`Linearization::finite_difference`], central
//! differences of the nonlinear model ([`Plant::rates`]). Tests hold them to each other, so a
//! sign error in either the model or the closed form cannot hide.

use crate::dynamics::{Plant, PlantConfig, Push};
use crate::params::Params;
use nalgebra::Matrix4;
use serde::Serialize;

/// x' = A x + B V + W F_d with x = [phi, phi', theta, theta'], V the (common) motor voltage and
/// F_d the push at height d (paper convention: positive toward -x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Linearization {
    #[serde(rename = "A")]
    pub a: [[f64; 4]; 4],
    #[serde(rename = "B")]
    pub b: [f64; 4],
    #[serde(rename = "W")]
    pub w: [f64; 4],
}

/// One eigenvalue of A.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pole {
    pub re: f64,
    pub im: f64,
}

impl Linearization {
    /// Closed form: with E0 = [[E11, E12(0)], [E12(0), E22]] and D = det E0, the accelerations
    /// are E0^-1 times the linearized right-hand sides
    /// `[-beta (phi' - theta') + alpha V - r F_d, beta (phi' - theta') + M g l theta - alpha V - d F_d]`.
    pub fn analytic(p: &Params) -> Self {
        let c = p.coefficients();
        let det = c.e11 * c.e22 - c.e12_0 * c.e12_0;
        // Rows of E0^-1.
        let (i11, i12) = (c.e22 / det, -c.e12_0 / det);
        let (i21, i22) = (-c.e12_0 / det, c.e11 / det);
        // d(rhs)/d(state) and d(rhs)/d(input) for the wheel row (0) and the pitch row (1).
        let d_rhs0 = [0.0, -c.beta, 0.0, c.beta];
        let d_rhs1 = [0.0, c.beta, c.mgl, -c.beta];
        let (u0, u1) = (c.alpha, -c.alpha);
        let (f0, f1) = (-p.r, -p.d);
        let row = |a: f64, b: f64| -> [f64; 4] {
            core::array::from_fn(|j| a * d_rhs0[j] + b * d_rhs1[j])
        };
        Linearization {
            a: [
                [0.0, 1.0, 0.0, 0.0],
                row(i11, i12),
                [0.0, 0.0, 0.0, 1.0],
                row(i21, i22),
            ],
            b: [0.0, i11 * u0 + i12 * u1, 0.0, i21 * u0 + i22 * u1],
            w: [0.0, i11 * f0 + i12 * f1, 0.0, i21 * f0 + i22 * f1],
        }
    }

    /// Jacobian of the nonlinear model at the origin by central differences with one Richardson
    /// extrapolation step, `(4 D(h/2) - D(h)) / 3`, whose error is O(h^4): with h = 1e-3 both
    /// truncation (~1e-12) and round-off (~eps |f| / h ~ 1e-11) stay far below what the closed
    /// form is checked to, so a disagreement means a modelling error, not numerical noise.
    pub fn finite_difference(p: &Params, h: f64) -> Self {
        let plant = Plant::new(PlantConfig::new(*p));
        // rates(x, V, F_d) with F_d applied at height d, the paper's W column.
        let f = |x: [f64; 4], v: f64, fd: f64| plant.rates(x, v, Push::at_height(fd, p.d));
        // Derivative of every output along one input direction (state j, or V, or F_d).
        let along = |dir: &dyn Fn(f64) -> ([f64; 4], f64, f64)| -> [f64; 4] {
            let central = |h: f64| -> [f64; 4] {
                let (xp, vp, fp) = dir(h);
                let (xm, vm, fm) = dir(-h);
                let (yp, ym) = (f(xp, vp, fp), f(xm, vm, fm));
                core::array::from_fn(|i| (yp[i] - ym[i]) / (2.0 * h))
            };
            let (coarse, fine) = (central(h), central(0.5 * h));
            core::array::from_fn(|i| (4.0 * fine[i] - coarse[i]) / 3.0)
        };
        let mut a = [[0.0; 4]; 4];
        for j in 0..4 {
            let col = along(&|e| {
                let mut x = [0.0; 4];
                x[j] = e;
                (x, 0.0, 0.0)
            });
            for (i, row) in a.iter_mut().enumerate() {
                row[j] = col[i];
            }
        }
        let b = along(&|e| ([0.0; 4], e, 0.0));
        let w = along(&|e| ([0.0; 4], 0.0, e));
        Linearization { a, b, w }
    }

    pub fn a_matrix(&self) -> Matrix4<f64> {
        Matrix4::from_fn(|i, j| self.a[i][j])
    }

    /// Eigenvalues of A (open-loop poles), sorted by real part, descending. Computed from the real
    /// Schur form; `None` when the QR iteration does not converge (never seen for a physical set).
    pub fn open_loop_poles(&self) -> Option<Vec<Pole>> {
        let schur = nalgebra::linalg::Schur::try_new(self.a_matrix(), f64::EPSILON, 10_000)?;
        let mut poles: Vec<Pole> = schur
            .complex_eigenvalues()
            .iter()
            .map(|z| Pole { re: z.re, im: z.im })
            .collect();
        poles.sort_by(|x, y| y.re.total_cmp(&x.re).then(y.im.total_cmp(&x.im)));
        Some(poles)
    }

    /// Largest absolute entry-wise difference to another linearization (A, B and W together).
    pub fn max_abs_difference(&self, other: &Linearization) -> f64 {
        let mut worst: f64 = 0.0;
        for i in 0..4 {
            for j in 0..4 {
                worst = worst.max((self.a[i][j] - other.a[i][j]).abs());
            }
            worst = worst.max((self.b[i] - other.b[i]).abs());
            worst = worst.max((self.w[i] - other.w[i]).abs());
        }
        worst
    }
}
