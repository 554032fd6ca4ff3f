//! The HTTP side under hostile clients, against the real binary: declared bodies over the limit
//! refused at once, slow bodies and silent heads timed out, thousands of idle connections that
//! do not keep others out, clients that stop reading dropped; query parameters that would
//! multiply work refused; duplicate JSON keys refused by the API and by `wiprig run` alike; the
//! Bearer scheme in any case; serial devices shown by name, never by path.

use crate::common;

use common::{Server, raise_own_nofile, temp_config, temp_db, wait_done};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

/// Sends `head` (and nothing more) and reads the answer for at most `wait`: the status (None if
/// the connection closed or nothing came), the raw answer, and how long it took.
fn send_raw(addr: &str, head: &str, wait: Duration) -> (Option<u16>, String, Duration) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(wait)).unwrap();
    let start = Instant::now();
    s.write_all(head.as_bytes()).unwrap();
    let (status, raw) = read_answer(&mut s);
    (status, raw, start.elapsed())
}

/// Reads until the head and the `Content-Length` body are in, the connection closes or the
/// read times out.
fn read_answer(s: &mut TcpStream) -> (Option<u16>, String) {
    let mut raw = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => raw.extend_from_slice(&buf[..n]),
        }
        let text = String::from_utf8_lossy(&raw);
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let len = head
                .lines()
                .find_map(|l| {
                    l.to_ascii_lowercase()
                        .strip_prefix("content-length:")
                        .map(|v| v.trim().to_string())
                })
                .and_then(|v| v.parse::<usize>().ok());
            if len.is_some_and(|n| body.len() >= n) {
                break;
            }
        }
    }
    let text = String::from_utf8_lossy(&raw).to_string();
    let status = text.get(9..12).and_then(|s| s.parse().ok());
    (status, text)
}

fn body_of(raw: &str) -> serde_json::Value {
    raw.split_once("\r\n\r\n")
        .and_then(|(_, b)| serde_json::from_str(b).ok())
        .unwrap_or(serde_json::Value::Null)
}

fn post_head(content_length: u64) -> String {
    format!(
        "POST /api/campaigns HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {content_length}\r\n\r\n"
    )
}

/// A GET of `/api/health` on a fresh connection: (status, time to the answer).
fn health(addr: &str, wait: Duration) -> (Option<u16>, Duration) {
    let start = Instant::now();
    let addr: SocketAddr = addr.parse().unwrap();
    let Ok(mut s) = TcpStream::connect_timeout(&addr, wait) else {
        return (None, start.elapsed());
    };
    s.set_read_timeout(Some(wait)).unwrap();
    let _ = s.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
    let (status, _) = read_answer(&mut s);
    (status, start.elapsed())
}

/// Opens up to `n` connections that send nothing (even ones) or half a head (odd ones), giving
/// up after `budget` (a server that stops accepting would make each connect wait for SYN
/// retries).
fn idle_connections(addr: &str, n: usize, budget: Duration) -> Vec<TcpStream> {
    let addr: SocketAddr = addr.parse().unwrap();
    let deadline = Instant::now() + budget;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        if Instant::now() > deadline {
            break;
        }
        if let Ok(mut s) = TcpStream::connect_timeout(&addr, Duration::from_secs(3)) {
            if i % 2 == 1 {
                let _ = s.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\nX-Slow: ");
            }
            out.push(s);
        }
    }
    out
}

#[test]
fn a_declared_length_over_the_limit_is_refused_at_once() {
    let server = Server::start(&temp_db("h-413"));
    for declared in [1_000_000_000_000u64, 2_000_000] {
        let (status, raw, took) =
            send_raw(&server.addr, &post_head(declared), Duration::from_secs(5));
        eprintln!("Content-Length {declared}: {status:?} in {took:?}");
        assert_eq!(status, Some(413), "{raw}");
        assert!(took < Duration::from_secs(1), "took {took:?}");
        let v = body_of(&raw);
        assert_eq!(v["error"]["field"], "body", "{raw}");
        assert!(
            v["error"]["message"]
                .as_str()
                .unwrap()
                .contains(&declared.to_string()),
            "{raw}"
        );
    }
    // The server is fine afterwards.
    assert_eq!(health(&server.addr, Duration::from_secs(5)).0, Some(200));
}

