//! Disturbance scripts: shapes at key times, superposition, heights, CSV profiles, located error
//! messages, and a parser that never panics.

use std::collections::BTreeSet;
use std::f64::consts::PI;

use proptest::prelude::*;
use wiprig_plant_emulator::disturbance::{
    DEFAULT_G, DisturbanceError, DisturbanceScript, HalfSineSpec, ProfileSpec, RampSpec,
    ScriptSpec, SegmentSpec, SineSpec, StaircaseSpec, StepSpec, TrapezoidSpec, parse_profile_csv,
    segment_fields, segment_types,
};

const EPS: f64 = 1e-9;

fn no_files(path: &str) -> Result<String, String> {
    Err(format!("unexpected file {path}"))
}

fn script(json: &str) -> DisturbanceScript {
    DisturbanceScript::from_json(json, no_files).unwrap_or_else(|e| panic!("{e}"))
}

fn one(segment: &str) -> DisturbanceScript {
    script(&format!("[{segment}]"))
}

fn err(json: &str) -> DisturbanceError {
    DisturbanceScript::from_json(json, no_files).expect_err("must be rejected")
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < EPS
}

#[test]
fn step_is_half_open_and_may_be_open_ended() {
    let s = one(r#"{"type": "step", "start_s": 1.0, "end_s": 2.0, "force_n": -5}"#);
    assert_eq!(s.force_at(0.999), 0.0);
    assert_eq!(s.force_at(1.0), -5.0);
    assert_eq!(s.force_at(1.999), -5.0);
    assert_eq!(s.force_at(2.0), 0.0);
    let s = one(r#"{"type": "step", "start_s": 1.0, "force_n": 5}"#);
    assert_eq!(s.force_at(1e6), 5.0);
    assert_eq!(s.duration_hint(), 1.0);
}

#[test]
fn ramp_interpolates_and_holds_only_when_asked() {
    let r = r#"{"type": "ramp", "start_s": 1, "end_s": 3, "from_n": 10, "to_n": 30"#;
    let s = one(&format!("{r}}}"));
    assert_eq!(s.force_at(0.5), 0.0);
    assert!(close(s.force_at(1.0), 10.0));
    assert!(close(s.force_at(2.0), 20.0));
    assert_eq!(s.force_at(3.0), 0.0);
    let s = one(&format!(r#"{r}, "hold": true}}"#));
    assert!(close(s.force_at(2.5), 25.0));
    assert_eq!(s.force_at(3.0), 30.0);
    assert_eq!(s.force_at(100.0), 30.0);
    assert_eq!(s.duration_hint(), 3.0);
}

#[test]
fn staircase_adds_m_g_per_step_and_exposes_steps() {
    // The paper's Exp. A: 0.5 kg every 6.5 s.
    let s = one(
        r#"{"type": "staircase", "start_s": 2, "mass_per_step_kg": 0.5, "interval_s": 6.5, "count": 4}"#,
    );
    let w = 0.5 * DEFAULT_G;
    assert_eq!(s.force_at(1.99), 0.0);
    for k in 1..=4 {
        let t0 = 2.0 + f64::from(k - 1) * 6.5;
        assert!(close(s.force_at(t0 + 0.001), f64::from(k) * w), "step {k}");
        assert!(
            close(s.force_at(t0 + 6.4), f64::from(k) * w),
            "step {k} end"
        );
    }
    assert!(close(s.force_at(1000.0), 4.0 * w), "the full load stays");
    assert!(close(s.duration_hint(), 2.0 + 4.0 * 6.5));
    let steps = s.staircase_steps(f64::INFINITY);
    assert_eq!(steps.len(), 4);
    assert_eq!(
        (steps[0].step, steps[0].start_s, steps[0].end_s),
        (1, 2.0, Some(8.5))
    );
    assert_eq!(
        (steps[3].step, steps[3].start_s, steps[3].end_s),
        (4, 21.5, None)
    );
    assert!(
        steps
            .iter()
            .all(|st| close(st.force_n, f64::from(st.step) * w))
    );

    // Release after hold_s, custom g, explicit height.
    let s = one(
        r#"{"type": "staircase", "start_s": 0, "mass_per_step_kg": 1, "interval_s": 1,
            "count": 2, "g": 10, "hold_s": 3, "height_m": 0.5}"#,
    );
    assert!(close(s.force_at(0.5), 10.0));
    assert!(close(s.force_at(3.9), 20.0));
    assert_eq!(s.force_at(4.0), 0.0);
    assert_eq!(s.duration_hint(), 4.0);
    let steps = s.staircase_steps(f64::INFINITY);
    assert_eq!(steps[1].end_s, Some(4.0));
    assert_eq!(steps[1].height_m, Some(0.5));
    assert!(close(s.push_at(1.5, 0.7).moment_nm, 20.0 * 0.5));
}

#[test]
fn half_sine_peaks_in_the_middle_and_is_zero_at_the_ends() {
    // The paper's Exp. B reference push: 1 s, 50 N.
    let s = one(r#"{"type": "half_sine", "start_s": 3, "duration_s": 1, "peak_n": 50}"#);
    assert!(close(s.force_at(3.5), 50.0));
    assert!(s.force_at(3.0).abs() < EPS);
    assert!(s.force_at(4.0).abs() < EPS);
    assert!(close(s.force_at(3.25), 50.0 * (PI / 4.0).sin()));
    assert_eq!(s.force_at(2.9), 0.0);
    assert_eq!(s.force_at(4.1), 0.0);
    assert_eq!(s.duration_hint(), 4.0);
}

#[test]
fn trapezoid_rise_plateau_fall() {
    let s = one(
        r#"{"type": "trapezoid", "start_s": 1, "rise_s": 2, "hold_s": 3, "fall_s": 4, "peak_n": 8}"#,
    );
    assert_eq!(s.force_at(0.9), 0.0);
    assert!(close(s.force_at(2.0), 4.0));
    assert!(close(s.force_at(3.0), 8.0));
    assert!(close(s.force_at(5.9), 8.0));
    assert!(close(s.force_at(8.0), 4.0));
    assert_eq!(s.force_at(10.0), 0.0);
    assert_eq!(s.duration_hint(), 10.0);
    // Zero rise and fall: a rectangular pulse.
    let s = one(
        r#"{"type": "trapezoid", "start_s": 1, "rise_s": 0, "hold_s": 1, "fall_s": 0, "peak_n": 8}"#,
    );
    assert_eq!(s.force_at(1.0), 8.0);
    assert_eq!(s.force_at(2.0), 0.0);
}

#[test]
fn sine_with_offset_phase_and_end() {
    let s = one(
        r#"{"type": "sine", "start_s": 1, "end_s": 3, "amplitude_n": 2, "frequency_hz": 0.5,
            "phase_rad": 1.5707963267948966, "offset_n": 1}"#,
    );
    assert_eq!(s.force_at(0.99), 0.0);
    assert!(close(s.force_at(1.0), 3.0));
    assert!(close(s.force_at(2.0), -1.0));
    assert_eq!(s.force_at(3.0), 0.0);
    let s = one(r#"{"type": "sine", "start_s": 0, "amplitude_n": 2, "frequency_hz": 1}"#);
    assert!(close(s.force_at(100.25), 2.0));
}

#[test]
fn superposition_and_heights() {
    let s = script(
        r#"{"segments": [
            {"type": "step", "start_s": 0, "force_n": 10},
            {"type": "step", "start_s": 1, "end_s": 2, "force_n": 5, "height_m": 0.2},
            {"type": "half_sine", "start_s": 1, "duration_s": 2, "peak_n": 40, "height_m": 1.0}
        ], "description": "overlap"}"#,
    );
    let d = 0.7;
    let p = s.push_at(0.5, d);
    assert!(close(p.force_n, 10.0) && close(p.moment_nm, 10.0 * d));
    let p = s.push_at(2.0 - 1e-12, d);
    assert!(close(s.force_at(1.5), 10.0 + 5.0 + 40.0 * (PI / 4.0).sin()));
    let p2 = s.push_at(1.5, d);
    let hs = 40.0 * (PI / 4.0).sin();
    assert!(close(p2.force_n, 10.0 + 5.0 + hs));
    assert!(close(p2.moment_nm, 10.0 * d + 5.0 * 0.2 + hs * 1.0));
    assert!(p.force_n > 10.0);
    assert_eq!(s.duration_hint(), 3.0);
    assert_eq!(s.spec().description.as_deref(), Some("overlap"));
    // The empty script is zero.
    let e = script("[]");
    assert!(e.is_empty());
    assert_eq!((e.force_at(1.0), e.duration_hint()), (0.0, 0.0));
}

#[test]
fn profile_inline_points_interpolate_offset_scale_and_hold() {
    let pts = r#""points": [[0, 0], [1, 10], [1, 20], [3, 0]]"#;
    let s = one(&format!(r#"{{"type": "profile", {pts}}}"#));
    assert_eq!(s.force_at(-0.1), 0.0);
    assert!(close(s.force_at(0.5), 5.0));
    assert!(close(s.force_at(0.999_999), 10.0 - 1e-5));
    assert_eq!(s.force_at(1.0), 20.0, "equal times make a jump");
    assert!(close(s.force_at(2.0), 10.0));
    assert_eq!(s.force_at(3.0), 0.0);
    assert_eq!(s.force_at(3.1), 0.0);
    let s = one(&format!(
        r#"{{"type": "profile", {pts}, "time_offset_s": 10, "scale": -2, "hold_last": true}}"#
    ));
    assert!(close(s.force_at(10.5), -10.0));
    assert_eq!(s.force_at(5.0), 0.0);
    assert_eq!(s.duration_hint(), 13.0);
    let s = one(r#"{"type": "profile", "points": [[0, 1], [2, 7]], "hold_last": true}"#);
    assert_eq!(s.force_at(2.0), 7.0);
    assert_eq!(s.force_at(50.0), 7.0);
    let s = one(r#"{"type": "profile", "points": [[0, 1], [2, 7]]}"#);
    assert_eq!(
        s.force_at(2.0),
        7.0,
        "the last point itself is inside the profile"
    );
}

const CSV: &str = "\u{feff}t_s,force_n\r\n# a recorded push\r\n0.0, 0\r\n\r\n0.5,25 # rising\r\n1.0,50\r\n2.0,0\r\n";

#[test]
fn csv_profile_is_resolved_through_the_callback_and_inlined() {
    let mut asked = Vec::new();
    let s = DisturbanceScript::from_json(
        r#"[{"type": "profile", "csv": "pushes/a.csv", "height_m": 0.9}]"#,
        |p| {
            asked.push(p.to_string());
            Ok(CSV.to_string())
        },
    )
    .unwrap();
    assert_eq!(asked, ["pushes/a.csv"]);
    assert!(close(s.force_at(0.25), 12.5));
    assert!(close(s.force_at(1.5), 25.0));
    assert!(close(s.push_at(1.0, 0.7).moment_nm, 45.0));
    // The stored spec is self-contained and replays identically.
    let SegmentSpec::Profile(p) = &s.spec().segments[0] else {
        panic!()
    };
    assert!(p.csv.is_none());
    assert_eq!(p.points.as_ref().map(Vec::len), Some(4));
    let text = serde_json::to_string(s.spec()).unwrap();
    let again = script(&text);
    for i in 0..300 {
        let t = f64::from(i) * 0.01;
        assert_eq!(again.force_at(t), s.force_at(t));
    }
}

#[test]
fn csv_errors_name_the_line() {
    let cases = [
        ("0,1\n1,x\n", 2, "bad number `x`"),
        ("t,f\n0,1\n2,2\n1,3\n", 4, "before the previous time"),
        ("0,1\n1,2,3\n", 2, "2 columns"),
        ("0,1\n1,NaN\n", 2, "bad number"),
        ("0,1\nt,f\n", 2, "bad number `t`"),
        ("0,1x\n", 1, "bad number `1x`"),
    ];
    for (text, line, needle) in cases {
        let e = parse_profile_csv(text).unwrap_err();
        assert_eq!(e.line, Some(line), "{text:?}: {e}");
        assert!(e.to_string().contains(needle), "{text:?}: {e}");
        let json = r#"[{"type": "step", "start_s": 0, "force_n": 1}, {"type": "profile", "csv": "p.csv"}]"#;
        let e = DisturbanceScript::from_json(json, |_| Ok(text.to_string())).unwrap_err();
        assert_eq!(
            (e.segment, e.field.as_deref(), e.line),
            (Some(1), Some("csv"), Some(line))
        );
        let msg = e.to_string();
        assert!(
            msg.contains("segments[1]") && msg.contains(&format!("line {line}")),
            "{msg}"
        );
        assert!(msg.contains("p.csv"), "{msg}");
    }
    for empty in ["", "# nothing\n\n", "t_s,force_n\n"] {
        let e = parse_profile_csv(empty).unwrap_err();
        assert!(e.to_string().contains("no data points"), "{e}");
    }
    let e = DisturbanceScript::from_json(r#"[{"type": "profile", "csv": "gone.csv"}]"#, |_| {
        Err("not found".into())
    })
    .unwrap_err();
    assert_eq!(e.field.as_deref(), Some("csv"));
    assert!(
        e.to_string().contains("gone.csv") && e.to_string().contains("not found"),
        "{e}"
    );
}

/// (script, segment index, field, substring of the message)
const REJECTED: &[(&str, Option<usize>, Option<&str>, &str)] = &[
    (
        r#"[{"type": "step", "start_s": -1, "force_n": 1}]"#,
        Some(0),
        Some("start_s"),
        ">= 0",
    ),
    (
        r#"[{"type": "step", "start_s": 2, "end_s": 1, "force_n": 1}]"#,
        Some(0),
        Some("end_s"),
        "after start_s",
    ),
    (
        r#"[{"type": "step", "start_s": 2, "end_s": 2, "force_n": 1}]"#,
        Some(0),
        Some("end_s"),
        "after start_s",
    ),
    (
        r#"[{"type": "ramp", "start_s": 0, "end_s": 0, "from_n": 0, "to_n": 1}]"#,
        Some(0),
        Some("end_s"),
        "after",
    ),
    (
        r#"[{"type": "step", "start_s": 0, "force_n": 1}, {"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5, "interval_s": 1, "count": 0}]"#,
        Some(1),
        Some("count"),
        ">= 1",
    ),
    (
        r#"[{"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5, "interval_s": 0, "count": 3}]"#,
        Some(0),
        Some("interval_s"),
        "> 0",
    ),
    (
        r#"[{"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5, "interval_s": -2, "count": 3}]"#,
        Some(0),
        Some("interval_s"),
        "> 0",
    ),
    (
        r#"[{"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5, "interval_s": 1, "count": 2.5}]"#,
        Some(0),
        Some("count"),
        "non-negative integer",
    ),
    (
        r#"[{"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5, "interval_s": 1, "count": -1}]"#,
        Some(0),
        Some("count"),
        "non-negative integer",
    ),
    (
        r#"[{"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5, "interval_s": 1, "count": 2, "g": 0}]"#,
        Some(0),
        Some("g"),
        "> 0",
    ),
    (
        r#"[{"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5, "interval_s": 1, "count": 2, "hold_s": 0}]"#,
        Some(0),
        Some("hold_s"),
        "> 0",
    ),
    (
        r#"[{"type": "half_sine", "start_s": 0, "duration_s": -1, "peak_n": 50}]"#,
        Some(0),
        Some("duration_s"),
        "> 0",
    ),
    (
        r#"[{"type": "trapezoid", "start_s": 0, "rise_s": -1, "hold_s": 1, "fall_s": 1, "peak_n": 5}]"#,
        Some(0),
        Some("rise_s"),
        ">= 0",
    ),
    (
        r#"[{"type": "trapezoid", "start_s": 0, "rise_s": 0, "hold_s": 0, "fall_s": 0, "peak_n": 5}]"#,
        Some(0),
        Some("hold_s"),
        "> 0",
    ),
    (
        r#"[{"type": "sine", "start_s": 0, "amplitude_n": 1, "frequency_hz": -1}]"#,
        Some(0),
        Some("frequency_hz"),
        ">= 0",
    ),
    (
        r#"[{"type": "push", "start_s": 0}]"#,
        Some(0),
        Some("type"),
        "unknown segment type `push`",
    ),
    (r#"[{"start_s": 0}]"#, Some(0), Some("type"), "missing"),
    (
        r#"[{"type": 3}]"#,
        Some(0),
        Some("type"),
        "expected a string",
    ),
    (r#"[42]"#, Some(0), Some("type"), "expected an object"),
    (
        r#"[{"type": "step", "start_s": 0}]"#,
        Some(0),
        Some("force_n"),
        "missing required field",
    ),
    (
        r#"[{"type": "step", "start_s": 0, "force_n": null}]"#,
        Some(0),
        Some("force_n"),
        "expected a number, got null",
    ),
    (
        r#"[{"type": "step", "start_s": 0, "force_n": 1, "direction": "back"}]"#,
        Some(0),
        Some("direction"),
        "unknown field",
    ),
    (
        r#"[{"type": "step", "start_s": "soon", "force_n": 1}]"#,
        Some(0),
        Some("start_s"),
        "expected a number",
    ),
    (
        r#"[{"type": "ramp", "start_s": 0, "end_s": 1, "from_n": 0, "to_n": 1, "hold": 1}]"#,
        Some(0),
        Some("hold"),
        "true or false",
    ),
    (
        r#"[{"type": "profile"}]"#,
        Some(0),
        Some("csv"),
        "exactly one",
    ),
    (
        r#"[{"type": "profile", "csv": "a.csv", "points": [[0, 1]]}]"#,
        Some(0),
        Some("csv"),
        "exactly one",
    ),
    (
        r#"[{"type": "profile", "points": []}]"#,
        Some(0),
        Some("points"),
        "no data points",
    ),
    (
        r#"[{"type": "profile", "points": [[0, 1], [2, 1], [1, 1]]}]"#,
        Some(0),
        Some("points"),
        "point 2",
    ),
    (
        r#"[{"type": "profile", "points": [[0, 1, 2]]}]"#,
        Some(0),
        Some("points"),
        "pairs",
    ),
    (
        r#"[{"type": "profile", "csv": 5}]"#,
        Some(0),
        Some("csv"),
        "a string",
    ),
    (
        r#"{"segments": [], "name": "x"}"#,
        None,
        Some("name"),
        "unknown top-level field",
    ),
    (r#"{"segments": {}}"#, None, Some("segments"), "array"),
    (
        r#"{"description": "no segments"}"#,
        None,
        Some("segments"),
        "array",
    ),
    (
        r#"{"segments": [], "description": 1}"#,
        None,
        Some("description"),
        "string",
    ),
    (r#""step""#, None, None, "expected"),
    (
        r#"[{"type": "step", "start_s": 0,"#,
        None,
        None,
        "invalid JSON",
    ),
];

#[test]
fn every_rejection_names_its_segment_and_field() {
    for &(json, segment, field, needle) in REJECTED {
        let e = err(json);
        assert_eq!(e.segment, segment, "{json}: {e}");
        assert_eq!(e.field.as_deref(), field, "{json}: {e}");
        let msg = e.to_string();
        assert!(msg.contains(needle), "{json}: {msg}");
        if let Some(i) = segment {
            assert!(msg.contains(&format!("segments[{i}]")), "{msg}");
        }
        if let Some(f) = field {
            assert!(msg.contains(&format!("`{f}`")), "{msg}");
        }
    }
}

#[test]
fn non_finite_values_from_other_formats_are_rejected() {
    // JSON cannot carry NaN or infinity, but a spec built in code or read from TOML can.
    let bad = [
        (
            SegmentSpec::Step(StepSpec {
                start_s: f64::NAN,
                force_n: 1.0,
                end_s: None,
                height_m: None,
            }),
            "start_s",
        ),
        (
            SegmentSpec::Step(StepSpec {
                start_s: 0.0,
                force_n: f64::INFINITY,
                end_s: None,
                height_m: None,
            }),
            "force_n",
        ),
        (
            SegmentSpec::Step(StepSpec {
                start_s: 0.0,
                force_n: 1.0,
                end_s: None,
                height_m: Some(f64::NAN),
            }),
            "height_m",
        ),
        (
            SegmentSpec::HalfSine(HalfSineSpec {
                start_s: 0.0,
                duration_s: f64::NAN,
                peak_n: 1.0,
                height_m: None,
            }),
            "duration_s",
        ),
        (
            SegmentSpec::Sine(SineSpec {
                start_s: 0.0,
                end_s: None,
                amplitude_n: 1.0,
                frequency_hz: 1.0,
                phase_rad: Some(f64::INFINITY),
                offset_n: None,
                height_m: None,
            }),
            "phase_rad",
        ),
        (
            SegmentSpec::Profile(ProfileSpec {
                csv: None,
                points: Some(vec![[0.0, f64::NAN]]),
                time_offset_s: None,
                scale: None,
                hold_last: false,
                height_m: None,
            }),
            "points",
        ),
        (
            SegmentSpec::Profile(ProfileSpec {
                csv: None,
                points: Some(vec![[0.0, 1.0]]),
                time_offset_s: None,
                scale: Some(f64::NAN),
                hold_last: false,
                height_m: None,
            }),
            "scale",
        ),
    ];
    for (seg, field) in bad {
        let spec = ScriptSpec {
            segments: vec![seg],
            description: None,
        };
        let e = spec.build().unwrap_err();
        assert_eq!(e.field.as_deref(), Some(field), "{e}");
        assert!(e.to_string().contains("finite"), "{e}");
    }
    let toml_text = "[[segments]]\ntype = \"step\"\nstart_s = nan\nforce_n = 1.0\n";
    let spec: ScriptSpec = toml::from_str(toml_text).unwrap();
    assert_eq!(spec.build().unwrap_err().field.as_deref(), Some("start_s"));
}

#[test]
fn specs_embed_in_toml_and_build_in_code() {
    let spec: ScriptSpec = toml::from_str(
        "[[segments]]\ntype = \"half_sine\"\nstart_s = 1.0\nduration_s = 1.0\npeak_n = 50.0\n",
    )
    .unwrap();
    assert!(close(spec.build().unwrap().force_at(1.5), 50.0));
    let spec = ScriptSpec {
        segments: vec![SegmentSpec::Ramp(RampSpec {
            start_s: 0.0,
            end_s: 2.0,
            from_n: 0.0,
            to_n: 4.0,
            hold: true,
            height_m: None,
        })],
        description: None,
    };
    assert!(close(spec.build().unwrap().force_at(1.0), 2.0));
    let with_file = ScriptSpec {
        segments: vec![SegmentSpec::Profile(ProfileSpec {
            csv: Some("x.csv".into()),
            points: None,
            time_offset_s: None,
            scale: None,
            hold_last: false,
            height_m: None,
        })],
        description: None,
    };
    assert_eq!(with_file.build().unwrap_err().field.as_deref(), Some("csv"));
}

/// The hand-written schema used for located errors must list exactly the spec structs' fields.
#[test]
fn schema_matches_the_spec_types() {
    let full = [
        SegmentSpec::Step(StepSpec {
            start_s: 0.0,
            force_n: 1.0,
            end_s: Some(1.0),
            height_m: Some(0.5),
        }),
        SegmentSpec::Ramp(RampSpec {
            start_s: 0.0,
            end_s: 1.0,
            from_n: 0.0,
            to_n: 1.0,
            hold: true,
            height_m: Some(0.5),
        }),
        SegmentSpec::Staircase(StaircaseSpec {
            start_s: 0.0,
            mass_per_step_kg: 0.5,
            interval_s: 1.0,
            count: 2,
            g: Some(9.8),
            hold_s: Some(1.0),
            height_m: Some(0.5),
        }),
        SegmentSpec::HalfSine(HalfSineSpec {
            start_s: 0.0,
            duration_s: 1.0,
            peak_n: 1.0,
            height_m: Some(0.5),
        }),
        SegmentSpec::Trapezoid(TrapezoidSpec {
            start_s: 0.0,
            rise_s: 1.0,
            hold_s: 1.0,
            fall_s: 1.0,
            peak_n: 1.0,
            height_m: Some(0.5),
        }),
        SegmentSpec::Sine(SineSpec {
            start_s: 0.0,
            end_s: Some(1.0),
            amplitude_n: 1.0,
            frequency_hz: 1.0,
            phase_rad: Some(0.0),
            offset_n: Some(0.0),
            height_m: Some(0.5),
        }),
        SegmentSpec::Profile(ProfileSpec {
            csv: None,
            points: Some(vec![[0.0, 1.0]]),
            time_offset_s: Some(0.0),
            scale: Some(1.0),
            hold_last: true,
            height_m: Some(0.5),
        }),
    ];
    let types: Vec<&str> = full.iter().map(SegmentSpec::type_name).collect();
    assert_eq!(types, segment_types().collect::<Vec<_>>());
    for seg in &full {
        let v = serde_json::to_value(seg).unwrap();
        let keys: BTreeSet<String> = v
            .as_object()
            .unwrap()
            .keys()
            .filter(|k| *k != "type")
            .cloned()
            .collect();
        let schema: BTreeSet<String> = segment_fields(seg.type_name())
            .unwrap()
            .into_iter()
            .map(String::from)
            .collect();
        // `csv` is None in the profile example but is still a serialized key (null).
        assert_eq!(keys, schema, "{}", seg.type_name());
        // And every full example passes the located-error parser.
        let json = serde_json::to_string(&[seg]).unwrap();
        DisturbanceScript::from_json(&json, no_files).unwrap_or_else(|e| panic!("{e}"));
    }
}

fn fragment() -> impl Strategy<Value = String> {
    let key = prop::sample::select(vec![
        "type",
        "start_s",
        "end_s",
        "force_n",
        "from_n",
        "to_n",
        "hold",
        "mass_per_step_kg",
        "interval_s",
        "count",
        "g",
        "hold_s",
        "duration_s",
        "peak_n",
        "rise_s",
        "fall_s",
        "amplitude_n",
        "frequency_hz",
        "phase_rad",
        "offset_n",
        "csv",
        "points",
        "time_offset_s",
        "scale",
        "hold_last",
        "height_m",
        "segments",
        "bogus",
    ]);
    let value = prop_oneof![
        prop::sample::select(vec![
            "\"step\"",
            "\"ramp\"",
            "\"staircase\"",
            "\"half_sine\"",
            "\"trapezoid\"",
            "\"sine\"",
            "\"profile\"",
            "\"p.csv\"",
            "true",
            "null",
            "[]",
            "[[0,1],[1,2]]",
            "[[1,0],[0,1]]",
            "{}",
            "1e308",
            "-1e308",
            "0",
            "4294967296",
        ])
        .prop_map(String::from),
        any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(|v| format!("{v:?}")),
        (0u32..5).prop_map(|v| v.to_string()),
    ];
    prop::collection::vec((key, value), 0..8).prop_map(|kv| {
        let body: Vec<String> = kv.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
        format!("{{{}}}", body.join(", "))
    })
}

/// A segment of a real type with most of its fields, so that many cases pass the schema and
/// reach validation and evaluation.
fn typed_segment() -> impl Strategy<Value = String> {
    let types: Vec<&'static str> = segment_types().collect();
    let value = prop_oneof![
        4 => (-5.0f64..50.0).prop_map(|v| format!("{v:?}")),
        1 => (0u32..6).prop_map(|v| v.to_string()),
        1 => any::<f64>().prop_filter("finite", |v| v.is_finite()).prop_map(|v| format!("{v:?}")),
        1 => Just("true".to_string()),
        1 => Just("[[0,1],[0.5,3],[0.5,-2],[2,0]]".to_string()),
        1 => Just("\"p.csv\"".to_string()),
    ];
    (
        prop::sample::select(types),
        prop::collection::vec((any::<u8>(), value), 12),
    )
        .prop_map(|(ty, vals)| {
            let fields = segment_fields(ty).unwrap();
            let mut body = vec![format!("\"type\": \"{ty}\"")];
            for (f, (keep, v)) in fields.iter().zip(vals) {
                if keep % 8 != 0 {
                    body.push(format!("\"{f}\": {v}"));
                }
            }
            format!("{{{}}}", body.join(", "))
        })
}

proptest! {
    #[test]
    fn arbitrary_text_never_panics(text in "[\\[\\]{}\",:0-9a-z_ .#\\-eE\n]{0,120}") {
        let _ = DisturbanceScript::from_json(&text, |_| Ok(text.clone()));
        let _ = parse_profile_csv(&text);
    }

    #[test]
    fn arbitrary_segments_never_panic_and_evaluate_finitely(
        segs in prop::collection::vec(prop_oneof![fragment(), typed_segment()], 0..4),
        bare in any::<bool>(),
        csv in "[0-9,.#\\-\n a]{0,60}",
        times in prop::collection::vec(-10.0f64..1e4, 1..8),
    ) {
        let list = format!("[{}]", segs.join(", "));
        let json = if bare { list } else { format!("{{\"segments\": {list}}}") };
        if let Ok(s) = DisturbanceScript::from_json(&json, |_| Ok(csv.clone())) {
            for t in times {
                let p = s.push_at(t, 0.7);
                prop_assert!(!p.force_n.is_nan() && !p.moment_nm.is_nan());
            }
            prop_assert!(!s.duration_hint().is_nan());
            let _ = s.staircase_steps(1e4);
        }
    }
}
