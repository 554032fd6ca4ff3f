//! The REST API against the real server binary on an ephemeral port with a temporary SQLite
//! file: create a campaign, poll it to completion, read runs and series, refuse bad input with
//! a 4xx naming the field, and read everything back after a restart.

use std::time::{Duration, Instant};

use crate::common;

use common::{Server, temp_db, wait_done};

#[test]
fn a_preset_campaign_runs_is_stored_and_survives_a_restart() {
    let db = temp_db("roundtrip");
    let server = Server::start(&db);
    let (status, presets) = server.json("GET", "/api/presets", None);
    assert_eq!(status, 200);
    assert!(
        presets
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["name"] == "paper-b")
    );

    let (status, created) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"preset": "paper-b", "link": "in-process"}"#),
    );
    assert_eq!(status, 202, "{created}");
    let id = created["id"].as_i64().unwrap();
    assert_eq!(created["location"], format!("/api/campaigns/{id}"));
    let done = wait_done(&server, id);
    assert_eq!(done["campaign"]["status"], "completed", "{done}");
    let runs = done["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert!(runs.iter().all(|r| r["passed"] == true), "{runs:?}");

    let on = runs.iter().find(|r| r["label"] == "hfmc-on").unwrap()["id"]
        .as_i64()
        .unwrap();
    let (status, run) = server.json("GET", &format!("/api/runs/{on}"), None);
    assert_eq!(status, 200);
    let max_tilt = run["run"]["metrics"]["max_tilt_rad"].as_f64().unwrap();
    assert!(max_tilt <= 0.35);
    assert_eq!(run["run"]["firmware"]["name"], "wiprig-rs");
    assert_eq!(run["criteria"].as_array().unwrap().len(), 4);

    // Decimated series keep the peak: the max of the decimated theta is the true max tilt.
    let (status, series) = server.json(
        "GET",
        &format!("/api/runs/{on}/series?channels=theta,phi&max_points=500"),
        None,
    );
    assert_eq!(status, 200, "{series}");
    assert_eq!(series["samples"], 60_000);
    let theta: Vec<f64> = series["channels"]["theta"]["v"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(theta.len() <= 500);
    let peak = theta.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        (peak - max_tilt).abs() < 1e-12,
        "peak {peak} vs max tilt {max_tilt}"
    );
    let (status, window) = server.json(
        "GET",
        &format!("/api/runs/{on}/series?channels=theta&from=1&to=2&max_points=10000"),
        None,
    );
    assert_eq!(status, 200);
    assert_eq!(window["samples"], 1000);

    // HFMC on vs off: the tilt got better, and /compare says so.
    let off = runs.iter().find(|r| r["label"] == "hfmc-off").unwrap()["id"]
        .as_i64()
        .unwrap();
    let (status, cmp) = server.json("GET", &format!("/api/compare?a=run:{off}&b=run:{on}"), None);
    assert_eq!(status, 200, "{cmp}");
    let change = |name: &str| {
        cmp["pairs"][0]["metrics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["metric"] == name)
            .unwrap()["change"]
            .clone()
    };
    assert_eq!(change("max_tilt_rad"), "improvement");
    assert_eq!(change("tilt_bound_held"), "improvement");
    // Streamed (chunked): `get_raw` undoes the transfer encoding.
    let (status, _, csv) = server.get_raw(&format!("/api/runs/{on}/series.csv"));
    assert_eq!(status, 200);
    assert_eq!(String::from_utf8(csv).unwrap().lines().count(), 60_001);

    // Restart on the same file: everything reads back.
    drop(server);
    let server = Server::start(&db);
    let (status, again) = server.json("GET", &format!("/api/runs/{on}"), None);
    assert_eq!(status, 200);
    assert_eq!(again["run"]["metrics"], run["run"]["metrics"]);
    let (status, list) = server.json("GET", "/api/campaigns?status=completed", None);
    assert_eq!(status, 200);
    assert_eq!(list["total"], 1, "{list}");
}

#[test]
fn bad_requests_are_4xx_naming_the_field_and_the_server_stays_healthy() {
    let server = Server::start(&temp_db("bad"));
    let cases: &[(&str, &str, Option<&str>, u16, &str)] = &[
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"preset": "paper-z"}"#),
            400,
            "preset",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"preset": "paper-b", "spec": {}}"#),
            400,
            "body",
        ),
        ("POST", "/api/campaigns", Some(r#"{}"#), 400, "body"),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"preset": "paper-b", "colour": 1}"#),
            400,
            "body",
        ),
        ("POST", "/api/campaigns", Some("not json"), 400, "body"),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"preset": "paper-b", "link": "serial:/dev/ttyS0"}"#),
            400,
            "link",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"preset": "paper-b", "link": "carrier-pigeon"}"#),
            400,
            "link",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": -1}]}}"#),
            400,
            "scenarios[0].duration_s",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1, "criteria": [{"metric": "nope", "op": "<", "limit": 1}]}]}}"#,
            ),
            400,
            "scenarios[0].criteria",
        ),
        ("GET", "/api/campaigns/abc", None, 400, "id"),
        ("GET", "/api/campaigns/999999", None, 404, ""),
        ("GET", "/api/campaigns?status=sleeping", None, 400, "status"),
        ("GET", "/api/campaigns?page=0", None, 400, "page"),
        (
            "GET",
            "/api/campaigns?per_page=100000",
            None,
            400,
            "per_page",
        ),
        ("GET", "/api/runs/-x", None, 400, "id"),
        ("GET", "/api/runs/424242", None, 404, ""),
        (
            "GET",
            "/api/runs/1/series?channels=../../etc/passwd",
            None,
            400,
            "channels",
        ),
        (
            "GET",
            "/api/runs/1/series?max_points=1",
            None,
            400,
            "max_points",
        ),
        ("GET", "/api/runs/1/series?from=3&to=1", None, 400, "from"),
        ("GET", "/api/runs/1/series?from=NaN", None, 400, "from"),
        ("GET", "/api/runs/1/series?to=inf", None, 400, "to"),
        ("GET", "/api/runs/1/series?bogus=1", None, 400, "query"),
        (
            "GET",
            "/api/runs/1/series?max_points=abc",
            None,
            400,
            "query",
        ),
        ("GET", "/api/runs/1/series?from=abc", None, 400, "query"),
        ("GET", "/api/runs/99999999999999999999999", None, 400, "id"),
        ("GET", "/api/campaigns/1.5", None, 400, "id"),
        ("GET", "/api/campaigns?page=-1", None, 400, "query"),
        ("GET", "/api/campaigns?per_page=x", None, 400, "query"),
        ("GET", "/api/campaigns?colour=red", None, 400, "query"),
        ("POST", "/api/campaigns/abc/cancel", None, 400, "id"),
        ("POST", "/api/campaigns/abc/rerun", None, 400, "id"),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"preset": 5}"#),
            400,
            "body",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"preset": null, "spec": null}"#),
            400,
            "body",
        ),
        ("POST", "/api/campaigns", Some(r#"[]"#), 400, "body"),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"spec": 42}"#),
            400,
            "campaign",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"spec": {"name": "", "scenarios": [{"name": "s", "duration_s": 1}]}}"#),
            400,
            "name",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"spec": {"name": "x", "scenarios": []}}"#),
            400,
            "scenarios",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": "long"}]}}"#),
            400,
            "scenarios[0].duration_s",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "timing": {"rate_hz": 0}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "timing.rate_hz",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "timing": {"mode": "warp"}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "timing.mode",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "link": "serial:/etc/passwd@9600", "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "link",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "plant": {"params": {"base": "reference", "M": -1}}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "plant.params",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "plant": {"params": {"base": "reference", "Mass": 1}}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "plant.params",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "plant": {"substeps": 0}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "plant.substeps",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "plant": {"sensors": {"gyro": {"bits": 40}}}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "plant",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "controller": {"observer": "psychic"}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "controller.observer",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "controller": {"dead_zone_n": [15, 5]}, "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "controller.dead_zone_n",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1, "x0": [0, 0, "a", 0]}]}}"#,
            ),
            400,
            "scenarios[0].x0",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1, "tilt_limit_deg": 95}]}}"#,
            ),
            400,
            "scenarios[0].tilt_limit_deg",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1, "disturbance": [{"type": "step", "start_s": -1, "force_n": 1}]}]}}"#,
            ),
            400,
            "scenarios[0].disturbance",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1, "disturbance": [{"type": "profile", "csv": "../../etc/passwd"}]}]}}"#,
            ),
            400,
            "scenarios[0].disturbance",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1, "push_scale": -2}]}}"#,
            ),
            400,
            "scenarios[0].push_scale",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1}], "sweep": {"cartesian": {"seed": [1.5]}}}}"#,
            ),
            400,
            "sweep.seed",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "scenarios": [{"name": "s", "duration_s": 1}], "sweep": {"monte_carlo": {"runs": 5000, "ranges": {"push_scale": [0, 1]}}}}}"#,
            ),
            400,
            "sweep",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "link": "pty", "firmware": "../../bin/sh", "scenarios": [{"name": "s", "duration_s": 1}]}}"#,
            ),
            400,
            "firmware",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "link": "in-process", "scenarios": [{"name": "s", "duration_s": 1, "firmware": "c"}]}}"#,
            ),
            400,
            "scenarios[0].firmware",
        ),
        (
            "POST",
            "/api/campaigns",
            Some(
                r#"{"spec": {"name": "x", "link": "pty", "scenarios": [{"name": "s", "duration_s": 1, "firmware": 3}]}}"#,
            ),
            400,
            "scenarios[0].firmware",
        ),
    ];
    for (method, path, body, want, field) in cases {
        let (status, v) = server.json(method, path, *body);
        assert_eq!(status, *want, "{method} {path} {body:?}: {v}");
        assert!(
            v["error"]["message"].is_string(),
            "{method} {path}: error body {v}"
        );
        if !field.is_empty() {
            let got = v["error"]["field"].as_str().unwrap_or("");
            assert!(
                got.contains(field),
                "{method} {path}: field `{got}`, wanted `{field}`"
            );
        }
    }
    let huge = format!(
        r#"{{"preset": "paper-b", "pad": "{}"}}"#,
        "x".repeat(2 << 20)
    );
    let (status, _) = server.request("POST", "/api/campaigns", Some(&huge));
    assert_eq!(status, 413, "a 2 MB body is refused");
    let (status, _) = server.json("GET", "/api/health", None);
    assert_eq!(status, 200, "still healthy");
}

