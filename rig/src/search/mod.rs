//! Worst-case search: the input that breaks the controller, its smallest form, and the
//! envelope it survives. A campaign's `search` section names a scenario, the numbers to vary
//! (sweep axes or spec paths, each with its range), a method and a budget of runs:
//!
//! ```json
//! "search": {"scenario": "hfmc-on",
//!            "vary": {"push_scale": [0.2, 6.0]},
//!            "method": "cmaes", "budget": 60, "seed": 1,
//!            "shrink": "push_scale", "tolerance": 0.002,
//!            "envelope": {"x": {"upper_weight_kg": [0, 5, 10]}, "y": "push_scale"}}
//! ```
//!
//! Every evaluation is a run of the scenario at a point, judged by its robustness (see
//! [`crate::robustness`]): the search minimises it, and a negative one is a falsification. The
//! engine here only chooses points and reads robustness; who runs the points (threads of this
//! process, a server's queue) is the caller's [`Evaluate`].

mod cmaes;
mod methods;
#[cfg(test)]
mod tests;

pub use methods::run;

use crate::error::SpecError;
use crate::plan::spec_path;
use crate::spec::CampaignSpec;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Most runs one search may spend (its budget, its shrink and its envelope together).
pub const MAX_EVALUATIONS: u32 = 10_000;

/// How the search chooses its points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// CMA-ES: a population per batch whose distribution adapts toward low robustness.
    Cmaes,
    /// Uniform random points in the box (a baseline).
    Random,
    /// A Latin hypercube of `budget` points: every axis cut in `budget` strata, one point per
    /// stratum (a baseline that covers the box evenly).
    Lhs,
    /// One axis: the boundary between holding and failing, by bisection between its ends.
    Bisect,
}

/// `"envelope": {"x": {"upper_weight_kg": [0, 5, 10]}, "y": "push_scale"}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeSpec {
    /// One axis and its values: a boundary is found at each.
    pub x: BTreeMap<String, Vec<f64>>,
    /// The axis the boundary is in; its range is `vary`'s.
    pub y: String,
    /// Relative width the boundary is bisected to (default: the search's).
    #[serde(default)]
    pub tolerance: Option<f64>,
    /// Points of the coarse grid the boundary is bracketed on first.
    #[serde(default = "default_grid")]
    pub grid: u32,
}

fn default_grid() -> u32 {
    8
}

/// A campaign's `search` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchSpec {
    /// The scenario searched: its name, or its index.
    pub scenario: ScenarioRef,
    /// The numbers varied and their ranges `[low, high]`: sweep axes (`push_scale`,
    /// `upper_weight_kg`, `params.<symbol>`, `controller.h`, `controller.observer_pole`) or
    /// spec paths (`scenarios[0].disturbance.segments[0].duration_s`).
    pub vary: BTreeMap<String, [f64; 2]>,
    pub method: Method,
    pub budget: u32,
    #[serde(default)]
    pub seed: u64,
    /// From the worst falsifying point, the smallest value of this axis that still fails.
    #[serde(default)]
    pub shrink: Option<String>,
    /// Relative width shrink and bisection stop at.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    #[serde(default)]
    pub envelope: Option<EnvelopeSpec>,
    /// A second method (`random` or `lhs`) run over the same box with the same budget and
    /// seed after the search, so its convergence can be compared with a baseline's.
    #[serde(default)]
    pub baseline: Option<Method>,
}

fn default_tolerance() -> f64 {
    0.002
}

/// A scenario by name or by index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ScenarioRef {
    Index(usize),
    Name(String),
}

fn bad(field: impl Into<String>, reason: impl Into<String>) -> SpecError {
    SpecError::new(field, reason)
}

impl SearchSpec {
    /// The campaign's index of the searched scenario.
    pub fn scenario_index(&self, spec: &CampaignSpec) -> Result<usize, SpecError> {
        match &self.scenario {
            ScenarioRef::Index(i) if *i < spec.scenarios.len() => Ok(*i),
            ScenarioRef::Name(n) => {
                spec.scenarios
                    .iter()
                    .position(|s| s.name == *n)
                    .ok_or_else(|| {
                        let names: Vec<&str> =
                            spec.scenarios.iter().map(|s| s.name.as_str()).collect();
                        bad(
                            "search.scenario",
                            format!("no scenario `{n}` (there are: {})", names.join(", ")),
                        )
                    })
            }
            ScenarioRef::Index(i) => Err(bad(
                "search.scenario",
                format!("no scenario {i}: the campaign has {}", spec.scenarios.len()),
            )),
        }
    }

