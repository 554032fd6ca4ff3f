//! The script as written: one serde struct per segment shape, the field schema that lets errors
//! name their field, and the JSON entry point.

use super::*;

/// Constant `force_n` from `start_s`, until `end_s` (or forever).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    pub start_s: f64,
    pub force_n: f64,
    pub end_s: Option<f64>,
    pub height_m: Option<f64>,
}

/// Linear from `from_n` at `start_s` to `to_n` at `end_s`; afterwards `to_n` if `hold`, else 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RampSpec {
    pub start_s: f64,
    pub end_s: f64,
    pub from_n: f64,
    pub to_n: f64,
    #[serde(default)]
    pub hold: bool,
    pub height_m: Option<f64>,
}

/// The paper's Exp. A: a weight of `mass_per_step_kg` is hung on at `start_s` and another every
/// `interval_s`, `count` in all; step k (1-based) carries `k m g`. The full load stays until the
/// run ends, or for `hold_s` after the last step and is then released.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StaircaseSpec {
    pub start_s: f64,
    pub mass_per_step_kg: f64,
    pub interval_s: f64,
    pub count: u32,
    /// Gravity for `m g` (default [`DEFAULT_G`]).
    pub g: Option<f64>,
    pub hold_s: Option<f64>,
    pub height_m: Option<f64>,
}

/// `peak_n sin(pi (t - start_s) / duration_s)` for one half period: the paper's Exp. B human
/// push (1 s, 50 N at `d`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HalfSineSpec {
    pub start_s: f64,
    pub duration_s: f64,
    pub peak_n: f64,
    pub height_m: Option<f64>,
}

/// Linear rise over `rise_s`, plateau `peak_n` for `hold_s`, linear fall over `fall_s` (any of
/// the three may be 0, not all).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrapezoidSpec {
    pub start_s: f64,
    pub rise_s: f64,
    pub hold_s: f64,
    pub fall_s: f64,
    pub peak_n: f64,
    pub height_m: Option<f64>,
}

/// `offset_n + amplitude_n sin(2 pi frequency_hz (t - start_s) + phase_rad)` from `start_s`
/// until `end_s` (or forever).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineSpec {
    pub start_s: f64,
    pub end_s: Option<f64>,
    pub amplitude_n: f64,
    pub frequency_hz: f64,
    pub phase_rad: Option<f64>,
    pub offset_n: Option<f64>,
    pub height_m: Option<f64>,
}

/// A measured or designed profile: `(t_s, force_n)` points from a CSV file (`csv`, loaded by the
/// caller's resolver) or inline (`points`), linearly interpolated, shifted by `time_offset_s`
/// (any sign) and multiplied by `scale`; zero outside its time span, or the last value after it
/// if `hold_last`. Equal consecutive times are allowed and make a jump.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileSpec {
    pub csv: Option<String>,
    pub points: Option<Vec<[f64; 2]>>,
    pub time_offset_s: Option<f64>,
    pub scale: Option<f64>,
    #[serde(default)]
    pub hold_last: bool,
    pub height_m: Option<f64>,
}

/// One segment as written in a script, tagged by `type`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum SegmentSpec {
    Step(StepSpec),
    Ramp(RampSpec),
    Staircase(StaircaseSpec),
    HalfSine(HalfSineSpec),
    Trapezoid(TrapezoidSpec),
    Sine(SineSpec),
    Profile(ProfileSpec),
}

impl SegmentSpec {
    /// The `type` tag.
    pub fn type_name(&self) -> &'static str {
        match self {
            Self::Step(_) => "step",
            Self::Ramp(_) => "ramp",
            Self::Staircase(_) => "staircase",
            Self::HalfSine(_) => "half_sine",
            Self::Trapezoid(_) => "trapezoid",
            Self::Sine(_) => "sine",
            Self::Profile(_) => "profile",
        }
    }
}

