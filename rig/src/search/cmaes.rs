//! CMA-ES (Hansen's (mu/mu_w, lambda) covariance matrix adaptation evolution strategy, with the
//! default parameters of "The CMA Evolution Strategy: A Tutorial", 2016), in ask-and-tell form
//! so that each generation is one batch of runs. The search box is normalised to `[0, 1]^n`
//! and a sample outside it is reflected back in, so the strategy itself stays unbounded.
//!
//! Written here rather than taken from the `cmaes` crate: that crate evaluates its objective
//! one point per call (or on its own rayon pool), which does not fit an evaluation that is a
//! batch of rig runs handed to a server's queue, and it would bring a second nalgebra and rand
//! into the build. This one is the tutorial's update rules on the nalgebra the plant already
//! uses, seeded from the search's seed.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use wiprig_plant_emulator::rng::NoiseRng;

pub struct Cmaes {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    chi_n: f64,
    mean: DVector<f64>,
    sigma: f64,
    cov: DMatrix<f64>,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    generation: u32,
    rng: NoiseRng,
    /// This generation's steps `y_k` (sampled in `ask`, ranked in `tell`).
    steps: Vec<DVector<f64>>,
}

/// `u` folded into `[0, 1]` by reflection at the edges.
pub fn reflect(u: f64) -> f64 {
    let r = u.rem_euclid(2.0);
    if r > 1.0 { 2.0 - r } else { r }
}

impl Cmaes {
    /// A strategy over `n` normalised coordinates, starting at the box's centre with a step of
    /// 0.3 (about a third of the box, as the tutorial advises).
    pub fn new(n: usize, rng: NoiseRng) -> Self {
        let nf = n as f64;
        let lambda = 4 + (3.0 * nf.ln()).floor() as usize;
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Self {
            n,
            lambda,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            mean: DVector::from_element(n, 0.5),
            sigma: 0.3,
            cov: DMatrix::identity(n, n),
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            generation: 0,
            rng,
            steps: Vec::new(),
        }
    }

    /// Points per generation.
    pub fn lambda(&self) -> usize {
        self.lambda
    }

    fn eigen(&self) -> (DMatrix<f64>, DVector<f64>) {
        let e = SymmetricEigen::new(self.cov.clone());
        let d = e.eigenvalues.map(|v| v.max(1e-20).sqrt());
        (e.eigenvectors, d)
    }

    /// This generation's points, in normalised coordinates folded into the box.
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        let (b, d) = self.eigen();
        self.steps = (0..self.lambda)
            .map(|_| {
                let z = DVector::from_fn(self.n, |_, _| self.rng.gaussian());
                &b * z.component_mul(&d)
            })
            .collect();
        self.steps
            .iter()
            .map(|y| {
                (&self.mean + y * self.sigma)
                    .iter()
                    .map(|u| reflect(*u))
                    .collect()
            })
            .collect()
    }

    /// Updates the strategy with the objective (to minimise) of each point `ask` gave, in order.
    pub fn tell(&mut self, values: &[f64]) {
        let mut order: Vec<usize> = (0..self.steps.len().min(values.len())).collect();
        order.sort_by(|a, b| values[*a].total_cmp(&values[*b]));
        let y_w = order
            .iter()
            .zip(&self.weights)
            .fold(DVector::zeros(self.n), |acc, (k, w)| {
                acc + &self.steps[*k] * *w
            });
        self.mean += &y_w * self.sigma;
        // Keep the mean in the box, where the points are.
        self.mean.apply(|u| *u = reflect(*u));
        let (b, d) = self.eigen();
        let inv_sqrt = &b * DMatrix::from_diagonal(&d.map(|v| 1.0 / v)) * b.transpose();
        self.p_sigma = &self.p_sigma * (1.0 - self.c_sigma)
            + &inv_sqrt * &y_w * (self.c_sigma * (2.0 - self.c_sigma) * self.mu_eff).sqrt();
        self.generation += 1;
        let norm = self.p_sigma.norm()
            / (1.0 - (1.0 - self.c_sigma).powi(2 * self.generation as i32)).sqrt();
        let h_sigma = if norm < (1.4 + 2.0 / (self.n as f64 + 1.0)) * self.chi_n {
            1.0
        } else {
            0.0
        };
        self.p_c = &self.p_c * (1.0 - self.c_c)
            + &y_w * (h_sigma * (self.c_c * (2.0 - self.c_c) * self.mu_eff).sqrt());
        let rank_mu = order
            .iter()
            .zip(&self.weights)
            .fold(DMatrix::zeros(self.n, self.n), |acc, (k, w)| {
                acc + &self.steps[*k] * self.steps[*k].transpose() * *w
            });
        let rank_one = &self.p_c * self.p_c.transpose()
            + &self.cov * ((1.0 - h_sigma) * self.c_c * (2.0 - self.c_c));
        self.cov =
            &self.cov * (1.0 - self.c_1 - self.c_mu) + rank_one * self.c_1 + rank_mu * self.c_mu;
        // Symmetric by construction; rounding is kept from drifting it.
        self.cov = (&self.cov + self.cov.transpose()) * 0.5;
        self.sigma *=
            ((self.c_sigma / self.d_sigma) * (self.p_sigma.norm() / self.chi_n - 1.0)).exp();
        self.sigma = self.sigma.clamp(1e-8, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_finds_the_minimum_of_a_shifted_ill_conditioned_quadratic() {
        // f(u) = sum 10^(2i/(n-1)) (u_i - c_i)^2, minimum at c inside the box.
        let c = [0.2, 0.7, 0.35, 0.9];
        let f = |u: &[f64]| -> f64 {
            u.iter()
                .zip(c)
                .enumerate()
                .map(|(i, (x, ci))| 10f64.powf(2.0 * i as f64 / 3.0) * (x - ci).powi(2))
                .sum()
        };
        let mut es = Cmaes::new(4, NoiseRng::new(1, 0));
        let mut best = f64::INFINITY;
        for _ in 0..150 {
            let points = es.ask();
            let values: Vec<f64> = points.iter().map(|p| f(p)).collect();
            best = values.iter().copied().fold(best, f64::min);
            es.tell(&values);
        }
        assert!(best < 1e-8, "{best}");
    }

    #[test]
    fn reflection_folds_into_the_box() {
        for (u, r) in [
            (0.3, 0.3),
            (1.2, 0.8),
            (-0.1, 0.1),
            (2.3, 0.3),
            (-1.25, 0.75),
        ] {
            assert!((reflect(u) - r).abs() < 1e-12, "{u}");
        }
    }
}
