use super::*;

/// A one-scenario campaign; `scenario` is spliced into the scenario object.
fn with_scenario(scenario: &str) -> Result<CampaignSpec, SpecError> {
    CampaignSpec::from_json(&format!(
        r#"{{"name": "c", "link": "in-process",
            "scenarios": [{{"name": "s", "duration_s": 0.2{scenario}}}]}}"#
    ))
}

fn staircase(interval_s: f64, count: u32) -> String {
    format!(
        r#", "disturbance": [{{"type": "staircase", "start_s": 0, "mass_per_step_kg": 0.5,
            "interval_s": {interval_s}, "count": {count}}}]"#
    )
}

#[test]
fn a_staircase_counts_only_the_steps_within_the_run() {
    // 2^32 - 1 steps, one of which starts within the 0.2 s: fine.
    with_scenario(&staircase(1.0, u32::MAX)).unwrap();
    // All of them within the run: refused, naming the staircase's count.
    let e = with_scenario(&staircase(1e-9, u32::MAX)).unwrap_err();
    assert_eq!(e.field, "scenarios[0].disturbance.segments[0].count", "{e}");
    // 200 steps in the run, measured in the whole run and in 4 windows: 1000, fine; in 5
    // windows: 1200, refused naming the criteria.
    let windows = |n: usize| {
        let list: Vec<String> = (0..n)
            .map(|i| {
                format!(
                    r#"{{"metric": "samples", "op": ">", "limit": 0, "window": {{"from_s": {}}}}}"#,
                    0.01 * i as f64
                )
            })
            .collect();
        format!(r#", "criteria": [{}]"#, list.join(","))
    };
    let stairs = staircase(1e-3, u32::MAX);
    with_scenario(&format!("{stairs}{}", windows(4))).unwrap();
    let e = with_scenario(&format!("{stairs}{}", windows(5))).unwrap_err();
    assert_eq!(e.field, "scenarios[0].criteria", "{e}");
    assert!(e.reason.contains("1200"), "{e}");
}

#[test]
fn counts_and_lengths_are_capped_naming_the_field() {
    let fault = r#"{"from_s": 0, "to_s": 0.1, "fault": {"type": "power_loss"}}"#;
    let faults = |n: usize| format!(r#", "faults": [{}]"#, vec![fault; n].join(","));
    with_scenario(&faults(MAX_FAULTS)).unwrap();
    let e = with_scenario(&faults(MAX_FAULTS + 1)).unwrap_err();
    assert_eq!(e.field, "scenarios[0].faults", "{e}");

    let criteria = |n: usize| {
        let c = r#"{"metric": "samples", "op": ">", "limit": 0}"#;
        format!(r#", "criteria": [{}]"#, vec![c; n].join(","))
    };
    let e = with_scenario(&criteria(65)).unwrap_err();
    assert_eq!(e.field, "scenarios[0].criteria", "{e}");

    let long = "n".repeat(MAX_NAME_BYTES + 1);
    let text = format!(r#"{{"name": "{long}", "scenarios": [{{"name": "s", "duration_s": 1}}]}}"#);
    assert_eq!(CampaignSpec::from_json(&text).unwrap_err().field, "name");
    let text = format!(r#"{{"name": "c", "scenarios": [{{"name": "{long}", "duration_s": 1}}]}}"#);
    let e = CampaignSpec::from_json(&text).unwrap_err();
    assert_eq!(e.field, "scenarios[0].name");
    let text = format!(
        r#"{{"name": "c", "description": "{}", "scenarios": [{{"name": "s", "duration_s": 1}}]}}"#,
        "d".repeat(MAX_DESCRIPTION_BYTES + 1)
    );
    assert_eq!(
        CampaignSpec::from_json(&text).unwrap_err().field,
        "description"
    );
}

#[test]
fn a_disturbance_error_names_the_segment_and_field() {
    let e = with_scenario(r#", "disturbance": [{"type": "step", "start_s": 0, "force_n": 1}, {"type": "step", "start_s": -1, "force_n": 1}]"#)
        .unwrap_err();
    assert_eq!(
        e.field, "scenarios[0].disturbance.segments[1].start_s",
        "{e}"
    );
}

#[test]
fn a_json_syntax_error_names_the_object_it_is_in_and_says_it_is_the_json() {
    let e = CampaignSpec::parse(r#"{"name": "x", "scenarios": [{"name": "a",}]}"#).unwrap_err();
    assert_eq!(e.field, "scenarios[0]", "{e}");
    assert!(e.reason.starts_with("not valid JSON:"), "{e}");
    assert!(!e.to_string().contains('?'), "{e}");
    let e = CampaignSpec::parse(r#"{"name": "x", "#).unwrap_err();
    assert_eq!(e.field, "campaign", "{e}");
    assert!(e.reason.contains("not valid JSON"), "{e}");
}