#[test]
fn a_cancelled_campaign_starts_no_further_run_and_keeps_finished_ones() {
    let server = Server::start(&temp_db("cancel"));
    // 24 runs of 10 s simulated each: long enough to cancel while most are still queued.
    let spec = r#"{"spec": {"name": "long", "link": "in-process",
        "scenarios": [{"name": "stand", "duration_s": 10.0}],
        "sweep": {"cartesian": {"seed": [1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23,24]}}}}"#;
    let (status, created) = server.json("POST", "/api/campaigns", Some(spec));
    assert_eq!(status, 202, "{created}");
    let id = created["id"].as_i64().unwrap();
    let (status, reply) = server.json("POST", &format!("/api/campaigns/{id}/cancel"), None);
    assert_eq!(status, 202, "{reply}");
    let done = wait_done_or_cancelled(&server, id);
    assert_eq!(done["campaign"]["status"], "cancelled", "{done}");
    let runs = done["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 24);
    let count = |s: &str| runs.iter().filter(|r| r["status"] == s).count();
    assert!(count("cancelled") > 0, "{runs:?}");
    assert_eq!(
        count("queued") + count("running"),
        0,
        "nothing left pending: {runs:?}"
    );
    assert_eq!(count("cancelled") + count("completed"), 24);
    // Cancelling again is a conflict; an unknown campaign is 404.
    let (status, v) = server.json("POST", &format!("/api/campaigns/{id}/cancel"), None);
    assert_eq!(status, 409, "{v}");
    let (status, _) = server.json("POST", "/api/campaigns/999999/cancel", None);
    assert_eq!(status, 404);
}

