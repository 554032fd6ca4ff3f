//! The regression gate: is a candidate worse than its baseline, metric by metric, by more than
//! the metric's practical tolerance and more than its noise? What `wiprig gate` asks of two
//! `wiprig run --json` reports in CI, and what `GET /api/compare` and the dashboard's compare
//! page show for two stored runs or campaigns.
//!
//! **Grouping.** Runs are grouped by scenario: a run's label without its sweep point (a sweep
//! labels its runs `name[param=value,...]`; the part from the last `[` is dropped when the run
//! has sweep values). Groups of the same scenario name on both sides are compared; a scenario
//! on one side only is listed, not compared.
//!
//! **Single runs.** A group with one run a side (a scenario without a sweep) compares the two
//! values: the difference `candidate - baseline` is judged against the tolerance.
//!
//! **Distributions.** A group with more runs on either side (a grid or Monte Carlo sweep, or
//! repeats) compares the distributions of each metric: the median and the p95 of each side, and
//! a percentile-bootstrap confidence interval ([`Options::resamples`] resamples, seeded, so the
//! same reports always give the same verdict) of the difference of the medians and of the
//! p95s. The sides are resampled independently, so two Monte Carlo campaigns under different
//! seeds (different draws, different labels) compare as well as two under the same seed.
//!
//! **Verdicts.** Each metric's better direction and tolerance come from the metrics table
//! ([`crate::metrics::table::MetricDef::gate_tolerance`]); the candidate campaign's `gate`
//! section ([`spec::GateSpec`]) overrides the tolerance of its median and its p95. A statistic
//! is a *regression* when the whole interval of its difference is worse, in the better
//! direction, by more than the tolerance (for single runs: the difference itself); an
//! *improvement* symmetrically; otherwise *same* (within noise or tolerance). A metric without
//! a direction or a tolerance is reported but never gated: it is `changed` when its interval
//! clears the tolerance (or zero), else `same`. A distribution's metric regresses when its
//! median or its p95 does.

pub mod report;
pub mod spec;
pub mod stats;

use crate::metrics::table::{self, Better};
use serde::Serialize;
pub use spec::{GateRule, GateSpec, Statistic, Tolerance};
use std::collections::{BTreeMap, HashMap};

/// One run as the gate sees it: its label, its scenario (the group it belongs to) and its
/// metric values by name.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub label: String,
    pub scenario: String,
    pub metrics: BTreeMap<String, f64>,
}

/// The scenario a run belongs to: its label without the sweep point, when it has one.
pub fn scenario_name(label: &str, swept: bool) -> &str {
    if swept
        && label.ends_with(']')
        && let Some(i) = label.rfind('[')
    {
        return &label[..i];
    }
    label
}

/// Bootstrap resamples per metric by default: enough for stable 2.5 % and 97.5 % percentiles.
pub const RESAMPLES: usize = 2000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Bootstrap resamples per metric.
    pub resamples: usize,
    /// The intervals' coverage (0.95: the central 95 %).
    pub confidence: f64,
    /// The bootstrap's seed; each (scenario, metric) derives its own stream from it.
    pub seed: u64,
    /// A relative change no larger than this share of the larger value is `same` too, whatever
    /// the absolute tolerance (the API's `tolerance` parameter; 0 for the gate).
    pub relative_floor: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            resamples: RESAMPLES,
            confidence: 0.95,
            seed: 0x6a7e_5eed,
            relative_floor: 0.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Within tolerance or noise.
    Same,
    Regression,
    Improvement,
    /// A metric without a direction or a tolerance moved: reported, never gated.
    Changed,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Same => "same",
            Verdict::Regression => "regression",
            Verdict::Improvement => "improvement",
            Verdict::Changed => "changed",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// One run a side: the two values.
    Single,
    /// More runs on a side: medians, p95s and bootstrap intervals.
    Distribution,
}

/// One side's figures of a metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    /// Runs that measured it.
    pub n: usize,
    pub median: f64,
    pub p95: f64,
}

