//! Disturbance scripts: the external forces a test run pushes the robot with.
//!
//! A script is a list of segments whose forces **sum** (overlap means superposition), so a
//! staircase plus a push plus a sine is just three segments. Forces are in newtons in the
//! paper's `F_d` convention: **positive toward -x** (backward), so a positive static force makes
//! the robot lean forward into it. There is no `direction` field: the sign of the magnitude is
//! the direction, which keeps one convention from the script to the plant. Each segment acts at
//! `height_m` above the axle (default: the caller's `d`, the paper's push point), and
//! [`DisturbanceScript::push_at`] returns the total force and its moment about the axle.
//!
//! Two stages, because the crate does no I/O: [`ScriptSpec`] is the parsed, serde-friendly form
//! (it can be embedded in a campaign file, JSON or TOML), and [`ScriptSpec::resolve`] validates it
//! and loads `profile` CSVs through a caller-supplied resolver into a [`DisturbanceScript`], which
//! the 1 ms loop evaluates without allocating. Times are seconds from the start of the run;
//! active intervals are half-open, `[start, end)`.
//!
//! ```
//! use wiprig_plant_emulator::disturbance::DisturbanceScript;
//! let json = r#"{"segments": [
//!     {"type": "staircase", "start_s": 2, "mass_per_step_kg": 0.5, "interval_s": 6.5, "count": 6},
//!     {"type": "half_sine", "start_s": 45, "duration_s": 1, "peak_n": 50, "height_m": 0.9}
//! ]}"#;
//! let script = DisturbanceScript::from_json(json, |p| Err(format!("no file {p}"))).unwrap();
//! assert!((script.force_at(9.0) - 2.0 * 0.5 * 9.81).abs() < 1e-12);
//! let push = script.push_at(45.5, 0.70);
//! assert!((push.moment_nm - (6.0 * 0.5 * 9.81 * 0.70 + 50.0 * 0.9)).abs() < 1e-9);
//! ```

use std::f64::consts::{PI, TAU};
use std::fmt;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::dynamics::Push;

mod compile;
mod profile;
mod spec;

use compile::{Check, Piece};
pub use compile::{
    MAX_ABS_FORCE_N, MAX_ABS_HEIGHT_M, MAX_DESCRIPTION_BYTES, MAX_FREQUENCY_HZ, MAX_PROFILE_POINTS,
    MAX_SEGMENTS, MAX_TIME_S,
};
pub use profile::parse_profile_csv;
pub use spec::*;

/// Gravity used by `staircase` when the segment does not say (m/s^2).
pub const DEFAULT_G: f64 = 9.81;

/// A script error, located as precisely as possible: segment index and type, field, line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct DisturbanceError {
    /// Index into `segments`, when the error is inside one.
    pub segment: Option<usize>,
    /// The segment's `type`, when known.
    pub kind: Option<String>,
    /// The offending field (`end_s`, `csv`, ...).
    pub field: Option<String>,
    /// 1-based line in the CSV profile (or in the JSON text for syntax errors).
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for DisturbanceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.segment {
            Some(i) => write!(f, "segments[{i}]")?,
            None => write!(f, "disturbance script")?,
        }
        if let Some(k) = &self.kind {
            write!(f, " ({k})")?;
        }
        if let Some(field) = &self.field {
            write!(f, " `{field}`")?;
        }
        if let Some(line) = self.line {
            write!(f, " line {line}")?;
        }
        write!(f, ": {}", self.message)
    }
}

pub(super) fn top_err(field: Option<&str>, message: impl Into<String>) -> DisturbanceError {
    DisturbanceError {
        segment: None,
        kind: None,
        field: field.map(str::to_string),
        line: None,
        message: message.into(),
    }
}

/// One loaded step of a staircase, for per-step estimation statistics (paper Fig. 9).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StaircaseStep {
    /// Index of the staircase in the script's segments.
    pub segment: usize,
    /// 1-based: step k carries k weights.
    pub step: u32,
    pub start_s: f64,
    /// `None` for the last step of a staircase that is never released: it lasts until the run
    /// ends (the rig clips to the run length).
    pub end_s: Option<f64>,
    /// This staircase's own force during the step (N, F_d convention); overlapping segments are
    /// not included.
    pub force_n: f64,
    /// The segment's application height, if it sets one.
    pub height_m: Option<f64>,
}

/// A validated script, ready to evaluate every control period.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DisturbanceScript {
    pieces: Vec<Piece>,
    spec: ScriptSpec,
    duration_hint: f64,
}

impl DisturbanceScript {
    /// Parse, validate and resolve in one go; see [`ScriptSpec::from_json`] and
    /// [`ScriptSpec::resolve`].
    pub fn from_json(
        text: &str,
        resolve: impl FnMut(&str) -> Result<String, String>,
    ) -> Result<Self, DisturbanceError> {
        ScriptSpec::from_json(text)?.resolve(resolve)
    }

