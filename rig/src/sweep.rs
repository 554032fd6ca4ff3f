//! Sweeps: a campaign's scenarios run over a grid (cartesian product of named parameter values)
//! or over Monte Carlo draws from parameter ranges (seeded). Each point is an ordinary run of a
//! modified copy of the campaign, so a sweep point can be replayed on its own from its spec.
//!
//! Parameters a sweep may vary:
//! - `upper_weight_kg`: the paper's adjustable upper weight (updates M, l_cg, I_cg together);
//! - `push_scale`: multiplies every disturbance force of the scenario;
//! - `params.<symbol>`: a plant parameter (`params.K_t`, `params.M`): model mismatch, since the
//!   firmware keeps the model it was designed on;
//! - `controller.h`, `controller.observer_pole`: controller settings sent with `Configure`;
//! - `seed`: the noise seed.

use super::error::SpecError;
use super::plan::{MAX_RUNS, too_many_runs};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use wiprig_plant_emulator::rng::NoiseRng;

/// How a campaign's scenarios are repeated.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Every combination of the listed values.
    #[serde(default)]
    pub cartesian: BTreeMap<String, Vec<f64>>,
    #[serde(default)]
    pub monte_carlo: Option<MonteCarloSpec>,
}

/// `runs` draws, each parameter uniform in its `[low, high]` range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    pub runs: u32,
    #[serde(default)]
    pub seed: u64,
    pub ranges: BTreeMap<String, [f64; 2]>,
}

fn bad(field: String, reason: impl Into<String>) -> SpecError {
    SpecError {
        field,
        reason: reason.into(),
    }
}

pub(crate) fn check_name(field: &str, name: &str) -> Result<(), SpecError> {
    let ok = matches!(
        name,
        "upper_weight_kg" | "push_scale" | "controller.h" | "controller.observer_pole" | "seed"
    ) || name.strip_prefix("params.").is_some_and(|s| {
        [
            "M", "l_cg", "d", "I_cg", "m", "r", "J", "J_m", "b_m", "K_t", "K_e", "R_m", "n",
            "V_max", "g",
        ]
        .contains(&s)
    });
    if ok {
        Ok(())
    } else {
        Err(bad(
            format!("{field}.{name}"),
            "unknown sweep parameter (known: upper_weight_kg, push_scale, params.<symbol>, controller.h, controller.observer_pole, seed)",
        ))
    }
}

impl SweepSpec {
    pub fn is_empty(&self) -> bool {
        self.cartesian.is_empty() && self.monte_carlo.is_none()
    }

    pub fn validate(&self) -> Result<(), SpecError> {
        for (name, values) in &self.cartesian {
            check_name("sweep.cartesian", name)?;
            if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
                return Err(bad(
                    format!("sweep.cartesian.{name}"),
                    "needs at least one finite value",
                ));
            }
        }
        if let Some(mc) = &self.monte_carlo {
            if mc.runs == 0 {
                return Err(bad("sweep.monte_carlo.runs".into(), "must be at least 1"));
            }
            for (name, [lo, hi]) in &mc.ranges {
                check_name("sweep.monte_carlo.ranges", name)?;
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(bad(
                        format!("sweep.monte_carlo.ranges.{name}"),
                        format!("must be [low, high] with low <= high, got [{lo}, {hi}]"),
                    ));
                }
                if self.cartesian.contains_key(name) {
                    return Err(bad(
                        format!("sweep.monte_carlo.ranges.{name}"),
                        "is also swept on the grid",
                    ));
                }
            }
        }
        match self.points_per_scenario() {
            Some(n) if n <= MAX_RUNS => Ok(()),
            n => Err(bad("sweep".into(), too_many_runs(n, "per scenario"))),
        }
    }

    /// Sweep points per scenario (grid points times Monte Carlo draws), from the sizes alone;
    /// `None` when the product does not even fit a `usize`.
    pub fn points_per_scenario(&self) -> Option<usize> {
        let draws = self.monte_carlo.as_ref().map_or(1, |m| m.runs as usize);
        (self.cartesian.values()).try_fold(draws, |acc, values| acc.checked_mul(values.len()))
    }

    /// The parameter sets of one scenario: grid points times Monte Carlo draws. Only for a
    /// validated sweep: [`SweepSpec::validate`] bounds how many there are.
    pub(crate) fn points(&self) -> Vec<Vec<(String, f64)>> {
        let mut grid: Vec<Vec<(String, f64)>> = vec![vec![]];
        for (name, values) in &self.cartesian {
            grid = grid
                .into_iter()
                .flat_map(|p| {
                    values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.push((name.clone(), *v));
                        q
                    })
                })
                .collect();
        }
        let Some(mc) = &self.monte_carlo else {
            return grid;
        };
        let mut rng = NoiseRng::new(mc.seed, wiprig_plant_emulator::rng::stream::OTHER + 2);
        let mut out = Vec::with_capacity(grid.len() * mc.runs as usize);
        for p in &grid {
            for _ in 0..mc.runs {
                let mut q = p.clone();
                for (name, [lo, hi]) in &mc.ranges {
                    q.push((name.clone(), lo + (hi - lo) * rng.uniform()));
                }
                out.push(q);
            }
        }
        out
    }
}
