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

/// Most runs one campaign may plan: every scenario at every sweep point (grid points times
/// Monte Carlo draws). The plan is built, and every run's spec validated and stored, before
/// anything runs, so this is checked from the sweep's sizes alone, before any point is
/// expanded. A planned run costs about a kilobyte before its spec, so the plan stays around
/// 10 MB; a server refuses campaigns far smaller than this (`limits.max_runs_per_campaign`).
pub const MAX_RUNS: usize = 10_000;

/// Most bytes of spec (as JSON) a campaign's runs may hold together: each run is validated,
/// stored and queued with its own copy of the campaign and of its scenario, so a sweep
/// multiplies the scenario's size (a long profile, many segments) by its run count. 16 MiB is
/// a thousand runs of a 16 kB scenario; in memory a spec is at most about three times its
/// JSON, so a whole plan stays well under 100 MB.
pub const MAX_PLANNED_SPEC_BYTES: u64 = 16 << 20;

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

fn too_many_runs(n: Option<usize>, what: &str) -> String {
    let n = n.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string());
    format!("{n} runs {what} is more than the {MAX_RUNS} a campaign may plan")
}

/// Runs the campaign plans (every scenario at every sweep point), from the sizes alone, refused
/// over [`MAX_RUNS`] before anything is expanded.
pub fn run_count(spec: &CampaignSpec) -> Result<usize, SpecError> {
    let scenarios = spec.scenarios.len();
    if scenarios > MAX_RUNS {
        return Err(bad("scenarios".into(), too_many_runs(Some(scenarios), "")));
    }
    let total = (spec.sweep.points_per_scenario()).and_then(|p| p.checked_mul(scenarios));
    match total {
        Some(n) if n <= MAX_RUNS => Ok(n),
        n => Err(bad(
            "sweep".into(),
            too_many_runs(n, &format!("({scenarios} scenarios at every sweep point)")),
        )),
    }
}

/// Refuses a campaign whose runs would hold more than [`MAX_PLANNED_SPEC_BYTES`] of spec
/// together: each run holds the campaign's own fields and its scenario (see [`apply`]).
/// Measured as JSON without building any of it, so the check costs one pass over the spec.
pub fn check_planned_size(spec: &CampaignSpec) -> Result<(), SpecError> {
    let points = run_count(spec)? / spec.scenarios.len().max(1);
    let base = json_len(&single(spec, None));
    let mut total = 0u64;
    // (bytes, index) of the largest scenario, for the message.
    let mut largest = (0u64, 0usize);
    for (i, scenario) in spec.scenarios.iter().enumerate() {
        let size = json_len(scenario);
        if i == 0 || size > largest.0 {
            largest = (size, i);
        }
        let per_run = base.saturating_add(size);
        total = total.saturating_add(per_run.saturating_mul(points as u64));
    }
    if total <= MAX_PLANNED_SPEC_BYTES {
        return Ok(());
    }
    let mib = |b: u64| b as f64 / f64::from(1u32 << 20);
    let reason = format!(
        "the {} planned runs would hold {:.1} MiB of spec in all (each its own copy of the campaign, {} bytes, and of its scenario; the largest is scenarios[{}], {} bytes), more than the {:.0} MiB a campaign may plan: fewer sweep points or a smaller scenario",
        points * spec.scenarios.len(),
        mib(total),
        base,
        largest.1,
        largest.0,
        mib(MAX_PLANNED_SPEC_BYTES),
    );
    let field = if points > 1 { "sweep" } else { "scenarios" };
    Err(bad(field.into(), reason))
}

