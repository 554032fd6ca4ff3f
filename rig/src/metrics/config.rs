//! What a run's metrics are computed over: time windows, staircase steps, the configuration
//! (tilt limit, push height, sample period), and one recorded sample.

use serde::{Deserialize, Serialize};
use std::fmt;

/// A half-open time range `[from_s, to_s)` of a run; a missing edge is the run's start or end.
/// Half-open so that adjacent windows (`[0, 5)`, `[5, 10)`) never count a sample twice.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_s: Option<f64>,
}

impl Window {
    pub fn contains(&self, t: f64) -> bool {
        self.from_s.is_none_or(|from| t >= from) && self.to_s.is_none_or(|to| t < to)
    }

    /// `{}` (no edges) is the whole run: it needs no accumulator of its own.
    pub fn is_whole_run(&self) -> bool {
        self.from_s.is_none() && self.to_s.is_none()
    }
}

impl fmt::Display for Window {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.from_s {
            Some(from) => write!(f, "[{from} s, ")?,
            None => write!(f, "[start, ")?,
        }
        match self.to_s {
            Some(to) => write!(f, "{to} s)"),
            None => write!(f, "end)"),
        }
    }
}

/// One step of a force staircase (paper Figs. 8-9): the scripted force from `start_s` until
/// `end_s` (`None`: the run's end).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepWindow {
    pub start_s: f64,
    #[serde(default)]
    pub end_s: Option<f64>,
    pub true_force_n: f64,
}

/// What the metrics need to know about the rig and the scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// The tilt bound the controller must respect (paper: 20 deg).
    pub tilt_limit_deg: f64,
    /// d, axle to push point: turns forces into torques T_d = F_d d cos(theta) (paper eq. 9).
    pub push_height_m: f64,
    /// Control period; each sample stands for one period (zero-order hold) in `duration_s`.
    pub sample_period_s: f64,
    /// Battery rail. A sample whose applied voltage is at the rail counts as saturated even if
    /// its flag is clear: a DUT that clips its own command is as saturated as one the rig clips.
    /// `inf` disables this and trusts the flag alone.
    pub v_max: f64,
    pub staircase_steps: Vec<StepWindow>,
    /// Skipped after each step start for per-step statistics, so the observer's transient
    /// (pole at -20 rad/s: 5 time constants in 0.25 s) does not inflate the spread.
    pub estimate_settle_s: f64,
    /// The lag ends when the estimate has covered this fraction of the change (0.9: t90).
    pub lag_threshold_fraction: f64,
    /// A change of the true force larger than this (N) starts the lag measurement; smaller
    /// wiggles are not a "change" worth timing an observer against.
    pub lag_min_change_n: f64,
}

impl Default for MetricsConfig {
    /// The reference rig (docs/model.md): 20 deg, d = 0.70 m, 1 kHz, 24 V.
    fn default() -> Self {
        MetricsConfig {
            tilt_limit_deg: 20.0,
            push_height_m: 0.70,
            sample_period_s: 1e-3,
            v_max: 24.0,
            staircase_steps: Vec::new(),
            estimate_settle_s: 1.0,
            lag_threshold_fraction: 0.9,
            lag_min_change_n: 1.0,
        }
    }
}

/// A configuration value that would make the metrics meaningless (names the field).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("metrics config: {field}: {reason}")]
pub struct MetricsConfigError {
    pub field: String,
    pub reason: String,
}

impl MetricsConfig {
    /// The first value that would make the figures meaningless, by field name.
    pub fn validate(&self) -> Result<(), MetricsConfigError> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        let (p, f) = ("a positive finite number", self.lag_threshold_fraction);
        let rail = "positive (inf: trust the flag alone)";
        let checks = [
            ("tilt_limit_deg", pos(self.tilt_limit_deg), p),
            ("push_height_m", pos(self.push_height_m), p),
            ("sample_period_s", pos(self.sample_period_s), p),
            ("v_max", self.v_max > 0.0, rail),
            (
                "estimate_settle_s",
                nonneg(self.estimate_settle_s),
                "finite and >= 0",
            ),
            ("lag_threshold_fraction", f > 0.0 && f <= 1.0, "in (0, 1]"),
            ("lag_min_change_n", pos(self.lag_min_change_n), p),
        ];
        if let Some((field, _, want)) = checks.into_iter().find(|c| !c.1) {
            return Err(MetricsConfigError {
                field: field.into(),
                reason: format!("must be {want}"),
            });
        }
        for (i, s) in self.staircase_steps.iter().enumerate() {
            let end_ok = s.end_s.is_none_or(|e| e.is_finite() && e > s.start_s);
            if !(s.start_s.is_finite() && s.true_force_n.is_finite() && end_ok) {
                return Err(MetricsConfigError {
                    field: format!("staircase_steps[{i}]"),
                    reason: "needs finite start_s and true_force_n, and end_s > start_s".into(),
                });
            }
        }
        Ok(())
    }
}

/// One control sample as the rig saw it: plant truth, DUT telemetry, applied command.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Sample {
    pub t: f64,
    pub phi: f64,
    pub phi_dot: f64,
    pub theta: f64,
    pub theta_dot: f64,
    /// The DUT's tilt estimate (its T_d_hat uses it, eq. 9).
    pub theta_hat: f64,
    pub fd_true: f64,
    pub fd_hat: f64,
    /// Applied voltage, after saturation.
    pub voltage: f64,
    /// Carried for recorders; no metric uses it yet.
    pub phi_ref: f64,
    pub saturated: bool,
    /// The plant reached its fall angle.
    pub fell: bool,
}

/// Disturbance torque about the axle, paper eq. 9: T_d = F_d d cos(theta). The one formula for
/// metrics and for the `td_true` / `td_hat` series channels, so they cannot disagree.
pub fn torque_nm(force_n: f64, push_height_m: f64, theta_rad: f64) -> f64 {
    torque_nm_cos(force_n, push_height_m, theta_rad.cos())
}

/// [`torque_nm`] with `cos(theta)` already known (the same bits).
#[inline]
pub fn torque_nm_cos(force_n: f64, push_height_m: f64, cos_theta: f64) -> f64 {
    force_n * push_height_m * cos_theta
}
