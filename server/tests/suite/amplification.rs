//! Specs whose counts and sizes would multiply memory or CPU (a staircase of 2^32 steps, a
//! sweep product past 2^64, thousands of scenarios, segments, criteria or faults, a long
//! profile copied into every run of a sweep) against the real server binary: each is refused at
//! once with a 400 naming the field, or runs with the server's peak RSS (`VmHWM` from `/proc`)
//! under 200 MB.

use std::time::{Duration, Instant};

use crate::common;

use common::{Server, temp_db, wait_done};

/// What the server may reach, peak, while refusing or running any of these.
const MAX_RSS_BYTES: u64 = 200 << 20;

/// How long a refusal may take (a debug build parsing up to a megabyte of JSON).
const MAX_ANSWER: Duration = Duration::from_secs(3);

fn assert_rss_bounded(server: &Server, what: &str) {
    let peak = server.peak_rss_bytes();
    assert!(
        peak < MAX_RSS_BYTES,
        "{what}: server peak RSS {} MB, over {} MB",
        peak >> 20,
        MAX_RSS_BYTES >> 20
    );
}

/// The request that once amplified, byte for byte: a staircase of 4294967295 steps in a 0.2 s run.
const STAIRCASE: &str = r#"{"spec":{"name":"oom","scenarios":[{"name":"s","duration_s":0.2,"disturbance":{"segments":[{"type":"staircase","start_s":0,"mass_per_step_kg":0.5,"interval_s":1,"count":4294967295}]}}]}}"#;

#[test]
fn a_staircase_of_four_billion_steps_runs_in_bounded_memory() {
    let db = temp_db("amplify-staircase");
    let server = Server::start(&db);
    let started = Instant::now();
    let (status, v) = server.json("POST", "/api/campaigns", Some(STAIRCASE));
    assert!(
        started.elapsed() < MAX_ANSWER,
        "took {:?}",
        started.elapsed()
    );
    if status == 400 {
        let field = v["error"]["field"].as_str().unwrap_or("");
        assert!(field.contains("segments[0]"), "400 naming {field:?}: {v}");
    } else {
        assert_eq!(status, 202, "{v}");
        let done = wait_done(&server, v["id"].as_i64().unwrap());
        assert_eq!(done["campaign"]["status"], "completed", "{done}");
        let run = done["runs"][0]["id"].as_i64().unwrap();
        let (status, run) = server.json("GET", &format!("/api/runs/{run}"), None);
        assert_eq!(status, 200, "{run}");
        // The one step that starts within the run is measured; none of the others was built.
        let steps = run["run"]["metrics"]["steps"].as_array().unwrap();
        assert_eq!(steps.len(), 1, "{steps:?}");
        assert_eq!(steps[0]["end_s"], 0.2, "{steps:?}");
    }
    assert_rss_bounded(&server, "the staircase request");
}

/// `segments` copies of `item`, comma-separated.
fn many(item: &str, n: usize) -> String {
    vec![item; n].join(",")
}

