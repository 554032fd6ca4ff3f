//! An emulated line on the pty link, through `wiprig run`: in real time the link paces the
//! octets both ways, so the round trip the rig measures is the one the line makes (within
//! ~10 % at the median), and replies that take that long are on time (`late_replies` near
//! zero on a quiet run) though the round trip is more than a period; in lockstep the loop
//! keeps the line's clock and the firmware process gives the same figures as the closed form.

use crate::common;

use serde_json::Value;
use std::process::Command;
use wiprig_protocol::{ActuatorFrame, SensorFrame, UART_BITS_PER_BYTE};

/// The emulated round trip: both frames on the line back to back, and the DUT's compute.
fn closed_form_us(baud: u32, compute_us: f64) -> f64 {
    let octets = (SensorFrame::WIRE_LEN + ActuatorFrame::WIRE_LEN) as f64;
    octets * f64::from(UART_BITS_PER_BYTE) / f64::from(baud) * 1e6 + compute_us
}

/// `wiprig run` of a 3 s still scenario over the pty link with a line; the run's JSON.
fn run(name: &str, mode: &str, firmware: &str, rate_hz: u32, baud: u32, compute_us: f64) -> Value {
    let dir = common::TempDir::new(name);
    let spec = dir.0.join("spec.json");
    let out = dir.0.join("out.json");
    std::fs::write(
        &spec,
        format!(
            r#"{{"name": "{name}", "link": "pty", "firmware": "{firmware}", "seed": 4,
                 "timing": {{"mode": "{mode}", "rate_hz": {rate_hz}}},
                 "line": {{"baud": {baud}, "dut_compute_us": {compute_us}}},
                 "scenarios": [{{"name": "still", "duration_s": 3.0, "x0": [0, 0, 0.01, 0],
                   "criteria": [{{"metric": "tilt_bound_held", "op": "==", "limit": 1}}]}}]}}"#
        ),
    )
    .unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args([
            "run",
            spec.to_str().unwrap(),
            "--json",
            out.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    // 0: passed; 3: invalid (the rig broke its own timing budget, this VM stalls).
    assert!(
        matches!(status.code(), Some(0 | 3)),
        "{name}: wiprig run exited {status}"
    );
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let run = report["runs"][0].clone();
    let result = if run.get("result").is_some() {
        run["result"].clone()
    } else {
        run
    };
    assert_eq!(result["end"]["status"], "completed", "{name}: {result}");
    result
}

#[test]
fn in_real_time_the_paced_pty_gives_the_lines_round_trip_and_replies_are_on_time() {
    for (firmware, rate_hz, baud, compute_us) in [
        ("rust", 1000, 446_429, 150.0),
        ("c", 1000, 446_429, 150.0),
        ("rust", 500, 230_400, 300.0),
    ] {
        let name = format!("line-rt-{firmware}-{baud}");
        let r = run(&name, "realtime", firmware, rate_hz, baud, compute_us);
        let expected = closed_form_us(baud, compute_us);
        let t = &r["timing"];
        let p50 = t["rtt_p50_us"].as_f64().unwrap();
        let frames = (3.0 * f64::from(rate_hz)) as u64;
        let late = t["late_replies"].as_u64().unwrap();
        eprintln!(
            "{name}: round trip p50 {p50:.0} us (p99 {}), emulated {expected:.0} us; {late} late replies, {} lost",
            t["rtt_p99_us"], t["frames_lost"]
        );
        assert!(
            (p50 - expected).abs() <= 0.10 * expected,
            "{name}: measured round trip p50 {p50} us, the line makes {expected} us"
        );
        assert!(p50 >= expected - 5.0, "{name}: faster than the line: {p50}");
        // More than a period, yet on time: only stalls of this VM make replies late.
        assert!(expected > 1e6 / f64::from(rate_hz));
        assert!(
            late <= frames / 50,
            "{name}: {late} late replies of {frames}"
        );
        assert!(t["frames_lost"].as_u64().unwrap() <= frames / 100);
        let line = &t["line"];
        assert_eq!(line["baud"], baud);
        let periods = expected * 1e-6 * f64::from(rate_hz);
        let mean = line["transport_delay_mean_periods"].as_f64().unwrap();
        assert!((mean - periods).abs() < 1e-9, "{name}: {line}");
        assert!(line["budget"].as_str().unwrap().contains("round trip >="));
        let firmware_name = r["firmware"]["name"].as_str().unwrap();
        assert_eq!(
            firmware_name,
            if firmware == "c" {
                "wiprig-fw-c"
            } else {
                "wiprig-rs"
            }
        );
    }
}

#[test]
fn in_lockstep_the_firmware_process_gets_the_lines_delay_from_the_rigs_clock() {
    let r = run("line-lockstep", "lockstep", "rust", 1000, 446_429, 150.0);
    assert_eq!(r["verdict"], "pass", "{r}");
    let line = &r["timing"]["line"];
    let periods = closed_form_us(446_429, 150.0) * 1e-3;
    let mean = line["transport_delay_mean_periods"].as_f64().unwrap();
    assert!((mean - periods).abs() < 1e-9, "{line}");
    assert_eq!(line["applied_delay_max_periods"], 1.0);
    assert_eq!(r["timing"]["late_replies"], 0);
}

/// The paper-b-uart preset through the server: both runs pass, and comparing the direct run
/// with the one over the UART shows what the line costs: the delay itself, and the estimate
/// error it adds.
#[test]
fn paper_b_uart_passes_and_its_compare_shows_the_lines_cost() {
    let db = common::temp_db("paper-b-uart");
    let server = common::Server::start(&db);
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"preset": "paper-b-uart"}"#),
    );
    assert_eq!(status, 202, "{v}");
    let done = common::wait_done(&server, v["id"].as_i64().unwrap());
    let runs = done["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert!(runs.iter().all(|r| r["passed"] == true), "{done}");
    let id = |label: &str| {
        runs.iter().find(|r| r["label"] == label).unwrap()["id"]
            .as_i64()
            .unwrap()
    };
    let (direct, uart) = (id("direct"), id("uart-446429"));
    let (status, cmp) = server.json(
        "GET",
        &format!("/api/compare?a=run:{direct}&b=run:{uart}"),
        None,
    );
    assert_eq!(status, 200, "{cmp}");
    let metric = |name: &str| {
        cmp["pairs"][0]["metrics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["metric"] == name)
            .cloned()
            .unwrap_or_else(|| panic!("no {name} in {cmp}"))
    };
    let warnings = cmp["warnings"].to_string();
    assert!(
        warnings.contains("different loop delays: baseline none, candidate 1.40 periods"),
        "{warnings}"
    );
    let fd = metric("fd_error_rms_n");
    assert!(
        fd["b"].as_f64().unwrap() > fd["a"].as_f64().unwrap(),
        "{fd}"
    );
    for name in ["max_tilt_rad", "final_phi_rad"] {
        let m = metric(name);
        assert!(m["delta"].as_f64().unwrap() != 0.0, "{m}");
    }
    let (status, run) = server.json("GET", &format!("/api/runs/{uart}"), None);
    assert_eq!(status, 200);
    let line = &run["run"]["timing"]["line"];
    assert!(
        line["budget"]
            .as_str()
            .unwrap()
            .starts_with("446429 baud at 1 kHz: 37 % margin per direction; round trip >= 1.40 ms"),
        "{run}"
    );
}

/// A firmware that dies mid-run behind the paced link: the run ends `link_lost` with its data
/// so far, and `wiprig run` exits (the pacing threads stop with the link; they must not hold
/// the rig's loop, or the run would never end).
#[test]
fn a_firmware_killed_behind_the_paced_link_is_link_lost_and_the_run_ends() {
    let dir = common::TempDir::new("line-kill");
    let spec = dir.0.join("spec.json");
    let out = dir.0.join("out.json");
    std::fs::write(
        &spec,
        r#"{"name": "kill", "link": "pty", "seed": 4,
            "timing": {"mode": "realtime", "rate_hz": 1000},
            "line": {"baud": 446429, "dut_compute_us": 150},
            "scenarios": [{"name": "still", "duration_s": 20.0, "x0": [0, 0, 0.01, 0]}]}"#,
    )
    .unwrap();
    let mut rig = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args([
            "run",
            spec.to_str().unwrap(),
            "--json",
            out.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The firmware is the rig's child process, started by whichever of its threads runs the
    // run (`/proc` lists children per thread).
    let tasks = format!("/proc/{}/task", rig.id());
    let start = std::time::Instant::now();
    let firmware: i32 = loop {
        let child = std::fs::read_dir(&tasks)
            .into_iter()
            .flatten()
            .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("children")).ok())
            .find_map(|text| text.split_whitespace().next()?.parse().ok());
        if let Some(pid) = child {
            break pid;
        }
        assert!(start.elapsed().as_secs() < 20, "no firmware process");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    std::thread::sleep(std::time::Duration::from_secs(2));
    // SAFETY: kill(2) on a pid this test read from the rig's children.
    assert_eq!(unsafe { libc::kill(firmware, libc::SIGKILL) }, 0);
    let killed = std::time::Instant::now();
    let status = loop {
        if let Some(status) = rig.try_wait().unwrap() {
            break status;
        }
        if killed.elapsed().as_secs() > 30 {
            let _ = rig.kill();
            panic!("wiprig run did not end 30 s after its firmware was killed");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert_eq!(status.code(), Some(1), "a lost link is a failed run");
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let run = &report["runs"][0];
    assert_eq!(run["end"]["status"], "link_lost", "{run}");
    let at = run["end"]["at_s"].as_f64().unwrap();
    assert!(at > 1.0 && at < 19.0, "lost at {at} s");
}