/// `(name, kind, required)` of one field.
pub(super) type Field = (&'static str, Kind, bool);

#[derive(Clone, Copy, PartialEq)]
pub(super) enum Kind {
    Num,
    Count,
    Bool,
    Str,
    Points,
}

/// Field schema per segment type (`name, kind, required`; `height_m` is implied), mirroring the
/// spec structs (a test checks they agree). It lets [`ScriptSpec::from_json`] name the segment
/// *and field* of every mistake; serde alone does not name the field of a type mismatch.
#[rustfmt::skip]
pub(super) const SCHEMA: &[(&str, &[Field])] = {
    use Kind::*;
    &[
        ("step", &[("start_s", Num, true), ("force_n", Num, true), ("end_s", Num, false)]),
        ("ramp", &[("start_s", Num, true), ("end_s", Num, true), ("from_n", Num, true),
            ("to_n", Num, true), ("hold", Bool, false)]),
        ("staircase", &[("start_s", Num, true), ("mass_per_step_kg", Num, true),
            ("interval_s", Num, true), ("count", Count, true), ("g", Num, false),
            ("hold_s", Num, false)]),
        ("half_sine", &[("start_s", Num, true), ("duration_s", Num, true), ("peak_n", Num, true)]),
        ("trapezoid", &[("start_s", Num, true), ("rise_s", Num, true), ("hold_s", Num, true),
            ("fall_s", Num, true), ("peak_n", Num, true)]),
        ("sine", &[("start_s", Num, true), ("end_s", Num, false), ("amplitude_n", Num, true),
            ("frequency_hz", Num, true), ("phase_rad", Num, false), ("offset_n", Num, false)]),
        ("profile", &[("csv", Str, false), ("points", Points, false),
            ("time_offset_s", Num, false), ("scale", Num, false), ("hold_last", Bool, false)]),
    ]
};

/// The segment type names, in schema order.
pub fn segment_types() -> impl Iterator<Item = &'static str> {
    SCHEMA.iter().map(|(name, _)| *name)
}

/// Every field a segment type accepts besides `type` (for tests and documentation).
pub fn segment_fields(type_name: &str) -> Option<Vec<&'static str>> {
    let (_, fields) = SCHEMA.iter().find(|(n, _)| *n == type_name)?;
    Some(fields.iter().map(|f| f.0).chain(["height_m"]).collect())
}

/// A parsed, not yet validated script. Deserializes (serde) from `{"segments": [...]}`;
/// [`ScriptSpec::from_json`] also accepts a bare array and gives located error messages.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptSpec {
    pub segments: Vec<SegmentSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
}

impl ScriptSpec {
    /// Parses JSON text: `{"segments": [...], "description"?: "..."}` or a bare `[...]`.
    pub fn from_json(text: &str) -> Result<Self, DisturbanceError> {
        let value: Value = serde_json::from_str(text).map_err(|e| DisturbanceError {
            line: Some(e.line()),
            ..top_err(None, format!("invalid JSON: {e}"))
        })?;
        let (items, description) = match value {
            Value::Array(items) => (items, None),
            Value::Object(mut map) => {
                if let Some(k) = map.keys().find(|k| *k != "segments" && *k != "description") {
                    let msg = "unknown top-level field (expected `segments`, `description`)";
                    return Err(top_err(Some(k), msg));
                }
                let description = match map.remove("description") {
                    None | Some(Value::Null) => None,
                    Some(Value::String(s)) => Some(s),
                    Some(_) => return Err(top_err(Some("description"), "expected a string")),
                };
                match map.remove("segments") {
                    Some(Value::Array(items)) => (items, description),
                    _ => return Err(top_err(Some("segments"), "expected an array of segments")),
                }
            }
            _ => {
                let msg = "expected {\"segments\": [...]} or an array of segments";
                return Err(top_err(None, msg));
            }
        };
        check_sizes(items.len(), description.as_deref())?;
        let mut segments = Vec::with_capacity(items.len());
        for (i, item) in items.into_iter().enumerate() {
            let kind = check_schema(i, &item)?;
            // The schema check makes this infallible in practice; keep serde's message if not.
            let seg = serde_json::from_value(item).map_err(|e| DisturbanceError {
                segment: Some(i),
                kind: Some(kind.to_string()),
                ..top_err(None, e.to_string())
            })?;
            segments.push(seg);
        }
        Ok(Self {
            segments,
            description,
        })
    }

