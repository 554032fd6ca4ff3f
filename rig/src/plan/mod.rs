//! The planner: the one place where a campaign spec becomes runs.
//!
//! [`Plan::build`] validates the spec once, applies the caller's [`Limits`], checks that the
//! link can carry the loop, and expands the sweep into [`PlannedRun`]s, each with its own exact
//! spec (validated too: a sweep point may ask for a body the plant cannot have). The API, the
//! CLI, the bench and a rig agent all call it; a [`PlannedRun`] can only come from here, so
//! whatever runs one needs no second look at its spec.

mod expand;
pub mod spec_path;
#[cfg(test)]
mod tests;

pub use expand::MAX_PLANNED_SPEC_BYTES;
pub(crate) use expand::too_many_runs;

use crate::error::SpecError;
use crate::spec::{CampaignSpec, MAX_DURATION_S, TimingMode};

/// Most runs one campaign may plan: every scenario at every sweep point (grid points times
/// Monte Carlo draws). The plan is built, and every run's spec validated and stored, before
/// anything runs, so this is checked from the sweep's sizes alone, before any point is
/// expanded. A planned run costs about a kilobyte before its spec, so the plan stays around
/// 10 MB; a server refuses campaigns far smaller than this (`limits.max_runs_per_campaign`).
pub const MAX_RUNS: usize = 10_000;

/// What the caller lets a campaign ask for, on top of what the rig itself can do. A server
/// sets these from its config; `Limits::default()` is the rig's own maxima.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Runs per campaign (at most [`MAX_RUNS`]).
    pub max_runs: usize,
    /// Seconds per scenario.
    pub max_duration_s: f64,
    /// Control rate.
    pub max_rate_hz: u32,
    /// Whose limits these are, for the messages ("this server's").
    pub owner: &'static str,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_runs: MAX_RUNS,
            max_duration_s: MAX_DURATION_S,
            max_rate_hz: 20_000,
            owner: "the rig's",
        }
    }
}

/// One run of a plan: its place, its label, the sweep values it was given, and its exact spec
/// (the campaign with those values applied and only its scenario, as index 0), which also
/// replays it on its own.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun {
    pub ordinal: u32,
    /// Which scenario of the campaign it runs.
    pub scenario: usize,
    /// `scenario[param=value,...]`, or the scenario's name without a sweep.
    pub label: String,
    pub values: Vec<(String, f64)>,
    spec: CampaignSpec,
}

impl PlannedRun {
    /// The run's own spec: one scenario, no sweep.
    pub fn spec(&self) -> &CampaignSpec {
        &self.spec
    }

    /// Whether the run needs the rig to itself: a real-time run owns the clock (and a core),
    /// an exclusive link (a serial port) its device.
    pub fn is_exclusive(&self) -> bool {
        is_exclusive(&self.spec)
    }

    /// A run planned elsewhere, from its own spec as the planner made it (one scenario, no
    /// sweep): what a rig agent or another replica is handed from the queue. It is validated
    /// again under `limits`, since it crossed a process boundary.
    pub fn from_run_spec(
        spec: CampaignSpec,
        ordinal: u32,
        label: String,
        limits: &Limits,
    ) -> Result<PlannedRun, SpecError> {
        if spec.scenarios.len() != 1 {
            return Err(SpecError::new(
                "scenarios",
                format!(
                    "a planned run has one scenario, got {}",
                    spec.scenarios.len()
                ),
            ));
        }
        if expand::run_count(&spec)? != 1 {
            return Err(SpecError::new("sweep", "a planned run has no sweep left"));
        }
        let mut plan = Plan::build(spec, limits)?;
        let mut run = plan.runs.remove(0);
        run.ordinal = ordinal;
        run.label = label;
        Ok(run)
    }
}

/// A validated campaign and its runs, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The campaign as submitted (validated), kept as the record of what was asked.
    pub spec: CampaignSpec,
    pub runs: Vec<PlannedRun>,
}

fn is_exclusive(spec: &CampaignSpec) -> bool {
    spec.timing.mode == TimingMode::Realtime || spec.link.capabilities().exclusive
}