    /// The validated script with every CSV profile inlined as `points`: self-contained, so it is
    /// what a run record should store to be replayable without the files.
    pub fn spec(&self) -> &ScriptSpec {
        &self.spec
    }

    pub fn is_empty(&self) -> bool {
        self.spec.segments.is_empty()
    }

    /// Total force F_d at `t_s` (N, positive toward -x). `t_s` must be finite.
    pub fn force_at(&self, t_s: f64) -> f64 {
        self.pieces
            .iter()
            .filter(|p| t_s >= p.start && t_s < p.end)
            .map(|p| p.func.at(t_s))
            .sum()
    }

    /// Total force and moment about the axle at `t_s`; segments without `height_m` act at
    /// `default_height_m` (the robot's `d`). `t_s` must be finite.
    pub fn push_at(&self, t_s: f64, default_height_m: f64) -> Push {
        let active = self.pieces.iter().filter(|p| t_s >= p.start && t_s < p.end);
        active.fold(Push::default(), |acc, p| {
            acc + Push::at_height(p.func.at(t_s), p.height_m.unwrap_or(default_height_m))
        })
    }

    /// When the script stops changing: the latest end of any segment, where an open-ended segment
    /// counts its last change (a step's or sine's start, an unreleased staircase's last step plus
    /// one interval, a profile's last point). The rig adds its own settling margin; 0 if empty.
    pub fn duration_hint(&self) -> f64 {
        self.duration_hint
    }

    /// Every loaded step of every staircase that starts before `horizon_s` (the run's end), in
    /// script order. Steps from the horizon on are never built: a staircase may say
    /// `count: 4294967295`, and what a run can see of it is bounded by the run, not by the
    /// count (an infinite horizon does build every step). A step that starts before the
    /// horizon keeps its full `end_s` (the caller clips it to the run), so the per-step figures
    /// are those of the unclipped staircase.
    pub fn staircase_steps(&self, horizon_s: f64) -> Vec<StaircaseStep> {
        let mut out = Vec::new();
        for (segment, seg) in self.spec.segments.iter().enumerate() {
            let SegmentSpec::Staircase(s) = seg else {
                continue;
            };
            let per_step = s.mass_per_step_kg * s.g.unwrap_or(DEFAULT_G);
            for step in 1..=steps_before(s, horizon_s) {
                let start_s = step_start(s, step);
                let end_s = if step < s.count {
                    Some(start_s + s.interval_s)
                } else {
                    s.hold_s.map(|h| start_s + h)
                };
                let force_n = f64::from(step) * per_step;
                out.push(StaircaseStep {
                    segment,
                    step,
                    start_s,
                    end_s,
                    force_n,
                    height_m: s.height_m,
                });
            }
        }
        out
    }

    /// How many steps [`staircase_steps`](Self::staircase_steps) returns for `horizon_s`,
    /// without building them (a few comparisons per staircase): what a caller checks against
    /// its own budget before asking for the steps.
    pub fn staircase_step_count(&self, horizon_s: f64) -> u64 {
        self.staircase_step_counts(horizon_s)
            .map(|(_, n)| u64::from(n))
            .sum()
    }

    /// `(segment index, steps starting before horizon_s)` of every staircase, in script order.
    pub fn staircase_step_counts(&self, horizon_s: f64) -> impl Iterator<Item = (usize, u32)> {
        let segments = self.spec.segments.iter().enumerate();
        segments.filter_map(move |(i, seg)| match seg {
            SegmentSpec::Staircase(s) => Some((i, steps_before(s, horizon_s))),
            _ => None,
        })
    }
}

/// When step `step` (1-based) of `s` starts: the one expression every caller uses, so that the
/// count of steps before a horizon and the steps built agree to the last bit.
fn step_start(s: &StaircaseSpec, step: u32) -> f64 {
    s.start_s + f64::from(step.saturating_sub(1)) * s.interval_s
}

/// How many of the `count` steps of `s` start before `horizon_s`. Start times grow with the
/// step (the interval is > 0 once validated), so this is a binary search: at most 32
/// evaluations whatever the count, and no step is built. A NaN horizon sees no step.
fn steps_before(s: &StaircaseSpec, horizon_s: f64) -> u32 {
    let starts_before = |step: u32| step_start(s, step) < horizon_s;
    if s.count == 0 || !starts_before(1) {
        return 0;
    }
    // Invariant: step `lo` starts before the horizon, and the answer is in [lo, hi].
    let (mut lo, mut hi) = (1u32, s.count);
    while lo < hi {
        let mid = lo + (hi - lo).div_ceil(2);
        if starts_before(mid) {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    lo
}

#[cfg(test)]
mod tests;