fn scenario_with(extra: &str) -> String {
    format!(r#"{{"spec":{{"name":"x","scenarios":[{{"name":"s","duration_s":0.2{extra}}}]}}}}"#)
}

fn campaign_with(extra: &str) -> String {
    format!(r#"{{"spec":{{"name":"x","scenarios":[{{"name":"s","duration_s":0.2}}]{extra}}}}}"#)
}

/// (what, request body, the field the 400 must name)
fn refused_cases() -> Vec<(&'static str, String, &'static str)> {
    let params = [
        "M", "l_cg", "d", "I_cg", "m", "r", "J", "J_m", "b_m", "K_t", "K_e", "R_m", "n", "V_max",
        "g",
    ];
    let thirty: Vec<String> = (1..=30).map(|v| format!("{v}")).collect();
    let axes: Vec<String> = params
        .iter()
        .map(|p| format!(r#""params.{p}":[{}]"#, thirty.join(",")))
        .collect();
    let twenty_axes_of_20 = params[..6]
        .iter()
        .map(|p| format!(r#""params.{p}":[{}]"#, thirty[..20].join(",")))
        .collect::<Vec<_>>();
    let huge = "x".repeat(500_000);
    let point_list: Vec<String> = (0..60_000).map(|i| format!("[{i},1]")).collect();
    let scales: Vec<String> = (0..1000)
        .map(|i| format!("{}", 1.0 + f64::from(i) * 1e-3))
        .collect();
    let scenario = r#"{"name":"s","duration_s":0.1}"#;
    vec![
        (
            "a staircase whose steps all start within the run",
            scenario_with(
                r#","disturbance":{"segments":[{"type":"staircase","start_s":0,"mass_per_step_kg":0.5,"interval_s":1e-9,"count":4294967295}]}"#,
            ),
            "scenarios[0].disturbance.segments[0].count",
        ),
        (
            "a grid of 30^15 points (past 2^64)",
            campaign_with(&format!(
                r#","sweep":{{"cartesian":{{{}}}}}"#,
                axes.join(",")
            )),
            "sweep",
        ),
        (
            "a grid of 20^6 points",
            campaign_with(&format!(
                r#","sweep":{{"cartesian":{{{}}}}}"#,
                twenty_axes_of_20.join(",")
            )),
            "sweep",
        ),
        (
            "4294967295 Monte Carlo draws",
            campaign_with(
                r#","sweep":{"monte_carlo":{"runs":4294967295,"ranges":{"push_scale":[0.5,1.5]}}}"#,
            ),
            "sweep",
        ),
        (
            "2000 scenarios times 5000 Monte Carlo draws",
            format!(
                r#"{{"spec":{{"name":"x","scenarios":[{}],"sweep":{{"monte_carlo":{{"runs":5000,"ranges":{{"push_scale":[0.5,1.5]}}}}}}}}}}"#,
                many(scenario, 2000)
            ),
            "sweep",
        ),
        (
            "20000 scenarios",
            format!(
                r#"{{"spec":{{"name":"x","scenarios":[{}]}}}}"#,
                many(scenario, 20_000)
            ),
            "scenarios",
        ),
        (
            "10000 segments",
            scenario_with(&format!(
                r#","disturbance":{{"segments":[{}]}}"#,
                many(r#"{"type":"step","start_s":0,"force_n":1}"#, 10_000)
            )),
            "scenarios[0].disturbance",
        ),
        (
            "10000 criteria",
            scenario_with(&format!(
                r#","criteria":[{}]"#,
                many(r#"{"metric":"samples","op":">=","limit":0}"#, 10_000)
            )),
            "scenarios[0].criteria",
        ),
        (
            "10000 faults",
            scenario_with(&format!(
                r#","faults":[{}]"#,
                many(
                    r#"{"from_s":0,"to_s":0.1,"fault":{"type":"power_loss"}}"#,
                    10_000
                )
            )),
            "scenarios[0].faults",
        ),
        (
            "a 500 kB campaign name",
            format!(r#"{{"spec":{{"name":"{huge}","scenarios":[{scenario}]}}}}"#),
            "name",
        ),
        (
            "a 500 kB scenario name",
            format!(
                r#"{{"spec":{{"name":"x","scenarios":[{{"name":"{huge}","duration_s":0.1}}]}}}}"#
            ),
            "scenarios[0].name",
        ),
        (
            "a 500 kB description",
            format!(r#"{{"spec":{{"name":"x","description":"{huge}","scenarios":[{scenario}]}}}}"#),
            "description",
        ),
        (
            "a 500 kB disturbance description",
            scenario_with(&format!(
                r#","disturbance":{{"segments":[],"description":"{huge}"}}"#
            )),
            "scenarios[0].disturbance",
        ),
        (
            "a 500 kB unknown metric name (a suggestion would cost its length times every name's)",
            scenario_with(&format!(
                r#","criteria":[{{"metric":"{huge}","op":"<","limit":1}}]"#
            )),
            "scenarios[0].criteria",
        ),
        (
            "a 60000-point profile copied into each of 1000 sweep runs",
            format!(
                r#"{{"spec":{{"name":"x","scenarios":[{{"name":"s","duration_s":0.1,"disturbance":{{"segments":[{{"type":"profile","points":[{}]}}]}}}}],"sweep":{{"cartesian":{{"push_scale":[{}]}}}}}}}}"#,
                point_list.join(","),
                scales.join(",")
            ),
            "sweep",
        ),
        (
            "1000 staircase steps measured again in each of 2 criterion windows",
            r#"{"spec":{"name":"x","scenarios":[{"name":"s","duration_s":1,"disturbance":{"segments":[{"type":"staircase","start_s":0,"mass_per_step_kg":0.001,"interval_s":0.001,"count":1000}]},"criteria":[{"metric":"samples","op":">=","limit":0,"window":{"to_s":0.5}},{"metric":"samples","op":">=","limit":0,"window":{"from_s":0.5}}]}]}}"#
                .to_string(),
            "scenarios[0].criteria",
        ),
    ]
}

#[test]
fn amplifying_specs_are_refused_at_once_naming_the_field() {
    let db = temp_db("amplify-refused");
    let server = Server::start(&db);
    for (what, body, field) in refused_cases() {
        assert!(body.len() < 1 << 20, "{what}: {} bytes", body.len());
        let started = Instant::now();
        let (status, v) = server.json("POST", "/api/campaigns", Some(&body));
        let took = started.elapsed();
        let message = v["error"]["message"].as_str().unwrap_or("");
        let shown = &message[..message.len().min(300)];
        assert_eq!(status, 400, "{what}: {status} {shown}");
        let got = v["error"]["field"].as_str().unwrap_or("");
        assert!(
            got.starts_with(field),
            "{what}: field `{got}`, wanted `{field}` ({shown})"
        );
        assert!(took < MAX_ANSWER, "{what}: answered in {took:?}");
        assert!(
            message.len() < 4096,
            "{what}: a {} byte message quotes the request back",
            message.len()
        );
        assert_rss_bounded(&server, what);
    }
    // Nothing was stored, and the server still answers.
    let (status, list) = server.json("GET", "/api/campaigns", None);
    assert_eq!(status, 200, "{list}");
    assert_eq!(list["total"], 0, "{list}");
    assert_eq!(server.json("GET", "/api/health", None).0, 200);
}

#[test]
fn a_spec_at_the_caps_is_accepted_and_runs_in_bounded_memory() {
    // Every run: a staircase of 4294967295 steps of which 200 start within the 0.2 s, measured
    // in the whole run and in 4 windows (1000 step statistics), 255 more segments, 64 criteria
    // and 64 faults; 10 runs of it in a sweep.
    let windows = [(0.0, 0.05), (0.05, 0.1), (0.1, 0.15), (0.15, 0.2)];
    let mut criteria: Vec<String> = windows
        .iter()
        .map(|(a, b)| {
            format!(
                r#"{{"metric":"samples","op":">=","limit":0,"window":{{"from_s":{a},"to_s":{b}}}}}"#
            )
        })
        .collect();
    criteria.resize(64, r#"{"metric":"samples","op":">","limit":0}"#.to_string());
    let staircase = r#"{"type":"staircase","start_s":0,"mass_per_step_kg":0.01,"interval_s":0.001,"count":4294967295}"#;
    let pushes = many(
        r#"{"type":"half_sine","start_s":0.05,"duration_s":0.1,"peak_n":0.01}"#,
        255,
    );
    let faults = many(
        r#"{"from_s":0.1,"to_s":0.15,"fault":{"type":"sensor","channel":"gyro","bias_lsb":0.01}}"#,
        64,
    );
    let scales: Vec<String> = (0..10)
        .map(|i| format!("{}", 0.5 + f64::from(i) * 0.1))
        .collect();
    let body = format!(
        r#"{{"spec":{{"name":"caps","scenarios":[{{"name":"s","duration_s":0.2,"disturbance":{{"segments":[{staircase},{pushes}]}},"criteria":[{}],"faults":[{faults}]}}],"sweep":{{"cartesian":{{"push_scale":[{}]}}}}}}}}"#,
        criteria.join(","),
        scales.join(",")
    );
    let db = temp_db("amplify-caps");
    let server = Server::start(&db);
    let started = Instant::now();
    let (status, v) = server.json("POST", "/api/campaigns", Some(&body));
    assert!(
        started.elapsed() < MAX_ANSWER,
        "took {:?}",
        started.elapsed()
    );
    assert_eq!(status, 202, "{v}");
    let done = wait_done(&server, v["id"].as_i64().unwrap());
    assert_eq!(done["campaign"]["status"], "completed", "{done}");
    let runs = done["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 10);
    let (status, run) = server.json(
        "GET",
        &format!("/api/runs/{}", runs[0]["id"].as_i64().unwrap()),
        None,
    );
    assert_eq!(status, 200, "{run}");
    assert_eq!(
        run["run"]["metrics"]["steps"].as_array().unwrap().len(),
        200
    );
    assert_eq!(run["criteria"].as_array().unwrap().len(), 64);
    assert_rss_bounded(&server, "a spec at the caps");
}
