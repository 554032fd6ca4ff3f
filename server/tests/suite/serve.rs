//! `wiprig serve` as a lab runs it: live telemetry over SSE, the config file (token, limits,
//! serial allowlist, workers), the queue's exclusivity for real-time runs, and what a shutdown
//! or a crash leaves of a run in progress. All against the real binary and a real SQLite file.

use crate::common;

use common::{
    Server, create, realtime_spec, stored_samples, temp_config, temp_db, wait_done,
    wait_running_run,
};
use std::time::{Duration, Instant};

#[test]
fn live_events_stream_a_running_run_and_end_with_its_status() {
    let db = temp_db("live");
    let server = Server::start(&db);
    let id = create(&server, &realtime_spec("live", 2.0));
    let run = wait_running_run(&server, id);
    let events = server.sse(&format!("/api/runs/{run}/live"), Duration::from_secs(30));
    let names: Vec<&str> = events.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names.first(), Some(&"status"), "{names:?}");
    assert_eq!(names.last(), Some(&"end"), "{names:?}");
    assert_eq!(events.last().unwrap().1["status"], "completed");
    let mut rows = Vec::new();
    for (_, data) in events.iter().filter(|(n, _)| n == "samples") {
        let channels = data["channels"].as_array().unwrap();
        assert_eq!(channels.len(), 12);
        assert_eq!(channels[0], "t");
        rows.extend(data["rows"].as_array().unwrap().iter().cloned());
    }
    // 50 rows per second of rig time, decimated from 1 kHz; the viewer joined a little late.
    assert!(rows.len() >= 40 && rows.len() <= 101, "{} rows", rows.len());
    let t: Vec<f64> = rows.iter().map(|r| r[0].as_f64().unwrap()).collect();
    assert!(
        t.windows(2).all(|w| (w[1] - w[0] - 0.02).abs() < 1e-9),
        "{t:?}"
    );
    assert!(t.last().unwrap() > &1.9);

    // A finished run answers its status and the end at once.
    let events = server.sse(&format!("/api/runs/{run}/live"), Duration::from_secs(5));
    let names: Vec<&str> = events.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["status", "end"]);
    assert_eq!(events[1].1["status"], "completed");
    let (status, v) = server.json("GET", "/api/runs/999999/live", None);
    assert_eq!(status, 404, "{v}");
    let (status, v) = server.json("GET", "/api/runs/x/live", None);
    assert_eq!((status, v["error"]["field"].as_str()), (400, Some("id")));
}

#[test]
fn a_token_guards_every_mutation_and_reads_stay_open() {
    let db = temp_db("token");
    let cfg = temp_config("token", "token = \"s3cret-token\"\n");
    let server = Server::start_with(&db, &["--config", cfg.to_str().unwrap()]);
    let body = r#"{"preset": "paper-b"}"#;
    for headers in [
        &[][..],
        &["Authorization: Bearer wrong-token"][..],
        &["Authorization: s3cret-token"][..],
    ] {
        let (status, text) = server.request_with("POST", "/api/campaigns", Some(body), headers);
        assert_eq!(status, 401, "{headers:?}: {text}");
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["error"]["field"], "authorization", "{v}");
    }
    let (status, _) = server.request_with("POST", "/api/campaigns/1/cancel", None, &[]);
    assert_eq!(status, 401);
    let (status, text) = server.request_with(
        "POST",
        "/api/campaigns",
        Some(body),
        &["Authorization: Bearer s3cret-token"],
    );
    assert_eq!(status, 202, "{text}");
    let (status, _) = server.json("GET", "/api/campaigns", None);
    assert_eq!(status, 200);
    let (status, _) = server.json("GET", "/api/health", None);
    assert_eq!(status, 200);
}