    /// Validates every segment and loads CSV profiles: `resolve(path)` returns the file's
    /// contents (the caller decides what paths are relative to, and may sandbox them).
    pub fn resolve(
        &self,
        mut resolve: impl FnMut(&str) -> Result<String, String>,
    ) -> Result<DisturbanceScript, DisturbanceError> {
        // Before the clone: a spec built by serde (not `from_json`) meets the same bounds.
        check_sizes(self.segments.len(), self.description.as_deref())?;
        let mut script = DisturbanceScript {
            spec: self.clone(),
            ..Default::default()
        };
        let mut points = 0usize;
        for (i, seg) in script.spec.segments.iter_mut().enumerate() {
            let c = Check {
                i,
                kind: seg.type_name(),
            };
            let field = match seg {
                SegmentSpec::Profile(p) if p.csv.is_some() => "csv",
                _ => "points",
            };
            let settles = compile::compile(&c, seg, &mut resolve, &mut script.pieces)?;
            script.duration_hint = script.duration_hint.max(settles);
            if let SegmentSpec::Profile(p) = seg {
                points += p.points.as_ref().map_or(0, Vec::len);
                if points > MAX_PROFILE_POINTS {
                    let msg = format!(
                        "the script's profiles have more than {MAX_PROFILE_POINTS} points in all"
                    );
                    return Err(DisturbanceError {
                        segment: Some(i),
                        kind: Some(c.kind.to_string()),
                        ..top_err(Some(field), msg)
                    });
                }
            }
        }
        Ok(script)
    }

    /// [`resolve`](Self::resolve) for scripts that reference no CSV file (presets, inline points).
    pub fn build(&self) -> Result<DisturbanceScript, DisturbanceError> {
        self.resolve(|p| {
            Err(format!(
                "no file access here (profile `{p}`); inline the points"
            ))
        })
    }
}

/// The script-wide size bounds ([`MAX_SEGMENTS`], [`MAX_DESCRIPTION_BYTES`]), checked before
/// any segment is converted or copied.
fn check_sizes(segments: usize, description: Option<&str>) -> Result<(), DisturbanceError> {
    if segments > MAX_SEGMENTS {
        let msg = format!("{segments} segments, more than the {MAX_SEGMENTS} a script may have");
        return Err(top_err(Some("segments"), msg));
    }
    if let Some(d) = description
        && d.len() > MAX_DESCRIPTION_BYTES
    {
        let msg = format!(
            "{} bytes, longer than the {MAX_DESCRIPTION_BYTES} allowed",
            d.len()
        );
        return Err(top_err(Some("description"), msg));
    }
    Ok(())
}

pub(super) fn check_schema(i: usize, item: &Value) -> Result<&'static str, DisturbanceError> {
    let err = |kind: Option<&str>, field: &str, message: String| DisturbanceError {
        segment: Some(i),
        kind: kind.map(str::to_string),
        ..top_err(Some(field), message)
    };
    let Value::Object(map) = item else {
        return Err(err(
            None,
            "type",
            "expected an object with a `type` field".into(),
        ));
    };
    let names = || segment_types().collect::<Vec<_>>().join(", ");
    let ty = match map.get("type") {
        Some(Value::String(s)) => s.as_str(),
        Some(_) => return Err(err(None, "type", "expected a string".into())),
        None => return Err(err(None, "type", format!("missing (one of {})", names()))),
    };
    let Some((kind, fields)) = SCHEMA.iter().find(|(name, _)| *name == ty) else {
        let msg = format!("unknown segment type `{ty}` (expected one of {})", names());
        return Err(err(None, "type", msg));
    };
    for (k, v) in map.iter().filter(|(k, _)| *k != "type") {
        let found = fields.iter().find(|f| f.0 == k).map(|f| (f.1, f.2));
        let Some((want, required)) = found.or((k == "height_m").then_some((Kind::Num, false)))
        else {
            let known = segment_fields(kind).unwrap_or_default().join(", ");
            return Err(err(
                Some(kind),
                k,
                format!("unknown field (expected one of {known})"),
            ));
        };
        let pair_ok = |p: &Value| {
            p.as_array()
                .is_some_and(|p| p.len() == 2 && p.iter().all(Value::is_number))
        };
        let (ok, expected) = match want {
            _ if v.is_null() && !required => (true, ""),
            Kind::Num => (v.is_number(), "a number"),
            Kind::Count => (
                v.as_u64().is_some_and(|n| n <= u64::from(u32::MAX)),
                "a non-negative integer",
            ),
            Kind::Bool => (v.is_boolean(), "true or false"),
            Kind::Str => (v.is_string(), "a string"),
            Kind::Points => (
                v.as_array().is_some_and(|a| a.iter().all(pair_ok)),
                "an array of [t_s, force_n] number pairs",
            ),
        };
        if !ok {
            return Err(err(Some(kind), k, format!("expected {expected}, got {v}")));
        }
    }
    for (name, _, required) in fields.iter() {
        if *required && map.get(*name).is_none_or(Value::is_null) {
            return Err(err(Some(kind), name, "missing required field".into()));
        }
    }
    Ok(kind)
}
