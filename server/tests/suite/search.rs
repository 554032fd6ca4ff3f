//! `wiprig search` on the real rig (lockstep, in process), checked against runs planned the
//! ordinary way: the minimal falsifying push fails and the push one tolerance below it holds;
//! each envelope boundary is bracketed the same way by a plain sweep; and the same seed gives
//! the same search.

use crate::common;

use std::process::Command;
use wiprig_server::rig::campaign::run_all;
use wiprig_server::rig::link::SerialDevices;
use wiprig_server::rig::plan::{Limits, Plan};
use wiprig_server::rig::sink::NoSink;
use wiprig_server::rig::spec::CampaignSpec;

const TOLERANCE: f64 = 0.004;

/// paper-b's HFMC-on push (6 s) judged on the tilt bound, with a search over its push scale.
fn campaign(method: &str, budget: u32) -> String {
    let mut spec: serde_json::Value =
        serde_json::to_value(wiprig_server::rig::presets::preset("paper-b").unwrap()).unwrap();
    let on = spec["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"].as_str().unwrap().contains("on"))
        .unwrap()
        .clone();
    let mut on = on;
    on["duration_s"] = 6.0.into();
    on["criteria"] = serde_json::json!([{"metric": "tilt_bound_held", "op": "==", "limit": 1}]);
    let name = on["name"].clone();
    spec["scenarios"] = serde_json::json!([on]);
    spec["link"] = "in-process".into();
    spec["search"] = serde_json::json!({
        "scenario": name, "vary": {"push_scale": [0.2, 4.0]}, "method": method,
        "budget": budget, "seed": 7, "shrink": "push_scale", "tolerance": TOLERANCE,
        "envelope": {"x": {"upper_weight_kg": [0.0, 5.0]}, "y": "push_scale", "grid": 6}
    });
    spec.to_string()
}

fn search(name: &str, text: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(search_to_file(name, text)).unwrap()).unwrap()
}

/// Runs the search with `--json FILE`; the path of its report.
fn search_to_file(name: &str, text: &str) -> std::path::PathBuf {
    let path =
        std::env::temp_dir().join(format!("wiprig-search-{}-{name}.json", std::process::id()));
    let report = path.with_extension("report.json");
    common::wiprig_search(text, &path, &report);
    report
}

/// Whether each (upper weight, if set; push scale) held, run as an ordinary campaign's sweep
/// points.
fn held(text: &str, points: &[(Option<f64>, f64)]) -> Vec<bool> {
    let mut spec = CampaignSpec::parse(text).unwrap();
    spec.search = None;
    points
        .iter()
        .map(|(w, p)| {
            let mut one = spec.clone();
            let mut grid = serde_json::json!({"push_scale": [p]});
            if let Some(w) = w {
                grid["upper_weight_kg"] = serde_json::json!([w]);
            }
            one.sweep = serde_json::from_value(serde_json::json!({"cartesian": grid})).unwrap();
            let plan = Plan::build(one, &Limits::default()).unwrap();
            let f = run_all(&plan, 1, &SerialDevices::Paths, |_| NoSink, |_, _, _, _| {});
            f.into_iter().next().unwrap().result.unwrap().passed
        })
        .collect()
}

#[test]
fn the_minimal_push_and_the_envelope_agree_with_plain_sweeps() {
    let text = campaign("lhs", 12);
    let report = search("lhs", &text);
    assert_eq!(report["falsified"], true, "{report}");
    assert!(report["worst"]["robustness"].as_f64().unwrap() < 0.0);
    let minimal = report["minimal"]["point"]["push_scale"].as_f64().unwrap();
    assert!(report["minimal"]["robustness"].as_f64().unwrap() < 0.0);
    // The minimal push fails; one tolerance below it holds.
    assert_eq!(
        held(
            &text,
            &[(None, minimal), (None, minimal * (1.0 - TOLERANCE))]
        ),
        [false, true],
        "minimal push {minimal}"
    );
    let envelope = report["envelope"].as_array().unwrap();
    assert_eq!(envelope.len(), 2);
    for b in envelope {
        let (x, y) = (b["x"].as_f64().unwrap(), b["boundary"].as_f64().unwrap());
        assert_eq!(b["monotone"], true, "{b}");
        assert_eq!(
            held(&text, &[(Some(x), y), (Some(x), y * (1.0 - TOLERANCE))]),
            [false, true],
            "boundary at upper weight {x}: {y}"
        );
    }
    let history = report["history"].as_array().unwrap();
    assert!(!history.is_empty());
    assert!(report["evaluations"].as_u64().unwrap() >= 12);
}

#[test]
fn the_same_seed_gives_the_same_search() {
    let text = campaign("random", 6);
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["search"]["envelope"] = serde_json::Value::Null;
    v["search"]["shrink"] = serde_json::Value::Null;
    let text = v.to_string();
    let a = search("seed-a", &text);
    let b = search("seed-b", &text);
    assert_eq!(a["history"], b["history"]);
    assert_eq!(a["worst"], b["worst"]);
}

#[test]
fn a_bad_search_is_refused_naming_the_field() {
    let mut v: serde_json::Value = serde_json::from_str(&campaign("lhs", 4)).unwrap();
    v["search"]["vary"] =
        serde_json::json!({"scenarios[0].disturbance.segments[7].duration_s": [0.1, 2.0]});
    let path = std::env::temp_dir().join(format!("wiprig-search-bad-{}.json", std::process::id()));
    std::fs::write(&path, v.to_string()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(["search", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("search.vary.scenarios[0].disturbance.segments[7].duration_s"),
        "{err}"
    );
}

#[test]
fn a_case_the_search_found_replays_on_another_link_and_firmware() {
    let report = search_to_file("replay", &campaign("lhs", 8));
    let found: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let replay = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_wiprig"))
            .args([
                "run",
                "--from-search",
                report.to_str().unwrap(),
                "--json",
                "-",
            ])
            .args(args)
            .output()
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
        (
            out.status.code(),
            v,
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // The minimal case on the same link is the same run: it fails, as robust as the search said.
    let (code, v, err) = replay(&["--pick", "minimal"]);
    assert_eq!(code, Some(1), "{err}");
    assert_eq!(
        v["runs"][0]["metrics"]["robustness"], found["minimal"]["robustness"],
        "{err}"
    );
    // The worst case on the fixed-point C firmware over a pseudo-terminal fails there too.
    let (code, v, err) = replay(&["--pick", "worst", "--link", "pty", "--firmware", "c"]);
    assert_eq!(code, Some(1), "{err}");
    assert_eq!(v["runs"][0]["firmware"]["name"], "wiprig-fw-c", "{v}");
    assert!(
        v["runs"][0]["metrics"]["robustness"].as_f64().unwrap() < 0.0,
        "{v}"
    );
}