fn wait_done_or_cancelled(server: &Server, id: i64) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, v) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        if ["completed", "failed", "cancelled"]
            .contains(&v["campaign"]["status"].as_str().unwrap_or(""))
        {
            return v;
        }
        assert!(Instant::now() < deadline, "campaign did not end: {v}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_rerun_replays_the_campaign_bit_for_bit_on_a_simulated_link() {
    let server = Server::start(&temp_db("rerun"));
    let spec = r#"{"spec": {"name": "short", "link": "wire", "seed": 9,
        "scenarios": [{"name": "push", "duration_s": 3.0,
          "disturbance": [{"type": "half_sine", "start_s": 0.5, "duration_s": 1.0, "peak_n": 30}]}]}}"#;
    let (status, first) = server.json("POST", "/api/campaigns", Some(spec));
    assert_eq!(status, 202);
    let a = first["id"].as_i64().unwrap();
    wait_done_or_cancelled(&server, a);
    let (status, second) = server.json("POST", &format!("/api/campaigns/{a}/rerun"), None);
    assert_eq!(status, 202, "{second}");
    let b = second["id"].as_i64().unwrap();
    assert_ne!(a, b);
    let done = wait_done_or_cancelled(&server, b);
    assert_eq!(done["campaign"]["status"], "completed");
    let run_of = |id: i64| {
        let (_, c) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        let run = c["runs"][0]["id"].as_i64().unwrap();
        server.json("GET", &format!("/api/runs/{run}"), None).1
    };
    let (ra, rb) = (run_of(a), run_of(b));
    assert_eq!(ra["run"]["metrics"], rb["run"]["metrics"]);
    assert_eq!(ra["run"]["seed"], rb["run"]["seed"]);
    let (status, _) = server.json("POST", "/api/campaigns/31337/rerun", None);
    assert_eq!(status, 404);
    // The replay compares equal, metric by metric.
    let (status, cmp) = server.json(
        "GET",
        &format!("/api/compare?a=campaign:{a}&b=campaign:{b}"),
        None,
    );
    assert_eq!(status, 200, "{cmp}");
    assert_eq!(
        (cmp["regressions"].as_u64(), cmp["improvements"].as_u64()),
        (Some(0), Some(0)),
        "{cmp}"
    );
    let metrics = cmp["pairs"][0]["metrics"].as_array().unwrap();
    assert!(metrics.len() > 10 && metrics.iter().all(|m| m["change"] == "same"));
    for (query, field) in [
        ("a=foo&b=run:1", "a"),
        ("a=run:1&b=campaign:x", "b"),
        ("a=run:1", "query"),
        ("a=run:1&b=run:2&tolerance=-1", "tolerance"),
    ] {
        let (status, v) = server.json("GET", &format!("/api/compare?{query}"), None);
        assert_eq!(status, 400, "{query}: {v}");
        assert!(
            v["error"]["field"].as_str().unwrap_or("").contains(field),
            "{query}: {v}"
        );
    }
    let (status, _) = server.json("GET", "/api/compare?a=run:77777&b=run:1", None);
    assert_eq!(status, 404);
}

