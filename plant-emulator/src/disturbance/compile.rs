//! Validation and compilation of a spec into allocation-free pieces the control loop evaluates.

use super::*;

/// Plausibility bounds. Far beyond any real test, they exist so that no accepted script can
/// overflow to infinity or NaN when forces are summed and multiplied by heights.
pub const MAX_ABS_FORCE_N: f64 = 1e6;
/// Bound on times, durations and offsets (s), about 115 days.
pub const MAX_TIME_S: f64 = 1e7;
/// Bound on `|height_m|` (m).
pub const MAX_ABS_HEIGHT_M: f64 = 100.0;
/// Bound on `frequency_hz`; anything above the control rate's Nyquist frequency aliases anyway.
pub const MAX_FREQUENCY_HZ: f64 = 1e6;

/// Most segments in one script. The control loop sums every active segment each period (up to
/// three pieces per segment), and a stored run keeps the script: far above any experiment (the
/// paper's use one or two; a push every 15 s for an hour is 240), low enough that evaluating
/// all of them stays a few microseconds per period and a spec cannot grow without bound.
/// Longer scripted sequences belong in a `profile`.
pub const MAX_SEGMENTS: usize = 256;

/// Most `[t_s, force_n]` points of all the profiles of one script together (CSV rows or inline
/// `points`). Each point costs 16 bytes per copy and a run holds about three (the stored spec,
/// the script's own, the evaluated table), so this keeps a script under ~50 MB; it is 1000 s
/// of a profile sampled at the reference rig's 1 kHz control rate.
pub const MAX_PROFILE_POINTS: usize = 1_000_000;

/// Longest `description` (bytes, UTF-8): a sentence or a paragraph, not a document. A stored run
/// keeps a copy, so an unbounded text would be multiplied by every run of a sweep.
pub const MAX_DESCRIPTION_BYTES: usize = 4096;

/// Validation context of one segment: builds errors that name it.
pub(super) struct Check {
    pub(super) i: usize,
    pub(super) kind: &'static str,
}

pub(super) type Res<T> = Result<T, DisturbanceError>;

impl Check {
    fn err(&self, field: &str, message: String) -> DisturbanceError {
        DisturbanceError {
            segment: Some(self.i),
            kind: Some(self.kind.to_string()),
            ..top_err(Some(field), message)
        }
    }
    fn ensure(&self, field: &str, v: f64, ok: bool, rule: &str) -> Res<f64> {
        let msg = || format!("must be {rule} (got {v})");
        ok.then_some(v).ok_or_else(|| self.err(field, msg()))
    }
    fn within(&self, field: &str, v: f64, bound: f64) -> Res<f64> {
        let rule = format!("finite and within ±{bound:e}");
        self.ensure(field, v, v.is_finite() && v.abs() <= bound, &rule)
    }
    fn force(&self, field: &str, v: f64) -> Res<f64> {
        self.within(field, v, MAX_ABS_FORCE_N)
    }
    /// A time or a duration: in `[0, MAX_TIME_S]`.
    fn time(&self, field: &str, v: f64) -> Res<f64> {
        let ok = v.is_finite() && (0.0..=MAX_TIME_S).contains(&v);
        self.ensure(field, v, ok, "finite, >= 0 and <= 1e7")
    }
    fn positive(&self, field: &str, v: f64) -> Res<f64> {
        let ok = v.is_finite() && v > 0.0 && v <= MAX_TIME_S;
        self.ensure(field, v, ok, "finite, > 0 and <= 1e7")
    }
    /// An optional end time: after `start`, or `INFINITY` when absent.
    fn end(&self, field: &str, end: Option<f64>, start: f64) -> Res<f64> {
        let Some(end) = end else {
            return Ok(f64::INFINITY);
        };
        let end = self.time(field, end)?;
        let msg = || format!("must be after start_s (got {end}, start_s = {start})");
        (end > start)
            .then_some(end)
            .ok_or_else(|| self.err(field, msg()))
    }
}