    /// Checks the section against its campaign, naming the field at fault: every varied name
    /// is an axis or a path that is there, every range is `[low, high]` with low < high and
    /// makes runs within `limits` at both ends, the campaign is lockstep, and the scenario has
    /// criteria to be judged by. Returns the searched scenario's index.
    pub fn validate(
        &self,
        spec: &CampaignSpec,
        limits: &crate::plan::Limits,
    ) -> Result<usize, SpecError> {
        let scenario = self.scenario_index(spec)?;
        if spec.timing.mode != crate::spec::TimingMode::Lockstep {
            return Err(bad(
                "timing.mode",
                "a search runs lockstep (its runs are many, independent and reproducible); \
                 replay a case it finds in real time with `wiprig run --from-search`",
            ));
        }
        if spec.scenarios[scenario].criteria.is_empty() {
            return Err(bad(
                "search.scenario",
                "the scenario has no criteria: a search minimises the robustness they give",
            ));
        }
        if self.vary.is_empty() {
            return Err(bad("search.vary", "names nothing to vary"));
        }
        for (name, [lo, hi]) in &self.vary {
            let field = format!("search.vary.{name}");
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(bad(
                    field,
                    format!("must be [low, high] with low < high, got [{lo}, {hi}]"),
                ));
            }
            check_axis(&field, name)?;
            // Both ends must make a run the plant can take (a weight it cannot hold, a
            // negative duration): refused now, not as a failed evaluation later.
            for v in [*lo, *hi] {
                check_point(spec, scenario, limits, &field, &[(name.clone(), v)])?;
            }
        }
        let most = (MAX_EVALUATIONS as usize).min(limits.max_runs) as u32;
        if !(1..=most).contains(&self.budget) {
            return Err(bad(
                "search.budget",
                format!("must be in 1..={most}, got {}", self.budget),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 0.5) {
            return Err(bad(
                "search.tolerance",
                format!("must be in (0, 0.5), got {}", self.tolerance),
            ));
        }
        if self.method == Method::Bisect && self.vary.len() != 1 {
            return Err(bad(
                "search.method",
                format!("bisect varies one axis, `vary` names {}", self.vary.len()),
            ));
        }
        if let Some(b) = self.baseline
            && !matches!(b, Method::Random | Method::Lhs)
        {
            return Err(bad(
                "search.baseline",
                format!("must be `random` or `lhs`, got {b:?}"),
            ));
        }
        if let Some(axis) = &self.shrink
            && !self.vary.contains_key(axis)
        {
            return Err(bad(
                "search.shrink",
                format!("`{axis}` is not one of `vary`'s"),
            ));
        }
        if let Some(env) = &self.envelope {
            let [(x, values)] = env.x.iter().collect::<Vec<_>>()[..] else {
                return Err(bad("search.envelope.x", "names one axis and its values"));
            };
            check_axis(&format!("search.envelope.x.{x}"), x)?;
            if values.is_empty() || values.len() > 100 || values.iter().any(|v| !v.is_finite()) {
                return Err(bad(
                    format!("search.envelope.x.{x}"),
                    "needs 1 to 100 finite values",
                ));
            }
            if !self.vary.contains_key(&env.y) {
                return Err(bad(
                    "search.envelope.y",
                    format!(
                        "`{}` is not one of `vary`'s (its range is the boundary's)",
                        env.y
                    ),
                ));
            }
            if *x == env.y {
                return Err(bad("search.envelope.y", "is the same axis as `x`"));
            }
            // Each x value with y's range: runs the plant can take, within the limits.
            let [y_lo, y_hi] = self.vary[&env.y];
            for (i, v) in values.iter().enumerate() {
                for y in [y_lo, y_hi] {
                    let point = [(x.clone(), *v), (env.y.clone(), y)];
                    check_point(
                        spec,
                        scenario,
                        limits,
                        &format!("search.envelope.x.{x}[{i}]"),
                        &point,
                    )?;
                }
            }
            if !(2..=100).contains(&env.grid) {
                return Err(bad("search.envelope.grid", "must be in 2..=100"));
            }
            if let Some(t) = env.tolerance
                && !(t.is_finite() && t > 0.0 && t < 0.5)
            {
                return Err(bad("search.envelope.tolerance", "must be in (0, 0.5)"));
            }
        }
        Ok(scenario)
    }
}

/// Whether `point` makes a run of the scenario the plant can take within `limits` (a weight
/// it cannot hold, a negative duration, a scenario over the length limit): refused now, naming
/// `field`, not as a failed evaluation later.
fn check_point(
    spec: &CampaignSpec,
    scenario: usize,
    limits: &crate::plan::Limits,
    field: &str,
    point: &[(String, f64)],
) -> Result<(), SpecError> {
    crate::plan::Plan::at_points(spec, scenario, &[point.to_vec()], limits)
        .map(drop)
        .map_err(|e| {
            let at: Vec<String> = point.iter().map(|(n, v)| format!("{n}={v}")).collect();
            bad(
                field,
                format!("at {}: {}: {}", at.join(", "), e.field, e.reason),
            )
        })
}

fn check_axis(field: &str, name: &str) -> Result<(), SpecError> {
    if spec_path::is_path(name) {
        return Ok(());
    }
    if name == "seed" {
        return Err(bad(field, "the seed is not a number to search over"));
    }
    crate::sweep::check_name(field.rsplit_once('.').map_or(field, |(f, _)| f), name)
        .map_err(|e| bad(field, e.reason))
}

/// The campaign that replays a case a search found: scenario `scenario` of `campaign` alone,
/// at `point`, applied as the search applied it; named `NAME/PICK`. Its link, firmware and
/// timing are the campaign's until the caller changes them (a replay on the C firmware, the
/// pty link, the board in real time).
pub fn replay_spec(
    campaign: &CampaignSpec,
    scenario: usize,
    point: &BTreeMap<String, f64>,
    pick: &str,
) -> Result<CampaignSpec, SpecError> {
    let mut spec = campaign.clone();
    spec.search = None;
    let point: Point = point.iter().map(|(n, v)| (n.clone(), *v)).collect();
    let plan =
        crate::plan::Plan::at_points(&spec, scenario, &[point], &crate::plan::Limits::default())
            .map_err(|e| {
                bad(
                    format!("{pick}.point"),
                    format!("{}: {}", e.field, e.reason),
                )
            })?;
    let mut replay = plan.runs[0].spec().clone();
    replay.name = format!("{}/{pick}", campaign.name);
    Ok(replay)
}

/// A point: a value for each varied name.
pub type Point = Vec<(String, f64)>;

/// What one evaluation gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluated {
    pub point: BTreeMap<String, f64>,
    pub robustness: f64,
    /// The run it was, where the caller stored it (a server's run id).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run: Option<i64>,
}