/// One statistic's difference and its verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Candidate minus baseline.
    pub delta: f64,
    /// The bootstrap interval of `delta` (distributions only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ci: Option<[f64; 2]>,
    /// `None`: the metric is never gated.
    pub tolerance: Option<Tolerance>,
    pub verdict: Verdict,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricComparison {
    pub metric: String,
    pub unit: &'static str,
    /// `lower`, `higher` or `none` (also for a name the table does not know).
    pub better: &'static str,
    /// Whether a regression of it fails the gate: it has a direction and a tolerance.
    pub gated: bool,
    pub baseline: Summary,
    pub candidate: Summary,
    /// A single run's difference, or the medians'.
    pub median: Stat,
    /// The p95s' (distributions only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p95: Option<Stat>,
    pub verdict: Verdict,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupComparison {
    pub scenario: String,
    pub kind: Kind,
    pub baseline_runs: usize,
    pub candidate_runs: usize,
    pub regressions: usize,
    pub improvements: usize,
    /// What makes the comparison doubtful (runs of different lengths).
    pub warnings: Vec<String>,
    pub metrics: Vec<MetricComparison>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    pub resamples: usize,
    pub confidence: f64,
    pub seed: u64,
    /// Regressed metrics over every group.
    pub regressions: usize,
    pub improvements: usize,
    pub groups: Vec<GroupComparison>,
    pub only_in_baseline: Vec<String>,
    pub only_in_candidate: Vec<String>,
    /// Every group's warnings, each prefixed with its scenario.
    pub warnings: Vec<String>,
}

impl Comparison {
    /// The regressed metrics, with their group.
    pub fn regressed(&self) -> impl Iterator<Item = (&GroupComparison, &MetricComparison)> {
        (self.groups.iter())
            .flat_map(|g| g.metrics.iter().map(move |m| (g, m)))
            .filter(|(_, m)| m.verdict == Verdict::Regression)
    }
}

/// Runs by scenario, and the scenarios in the order they first appear.
type Groups<'a> = (Vec<String>, HashMap<String, Vec<&'a Sample>>);

fn group(runs: &[Sample]) -> Groups<'_> {
    let mut order: Vec<String> = Vec::new();
    let mut by: HashMap<String, Vec<&Sample>> = HashMap::new();
    for s in runs {
        let entry = by.entry(s.scenario.clone()).or_default();
        if entry.is_empty() {
            order.push(s.scenario.clone());
        }
        entry.push(s);
    }
    (order, by)
}

/// Compares `candidate` against `baseline`, scenario by scenario (see the module's rule).
pub fn compare(
    baseline: &[Sample],
    candidate: &[Sample],
    gate: &GateSpec,
    opts: &Options,
) -> Comparison {
    let ((order_a, by_a), (order_b, by_b)) = (group(baseline), group(candidate));
    let groups: Vec<GroupComparison> = (order_a.iter())
        .filter_map(|name| {
            let b = by_b.get(name)?;
            Some(compare_group(name, &by_a[name], b, gate, opts))
        })
        .collect();
    let only = |order: &[String], other: &HashMap<String, Vec<&Sample>>| -> Vec<String> {
        (order.iter())
            .filter(|n| !other.contains_key(*n))
            .cloned()
            .collect()
    };
    finish(groups, only(&order_a, &by_b), only(&order_b, &by_a), opts)
}

/// A comparison of already chosen groups (the API compares two runs of any labels as one).
pub fn finish(
    groups: Vec<GroupComparison>,
    only_in_baseline: Vec<String>,
    only_in_candidate: Vec<String>,
    opts: &Options,
) -> Comparison {
    let warnings = (groups.iter())
        .flat_map(|g| {
            g.warnings
                .iter()
                .map(move |w| format!("{}: {w}", g.scenario))
        })
        .collect();
    Comparison {
        resamples: opts.resamples,
        confidence: opts.confidence,
        seed: opts.seed,
        regressions: groups.iter().map(|g| g.regressions).sum(),
        improvements: groups.iter().map(|g| g.improvements).sum(),
        groups,
        only_in_baseline,
        only_in_candidate,
        warnings,
    }
}

/// The metric names both sides measured: the table's in table order, then any other name (a
/// row stored under a name since retired), sorted.
fn common_metrics(a: &[&Sample], b: &[&Sample]) -> Vec<String> {
    let has = |side: &[&Sample], name: &str| side.iter().any(|s| s.metrics.contains_key(name));
    let mut names: Vec<String> = (table::METRICS.iter())
        .filter(|d| has(a, d.name) && has(b, d.name))
        .map(|d| d.name.to_string())
        .collect();
    let mut others: Vec<String> = (a.iter())
        .flat_map(|s| s.metrics.keys())
        .filter(|n| table::find(n).is_none() && has(b, n))
        .cloned()
        .collect();
    others.sort();
    others.dedup();
    names.extend(others);
    names
}

/// Judges an interval `[lo, hi]` of a difference (a single difference: `lo == hi`).
fn judge(lo: f64, hi: f64, better: Better, tolerance: f64) -> Verdict {
    match better {
        Better::Lower if lo > tolerance => Verdict::Regression,
        Better::Lower if hi < -tolerance => Verdict::Improvement,
        Better::Higher if hi < -tolerance => Verdict::Regression,
        Better::Higher if lo > tolerance => Verdict::Improvement,
        Better::None if lo > tolerance || hi < -tolerance => Verdict::Changed,
        _ => Verdict::Same,
    }
}

/// The worst of two statistics' verdicts: a regression of either is one.
fn worst(a: Verdict, b: Verdict) -> Verdict {
    let rank = |v| match v {
        Verdict::Regression => 3,
        Verdict::Improvement => 2,
        Verdict::Changed => 1,
        Verdict::Same => 0,
    };
    if rank(b) > rank(a) { b } else { a }
}