impl Plan {
    /// Validates `spec` under `limits` and expands it into runs. Every refusal names the field
    /// at fault: `sweep` or `scenarios` for too many runs, `link` for a link that cannot carry
    /// the loop, `timing.rate_hz` and `scenarios[i].duration_s` for the limits, and the run's
    /// own field for a sweep point its plant cannot take.
    pub fn build(spec: CampaignSpec, limits: &Limits) -> Result<Plan, SpecError> {
        // From the sizes alone, before any scenario is looked at or any run expanded.
        let count = expand::run_count(&spec)?;
        spec.validate()?;
        if let Some(reason) = crate::link::budget_refusal(&spec.link, spec.timing.rate_hz) {
            return Err(SpecError::new("link", reason));
        }
        check_limits(limits, &spec, count)?;
        expand::check_planned_size(&spec)?;
        if let Some(search) = &spec.search {
            search.validate(&spec, limits)?;
        }
        let runs = expand::points(&spec)
            .into_iter()
            .enumerate()
            .map(|(i, point)| {
                let single = expand::apply(&spec, &point)?;
                Ok(PlannedRun {
                    ordinal: i as u32,
                    scenario: point.scenario,
                    label: point.label,
                    values: point.values,
                    spec: single,
                })
            })
            .collect::<Result<Vec<_>, SpecError>>()?;
        Ok(Plan { spec, runs })
    }

    /// Runs of scenario `scenario` at arbitrary `points` (a search's evaluations), each point's
    /// values applied as a sweep's would be (a sweep axis, or a spec path into the scenario) and
    /// the result validated. The campaign's own sweep is not used.
    pub fn at_points(
        spec: &CampaignSpec,
        scenario: usize,
        points: &[Vec<(String, f64)>],
        limits: &Limits,
    ) -> Result<Plan, SpecError> {
        let mut base = spec.clone();
        base.sweep = Default::default();
        // The points are the search's; planning them does not validate it again.
        base.search = None;
        let name = base
            .scenarios
            .get(scenario)
            .map(|s| s.name.clone())
            .ok_or_else(|| SpecError::new("search.scenario", "no such scenario"))?;
        let mut plan = Plan::build(base, limits)?;
        let spec = plan.spec.clone();
        plan.runs = points
            .iter()
            .enumerate()
            .map(|(i, values)| {
                let label = expand::label(&name, values);
                let point = expand::RunPlan {
                    scenario,
                    label: label.clone(),
                    values: values.clone(),
                };
                Ok(PlannedRun {
                    ordinal: i as u32,
                    scenario,
                    label,
                    values: values.clone(),
                    spec: expand::apply(&spec, &point)?,
                })
            })
            .collect::<Result<_, SpecError>>()?;
        Ok(plan)
    }

    /// Whether the campaign's runs need the rig to themselves (see
    /// [`PlannedRun::is_exclusive`]): they then go one at a time.
    pub fn is_exclusive(&self) -> bool {
        is_exclusive(&self.spec)
    }

    /// How many runs may go at once: lockstep runs are independent (each its own DUT), so they
    /// spread over the cores; exclusive runs go one at a time.
    pub fn max_workers(&self) -> usize {
        if self.is_exclusive() {
            1
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }
}

fn check_limits(limits: &Limits, spec: &CampaignSpec, runs: usize) -> Result<(), SpecError> {
    let owner = limits.owner;
    if runs > limits.max_runs {
        return Err(SpecError::new(
            "sweep",
            format!(
                "{runs} runs is more than the {} allowed per campaign",
                limits.max_runs
            ),
        ));
    }
    if spec.timing.rate_hz > limits.max_rate_hz {
        return Err(SpecError::new(
            "timing.rate_hz",
            format!(
                "{} Hz is above {owner} limit of {} Hz",
                spec.timing.rate_hz, limits.max_rate_hz
            ),
        ));
    }
    for (i, s) in spec.scenarios.iter().enumerate() {
        if s.duration_s > limits.max_duration_s {
            return Err(SpecError::new(
                format!("scenarios[{i}].duration_s"),
                format!(
                    "{} s is above {owner} limit of {} s",
                    s.duration_s, limits.max_duration_s
                ),
            ));
        }
    }
    Ok(())
}