/// The JSON length of `value`, counted as it is written (nothing is kept).
fn json_len(value: &impl Serialize) -> u64 {
    struct Count(u64);
    impl std::io::Write for Count {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0 += buf.len() as u64;
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut count = Count(0);
    // Serializing these types cannot fail (no maps with non-string keys); a failure counts 0.
    let _ = serde_json::to_writer(&mut count, value);
    count.0
}

/// A copy of the campaign's own fields with no sweep and only scenario `index` (or none), as
/// index 0: what one run holds. The other scenarios are never copied, so building a run's
/// spec costs that run's size, not the whole campaign's.
fn single(spec: &CampaignSpec, index: Option<usize>) -> CampaignSpec {
    CampaignSpec {
        name: spec.name.clone(),
        description: spec.description.clone(),
        seed: spec.seed,
        plant: spec.plant.clone(),
        link: spec.link.clone(),
        timing: spec.timing,
        controller: spec.controller,
        firmware: spec.firmware.clone(),
        scenarios: index
            .and_then(|i| spec.scenarios.get(i))
            .cloned()
            .into_iter()
            .collect(),
        sweep: SweepSpec::default(),
    }
}

/// Every run of the campaign, in order: each scenario at each sweep point. Only for a
/// validated spec ([`CampaignSpec::validate`] bounds the count with [`run_count`]).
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
    let mut out = single(spec, Some(plan.scenario));
    let Some(scenario) = out.scenarios.first_mut() else {
        return Err(bad(
            "scenarios".into(),
            format!(
                "the plan names scenario {}, which is not there",
                plan.scenario
            ),
        ));
    };
    scenario.name = plan.label.clone();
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn campaign(extra: &str) -> String {
        format!(
            r#"{{"name": "c", "link": "in-process",
                "scenarios": [{{"name": "s", "duration_s": 0.1}}]{extra}}}"#
        )
    }

    fn refused(text: &str) -> SpecError {
        CampaignSpec::from_json(text).expect_err("must be refused")
    }

    #[test]
    fn a_grid_product_past_usize_is_refused_from_the_sizes_without_overflow() {
        let symbols = [
            "M", "l_cg", "d", "I_cg", "m", "r", "J", "J_m", "b_m", "K_t", "K_e", "R_m", "n",
            "V_max", "g",
        ];
        let mut sweep = SweepSpec::default();
        for s in symbols {
            sweep
                .cartesian
                .insert(format!("params.{s}"), (1..=30).map(f64::from).collect());
        }
        assert_eq!(sweep.points_per_scenario(), None, "30^15 does not fit");
        let started = Instant::now();
        let e = sweep.validate().unwrap_err();
        assert_eq!(e.field, "sweep");
        assert!(e.reason.contains("more than 2^64"), "{e}");
        assert!(started.elapsed() < Duration::from_secs(1));
    }

    #[test]
    fn runs_are_counted_over_every_scenario_before_any_is_expanded() {
        let scenarios = vec![r#"{"name": "s", "duration_s": 0.1}"#; 2000].join(",");
        let text = format!(
            r#"{{"name": "c", "scenarios": [{scenarios}],
                "sweep": {{"monte_carlo": {{"runs": 5000, "ranges": {{"push_scale": [0.5, 1.5]}}}}}}}}"#
        );
        let started = Instant::now();
        let e = refused(&text);
        assert_eq!(e.field, "sweep", "{e}");
        assert!(e.reason.contains("10000000 runs"), "{e}");
        assert!(started.elapsed() < Duration::from_secs(2));

        let e = refused(&format!(
            r#"{{"name": "c", "scenarios": [{}]}}"#,
            vec![r#"{"name": "s", "duration_s": 0.1}"#; MAX_RUNS + 1].join(",")
        ));
        assert_eq!(e.field, "scenarios", "{e}");

        let spec = CampaignSpec::from_json(&campaign(
            r#", "sweep": {"cartesian": {"push_scale": [1, 2, 3]}, "monte_carlo": {"runs": 4, "ranges": {"seed": [0, 9]}}}"#,
        ))
        .unwrap();
        assert_eq!(run_count(&spec).unwrap(), 12);
        assert_eq!(plan(&spec).len(), 12);
    }

    #[test]
    fn a_scenario_copied_into_every_run_of_a_sweep_is_bounded_in_all() {
        // About 1.2 MB of points: fine once, not once per each of 20 runs.
        let points: Vec<String> = (0..100_000).map(|i| format!("[{i},1]")).collect();
        let profile = format!(
            r#"{{"name": "c", "scenarios": [{{"name": "s", "duration_s": 0.1,
                "disturbance": [{{"type": "profile", "points": [{}]}}]}}]"#,
            points.join(",")
        );
        CampaignSpec::from_json(&format!("{profile}}}")).unwrap();
        let scales: Vec<String> = (1..=20).map(|i| i.to_string()).collect();
        let e = refused(&format!(
            r#"{profile}, "sweep": {{"cartesian": {{"push_scale": [{}]}}}}}}"#,
            scales.join(",")
        ));
        assert_eq!(e.field, "sweep", "{e}");
        assert!(e.reason.contains("scenarios[0]"), "{e}");
    }

    #[test]
    fn a_run_holds_only_its_own_scenario() {
        let spec = CampaignSpec::from_json(
            r#"{"name": "c", "link": "in-process", "description": "d",
                "scenarios": [{"name": "a", "duration_s": 0.1}, {"name": "b", "duration_s": 0.2}],
                "sweep": {"cartesian": {"push_scale": [0.5, 1]}}}"#,
        )
        .unwrap();
        let plans = plan(&spec);
        assert_eq!(plans.len(), 4);
        let run = apply(&spec, &plans[3]).unwrap();
        assert_eq!(run.scenarios.len(), 1);
        assert_eq!(run.scenarios[0].name, "b[push_scale=1]");
        assert_eq!(
            (run.scenarios[0].duration_s, run.scenarios[0].push_scale),
            (0.2, 1.0)
        );
        assert_eq!(run.description.as_deref(), Some("d"));
        assert!(run.sweep.is_empty());
        let bad = RunPlan {
            scenario: 7,
            ..plans[0].clone()
        };
        assert_eq!(apply(&spec, &bad).unwrap_err().field, "scenarios");
    }
}
