//! Robustness: how far a run was from failing each of its criteria, as a signed margin scaled by
//! the criterion's limit, positive exactly when the criterion held. `max_tilt_deg < 20` at 12°
//! is `(20 - 12) / 20 = 0.4`; at 25° it is `-0.25`. A run's robustness is the smallest over its
//! criteria: the one it came closest to failing (or failed worst). Falsification tools (S-TaLiRo,
//! Breach) minimise the same kind of quantity to find the input that breaks a requirement; the
//! worst-case search does too.
//!
//! Two-valued criteria (`tilt_bound_held == 1`) would give a search nothing to follow, so a
//! metric that is a verdict on a continuous figure has its margin taken from that figure: the
//! tilt bound's from the largest tilt against the bound.

use crate::criteria::{Op, Verdict};
use crate::metrics::RunMetrics;

/// The margin of a criterion whose value was not measured, or not a number: a failure by the
/// whole scale.
pub const UNMEASURED: f64 = -1.0;

/// The limit's magnitude, or 1 for a limit of 0 (a margin is then in the metric's own unit).
fn scale(limit: f64) -> f64 {
    if limit != 0.0 && limit.is_finite() {
        limit.abs()
    } else {
        1.0
    }
}

/// `raw` with the verdict's sign: a held criterion is never below the smallest positive number
/// (a `<=` met exactly is a hair inside), a failed one never above its negative, and a margin
/// that is not a number is [`UNMEASURED`] (or a hair inside, if the verdict held).
fn signed(raw: f64, passed: bool) -> f64 {
    match (raw.is_nan(), passed) {
        (true, true) => f64::MIN_POSITIVE,
        (true, false) => UNMEASURED,
        (false, true) => raw.max(f64::MIN_POSITIVE),
        (false, false) => raw.min(-f64::MIN_POSITIVE),
    }
}

/// The margin of `value op limit` alone (no metric behind it to look at).
pub fn margin(op: Op, value: f64, limit: f64, passed: bool) -> f64 {
    if !value.is_finite() {
        return signed(f64::NAN, passed);
    }
    let s = scale(limit);
    let raw = match op {
        Op::Lt | Op::Le => (limit - value) / s,
        Op::Gt | Op::Ge => (value - limit) / s,
        // An exact value (a flag, a count) held is held by a whole scale; missed, by how far.
        Op::Eq if passed => 1.0,
        Op::Eq => -((value - limit).abs() / s),
    };
    signed(raw, passed)
}

/// The margin of a verdict, judged on `metrics` (the whole run's, or its window's).
pub fn of_verdict(v: &Verdict, metrics: Option<&RunMetrics>) -> f64 {
    let Some(value) = v.value else {
        return signed(f64::NAN, v.passed);
    };
    if let (Some(m), "tilt_bound_held") = (metrics, v.metric.as_str()) {
        // `tilt_bound_held == 1` (or `>= 1`, `> 0`): how far the largest tilt stayed below the
        // bound; `== 0` (expected to break it) the other way round.
        let tilt = m.max_tilt_deg;
        let bound = m.tilt_limit_deg;
        let inside = (bound - tilt) / scale(bound);
        let wants_held = v.op.holds(1.0, v.limit) && !v.op.holds(0.0, v.limit);
        let wants_broken = v.op.holds(0.0, v.limit) && !v.op.holds(1.0, v.limit);
        if tilt.is_finite() && (wants_held || wants_broken) {
            let raw = if wants_held { inside } else { -inside };
            return signed(raw, v.passed);
        }
    }
    margin(v.op, value, v.limit, v.passed)
}

/// A run's robustness: the smallest margin over its verdicts (`None` without criteria).
pub fn of_run(margins: impl IntoIterator<Item = f64>) -> Option<f64> {
    margins.into_iter().reduce(f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_margin_is_the_distance_to_the_limit_scaled_by_it() {
        assert_eq!(margin(Op::Lt, 12.0, 20.0, true), 0.4);
        assert_eq!(margin(Op::Lt, 25.0, 20.0, false), -0.25);
        assert_eq!(margin(Op::Ge, 3.0, 2.0, true), 0.5);
        assert_eq!(
            margin(Op::Gt, 0.5, 0.0, true),
            0.5,
            "a limit of 0 scales by 1"
        );
    }

    #[test]
    fn the_sign_is_the_verdict_even_on_the_limit() {
        // `<= 20` met exactly holds; `< 20` met exactly fails.
        assert!(margin(Op::Le, 20.0, 20.0, true) > 0.0);
        assert!(margin(Op::Lt, 20.0, 20.0, false) < 0.0);
        assert!(margin(Op::Eq, 1.0, 1.0, true) > 0.0);
        assert!(margin(Op::Eq, 0.0, 1.0, false) < 0.0);
        assert_eq!(margin(Op::Lt, f64::NAN, 1.0, false), UNMEASURED);
        assert_eq!(margin(Op::Lt, f64::INFINITY, 1.0, false), UNMEASURED);
    }

    #[test]
    fn a_run_is_as_robust_as_its_weakest_criterion() {
        assert_eq!(of_run([0.4, -0.1, 2.0]), Some(-0.1));
        assert_eq!(of_run([]), None);
    }
}
