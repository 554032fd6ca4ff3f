//! From a campaign to its runs: how many there are (from the sizes alone), what they weigh,
//! and each run's own spec (the campaign with its sweep point applied and only its scenario).

use super::MAX_RUNS;
use crate::error::SpecError;
use crate::spec::CampaignSpec;
use crate::sweep::SweepSpec;
use serde::Serialize;

/// Most bytes of spec (as JSON) a campaign's runs may hold together: each run is validated,
/// stored and queued with its own copy of the campaign and of its scenario, so a sweep
/// multiplies the scenario's size (a long profile, many segments) by its run count. 16 MiB is
/// a thousand runs of a 16 kB scenario; in memory a spec is at most about three times its
/// JSON, so a whole plan stays well under 100 MB.
pub const MAX_PLANNED_SPEC_BYTES: u64 = 16 << 20;

fn bad(field: String, reason: impl Into<String>) -> SpecError {
    SpecError::new(field, reason)
}

/// One run of a sweep: which scenario, with which parameter values.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(super) struct RunPlan {
    pub(super) scenario: usize,
    /// `name[param=value,...]`, or the scenario's name without a sweep.
    pub(super) label: String,
    pub(super) values: Vec<(String, f64)>,
}

pub(crate) fn too_many_runs(n: Option<usize>, what: &str) -> String {
    let n = n.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string());
    format!("{n} runs {what} is more than the {MAX_RUNS} a campaign may plan")
}

/// Runs the campaign plans (every scenario at every sweep point), from the sizes alone, refused
/// over [`MAX_RUNS`] before anything is expanded.
pub(super) fn run_count(spec: &CampaignSpec) -> Result<usize, SpecError> {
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
pub(super) fn check_planned_size(spec: &CampaignSpec) -> Result<(), SpecError> {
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
        line: spec.line,
        scenarios: index
            .and_then(|i| spec.scenarios.get(i))
            .cloned()
            .into_iter()
            .collect(),
        sweep: SweepSpec::default(),
        requires: spec.requires.clone(),
        // A run is one point: the search that chose it is its campaign's.
        search: None,
        // The gate compares campaigns, not one run.
        gate: Default::default(),
    }
}

/// Every run of the campaign, in order: each scenario at each sweep point. Only for a
/// validated spec ([`CampaignSpec::validate`] bounds the count with [`run_count`]).
pub(super) fn points(spec: &CampaignSpec) -> Vec<RunPlan> {
    let points = spec.sweep.points();
    let mut plans = Vec::new();
    for (i, s) in spec.scenarios.iter().enumerate() {
        for values in &points {
            let label = label(&s.name, values);
            plans.push(RunPlan {
                scenario: i,
                label,
                values: values.clone(),
            });
        }
    }
    plans
}

/// `name[param=value,...]`, or `name` without values.
pub(super) fn label(name: &str, values: &[(String, f64)]) -> String {
    if values.is_empty() {
        return name.to_string();
    }
    let parts: Vec<String> = values
        .iter()
        .map(|(n, v)| {
            format!("{n}={v:.6}")
                .trim_end_matches('0')
                .trim_end_matches('.')
                .to_string()
        })
        .collect();
    format!("{name}[{}]", parts.join(","))
}

/// The campaign as this run sees it: a copy with the plan's values applied and only the plan's
/// scenario left (as index 0). Validated, so a bad combination (e.g. a weight the body cannot
/// hold) is refused with the field named.
pub(super) fn apply(spec: &CampaignSpec, plan: &RunPlan) -> Result<CampaignSpec, SpecError> {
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
    let mut paths: Vec<(&str, f64)> = Vec::new();
    for (name, v) in &plan.values {
        if super::spec_path::is_path(name) {
            paths.push((name.as_str(), *v));
            continue;
        }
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
    let out = super::spec_path::set_all(out, plan.scenario, &paths)?;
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
