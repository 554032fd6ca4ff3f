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

use super::spec::{CampaignSpec, SpecError};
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

/// One run of a sweep: which scenario, with which parameter values.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunPlan {
    pub scenario: usize,
    /// `name[param=value,...]`, or the scenario's name without a sweep.
    pub label: String,
    pub values: Vec<(String, f64)>,
}

const MAX_RUNS: usize = 100_000;

fn bad(field: String, reason: impl Into<String>) -> SpecError {
    SpecError {
        field,
        reason: reason.into(),
    }
}

fn check_name(field: &str, name: &str) -> Result<(), SpecError> {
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
        let grid: usize = self.cartesian.values().map(Vec::len).product();
        let draws = self.monte_carlo.as_ref().map_or(1, |m| m.runs as usize);
        if grid.saturating_mul(draws) > MAX_RUNS {
            return Err(bad(
                "sweep".into(),
                format!(
                    "{} runs per scenario is more than the {MAX_RUNS} allowed",
                    grid.saturating_mul(draws)
                ),
            ));
        }
        Ok(())
    }

    /// The parameter sets of one scenario: grid points times Monte Carlo draws.
    fn points(&self) -> Vec<Vec<(String, f64)>> {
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

/// Every run of the campaign, in order: each scenario at each sweep point.
pub fn plan(spec: &CampaignSpec) -> Vec<RunPlan> {
    let points = spec.sweep.points();
    let mut plans = Vec::new();
    for (i, s) in spec.scenarios.iter().enumerate() {
        for values in &points {
            let label = if values.is_empty() {
                s.name.clone()
            } else {
                let parts: Vec<String> = values
                    .iter()
                    .map(|(n, v)| {
                        format!("{n}={v:.6}")
                            .trim_end_matches('0')
                            .trim_end_matches('.')
                            .to_string()
                    })
                    .collect();
                format!("{}[{}]", s.name, parts.join(","))
            };
            plans.push(RunPlan {
                scenario: i,
                label,
                values: values.clone(),
            });
        }
    }
    plans
}

/// The campaign as this run sees it: a copy with the plan's values applied and only the plan's
/// scenario left (as index 0). Validated, so a bad combination (e.g. a weight the body cannot
/// hold) is refused with the field named.
pub fn apply(spec: &CampaignSpec, plan: &RunPlan) -> Result<CampaignSpec, SpecError> {
    let mut out = spec.clone();
    out.sweep = SweepSpec::default();
    out.scenarios = vec![spec.scenarios[plan.scenario].clone()];
    out.scenarios[0].name = plan.label.clone();
    for (name, v) in &plan.values {
        let field = || format!("sweep.{name}");
        match name.as_str() {
            "push_scale" => out.scenarios[0].push_scale = *v,
            "seed" => {
                if *v < 0.0 || v.fract() != 0.0 {
                    return Err(bad(
                        field(),
                        format!("a seed must be a whole number >= 0, got {v}"),
                    ));
                }
                out.seed = *v as u64;
            }
            "controller.h" => out.scenarios[0].controller.h = Some(*v),
            "controller.observer_pole" => out.scenarios[0].controller.observer_pole = Some(*v),
            "upper_weight_kg" => set_param(&mut out, "upper_weight_kg", *v),
            other => set_param(&mut out, other.trim_start_matches("params."), *v),
        }
    }
    out.validate()?;
    Ok(out)
}

fn set_param(spec: &mut CampaignSpec, key: &str, v: f64) {
    if !spec.plant.params.is_object() {
        spec.plant.params = serde_json::json!({"base": "reference"});
    }
    if let Some(map) = spec.plant.params.as_object_mut() {
        map.insert(key.to_string(), serde_json::json!(v));
    }
}