#[test]
fn a_slow_or_unsent_body_is_cut_off_at_the_body_read_timeout() {
    let cfg = temp_config("h-408", "[limits]\nbody_read_timeout_s = 1.0\n");
    let server = Server::start_with(&temp_db("h-408"), &["--config", cfg.to_str().unwrap()]);
    // Declared, never sent.
    let (status, raw, took) = send_raw(&server.addr, &post_head(1000), Duration::from_secs(6));
    assert_eq!(status, Some(408), "{raw}");
    assert!(
        took >= Duration::from_millis(900) && took < Duration::from_secs(4),
        "took {took:?}"
    );
    assert_eq!(body_of(&raw)["error"]["field"], "body", "{raw}");
    // Sent a byte every 100 ms: the deadline is for the whole body, not per read.
    let mut s = TcpStream::connect(&server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(6))).unwrap();
    let start = Instant::now();
    s.write_all(post_head(1000).as_bytes()).unwrap();
    let mut writer = s.try_clone().unwrap();
    let trickle = std::thread::spawn(move || {
        for _ in 0..60 {
            std::thread::sleep(Duration::from_millis(100));
            if writer.write_all(b" ").is_err() {
                return;
            }
        }
    });
    let (status, raw) = read_answer(&mut s);
    let took = start.elapsed();
    assert_eq!(status, Some(408), "{raw}");
    assert!(
        took >= Duration::from_millis(900) && took < Duration::from_secs(4),
        "took {took:?}"
    );
    drop(s);
    trickle.join().unwrap();
    // A body that does arrive in time is served as before.
    let (status, v) = server.json("POST", "/api/campaigns", Some(r#"{"preset": "nope"}"#));
    assert_eq!(
        (status, v["error"]["field"].as_str()),
        (400, Some("preset")),
        "{v}"
    );
}

#[test]
fn a_silent_or_half_sent_head_is_closed_at_the_header_read_timeout() {
    let cfg = temp_config("h-head", "[limits]\nheader_read_timeout_s = 1.0\n");
    let server = Server::start_with(&temp_db("h-head"), &["--config", cfg.to_str().unwrap()]);
    for head in ["", "GET /api/health HTTP/1.1\r\nHost: x\r\n"] {
        let (status, raw, took) = send_raw(&server.addr, head, Duration::from_secs(6));
        // Closed without an answer, or with hyper's 408 for a half-read head; in time either way.
        assert!(matches!(status, None | Some(408)), "{head:?}: {raw}");
        assert!(took < Duration::from_secs(4), "{head:?}: open for {took:?}");
    }
}

#[test]
fn health_answers_while_5000_idle_connections_are_open() {
    let (_, hard) = raise_own_nofile();
    if hard < 6000 {
        eprintln!(
            "skipped: this process may open {hard} descriptors, fewer than 5000 connections need"
        );
        return;
    }
    // The soft limit most systems start a process with: the server raises it itself.
    let (server, log) = Server::start_logged(&temp_db("h-flood"), &[], Some((1024, hard)));
    let start = Instant::now();
    let idle = idle_connections(&server.addr, 5000, Duration::from_secs(60));
    eprintln!(
        "{} idle connections opened in {:?}",
        idle.len(),
        start.elapsed()
    );
    assert_eq!(idle.len(), 5000, "the server stopped accepting");
    let (status, took) = health(&server.addr, Duration::from_secs(10));
    eprintln!("health with 5000 idle connections: {status:?} in {took:?}");
    assert_eq!(status, Some(200), "log: {:?}", log.lock().unwrap());
    assert!(took < Duration::from_secs(3), "health took {took:?}");
    drop(idle);
}

#[test]
fn under_a_low_descriptor_limit_the_cap_leaves_room_for_the_database() {
    let (_, hard) = raise_own_nofile();
    if hard < 4000 {
        eprintln!(
            "skipped: this process may open {hard} descriptors, fewer than 3000 connections need"
        );
        return;
    }
    let (server, log) =
        Server::start_logged(&temp_db("h-cap"), &["--workers", "2"], Some((2048, 2048)));
    let idle = idle_connections(&server.addr, 3000, Duration::from_secs(60));
    assert_eq!(idle.len(), 3000, "the server stopped accepting");
    assert!(
        log.lock()
            .unwrap()
            .iter()
            .any(|l| l.contains("serving at most 1776 connections")),
        "{:?}",
        log.lock().unwrap()
    );
    // The database still opens what a campaign needs, behind thousands of connections.
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"spec": {"name": "cap", "link": "in-process", "scenarios": [{"name": "s", "duration_s": 0.5}]}}"#),
    );
    assert_eq!(status, 202, "{v}");
    let done = wait_done(&server, v["id"].as_i64().unwrap());
    assert_eq!(done["campaign"]["status"], "completed", "{done}");
    let run = done["runs"][0]["id"].as_i64().unwrap();
    let (status, series) = server.json(
        "GET",
        &format!("/api/runs/{run}/series?channels=theta"),
        None,
    );
    assert_eq!(
        (status, series["samples"].as_u64()),
        (200, Some(500)),
        "{series}"
    );
    drop(idle);
}