/// Compares one scenario's runs of each side (both non-empty).
pub fn compare_group(
    scenario: &str,
    a: &[&Sample],
    b: &[&Sample],
    gate: &GateSpec,
    opts: &Options,
) -> GroupComparison {
    let kind = if a.len() == 1 && b.len() == 1 {
        Kind::Single
    } else {
        Kind::Distribution
    };
    let values = |side: &[&Sample], name: &str| -> Vec<f64> {
        (side.iter())
            .filter_map(|s| s.metrics.get(name).copied())
            .filter(|v| v.is_finite())
            .collect()
    };
    let mut metrics = Vec::new();
    for name in common_metrics(a, b) {
        let (va, vb) = (values(a, &name), values(b, &name));
        if va.is_empty() || vb.is_empty() {
            continue;
        }
        let def = table::find(&name);
        let better = def.map_or(Better::None, |d| d.better);
        let (sa, sb) = (summary(&va), summary(&vb));
        let scale = (sa.median.abs()).max(sb.median.abs());
        let stat = |delta: f64, ci: Option<[f64; 2]>, which: Statistic| {
            let tolerance = spec::tolerance(gate, &name, which);
            // No tolerance: never gated, only `same` or `changed`.
            let direction = if tolerance.is_some() {
                better
            } else {
                Better::None
            };
            let t = tolerance.map_or(0.0, |t| t.value);
            let t = t.max(opts.relative_floor * scale);
            let [lo, hi] = ci.unwrap_or([delta, delta]);
            Stat {
                delta,
                ci,
                tolerance,
                verdict: judge(lo, hi, direction, t),
            }
        };
        let (median, p95) = match kind {
            Kind::Single => (stat(sb.median - sa.median, None, Statistic::Single), None),
            Kind::Distribution => {
                let seed = stats::seed_for(opts.seed, &[scenario, &name]);
                let (ci_median, ci_p95) =
                    stats::bootstrap_diff(&va, &vb, opts.resamples, opts.confidence, seed);
                (
                    stat(sb.median - sa.median, Some(ci_median), Statistic::Median),
                    Some(stat(sb.p95 - sa.p95, Some(ci_p95), Statistic::P95)),
                )
            }
        };
        let verdict = p95.map_or(median.verdict, |p| worst(median.verdict, p.verdict));
        metrics.push(MetricComparison {
            unit: def.map_or("", |d| d.unit),
            better: better.as_str(),
            gated: better != Better::None && median.tolerance.is_some(),
            metric: name,
            baseline: sa,
            candidate: sb,
            median,
            p95,
            verdict,
        });
    }
    let count = |v| metrics.iter().filter(|m| m.verdict == v).count();
    GroupComparison {
        scenario: scenario.to_string(),
        kind,
        baseline_runs: a.len(),
        candidate_runs: b.len(),
        regressions: count(Verdict::Regression),
        improvements: count(Verdict::Improvement),
        warnings: (length_warnings(&metrics).into_iter())
            .chain(line_warning(&values(a, LOOP_DELAY), &values(b, LOOP_DELAY)))
            .collect(),
        metrics,
    }
}

/// The metric an emulated line's delay is in.
const LOOP_DELAY: &str = "loop_delay_mean_periods";

/// Runs over different loop delays (an emulated line on one side only, or another baud or
/// compute time) are compared on purpose (what does the line cost?) or by mistake; either way
/// the answer says so, since a run without a line has no delay metric to show in the rows.
fn line_warning(a: &[f64], b: &[f64]) -> Option<String> {
    let words = |v: &[f64]| {
        if v.is_empty() {
            "none".to_string()
        } else {
            format!("{:.2} periods", stats::median_p95(v).0)
        }
    };
    let (wa, wb) = (words(a), words(b));
    (wa != wb).then(|| {
        format!(
            "different loop delays: baseline {wa}, candidate {wb} (an emulated line, {LOOP_DELAY}); the differences include what the delay costs"
        )
    })
}

fn summary(values: &[f64]) -> Summary {
    let (median, p95) = stats::median_p95(values);
    Summary {
        n: values.len(),
        median,
        p95,
    }
}

/// Runs of different lengths (a scenario's `duration_s` changed, a run that ended early, another
/// rate) measure different things: wheel travel, maxima and counts grow with the length, so
/// their comparison is said to be doubtful rather than silently made.
fn length_warnings(metrics: &[MetricComparison]) -> Vec<String> {
    let mut out = Vec::new();
    for (name, what, unit) in [
        ("duration_s", "runs of different lengths", "s"),
        ("samples", "runs of different sample counts", "samples"),
    ] {
        let Some(m) = metrics.iter().find(|m| m.metric == name) else {
            continue;
        };
        let (a, b) = (m.baseline.median, m.candidate.median);
        if (a - b).abs() > 1e-9 * a.abs().max(b.abs()) {
            out.push(format!(
                "{what}: baseline {a} {unit}, candidate {b} {unit} ({name}{}); figures that grow with a run's length (wheel travel, maxima, counts) are not comparable",
                if m.baseline.n > 1 || m.candidate.n > 1 {
                    ", medians"
                } else {
                    ""
                },
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests;
