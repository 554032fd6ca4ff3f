//! Pass/fail criteria: a threshold on one named metric, in either direction, optionally over a
//! time window. Thresholds go both ways because a baseline scenario may be *expected* to fail
//! (`{"metric": "fell", "op": "==", "limit": 1}` proves the push is hard enough to matter).
//!
//! A metric without a value (no lag measured, a window with no samples, jitter in a lockstep
//! run) fails its criterion with a message saying why: a criterion never passes vacuously.

pub use super::metrics::Window;
use super::metrics::{RunMetrics, TimingMetrics};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Comparison of the metric's value (left) against the limit (right).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Op {
    #[serde(rename = "<")]
    Lt,
    #[serde(rename = "<=")]
    Le,
    #[serde(rename = ">")]
    Gt,
    #[serde(rename = ">=")]
    Ge,
    /// Exact equality: meant for bools (0/1) and counts, which are exact in f64.
    #[serde(rename = "==")]
    Eq,
}

impl Op {
    pub fn holds(self, value: f64, limit: f64) -> bool {
        match self {
            Op::Lt => value < limit,
            Op::Le => value <= limit,
            Op::Gt => value > limit,
            Op::Ge => value >= limit,
            Op::Eq => value == limit,
        }
    }

    pub fn symbol(self) -> &'static str {
        match self {
            Op::Lt => "<",
            Op::Le => "<=",
            Op::Gt => ">",
            Op::Ge => ">=",
            Op::Eq => "==",
        }
    }
}

impl fmt::Display for Op {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.symbol())
    }
}

/// `{"metric": "max_tilt_deg", "op": "<", "limit": 20, "window": {"from_s": 1, "to_s": 5}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Criterion {
    pub metric: String,
    pub op: Op,
    pub limit: f64,
    /// Evaluate the metric over this part of the run only (run metrics, not timing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<Window>,
}

impl Criterion {
    /// The window that needs its own accumulator: `None` for no window or `{}` (whole run).
    pub fn effective_window(&self) -> Option<Window> {
        self.window.filter(|w| !w.is_whole_run())
    }
}

/// Most criteria one scenario may have. Each is judged once, but each distinct window costs the
/// run a whole metrics accumulator fed every sample (with its own staircase step statistics),
/// and every verdict is stored with the run: 64 is many times what any test needs (the
/// presets use two to four) and keeps that per-sample cost small.
pub const MAX_CRITERIA: usize = 64;

/// Longest metric name that is looked up for a "did you mean" suggestion: the longest valid
/// name is under 40 bytes, and the edit distance costs the product of the lengths, so a
/// megabyte-long name gets no suggestion rather than seconds of CPU.
const MAX_SUGGESTED_NAME_BYTES: usize = 64;

/// Why a criterion list was refused; names the criterion by its index in the list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CriterionError {
    #[error("{count} criteria, more than the {MAX_CRITERIA} a scenario may have")]
    TooMany { count: usize },
    #[error("criteria[{index}]: unknown metric `{name}`{suggestion}; valid metrics: {valid}")]
    UnknownMetric {
        index: usize,
        name: String,
        /// `" (did you mean `x`?)"` or empty.
        suggestion: String,
        valid: String,
    },
    #[error("criteria[{index}] ({metric}): limit must be a finite number, got {limit}")]
    NonFiniteLimit {
        index: usize,
        metric: String,
        limit: f64,
    },
    #[error("criteria[{index}]: `robustness` is computed from the criteria, so it cannot be one")]
    Circular { index: usize },
    #[error("criteria[{index}] ({metric}): window {reason}")]
    BadWindow {
        index: usize,
        metric: String,
        reason: String,
    },
}

fn is_timing(name: &str) -> bool {
    TimingMetrics::NAMES.contains(&name)
}

/// Every name a criterion may use: run metrics, then timing metrics.
pub fn metric_names() -> impl Iterator<Item = &'static str> {
    (RunMetrics::NAMES.iter())
        .chain(TimingMetrics::NAMES)
        .copied()
}