#[test]
fn shutdown_closes_idle_and_half_sent_connections_at_once() {
    let mut server = Server::start(&temp_db("h-stop"));
    let idle = idle_connections(&server.addr, 50, Duration::from_secs(20));
    assert_eq!(idle.len(), 50);
    std::thread::sleep(Duration::from_millis(200));
    let (tx, rx) = std::sync::mpsc::channel();
    let start = Instant::now();
    let pid = server.child.id();
    std::thread::spawn(move || {
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &pid.to_string()])
            .status();
        let _ = tx.send(());
    });
    rx.recv().unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let status = loop {
        if let Some(status) = server.child.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "still running {:?} after SIGTERM",
            start.elapsed()
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");
    drop(idle);
}

/// A finished lockstep run of `duration_s` at 1 kHz: its id.
fn long_run(server: &Server, duration_s: u32) -> i64 {
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(&format!(
            r#"{{"spec": {{"name": "long", "link": "in-process", "scenarios": [{{"name": "s", "duration_s": {duration_s}}}]}}}}"#
        )),
    );
    assert_eq!(status, 202, "{v}");
    let done = wait_done(server, v["id"].as_i64().unwrap());
    assert_eq!(done["runs"][0]["status"], "completed", "{done}");
    done["runs"][0]["id"].as_i64().unwrap()
}

#[test]
fn a_client_that_stops_reading_is_dropped_after_the_send_timeout() {
    let cfg = temp_config("h-send", "[limits]\nsend_timeout_s = 1.0\n");
    let server = Server::start_with(&temp_db("h-send"), &["--config", cfg.to_str().unwrap()]);
    // 150,000 samples, 19 chunks: ~22 MB of CSV, more than the kernel buffers both ends hold.
    let run = long_run(&server, 150);
    // The CSV is streamed in parts, every sample once, in order.
    let (status, _, csv) = server.get_raw(&format!("/api/runs/{run}/series.csv"));
    assert_eq!(status, 200);
    let csv = String::from_utf8(csv).unwrap();
    let full = csv.len();
    assert_eq!(csv.lines().count(), 150_001);
    assert!(csv.lines().next().unwrap().starts_with("t,phi,"));
    let t: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(t.windows(2).all(|w| w[0] < w[1]));
    // A client that reads nothing for 4 s.
    let mut s = TcpStream::connect(&server.addr).unwrap();
    write!(
        s,
        "GET /api/runs/{run}/series.csv HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    // Reading again: what comes is what the sockets held when the server gave up.
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut got = Vec::new();
    let t = Instant::now();
    let r = s.read_to_end(&mut got);
    eprintln!(
        "read {} of {full} bytes in {:?}: {r:?}",
        got.len(),
        t.elapsed()
    );
    assert!(
        got.len() < full,
        "the whole CSV ({} bytes) came through",
        got.len()
    );
}

#[test]
fn query_parameters_that_multiply_work_are_refused_in_milliseconds() {
    let server = Server::start(&temp_db("h-channels"));
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"spec": {"name": "c", "link": "in-process", "scenarios": [{"name": "s", "duration_s": 2}]}}"#),
    );
    assert_eq!(status, 202, "{v}");
    let run = wait_done(&server, v["id"].as_i64().unwrap())["runs"][0]["id"]
        .as_i64()
        .unwrap();
    let many = vec!["phi"; 16_000].join(",");
    let start = Instant::now();
    let (status, v) = server.json(
        "GET",
        &format!("/api/runs/{run}/series?channels={many}&max_points=7"),
        None,
    );
    let took = start.elapsed();
    eprintln!("16,000 duplicated channels: {status} in {took:?}");
    assert_eq!(status, 400, "{v}");
    assert_eq!(v["error"]["field"], "channels", "{v}");
    assert!(took < Duration::from_millis(500), "took {took:?}");
    let long_unknown = format!("{},phi", "x".repeat(10_000));
    for (query, field) in [
        ("channels=phi,theta,phi".to_string(), "channels"),
        (format!("channels={long_unknown}"), "channels"),
        ("channels=phi,".to_string(), "channels"),
        ("max_points=10001".to_string(), "max_points"),
    ] {
        let (status, v) = server.json("GET", &format!("/api/runs/{run}/series?{query}"), None);
        assert_eq!(status, 400, "{query}: {v}");
        assert_eq!(v["error"]["field"], field, "{query}: {v}");
        // An error message does not echo kilobytes back.
        assert!(v.to_string().len() < 1000, "{query}: {v}");
    }
    let (status, v) = server.json(
        "GET",
        &format!("/api/runs/{run}/series?channels=theta,phi&max_points=10000"),
        None,
    );
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["channels"]["theta"]["v"].as_array().unwrap().len(), 2000);
}