/// Runs points and says how robust each was: in order, one per point. An evaluation that
/// could not be carried out is an error (the search stops with it).
pub trait Evaluate {
    fn evaluate(&mut self, points: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String>;
}

/// The boundary at one x value of the envelope.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Boundary {
    pub x: f64,
    /// The smallest y found failing (to the tolerance) past the last holding one; none when the
    /// whole range held, or when it failed from its start.
    pub boundary: Option<f64>,
    /// Whether the coarse grid held up to one point and failed from there on.
    pub monotone: bool,
    /// Whether the range's low end already failed.
    pub fails_from_start: bool,
}

/// What a search found: the same JSON from the CLI and the API.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SearchReport {
    pub method: Method,
    pub evaluations: u32,
    pub falsified: bool,
    pub worst: Option<Evaluated>,
    pub minimal: Option<Evaluated>,
    pub envelope: Vec<Boundary>,
    /// The evaluation (from 1) of the main search that first falsified, if one did: the
    /// measure falsification tools are compared by.
    pub first_falsified_at: Option<u32>,
    /// `[evaluation, best robustness so far]` after each batch of the main search.
    pub history: Vec<(u32, f64)>,
    /// The baseline's search of the same box, when one was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<Baseline>,
}

/// What the baseline method found over the same box and budget.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Baseline {
    pub method: Method,
    pub falsified: bool,
    pub first_falsified_at: Option<u32>,
    pub worst: Option<Evaluated>,
    /// `[evaluation, best robustness so far]`, counted from the baseline's start.
    pub history: Vec<(u32, f64)>,
}

/// Evaluates points as lockstep runs of the searched scenario on this process's threads,
/// `workers` at a time (what `wiprig search` and the bench use).
pub struct LocalRuns<'a> {
    pub spec: &'a CampaignSpec,
    pub scenario: usize,
    pub workers: usize,
}

impl Evaluate for LocalRuns<'_> {
    fn evaluate(&mut self, points: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String> {
        let plan = crate::plan::Plan::at_points(
            self.spec,
            self.scenario,
            points,
            &crate::plan::Limits::default(),
        )
        .map_err(|e| e.to_string())?;
        let devices = crate::link::SerialDevices::Paths;
        let runs = crate::campaign::run_all(
            &plan,
            self.workers,
            &devices,
            |_| crate::sink::NoSink,
            |_, _, _, _| {},
        );
        runs.into_iter()
            .map(|f| {
                let label = &plan.runs[f.run].label;
                let r = f.result.map_err(|e| format!("{label}: {e}"))?;
                let robustness = r
                    .metrics
                    .robustness
                    .ok_or_else(|| format!("{label}: no robustness (no criteria)"))?;
                Ok((robustness, None))
            })
            .collect()
    }
}
