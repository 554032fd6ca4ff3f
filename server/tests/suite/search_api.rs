//! Worst-case search as a campaign kind, through the real server: every evaluation is a stored
//! run (claimed from the database's queue like any campaign's), the report is the one `wiprig
//! search` gives for the same spec and batch (computed independently, in process, by the CLI),
//! cancel stops it, a server killed mid-search leaves it to the next start (which replays the
//! seeded search over the stored runs and finishes it with no run done twice), and a case it
//! found replays as a new campaign on another link.

use crate::common;

use common::postgres::PgCluster;
use common::{Server, TempDir, create, temp_config};
use serde_json::{Value, json};
use std::path::Path;
use std::time::{Duration, Instant};

const TOLERANCE: f64 = 0.004;

/// paper-b's HFMC-on push (6 s) judged on the tilt bound, searched over its push scale.
fn campaign(method: &str, budget: u32, envelope: bool) -> Value {
    let mut spec =
        serde_json::to_value(wiprig_server::rig::presets::preset("paper-b").unwrap()).unwrap();
    let mut on = (spec["scenarios"].as_array().unwrap().iter())
        .find(|s| s["name"].as_str().unwrap().contains("on"))
        .unwrap()
        .clone();
    on["duration_s"] = 6.0.into();
    on["criteria"] = json!([{"metric": "tilt_bound_held", "op": "==", "limit": 1}]);
    let name = on["name"].clone();
    spec["scenarios"] = json!([on]);
    spec["link"] = "in-process".into();
    spec["search"] = json!({
        "scenario": name, "vary": {"push_scale": [0.2, 4.0]}, "method": method,
        "budget": budget, "seed": 7, "shrink": "push_scale", "tolerance": TOLERANCE,
    });
    if envelope {
        spec["search"]["envelope"] =
            json!({"x": {"upper_weight_kg": [0.0, 5.0]}, "y": "push_scale", "grid": 5});
    }
    spec
}

/// A server with two workers of its own (so a search's batch is 2, as the CLI's `--workers 2`)
/// and a 1 s lease (a dead server's search is taken over within it).
fn server(db: &Path, name: &str) -> Server {
    let config = temp_config(name, "workers = 2\n[fleet]\nlease_s = 1.0\n");
    Server::start_with(db, &["--config", config.to_str().unwrap()])
}

/// `wiprig search` on the same spec, in process, two runs at once.
fn cli_report(spec: &Value, name: &str) -> Value {
    let dir = TempDir::new(name);
    let report = dir.0.join("report.json");
    common::wiprig_search(&spec.to_string(), &dir.0.join("search.json"), &report);
    serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap()
}