#[test]
fn duplicate_json_keys_are_refused_by_the_api_and_by_wiprig_run() {
    let server = Server::start(&temp_db("h-dup"));
    let scenario = r#"{"name": "s", "duration_s": 0.5, "disturbance": {"segments": [{"type": "half_sine", "start_s": 0.1, "start_s": 0.2, "duration_s": 0.1, "peak_n": 5.0}]}}"#;
    let cases = [
        (
            r#"{"spec": {"name": "d", "seed": 1, "seed": 2, "link": "in-process", "scenarios": [{"name": "s", "duration_s": 0.5}]}}"#.to_string(),
            "seed",
        ),
        (
            format!(r#"{{"spec": {{"name": "d", "link": "in-process", "scenarios": [{scenario}]}}}}"#),
            "scenarios[0].disturbance.segments[0].start_s",
        ),
        (r#"{"preset": "paper-b", "link": "wire", "link": "in-process"}"#.to_string(), "link"),
    ];
    for (body, field) in &cases {
        let (status, v) = server.json("POST", "/api/campaigns", Some(body));
        assert_eq!(status, 400, "{body}: {v}");
        assert_eq!(v["error"]["field"], *field, "{body}: {v}");
        assert!(
            v["error"]["message"].as_str().unwrap().contains("twice"),
            "{v}"
        );
    }
    let (_, list) = server.json("GET", "/api/campaigns", None);
    assert_eq!(list["total"], 0, "{list}");
    // The same spec file, given to `wiprig run`: exit 2 naming the key with its path.
    let file = std::env::temp_dir().join(format!("wiprig-dup-{}.json", std::process::id()));
    std::fs::write(
        &file,
        format!(r#"{{"name": "d", "link": "in-process", "scenarios": [{scenario}]}}"#),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .arg("run")
        .arg(&file)
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&file);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("scenarios[0].disturbance.segments[0].start_s"),
        "{err}"
    );
}

#[test]
fn the_bearer_scheme_is_case_insensitive() {
    let cfg = temp_config("h-bearer", "token = \"s3cret-token\"\n");
    let server = Server::start_with(&temp_db("h-bearer"), &["--config", cfg.to_str().unwrap()]);
    let body = r#"{"spec": {"name": "b", "link": "in-process", "scenarios": [{"name": "s", "duration_s": 0.2}]}}"#;
    for auth in [
        "Bearer s3cret-token",
        "bearer s3cret-token",
        "BEARER s3cret-token",
        "bEaReR  s3cret-token",
    ] {
        let (status, v) = server.request_with(
            "POST",
            "/api/campaigns",
            Some(body),
            &[&format!("Authorization: {auth}")],
        );
        assert_eq!(status, 202, "{auth}: {v}");
    }
    for auth in [
        "Basic s3cret-token",
        "Bearer s3cret-tokeN",
        "Bearers3cret-token",
    ] {
        let (status, v) = server.request_with(
            "POST",
            "/api/campaigns",
            Some(body),
            &[&format!("Authorization: {auth}")],
        );
        assert_eq!(status, 401, "{auth}: {v}");
    }
}

#[test]
fn serial_devices_are_shown_by_name_and_logged_by_path() {
    let path = "/dev/wiprig-hardening-no-such-tty";
    let cfg = temp_config(
        "h-serial",
        &format!("[[serial]]\nname = \"board\"\npath = \"{path}\"\nmax_baud = 921600\n"),
    );
    let (server, log) = Server::start_logged(
        &temp_db("h-serial"),
        &["--config", cfg.to_str().unwrap()],
        None,
    );
    // By name, and by the path itself: either way the records name the device.
    for link in ["serial:board@460800", &format!("serial:{path}@460800")] {
        let body = format!(
            r#"{{"spec": {{"name": "x", "link": "{link}", "scenarios": [{{"name": "s", "duration_s": 1}}]}}}}"#
        );
        let (status, v) = server.json("POST", "/api/campaigns", Some(&body));
        assert_eq!(status, 202, "{v}");
        let id = v["id"].as_i64().unwrap();
        let done = wait_done(&server, id);
        let run = done["runs"][0]["id"].as_i64().unwrap();
        let (_, record) = server.request("GET", &format!("/api/runs/{run}"), None);
        let (_, campaign) = server.request("GET", &format!("/api/campaigns/{id}"), None);
        let (_, list) = server.request("GET", "/api/campaigns", None);
        for text in [&record, &campaign, &list] {
            assert!(!text.contains(path), "the path is shown: {text}");
        }
        let record: serde_json::Value = serde_json::from_str(&record).unwrap();
        assert_eq!(record["run"]["link"], "serial:board@460800", "{record}");
        assert_eq!(
            record["run"]["run_spec"]["link"], "serial:board@460800",
            "{record}"
        );
        assert_eq!(record["run"]["status"], "error", "{record}");
        assert!(
            record["run"]["error"].as_str().unwrap().contains("`board`"),
            "{record}"
        );
    }
    // The operator's log has the path.
    assert!(
        log.lock()
            .unwrap()
            .iter()
            .any(|l| l.contains(path) && l.contains("board")),
        "{:?}",
        log.lock().unwrap()
    );
}

#[test]
fn live_streams_over_the_cap_are_refused() {
    let cfg = temp_config("h-live", "[limits]\nmax_live_streams = 1\n");
    let server = Server::start_with(&temp_db("h-live"), &["--config", cfg.to_str().unwrap()]);
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"spec": {"name": "rt", "link": "in-process", "timing": {"mode": "realtime"}, "scenarios": [{"name": "s", "duration_s": 3}]}}"#),
    );
    assert_eq!(status, 202, "{v}");
    let (_, campaign) = server.json("GET", &format!("/api/campaigns/{}", v["id"]), None);
    let run = campaign["runs"][0]["id"].as_i64().unwrap();
    let mut first = TcpStream::connect(&server.addr).unwrap();
    write!(
        first,
        "GET /api/runs/{run}/live HTTP/1.1\r\nHost: x\r\n\r\n"
    )
    .unwrap();
    first
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut head = [0u8; 12];
    first.read_exact(&mut head).unwrap();
    assert_eq!(&head[9..12], b"200");
    let (status, v) = server.json("GET", &format!("/api/runs/{run}/live"), None);
    assert_eq!(status, 503, "{v}");
    // The slot is given back when the viewer leaves.
    drop(first);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let (status, _, _) = server.get_raw(&format!("/api/runs/{run}"));
        assert_eq!(status, 200);
        let events = server.sse(&format!("/api/runs/{run}/live"), Duration::from_secs(10));
        if events.first().is_some_and(|(e, _)| e == "status") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the slot was not given back: {events:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}