/// The evaluated form: every segment becomes one or more pieces, each a simple function on a
/// half-open window `[start, end)`. Evaluating is a loop over the pieces with no allocation.
/// Interpolations use the fraction `(t - t0) / dur`, which stays in `[0, 1)` inside the window,
/// so even extreme (accepted) durations cannot overflow.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Func {
    Const(f64),
    /// `f0 + (f1 - f0) (t - t0) / dur`.
    Lerp {
        t0: f64,
        dur: f64,
        f0: f64,
        f1: f64,
    },
    /// `offset + amp sin(omega (t - t0) + phase)`.
    Sine {
        t0: f64,
        offset: f64,
        amp: f64,
        omega: f64,
        phase: f64,
    },
    /// `min(floor((t - t0) / interval) + 1, count) * per_step`.
    Stairs {
        t0: f64,
        interval: f64,
        count: f64,
        per_step: f64,
    },
    /// Interpolated points (already shifted and scaled); zero before the first point, and after
    /// the last unless `hold_last`.
    Table {
        points: Vec<[f64; 2]>,
        hold_last: bool,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub(super) struct Piece {
    pub(super) start: f64,
    pub(super) end: f64,
    pub(super) height_m: Option<f64>,
    pub(super) func: Func,
}

pub(super) fn lerp(t: f64, t0: f64, dur: f64, f0: f64, f1: f64) -> f64 {
    f0 + (f1 - f0) * ((t - t0) / dur)
}

impl Func {
    pub(super) fn at(&self, t: f64) -> f64 {
        match *self {
            Func::Const(f) => f,
            Func::Lerp { t0, dur, f0, f1 } => lerp(t, t0, dur, f0, f1),
            Func::Sine {
                t0,
                offset,
                amp,
                omega,
                phase,
            } => offset + amp * (omega * (t - t0) + phase).sin(),
            Func::Stairs {
                t0,
                interval,
                count,
                per_step,
            } => (((t - t0) / interval).floor() + 1.0).min(count) * per_step,
            Func::Table {
                ref points,
                hold_last,
            } => {
                // First point strictly after t: the pair around t then has distinct times.
                let i = points.partition_point(|p| p[0] <= t);
                let last = points[points.len() - 1];
                if i == 0 {
                    0.0
                } else if i == points.len() {
                    if hold_last || t == last[0] {
                        last[1]
                    } else {
                        0.0
                    }
                } else {
                    let ([t0, f0], [t1, f1]) = (points[i - 1], points[i]);
                    lerp(t, t0, t1 - t0, f0, f1)
                }
            }
        }
    }
}

/// Validates `seg`, appends its pieces, inlines a loaded CSV into `seg`, and returns the time
/// after which the segment no longer changes (for [`DisturbanceScript::duration_hint`]).
pub(super) fn compile(
    c: &Check,
    seg: &mut SegmentSpec,
    resolve: &mut impl FnMut(&str) -> Result<String, String>,
    pieces: &mut Vec<Piece>,
) -> Res<f64> {
    let mut out: Vec<(f64, f64, Func)> = Vec::new();
    let (settles, height) = match seg {
        SegmentSpec::Step(s) => {
            let start = c.time("start_s", s.start_s)?;
            let end = c.end("end_s", s.end_s, start)?;
            out.push((start, end, Func::Const(c.force("force_n", s.force_n)?)));
            (if end.is_finite() { end } else { start }, s.height_m)
        }
        SegmentSpec::Ramp(s) => {
            let start = c.time("start_s", s.start_s)?;
            let end = c.end("end_s", Some(s.end_s), start)?;
            let (f0, f1) = (c.force("from_n", s.from_n)?, c.force("to_n", s.to_n)?);
            out.push((
                start,
                end,
                Func::Lerp {
                    t0: start,
                    dur: end - start,
                    f0,
                    f1,
                },
            ));
            if s.hold {
                out.push((end, f64::INFINITY, Func::Const(f1)));
            }
            (end, s.height_m)
        }
        SegmentSpec::Staircase(s) => {
            let start = c.time("start_s", s.start_s)?;
            let interval = c.positive("interval_s", s.interval_s)?;
            if s.count == 0 {
                return Err(c.err("count", "must be >= 1".into()));
            }
            let g = s.g.unwrap_or(DEFAULT_G);
            c.ensure(
                "g",
                g,
                g.is_finite() && g > 0.0 && g <= 1e3,
                "finite, > 0 and <= 1e3",
            )?;
            let m = c.within(
                "mass_per_step_kg",
                s.mass_per_step_kg,
                MAX_ABS_FORCE_N / 1e3,
            )?;
            let per_step = m * g;
            let count = f64::from(s.count);
            let release = match s.hold_s {
                Some(h) => start + (count - 1.0) * interval + c.positive("hold_s", h)?,
                None => f64::INFINITY,
            };
            out.push((
                start,
                release,
                Func::Stairs {
                    t0: start,
                    interval,
                    count,
                    per_step,
                },
            ));
            let settles = if release.is_finite() {
                release
            } else {
                start + count * interval
            };
            (settles, s.height_m)
        }
        SegmentSpec::HalfSine(s) => {
            let start = c.time("start_s", s.start_s)?;
            let duration = c.positive("duration_s", s.duration_s)?;
            let amp = c.force("peak_n", s.peak_n)?;
            let func = Func::Sine {
                t0: start,
                offset: 0.0,
                amp,
                omega: PI / duration,
                phase: 0.0,
            };
            out.push((start, start + duration, func));
            (start + duration, s.height_m)
        }
        SegmentSpec::Trapezoid(s) => {
            let start = c.time("start_s", s.start_s)?;
            let rise = c.time("rise_s", s.rise_s)?;
            let hold = c.time("hold_s", s.hold_s)?;
            let fall = c.time("fall_s", s.fall_s)?;
            if rise + hold + fall <= 0.0 {
                return Err(c.err("hold_s", "rise_s + hold_s + fall_s must be > 0".into()));
            }
            let peak = c.force("peak_n", s.peak_n)?;
            let (t1, t2, t3) = (
                start + rise,
                start + rise + hold,
                start + rise + hold + fall,
            );
            let ramp = |t0, dur, f0, f1| (t0, t0 + dur, Func::Lerp { t0, dur, f0, f1 });
            if rise > 0.0 {
                out.push(ramp(start, rise, 0.0, peak));
            }
            out.push((t1, t2, Func::Const(peak)));
            if fall > 0.0 {
                out.push(ramp(t2, fall, peak, 0.0));
            }
            (t3, s.height_m)
        }
        SegmentSpec::Sine(s) => {
            let start = c.time("start_s", s.start_s)?;
            let end = c.end("end_s", s.end_s, start)?;
            let (f, rule) = (s.frequency_hz, "finite, >= 0 and <= 1e6");
            let f = c.ensure(
                "frequency_hz",
                f,
                (0.0..=MAX_FREQUENCY_HZ).contains(&f),
                rule,
            )?;
            let func = Func::Sine {
                t0: start,
                offset: c.force("offset_n", s.offset_n.unwrap_or(0.0))?,
                amp: c.force("amplitude_n", s.amplitude_n)?,
                omega: TAU * f,
                phase: c.within("phase_rad", s.phase_rad.unwrap_or(0.0), 1e6)?,
            };
            out.push((start, end, func));
            (if end.is_finite() { end } else { start }, s.height_m)
        }
        SegmentSpec::Profile(s) => {
            let field = match (&s.csv, &s.points) {
                (Some(path), None) => {
                    let text = resolve(path).map_err(|e| c.err("csv", format!("`{path}`: {e}")))?;
                    let pts = parse_profile_csv(&text).map_err(|e| DisturbanceError {
                        line: e.line,
                        ..c.err("csv", format!("{} (file `{path}`)", e.message))
                    })?;
                    // Inline the data so the stored spec replays without the file.
                    s.csv = None;
                    s.points = Some(pts);
                    "csv"
                }
                (None, Some(_)) => "points",
                _ => return Err(c.err("csv", "give exactly one of `csv` or `points`".into())),
            };
            let raw = s.points.as_deref().unwrap_or_default();
            check_points(c, field, raw)?;
            let offset = c.within("time_offset_s", s.time_offset_s.unwrap_or(0.0), MAX_TIME_S)?;
            let scale = c.within("scale", s.scale.unwrap_or(1.0), MAX_ABS_FORCE_N)?;
            let points: Vec<[f64; 2]> = raw.iter().map(|[t, f]| [t + offset, f * scale]).collect();
            if let Some(p) = points.iter().find(|p| p[1].abs() > MAX_ABS_FORCE_N) {
                return Err(c.err("scale", format!("scaled force {} exceeds ±1e6 N", p[1])));
            }
            let settles = points[points.len() - 1][0];
            let func = Func::Table {
                points,
                hold_last: s.hold_last,
            };
            out.push((f64::NEG_INFINITY, f64::INFINITY, func));
            (settles, s.height_m)
        }
    };
    let height_m = height
        .map(|h| c.within("height_m", h, MAX_ABS_HEIGHT_M))
        .transpose()?;
    pieces.extend(out.into_iter().map(|(start, end, func)| Piece {
        start,
        end,
        height_m,
        func,
    }));
    Ok(settles)
}

pub(super) fn check_points(c: &Check, field: &str, pts: &[[f64; 2]]) -> Res<()> {
    if pts.is_empty() {
        return Err(c.err(field, "profile has no data points".into()));
    }
    for (j, &[t, f]) in pts.iter().enumerate() {
        let ok =
            t.is_finite() && t.abs() <= MAX_TIME_S && f.is_finite() && f.abs() <= MAX_ABS_FORCE_N;
        if !ok {
            let msg = format!("point {j}: ({t}, {f}) must be finite, |t| <= 1e7 s, |f| <= 1e6 N");
            return Err(c.err(field, msg));
        }
        if j > 0 && t < pts[j - 1][0] {
            let msg = format!(
                "point {j}: time {t} is before the previous time {}",
                pts[j - 1][0]
            );
            return Err(c.err(field, msg));
        }
    }
    Ok(())
}