/// Checks names, limits and windows up front, so a typo in a campaign is an error at load time
/// rather than a failed (or worse, skipped) verdict an hour into the run.
pub fn validate(criteria: &[Criterion]) -> Result<(), CriterionError> {
    if criteria.len() > MAX_CRITERIA {
        return Err(CriterionError::TooMany {
            count: criteria.len(),
        });
    }
    for (index, c) in criteria.iter().enumerate() {
        if c.metric == "robustness" {
            return Err(CriterionError::Circular { index });
        }
        if !metric_names().any(|n| n == c.metric) {
            let suggestion = closest_name(&c.metric)
                .map(|n| format!(" (did you mean `{n}`?)"))
                .unwrap_or_default();
            let valid = metric_names().collect::<Vec<_>>().join(", ");
            return Err(CriterionError::UnknownMetric {
                index,
                name: shortened(&c.metric),
                suggestion,
                valid,
            });
        }
        let metric = c.metric.clone();
        if !c.limit.is_finite() {
            return Err(CriterionError::NonFiniteLimit {
                index,
                metric,
                limit: c.limit,
            });
        }
        let Some(w) = c.effective_window() else {
            continue;
        };
        let bad = |reason: &str| CriterionError::BadWindow {
            index,
            metric: c.metric.clone(),
            reason: reason.into(),
        };
        if is_timing(&c.metric) {
            return Err(bad("is not supported: timing metrics cover the whole run"));
        }
        if [w.from_s, w.to_s].iter().flatten().any(|t| !t.is_finite()) {
            return Err(bad("edges must be finite"));
        }
        if let (Some(from), Some(to)) = (w.from_s, w.to_s)
            && from >= to
        {
            return Err(bad(&format!("is empty: from_s {from} >= to_s {to}")));
        }
    }
    Ok(())
}

/// A valid name the user plausibly meant: one it is a prefix of (`max_tilt`), else the nearest
/// by edit distance if that is close enough to be a typo.
fn closest_name(name: &str) -> Option<&'static str> {
    if name.len() > MAX_SUGGESTED_NAME_BYTES {
        return None;
    }
    if let Some(n) = metric_names().find(|n| name.len() >= 3 && n.starts_with(name)) {
        return Some(n);
    }
    let (best, dist) = metric_names()
        .map(|n| (n, edit_distance(name, n)))
        .min_by_key(|p| p.1)?;
    (dist <= (name.len() / 3).max(2)).then_some(best)
}

/// `name` as quoted back in an error: an unknown name can be as long as the request, and the
/// message needs only enough of it to recognise.
fn shortened(name: &str) -> String {
    if name.len() <= MAX_SUGGESTED_NAME_BYTES {
        return name.to_string();
    }
    let mut end = MAX_SUGGESTED_NAME_BYTES;
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}... ({} bytes)", &name[..end], name.len())
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diag + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// The distinct windows the criteria need, in first-use order: the run creates one extra
/// `MetricsAccumulator::with_window` per entry, so windows cost an accumulator, not a series.
pub fn windows(criteria: &[Criterion]) -> Vec<Window> {
    let mut out: Vec<Window> = Vec::new();
    for w in criteria.iter().filter_map(Criterion::effective_window) {
        if !out.contains(&w) {
            out.push(w);
        }
    }
    out
}

/// The judgement on one criterion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub metric: String,
    pub op: Op,
    pub limit: f64,
    /// The metric's value; `None` when it was not measured (then `passed` is false).
    pub value: Option<f64>,
    pub passed: bool,
    /// How far from failing: the signed margin of [`crate::robustness`], positive exactly when
    /// `passed`.
    #[serde(default)]
    pub robustness: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<Window>,
    /// One line for humans: `max_tilt_deg = 12.3 < 20: pass` or why it failed.
    pub message: String,
}

/// Judges every criterion (in order) against the whole-run metrics, the per-window metrics
/// (`windowed`, matched by window equality, as produced from [`windows`]) and the timing
/// metrics (`None` when the run has none).
pub fn evaluate(
    criteria: &[Criterion],
    whole: &RunMetrics,
    windowed: &[(Window, RunMetrics)],
    timing: Option<&TimingMetrics>,
) -> Vec<Verdict> {
    criteria
        .iter()
        .map(|c| judge(c, whole, windowed, timing))
        .collect()
}