#[test]
fn kill_9_mid_campaign_then_restart_reruns_the_lockstep_runs_it_held_and_keeps_finished_ones() {
    let db = temp_db("crash");
    let mut server = Server::start(&db);
    let spec = r#"{"spec": {"name": "crash", "link": "in-process",
        "scenarios": [{"name": "stand", "duration_s": 20.0}],
        "sweep": {"cartesian": {"seed": [1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16]}}}}"#;
    let (status, created) = server.json("POST", "/api/campaigns", Some(spec));
    assert_eq!(status, 202);
    let id = created["id"].as_i64().unwrap();
    // Wait until some runs are finished and some still running, then SIGKILL.
    let deadline = Instant::now() + Duration::from_secs(120);
    let before = loop {
        let (_, v) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        let runs = v["runs"].as_array().cloned().unwrap_or_default();
        let done = runs.iter().filter(|r| r["status"] == "completed").count();
        let running = runs.iter().filter(|r| r["status"] == "running").count();
        if done >= 1 && running >= 1 {
            break v;
        }
        assert!(
            Instant::now() < deadline && v["campaign"]["status"] != "completed",
            "no mid-campaign moment: {v}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    server.child.kill().unwrap(); // SIGKILL: no shutdown path runs
    server.child.wait().unwrap();
    drop(server);
    // What the dead server held, read from its file (a run can end between a snapshot over
    // HTTP and the kill).
    let was_running: Vec<i64> = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(async {
            let store = wiprig_server::store::Store::open(db.to_str().unwrap())
                .await
                .unwrap();
            let runs = store.list_runs(id).await.unwrap();
            store.close().await;
            (runs.iter())
                .filter(|r| r.status == wiprig_server::store::RunStatus::Running)
                .map(|r| r.id)
                .collect()
        });
    assert!(
        !was_running.is_empty(),
        "some runs were running at the kill"
    );

    // The runs that were running are lockstep: their leases lapse at the restart and they go
    // back in the queue, which the restarted server takes up; the campaign completes.
    let server = Server::start(&db);
    let after = common::wait_done(&server, id);
    assert_eq!(after["campaign"]["status"], "completed", "{after}");
    let runs = after["runs"].as_array().unwrap();
    assert!(runs.iter().all(|r| r["status"] == "completed"), "{runs:?}");
    for r in runs {
        let again = was_running.contains(&r["id"].as_i64().unwrap());
        assert_eq!(r["attempts"], if again { 2 } else { 1 }, "{r}");
        assert_eq!(r["rig"], "local");
    }
    // Every run that had completed before the kill is intact.
    for r in before["runs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["status"] == "completed")
    {
        let run = r["id"].as_i64().unwrap();
        let (status, v) = server.json("GET", &format!("/api/runs/{run}"), None);
        assert_eq!(status, 200);
        assert_eq!(v["run"]["status"], "completed");
        assert!(v["run"]["metrics"]["max_tilt_rad"].is_number());
        let (status, s) = server.json(
            "GET",
            &format!("/api/runs/{run}/series?channels=theta&max_points=100"),
            None,
        );
        assert_eq!(status, 200);
        assert_eq!(s["samples"], 20_000);
    }
    drop(server);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let store = wiprig_server::store::Store::open(db.to_str().unwrap())
            .await
            .unwrap();
        store
            .integrity_check()
            .await
            .expect("PRAGMA integrity_check ok");
        store.close().await;
    });
}
