//! The planner's refusals and what each run holds.

use super::expand::{RunPlan, apply, points, run_count};
use super::*;
use crate::sweep::SweepSpec;
use std::time::{Duration, Instant};

fn campaign(extra: &str) -> String {
    format!(
        r#"{{"name": "c", "link": "in-process",
            "scenarios": [{{"name": "s", "duration_s": 0.1}}]{extra}}}"#
    )
}

fn refused(text: &str) -> SpecError {
    let spec = CampaignSpec::parse(text).expect("parses");
    Plan::build(spec, &Limits::default()).expect_err("must be refused")
}

#[test]
fn a_grid_product_past_usize_is_refused_from_the_sizes_without_overflow() {
    let symbols = [
        "M", "l_cg", "d", "I_cg", "m", "r", "J", "J_m", "b_m", "K_t", "K_e", "R_m", "n", "V_max",
        "g",
    ];
    let mut sweep = SweepSpec::default();
    for s in symbols {
        sweep
            .cartesian
            .insert(format!("params.{s}"), (1..=30).map(f64::from).collect());
    }
    assert_eq!(sweep.points_per_scenario(), None, "30^15 does not fit");
    let started = Instant::now();
    let e = sweep.validate().unwrap_err();
    assert_eq!(e.field, "sweep");
    assert!(e.reason.contains("more than 2^64"), "{e}");
    assert!(started.elapsed() < Duration::from_secs(1));
}

#[test]
fn runs_are_counted_over_every_scenario_before_any_is_expanded() {
    let scenarios = vec![r#"{"name": "s", "duration_s": 0.1}"#; 2000].join(",");
    let text = format!(
        r#"{{"name": "c", "scenarios": [{scenarios}],
            "sweep": {{"monte_carlo": {{"runs": 5000, "ranges": {{"push_scale": [0.5, 1.5]}}}}}}}}"#
    );
    let started = Instant::now();
    let e = refused(&text);
    assert_eq!(e.field, "sweep", "{e}");
    assert!(e.reason.contains("10000000 runs"), "{e}");
    assert!(started.elapsed() < Duration::from_secs(2));

    let e = refused(&format!(
        r#"{{"name": "c", "scenarios": [{}]}}"#,
        vec![r#"{"name": "s", "duration_s": 0.1}"#; MAX_RUNS + 1].join(",")
    ));
    assert_eq!(e.field, "scenarios", "{e}");

    let spec = CampaignSpec::from_json(&campaign(
        r#", "sweep": {"cartesian": {"push_scale": [1, 2, 3]}, "monte_carlo": {"runs": 4, "ranges": {"seed": [0, 9]}}}"#,
    ))
    .unwrap();
    assert_eq!(run_count(&spec).unwrap(), 12);
    assert_eq!(points(&spec).len(), 12);
}

#[test]
fn a_scenario_copied_into_every_run_of_a_sweep_is_bounded_in_all() {
    // About 1.2 MB of points: fine once, not once per each of 20 runs.
    let points: Vec<String> = (0..100_000).map(|i| format!("[{i},1]")).collect();
    let profile = format!(
        r#"{{"name": "c", "scenarios": [{{"name": "s", "duration_s": 0.1,
            "disturbance": [{{"type": "profile", "points": [{}]}}]}}]"#,
        points.join(",")
    );
    CampaignSpec::from_json(&format!("{profile}}}")).unwrap();
    let scales: Vec<String> = (1..=20).map(|i| i.to_string()).collect();
    let e = refused(&format!(
        r#"{profile}, "sweep": {{"cartesian": {{"push_scale": [{}]}}}}}}"#,
        scales.join(",")
    ));
    assert_eq!(e.field, "sweep", "{e}");
    assert!(e.reason.contains("scenarios[0]"), "{e}");
}

#[test]
fn a_run_holds_only_its_own_scenario() {
    let spec = CampaignSpec::from_json(
        r#"{"name": "c", "link": "in-process", "description": "d",
            "scenarios": [{"name": "a", "duration_s": 0.1}, {"name": "b", "duration_s": 0.2}],
            "sweep": {"cartesian": {"push_scale": [0.5, 1]}}}"#,
    )
    .unwrap();
    let plans = points(&spec);
    assert_eq!(plans.len(), 4);
    let run = apply(&spec, &plans[3]).unwrap();
    assert_eq!(run.scenarios.len(), 1);
    assert_eq!(run.scenarios[0].name, "b[push_scale=1]");
    assert_eq!(
        (run.scenarios[0].duration_s, run.scenarios[0].push_scale),
        (0.2, 1.0)
    );
    assert_eq!(run.description.as_deref(), Some("d"));
    assert!(run.sweep.is_empty());
    let bad = RunPlan {
        scenario: 7,
        ..plans[0].clone()
    };
    assert_eq!(apply(&spec, &bad).unwrap_err().field, "scenarios");
}

#[test]
fn the_planner_applies_the_callers_limits_and_the_link_budget() {
    let spec = CampaignSpec::parse(&campaign(
        r#", "sweep": {"cartesian": {"push_scale": [1, 2, 3]}}"#,
    ))
    .unwrap();
    let tight = Limits {
        max_runs: 2,
        owner: "this server's",
        ..Limits::default()
    };
    let e = Plan::build(spec.clone(), &tight).unwrap_err();
    assert_eq!(e.field, "sweep", "{e}");
    let slow = Limits {
        max_duration_s: 0.05,
        ..Limits::default()
    };
    let e = Plan::build(spec.clone(), &slow).unwrap_err();
    assert_eq!(e.field, "scenarios[0].duration_s", "{e}");
    let plan = Plan::build(spec.clone(), &Limits::default()).unwrap();
    assert_eq!(plan.runs.len(), 3);
    assert_eq!(plan.runs[2].label, "s[push_scale=3]");
    assert_eq!(plan.runs[2].ordinal, 2);
    assert!(!plan.is_exclusive());

    let mut serial = spec;
    serial.link = "serial:/dev/null@9600".parse().unwrap();
    let e = Plan::build(serial, &Limits::default()).unwrap_err();
    assert_eq!(e.field, "link", "{e}");
    assert!(e.reason.contains("9600 baud cannot carry"), "{e}");
}

#[test]
fn a_planned_run_replans_to_itself() {
    let spec = CampaignSpec::parse(&campaign(
        r#", "sweep": {"monte_carlo": {"runs": 3, "seed": 4, "ranges": {"upper_weight_kg": [0, 2]}}}"#,
    ))
    .unwrap();
    let plan = Plan::build(spec, &Limits::default()).unwrap();
    for run in &plan.runs {
        let again = Plan::build(run.spec().clone(), &Limits::default()).unwrap();
        assert_eq!(again.runs.len(), 1);
        assert_eq!(again.runs[0].spec(), run.spec());
        assert_eq!(again.runs[0].label, run.label);
    }
}