fn judge(
    c: &Criterion,
    whole: &RunMetrics,
    windowed: &[(Window, RunMetrics)],
    timing: Option<&TimingMetrics>,
) -> Verdict {
    let window = c.effective_window();
    let name = c.metric.as_str();
    // The run figures the criterion is judged on (its window's), for its margin.
    let run_metrics = match window {
        None => Some(whole),
        Some(w) => windowed.iter().find(|(ww, _)| *ww == w).map(|(_, m)| m),
    };
    let looked_up: Result<f64, String> = if is_timing(name) {
        match (window, timing) {
            (Some(_), _) => Err("timing metrics cover the whole run; no window allowed".into()),
            (None, None) => Err("the run produced no timing metrics".into()),
            (None, Some(t)) => t.get(name).ok_or_else(|| t.missing_reason(name)),
        }
    } else if !RunMetrics::NAMES.contains(&name) {
        Err(format!("unknown metric `{name}`"))
    } else {
        match run_metrics {
            None => Err("no metrics were computed for this window".into()),
            Some(m) => m.get(name).ok_or_else(|| m.missing_reason(name)),
        }
    };
    let at = window.map(|w| format!(" over {w}")).unwrap_or_default();
    let (op, limit) = (c.op, c.limit);
    let (value, passed, message) = match looked_up {
        Ok(v) if !v.is_finite() => (
            Some(v),
            false,
            format!("{name}{at} = {v}: not a number: FAIL"),
        ),
        Ok(v) if op.holds(v, limit) => (
            Some(v),
            true,
            format!("{name}{at} = {} {op} {}: pass", num(v), num(limit)),
        ),
        Ok(v) => {
            let msg = format!(
                "{name}{at} = {}, expected {op} {}: FAIL",
                num(v),
                num(limit)
            );
            (Some(v), false, msg)
        }
        Err(why) => (None, false, format!("{name}{at}: no value ({why}): FAIL")),
    };
    let mut verdict = Verdict {
        metric: c.metric.clone(),
        op,
        limit,
        value,
        passed,
        robustness: 0.0,
        window,
        message,
    };
    let figures = run_metrics.filter(|_| !is_timing(name));
    verdict.robustness = crate::robustness::of_verdict(&verdict, figures);
    verdict
}

/// True when every verdict passed (an empty list passes: nothing was required).
pub fn all_passed(verdicts: &[Verdict]) -> bool {
    verdicts.iter().all(|v| v.passed)
}

/// Six significant digits without trailing zeros: enough to see why a limit was missed.
fn num(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e15 {
        return format!("{v:.0}");
    }
    if v.abs() < 1e-3 || v.abs() >= 1e6 {
        return format!("{v:.5e}");
    }
    let digits = (5 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn criterion(metric: &str) -> Criterion {
        Criterion {
            metric: metric.into(),
            op: Op::Lt,
            limit: 1.0,
            window: None,
        }
    }

    #[test]
    fn more_criteria_than_the_cap_are_refused() {
        let list = vec![criterion("samples"); MAX_CRITERIA];
        validate(&list).unwrap();
        let list = vec![criterion("samples"); MAX_CRITERIA + 1];
        assert_eq!(
            validate(&list),
            Err(CriterionError::TooMany {
                count: MAX_CRITERIA + 1
            })
        );
    }

    #[test]
    fn a_huge_unknown_name_is_refused_fast_with_a_short_message() {
        let name = "é".repeat(500_000);
        let started = Instant::now();
        let e = validate(&[criterion(&name)]).unwrap_err();
        assert!(
            started.elapsed() < Duration::from_secs(1),
            "{:?}",
            started.elapsed()
        );
        let msg = e.to_string();
        assert!(msg.contains("(1000000 bytes)"), "{}", &msg[..200]);
        assert!(msg.len() < 4096, "{} bytes", msg.len());
        // A short typo still gets its suggestion.
        let e = validate(&[criterion("max_tilt_dge")]).unwrap_err();
        assert!(e.to_string().contains("did you mean `max_tilt_deg`"), "{e}");
    }
}