#[test]
fn health_says_whether_writes_need_a_token_and_never_tells_it() {
    let open = Server::start(&temp_db("health-open"));
    let (status, v) = open.json("GET", "/api/health", None);
    assert_eq!(status, 200, "{v}");
    assert_eq!(
        v["auth"],
        serde_json::json!({"token_required": false}),
        "{v}"
    );
    let cfg = temp_config("health-token", "token = \"s3cret-token\"\n");
    let guarded = Server::start_with(
        &temp_db("health-token"),
        &["--config", cfg.to_str().unwrap()],
    );
    let (status, text) = guarded.request_with("GET", "/api/health", None, &[]);
    assert_eq!(status, 200, "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["auth"]["token_required"], true, "{v}");
    assert!(!text.contains("s3cret-token"), "the token is told: {text}");
}

#[test]
fn the_server_refuses_to_start_open_to_the_network_without_a_token_or_with_a_bad_config() {
    let db = temp_db("open");
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_wiprig"))
            .arg("serve")
            .args(args)
            .arg("--db")
            .arg(&db)
            .output()
            .unwrap()
    };
    let out = run(&["--bind", "0.0.0.0:0"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("bind") && err.contains("token"), "{err}");
    let cfg = temp_config("typo", "wokers = 3\n");
    let out = run(&["--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("wokers"), "{err}");
    let out = run(&["--config", "/nonexistent/wiprig.toml"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn configured_limits_and_the_serial_allowlist_refuse_with_the_field_named() {
    let db = temp_db("limits");
    let cfg = temp_config(
        "limits",
        "[limits]\nmax_duration_s = 5.0\nmax_rate_hz = 2000\nmax_runs_per_campaign = 3\n\n\
         [[serial]]\nname = \"board\"\npath = \"/dev/wiprig-test-no-such-device\"\nmax_baud = 921600\n",
    );
    let server = Server::start_with(&db, &["--config", cfg.to_str().unwrap()]);
    let scenario = |extra: &str| {
        format!(
            r#"{{"spec": {{"name": "x", "link": "in-process"{extra}, "scenarios": [{{"name": "s", "duration_s": 1}}]}}}}"#
        )
    };
    let cases = [
        (
            r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 6}]}}"#.to_string(),
            "scenarios[0].duration_s",
        ),
        (scenario(r#", "timing": {"rate_hz": 5000}"#), "timing.rate_hz"),
        (
            scenario(r#", "sweep": {"cartesian": {"seed": [1, 2, 3, 4]}}"#),
            "sweep",
        ),
        (r#"{"preset": "paper-b"}"#.to_string(), "scenarios[0].duration_s"),
        (
            r#"{"preset": "paper-b", "link": "serial:/dev/ttyS0@460800"}"#.to_string(),
            "link",
        ),
        (
            r#"{"preset": "paper-b", "link": "serial:board@3000000"}"#.to_string(),
            "link",
        ),
        // Allowlisted, but 9600 baud cannot carry 1 kHz: refused at submission, not as an
        // error of every run.
        (
            r#"{"preset": "paper-b", "link": "serial:board@9600"}"#.to_string(),
            "link",
        ),
        (
            r#"{"preset": "paper-b", "link": "serial:/dev/wiprig-test-no-such-device/../ttyS0@9600"}"#
                .to_string(),
            "link",
        ),
    ];
    for (body, field) in &cases {
        let (status, v) = server.json("POST", "/api/campaigns", Some(body));
        assert_eq!(status, 400, "{body}: {v}");
        assert_eq!(v["error"]["field"], *field, "{body}: {v}");
    }
    // The allowlisted device by name: accepted, opened at its configured path (absent here, so
    // the run ends in an error that names the device, by its allowlist name: records are read
    // without a token, so the path stays in the server's log).
    let body = r#"{"spec": {"name": "x", "link": "serial:board@460800", "scenarios": [{"name": "s", "duration_s": 1}]}}"#;
    let id = create(&server, body);
    let done = wait_done(&server, id);
    let run = done["runs"][0]["id"].as_i64().unwrap();
    let (_, v) = server.json("GET", &format!("/api/runs/{run}"), None);
    assert_eq!(v["run"]["status"], "error", "{v}");
    assert!(
        v["run"]["error"]
            .as_str()
            .unwrap()
            .contains("serial device `board`"),
        "{v}"
    );
    // The link table names the device by its allowlist name, never its path.
    let (status, links) = server.json("GET", "/api/links", None);
    assert_eq!(status, 200, "{links}");
    let names: Vec<&str> = (links.as_array().unwrap().iter())
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["in-process", "wire", "pty", "serial"]);
    let serial = &links[3];
    assert_eq!(serial["devices"], serde_json::json!(["board"]), "{links}");
    assert_eq!(
        (
            serial["exclusive"].as_bool(),
            serial["line_budget"].as_bool()
        ),
        (Some(true), Some(true))
    );
    assert_eq!(links[0]["carries_bytes"], false, "{links}");
    assert!(!links.to_string().contains("/dev/"), "{links}");
}

/// RFC 3339 UTC with milliseconds, compared as text: same length, same zone.
fn interval(run: &serde_json::Value) -> (String, String) {
    (
        run["started_at"].as_str().unwrap().to_string(),
        run["finished_at"].as_str().unwrap().to_string(),
    )
}

#[test]
fn realtime_runs_have_the_rig_to_themselves_and_lockstep_runs_share_the_workers() {
    let db = temp_db("queue");
    let server = Server::start_with(&db, &["--workers", "2"]);
    let lockstep = r#"{"spec": {"name": "ls", "link": "in-process", "sweep": {"cartesian": {"seed": [1, 2, 3, 4, 5, 6]}},
        "scenarios": [{"name": "s", "duration_s": 20}]}}"#;
    let ids = [
        create(&server, lockstep),
        create(&server, &realtime_spec("rt-a", 0.6)),
        create(&server, lockstep),
        create(&server, &realtime_spec("rt-b", 0.6)),
    ];
    let mut runs = Vec::new();
    for id in ids {
        let done = wait_done(&server, id);
        assert_eq!(done["campaign"]["status"], "completed", "{done}");
        for r in done["runs"].as_array().unwrap() {
            let (_, v) = server.json("GET", &format!("/api/runs/{}", r["id"]), None);
            assert_eq!(v["run"]["status"], "completed", "{v}");
            runs.push((id, v["run"].clone()));
        }
    }
    for (rt_campaign, rt) in runs.iter().filter(|(id, _)| *id == ids[1] || *id == ids[3]) {
        let (s, f) = interval(rt);
        for (other_campaign, other) in &runs {
            if other["id"] == rt["id"] {
                continue;
            }
            let (os, of) = interval(other);
            assert!(
                of <= s || os >= f,
                "run {} of campaign {other_campaign} ({os}..{of}) overlaps the real-time run {} of campaign {rt_campaign} ({s}..{f})",
                other["id"],
                rt["id"]
            );
        }
    }
    // The lockstep sweeps did use both workers: some of their runs overlap.
    let ls: Vec<_> = runs
        .iter()
        .filter(|(id, _)| *id == ids[0] || *id == ids[2])
        .map(|(_, r)| interval(r))
        .collect();
    let overlapping = ls.iter().enumerate().any(|(i, (s, f))| {
        ls.iter()
            .enumerate()
            .any(|(j, (os, of))| i != j && os < f && s < of)
    });
    assert!(overlapping, "{ls:?}");
}

#[test]
fn cancel_stops_a_real_time_run_in_progress_and_keeps_its_data() {
    // A 1.2 s lease: renewed (and the cancel seen) every 0.4 s.
    let cfg = common::temp_config("cancel-rt", "[fleet]\nlease_s = 1.2\n");
    let server = Server::start_with(&temp_db("cancel-rt"), &["--config", cfg.to_str().unwrap()]);
    let id = create(&server, &realtime_spec("long", 30.0));
    let run = wait_running_run(&server, id);
    std::thread::sleep(Duration::from_millis(1000));
    let (status, v) = server.json("POST", &format!("/api/campaigns/{id}/cancel"), None);
    assert_eq!(status, 202, "{v}");
    // Cancel reached the run when it stops.
    let v = common::wait_run_stopped(&server, run, Duration::from_secs(10));
    assert_eq!(v["run"]["status"], "interrupted", "{v}");
    assert!(
        v["run"]["error"]
            .as_str()
            .unwrap_or_default()
            .contains("cancelled"),
        "{v}"
    );
    assert!(
        stored_samples(&server, run) > 500,
        "its data so far is kept"
    );
    let (_, c) = server.json("GET", &format!("/api/campaigns/{id}"), None);
    assert_eq!(c["campaign"]["status"], "cancelled", "{c}");
}

#[test]
fn sigterm_stores_the_run_in_progress_as_interrupted_with_its_data_so_far() {
    let db = temp_db("sigterm");
    let mut server = Server::start(&db);
    let id = create(&server, &realtime_spec("long", 30.0));
    let run = wait_running_run(&server, id);
    std::thread::sleep(Duration::from_millis(1500));
    let status = server.terminate();
    assert!(status.success(), "{status:?}");
    let server = Server::start(&db);
    let (_, v) = server.json("GET", &format!("/api/runs/{run}"), None);
    assert_eq!(v["run"]["status"], "interrupted", "{v}");
    assert!(
        v["run"]["error"]
            .as_str()
            .unwrap()
            .contains("shutting down"),
        "{v}"
    );
    let samples = stored_samples(&server, run);
    assert!((300..30_000).contains(&samples), "{samples} samples");
    // Its one run has ended (interrupted): the campaign is over, and says so.
    let (_, c) = server.json("GET", &format!("/api/campaigns/{id}"), None);
    assert_eq!(c["campaign"]["status"], "completed", "{c}");
    assert_eq!(c["campaign"]["runs_errored"], 1, "{c}");
}

#[test]
fn a_crash_keeps_the_chunks_a_running_run_had_stored() {
    let db = temp_db("chunks");
    let mut server = Server::start(&db);
    let id = create(&server, &realtime_spec("long", 40.0));
    let run = wait_running_run(&server, id);
    // The first 8192-sample chunk is stored while the run goes on (at about 8.2 s of rig time).
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut samples = 0;
    while samples == 0 {
        assert!(
            Instant::now() < deadline,
            "no chunk was stored during the run"
        );
        std::thread::sleep(Duration::from_millis(250));
        samples = stored_samples(&server, run);
    }
    assert_eq!(samples, 8192);
    server.child.kill().unwrap();
    server.child.wait().unwrap();
    // A real-time run cannot be replayed as it ran: once its lease lapses (at the restart,
    // on SQLite) it is interrupted with what it had stored.
    let server = Server::start(&db);
    let v = common::wait_run_stopped(&server, run, Duration::from_secs(10));
    assert_eq!(v["run"]["status"], "interrupted", "{v}");
    assert!(stored_samples(&server, run) >= 8192);
    let (status, csv) = server.request("GET", &format!("/api/runs/{run}/series.csv"), None);
    assert_eq!(status, 200);
    assert!(csv.lines().count() > 8192);
}
