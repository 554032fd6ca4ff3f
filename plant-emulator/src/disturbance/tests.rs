//! Size bounds of a script: what a staircase builds for a horizon, and the caps on segments,
//! profile points and descriptions.

use super::*;
use proptest::prelude::*;
use std::time::{Duration, Instant};

fn staircase(start_s: f64, interval_s: f64, count: u32, hold_s: Option<f64>) -> StaircaseSpec {
    StaircaseSpec {
        start_s,
        mass_per_step_kg: 0.5,
        interval_s,
        count,
        g: None,
        hold_s,
        height_m: None,
    }
}

fn script_of(segments: Vec<SegmentSpec>) -> DisturbanceScript {
    ScriptSpec {
        segments,
        description: None,
    }
    .build()
    .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_huge_staircase_builds_only_the_steps_before_the_horizon_and_fast() {
    let s = script_of(vec![SegmentSpec::Staircase(staircase(
        0.0,
        1.0,
        u32::MAX,
        None,
    ))]);
    let started = Instant::now();
    let steps = s.staircase_steps(0.2);
    assert_eq!(steps.len(), 1, "{steps:?}");
    assert_eq!(s.staircase_step_count(0.2), 1);
    assert_eq!(
        (steps[0].step, steps[0].start_s, steps[0].end_s),
        (1, 0.0, Some(1.0))
    );
    let steps = s.staircase_steps(10.5);
    assert_eq!(steps.len(), 11);
    assert_eq!((steps[10].step, steps[10].start_s), (11, 10.0));
    // A step starting exactly at the horizon is not seen (runs are half-open).
    assert_eq!(s.staircase_step_count(10.0), 10);
    assert_eq!(s.staircase_step_count(0.0), 0);
    assert_eq!(s.staircase_step_count(f64::NAN), 0);
    assert_eq!(s.staircase_step_count(f64::INFINITY), u64::from(u32::MAX));
    assert!(
        started.elapsed() < Duration::from_secs(1),
        "took {:?}",
        started.elapsed()
    );
}

#[test]
fn steps_before_the_horizon_keep_their_unclipped_ends_and_forces() {
    // The paper's Exp. A staircase, seen by a run that ends in the middle of step 4.
    let spec = staircase(2.0, 6.5, 6, None);
    let s = script_of(vec![SegmentSpec::Staircase(spec)]);
    let all = s.staircase_steps(f64::INFINITY);
    assert_eq!(all.len(), 6);
    assert_eq!(all[5].end_s, None, "the last step lasts until the run ends");
    let seen = s.staircase_steps(22.0);
    assert_eq!(seen, all[..4].to_vec());
    assert_eq!(seen[3].end_s, Some(28.0));
    assert!((seen[3].force_n - 4.0 * 0.5 * DEFAULT_G).abs() < 1e-12);
}

#[test]
fn counts_are_per_staircase_in_script_order() {
    let s = script_of(vec![
        SegmentSpec::Staircase(staircase(0.0, 1.0, 3, Some(1.0))),
        SegmentSpec::Step(StepSpec {
            start_s: 0.0,
            force_n: 1.0,
            end_s: None,
            height_m: None,
        }),
        SegmentSpec::Staircase(staircase(1.5, 0.25, u32::MAX, None)),
    ]);
    let counts: Vec<_> = s.staircase_step_counts(2.0).collect();
    assert_eq!(counts, vec![(0, 2), (2, 2)]);
    let steps = s.staircase_steps(2.0);
    let segs: Vec<_> = steps.iter().map(|st| (st.segment, st.step)).collect();
    assert_eq!(segs, vec![(0, 1), (0, 2), (2, 1), (2, 2)]);
}

proptest! {
    /// The count and the steps built agree with building every step and filtering, for any
    /// staircase small enough to build whole.
    #[test]
    fn the_horizon_keeps_exactly_the_steps_that_start_before_it(
        start in 0.0f64..10.0,
        interval in 1e-3f64..5.0,
        count in 1u32..200,
        hold in prop::option::of(1e-3f64..5.0),
        horizon in -1.0f64..1e3,
    ) {
        let s = script_of(vec![SegmentSpec::Staircase(staircase(start, interval, count, hold))]);
        let want: Vec<_> = s
            .staircase_steps(f64::INFINITY)
            .into_iter()
            .filter(|st| st.start_s < horizon)
            .collect();
        prop_assert_eq!(s.staircase_step_count(horizon), want.len() as u64);
        prop_assert_eq!(s.staircase_steps(horizon), want);
    }
}

#[test]
fn more_segments_than_the_cap_are_refused_naming_segments() {
    let seg = r#"{"type": "step", "start_s": 0, "force_n": 1}"#;
    let at_cap = format!("[{}]", vec![seg; MAX_SEGMENTS].join(","));
    assert!(ScriptSpec::from_json(&at_cap).unwrap().build().is_ok());
    let over = format!("[{}]", vec![seg; MAX_SEGMENTS + 1].join(","));
    let e = ScriptSpec::from_json(&over).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("segments"), "{e}");
    assert!(e.to_string().contains(&MAX_SEGMENTS.to_string()), "{e}");
    // A spec built without the parser meets the same bound.
    let spec = ScriptSpec {
        segments: vec![
            SegmentSpec::Step(StepSpec {
                start_s: 0.0,
                force_n: 1.0,
                end_s: None,
                height_m: None,
            });
            MAX_SEGMENTS + 1
        ],
        description: None,
    };
    assert_eq!(spec.build().unwrap_err().field.as_deref(), Some("segments"));
}

#[test]
fn an_overlong_description_is_refused() {
    let text = format!(
        r#"{{"segments": [], "description": "{}"}}"#,
        "x".repeat(MAX_DESCRIPTION_BYTES + 1)
    );
    let e = ScriptSpec::from_json(&text).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("description"), "{e}");
    let ok = format!(
        r#"{{"segments": [], "description": "{}"}}"#,
        "x".repeat(MAX_DESCRIPTION_BYTES)
    );
    assert!(ScriptSpec::from_json(&ok).is_ok());
}

#[test]
fn profiles_over_the_point_cap_are_refused() {
    // In all: two profiles of 60 % of the cap each.
    let half = MAX_PROFILE_POINTS * 3 / 5;
    let profile = |n: usize| {
        SegmentSpec::Profile(ProfileSpec {
            csv: None,
            points: Some((0..n).map(|i| [i as f64 * 1e-3, 1.0]).collect()),
            time_offset_s: None,
            scale: None,
            hold_last: false,
            height_m: None,
        })
    };
    let spec = ScriptSpec {
        segments: vec![profile(half), profile(half)],
        description: None,
    };
    let e = spec.build().unwrap_err();
    assert_eq!(
        (e.segment, e.field.as_deref()),
        (Some(1), Some("points")),
        "{e}"
    );
    let one = ScriptSpec {
        segments: vec![profile(half)],
        description: None,
    };
    assert!(one.build().is_ok());

    // One CSV file: parsing stops at the first point over, naming its line.
    let mut csv = String::from("t_s,force_n\n");
    for i in 0..=MAX_PROFILE_POINTS {
        csv.push_str(&format!("{i},1\n"));
    }
    let e = parse_profile_csv(&csv).unwrap_err();
    assert_eq!(e.line, Some(MAX_PROFILE_POINTS + 2), "{e}");
    let e = ScriptSpec::from_json(r#"[{"type": "profile", "csv": "big.csv"}]"#)
        .unwrap()
        .resolve(|_| Ok(csv.clone()))
        .unwrap_err();
    assert_eq!(e.field.as_deref(), Some("csv"), "{e}");
}