fn wait_status(server: &Server, id: i64, statuses: &[&str]) -> Value {
    let deadline = Instant::now() + Duration::from_secs(240);
    loop {
        let (code, v) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        assert_eq!(code, 200, "{v}");
        if statuses.contains(&v["campaign"]["status"].as_str().unwrap()) {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "campaign {id} did not end: {}",
            v["campaign"]
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A point and its robustness, without the run it was (the CLI stores no runs).
fn case(v: &Value) -> Value {
    json!({"point": v["point"], "robustness": v["robustness"]})
}

/// The API's report equals the CLI's, field by field; every evaluation is a completed stored
/// run of the campaign, and each case's run is the run of its point.
fn check_against_cli(server: &Server, id: i64, spec: &Value, name: &str) -> Value {
    let done = wait_status(server, id, &["completed", "failed", "cancelled"]);
    assert_eq!(
        done["campaign"]["status"], "completed",
        "{}",
        done["campaign"]
    );
    assert_eq!(done["campaign"]["kind"], "search");
    let (code, api) = server.json("GET", &format!("/api/campaigns/{id}/search"), None);
    assert_eq!(code, 200, "{api}");
    assert_eq!(api["phase"], "done");
    let cli = cli_report(spec, name);
    for field in [
        "evaluations",
        "falsified",
        "first_falsified_at",
        "history",
        "envelope",
    ] {
        assert_eq!(api[field], cli[field], "{field}: api {api}\ncli {cli}");
    }
    for field in ["worst", "minimal"] {
        assert_eq!(case(&api[field]), case(&cli[field]), "{field}");
        if cli[field].is_null() {
            continue;
        }
        let run = api[field]["run"].as_i64().expect("the case's run");
        let (_, r) = server.json("GET", &format!("/api/runs/{run}"), None);
        assert_eq!(r["run"]["campaign_id"], id, "{r}");
        assert_eq!(
            r["run"]["metrics"]["robustness"], api[field]["robustness"],
            "{r}"
        );
    }
    let runs = done["runs"].as_array().unwrap();
    assert_eq!(runs.len() as u64, api["evaluations"].as_u64().unwrap());
    assert!(runs.iter().all(|r| r["status"] == "completed"), "{runs:?}");
    // The report carries what `wiprig run --from-search` needs.
    assert_eq!(api["scenario"], 0);
    assert!(api["campaign"]["search"].is_object());
    api
}

#[test]
fn a_search_campaign_stores_every_evaluation_and_reports_what_the_cli_does() {
    let dir = TempDir::new("search-api");
    let server = server(&dir.0.join("wiprig.sqlite"), "search-api");
    let spec = campaign("lhs", 8, true);
    let id = create(&server, &json!({"spec": spec}).to_string());
    let report = check_against_cli(&server, id, &spec, "search-api-cli");
    assert_eq!(report["falsified"], true, "{report}");
    assert_eq!(report["envelope"].as_array().unwrap().len(), 2);

    // A case found replays as a new campaign: on the same link it gives the same robustness;
    // on the pty link (the firmware as its own process) it runs and is judged.
    let minimal = &report["minimal"];
    let (code, v) = server.json(
        "POST",
        &format!("/api/campaigns/{id}/replay"),
        Some(r#"{"pick": "minimal"}"#),
    );
    assert_eq!(code, 202, "{v}");
    let replay = common::wait_done(&server, v["id"].as_i64().unwrap());
    let run = replay["runs"][0]["id"].as_i64().unwrap();
    let (_, r) = server.json("GET", &format!("/api/runs/{run}"), None);
    assert_eq!(
        r["run"]["metrics"]["robustness"], minimal["robustness"],
        "{r}"
    );
    let (code, v) = server.json(
        "POST",
        &format!("/api/campaigns/{id}/replay"),
        Some(r#"{"pick": "worst", "link": "pty"}"#),
    );
    assert_eq!(code, 202, "{v}");
    let replay = common::wait_done(&server, v["id"].as_i64().unwrap());
    assert_eq!(replay["runs"][0]["status"], "completed", "{replay}");
    assert_eq!(
        replay["runs"][0]["verdict"], "fail",
        "the worst push fails: {replay}"
    );

    // Refusals name the field.
    for (body, field) in [
        (r#"{"pick": "best"}"#, "pick"),
        (r#"{"pick": "worst", "link": "carrier-pigeon"}"#, "link"),
        (r#"{"pick": "worst", "mode": "fast"}"#, "mode"),
        (r#"{"pick": "worst", "colour": 1}"#, "body"),
    ] {
        let (code, v) = server.json("POST", &format!("/api/campaigns/{id}/replay"), Some(body));
        assert_eq!(code, 400, "{body}: {v}");
        assert_eq!(v["error"]["field"], field, "{body}: {v}");
    }
    // A campaign of runs has no search.
    let plain = create(&server, r#"{"preset": "paper-b"}"#);
    let (code, _) = server.json("GET", &format!("/api/campaigns/{plain}/search"), None);
    assert_eq!(code, 404);
}

#[test]
fn a_search_on_postgresql_is_the_same_search() {
    let cluster = PgCluster::start("search-api");
    let server = server(Path::new(&cluster.url()), "search-api-pg");
    let spec = campaign("cmaes", 12, false);
    let id = create(&server, &json!({"spec": spec}).to_string());
    check_against_cli(&server, id, &spec, "search-api-pg-cli");
}

#[test]
fn a_bad_search_is_a_400_naming_the_field() {
    let dir = TempDir::new("search-api-bad");
    let server = server(&dir.0.join("wiprig.sqlite"), "search-api-bad");
    let mut cases = Vec::new();
    let mut spec = campaign("lhs", 8, false);
    spec["search"]["vary"] = json!({"scenarios[0].disturbance.segments[7].duration_s": [0.1, 2.0]});
    cases.push((
        spec,
        "search.vary.scenarios[0].disturbance.segments[7].duration_s",
    ));
    let mut spec = campaign("lhs", 8, false);
    spec["timing"]["mode"] = "realtime".into();
    cases.push((spec, "timing.mode"));
    let mut spec = campaign("lhs", 8, false);
    spec["search"]["budget"] = 1_000_000.into();
    cases.push((spec, "search.budget"));
    let mut spec = campaign("lhs", 8, false);
    spec["search"]["baseline"] = "cmaes".into();
    cases.push((spec, "search.baseline"));
    let mut spec = campaign("lhs", 8, true);
    spec["search"]["envelope"]["x"] = json!({"upper_weight_kg": [0.0, -5.0]});
    cases.push((spec, "search.envelope.x.upper_weight_kg[1]"));
    for (spec, field) in cases {
        let (code, v) = server.json(
            "POST",
            "/api/campaigns",
            Some(&json!({"spec": spec}).to_string()),
        );
        assert_eq!(code, 400, "{field}: {v}");
        assert_eq!(v["error"]["field"], field, "{v}");
    }
    let (_, list) = server.json("GET", "/api/campaigns", None);
    assert_eq!(list["total"], 0, "nothing stored: {list}");
}

#[test]
fn cancel_stops_a_search_and_keeps_what_it_found() {
    let dir = TempDir::new("search-api-cancel");
    let server = server(&dir.0.join("wiprig.sqlite"), "search-api-cancel");
    let mut spec = campaign("random", 1000, false);
    spec["search"]["shrink"] = Value::Null;
    let id = create(&server, &json!({"spec": spec}).to_string());
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, s) = server.json("GET", &format!("/api/campaigns/{id}/search"), None);
        if s["evaluations"].as_u64().unwrap_or(0) >= 4 {
            assert_eq!(s["phase"], "running", "{s}");
            break;
        }
        assert!(Instant::now() < deadline, "no progress: {s}");
        std::thread::sleep(Duration::from_millis(50));
    }
    let (code, v) = server.json("POST", &format!("/api/campaigns/{id}/cancel"), None);
    assert_eq!(code, 202, "{v}");
    let done = wait_status(&server, id, &["cancelled", "completed", "failed"]);
    assert_eq!(
        done["campaign"]["status"], "cancelled",
        "{}",
        done["campaign"]
    );
    let runs = done["runs"].as_array().unwrap().len();
    assert!(runs < 1000, "{runs} runs");
    assert!(
        done["runs"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["status"] != "queued" && r["status"] != "running")
    );
    let (_, s) = server.json("GET", &format!("/api/campaigns/{id}/search"), None);
    assert_eq!(s["phase"], "cancelled", "{s}");
    assert!(
        s["worst"]["robustness"].is_number(),
        "what it found is kept: {s}"
    );
    std::thread::sleep(Duration::from_millis(700));
    let (_, after) = server.json("GET", &format!("/api/campaigns/{id}"), None);
    assert_eq!(
        after["runs"].as_array().unwrap().len(),
        runs,
        "no run added after cancel"
    );
}

#[test]
fn a_search_whose_server_dies_is_finished_by_the_next_start_without_running_anything_twice() {
    let dir = TempDir::new("search-api-crash");
    let db = dir.0.join("wiprig.sqlite");
    let mut spec = campaign("lhs", 24, false);
    spec["search"]["shrink"] = Value::Null;
    let id = {
        let mut first = server(&db, "search-api-crash-1");
        let id = create(&first, &json!({"spec": spec}).to_string());
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let (_, v) = first.json("GET", &format!("/api/campaigns/{id}"), None);
            if v["campaign"]["runs_finished"].as_u64().unwrap() >= 6 {
                break;
            }
            assert!(Instant::now() < deadline, "{v}");
            std::thread::sleep(Duration::from_millis(20));
        }
        // SIGKILL: nothing is released, the leases must lapse.
        first.child.kill().unwrap();
        first.child.wait().unwrap();
        id
    };
    let second = server(&db, "search-api-crash-2");
    let report = check_against_cli(&second, id, &spec, "search-api-crash-cli");
    assert_eq!(report["evaluations"], 24);
}
