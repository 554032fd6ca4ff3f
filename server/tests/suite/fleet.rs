//! A fleet of real processes on one real PostgreSQL: two `wiprig serve` replicas (pure
//! coordinators, `workers = 0`) and three `wiprig agent`s. A lockstep Monte Carlo submitted
//! to one replica is spread over every agent, survives a kill -9 of an agent and of a replica,
//! and gives what a single process gives, run for run. Tags route runs; a real-time run on a
//! killed agent ends interrupted with its chunks; a viewer on the other replica sees it live;
//! and agents authenticate with their own token and report only on runs they hold.

use crate::common;

use common::postgres::PgCluster;
use common::{Server, create, outcome, temp_config, temp_db, wait_done};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const USER_TOKEN: &str = "user-secret-1";
const AGENT_TOKEN: &str = "agent-secret-1";

/// A replica's config: no workers of its own, a 1 s lease, 1 s long polls.
fn replica_config(name: &str) -> String {
    let text = format!(
        "workers = 0\ntoken = \"{USER_TOKEN}\"\nagent_token = \"{AGENT_TOKEN}\"\n\
         [fleet]\nlease_s = 1.0\npoll_s = 1.0\noffline_after_s = 3.0\n"
    );
    temp_config(name, &text).to_string_lossy().into_owned()
}

fn replica(url: &str, name: &str) -> Server {
    Server::start_with(Path::new(url), &["--config", &replica_config(name)])
}

struct Agent(Child);

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `wiprig agent` with `servers`, its stderr drained (so it never blocks on a full pipe).
fn agent(servers: &[&Server], name: &str, tags: &str) -> Agent {
    agent_with(servers, name, tags, &[])
}

fn agent_with(servers: &[&Server], name: &str, tags: &str, args: &[&str]) -> Agent {
    let urls: Vec<String> = servers
        .iter()
        .map(|s| format!("http://{}", s.addr))
        .collect();
    let mut child = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(["agent", "--server", &urls.join(",")])
        // The token from the environment (as a host keeps it out of the process list).
        .env("WIPRIG_AGENT_TOKEN", AGENT_TOKEN)
        .args(["--name", name, "--tags", tags])
        .args(args)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn wiprig agent");
    let err = child.stderr.take().unwrap();
    let tag = name.to_string();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            eprintln!("[{tag}] {line}");
        }
    });
    Agent(child)
}

fn authed(server: &Server, method: &str, path: &str, body: &str) -> (u16, serde_json::Value) {
    let auth = format!("Authorization: Bearer {USER_TOKEN}");
    let (status, text) = server.request_with(method, path, Some(body), &[&auth]);
    (status, serde_json::from_str(&text).unwrap_or_default())
}

fn submit(server: &Server, body: &str) -> i64 {
    let (status, v) = authed(server, "POST", "/api/campaigns", body);
    assert_eq!(status, 202, "{v}");
    v["id"].as_i64().unwrap()
}

fn wait_rigs(server: &Server, n: usize) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (_, v) = server.json("GET", "/api/rigs", None);
        let idle = v["rigs"].as_array().map_or(0, |r| r.len());
        if idle >= n {
            return;
        }
        assert!(Instant::now() < deadline, "agents did not register: {v}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A seeded lockstep Monte Carlo of paper-b's push: 30 runs of 2 s.
const SWEEP: &str = r#"{"spec": {"name": "fleet", "link": "in-process", "seed": 4,
    "scenarios": [{"name": "push", "duration_s": 2,
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 0.5, "duration_s": 1, "peak_n": 40}]},
      "criteria": [{"metric": "tilt_bound_held", "op": "==", "limit": 1}]}],
    "sweep": {"monte_carlo": {"runs": 30, "seed": 9, "ranges": {"push_scale": [0.5, 1.5]}}}}}"#;

#[test]
fn two_replicas_and_three_agents_run_a_sweep_as_one_process_would_through_kills() {
    let pg = PgCluster::start("fleet");
    let url = pg.url();
    let mut a = replica(&url, "fleet-a");
    let b = replica(&url, "fleet-b");
    let mut agents = vec![
        agent(&[&a, &b], "rig-1", "lab"),
        agent(&[&a, &b], "rig-2", "lab"),
        agent(&[&a, &b], "rig-3", "lab,rt"),
    ];
    wait_rigs(&b, 3);
    let id = submit(&a, SWEEP);

    // Mid-campaign: kill -9 an agent holding a run, and the replica the campaign came in on.
    // The agent is frozen first (SIGSTOP), so the run it holds is the one it dies with.
    let deadline = Instant::now() + Duration::from_secs(120);
    let rig1 = agents[0].0.id() as i32;
    let killed_run = loop {
        let (_, v) = b.json("GET", &format!("/api/campaigns/{id}"), None);
        let runs = v["runs"].as_array().cloned().unwrap_or_default();
        let done = runs.iter().filter(|r| r["status"] == "completed").count();
        let rig1_done = runs
            .iter()
            .any(|r| r["status"] == "completed" && r["rig"] == "rig-1");
        if done >= 3 && rig1_done {
            unsafe { libc::kill(rig1, libc::SIGSTOP) };
            // Whatever it had in flight lands, or never does.
            std::thread::sleep(Duration::from_millis(300));
            let (_, v) = b.json("GET", &format!("/api/campaigns/{id}"), None);
            let held = (v["runs"].as_array().unwrap().iter())
                .find(|r| r["status"] == "running" && r["rig"] == "rig-1")
                .map(|r| r["id"].as_i64().unwrap());
            if let Some(run) = held {
                break run;
            }
            unsafe { libc::kill(rig1, libc::SIGCONT) };
        }
        assert!(Instant::now() < deadline, "no moment to kill: {v}");
        std::thread::sleep(Duration::from_millis(5));
    };
    agents[0].0.kill().unwrap();
    agents[0].0.wait().unwrap();
    a.child.kill().unwrap();
    a.child.wait().unwrap();

    // The other replica carries on: the agents reconnect to it, the lapsed run goes again.
    let done = wait_done(&b, id);
    assert_eq!(done["campaign"]["status"], "completed", "{done}");
    let runs = done["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 30);
    assert!(runs.iter().all(|r| r["status"] == "completed"), "{runs:?}");
    for rig in ["rig-1", "rig-2", "rig-3"] {
        assert!(
            runs.iter().any(|r| r["rig"] == rig),
            "{rig} ran nothing: {runs:?}"
        );
    }
    let again = runs.iter().find(|r| r["id"] == killed_run).unwrap();
    assert_eq!(again["attempts"], 2, "{again}");
    assert_ne!(again["rig"], "rig-1", "{again}");

    // What a single process gives, run for run (metrics, criteria, the whole series).
    let from_fleet = outcome(&b, &done);
    let single = Server::start(&temp_db("fleet-single"));
    let sid = create(&single, SWEEP);
    let alone = wait_done(&single, sid);
    assert_eq!(from_fleet, outcome(&single, &alone));

    let (_, rigs) = b.json("GET", "/api/rigs", None);
    let rig1 = (rigs["rigs"].as_array().unwrap().iter())
        .find(|r| r["name"] == "rig-1")
        .unwrap()
        .clone();
    assert_eq!(rig1["tags"], serde_json::json!(["lab"]));
    drop(agents);
}

/// Reads SSE events from `server` for `run` until one named `want` arrives or `timeout`.
fn first_event(server: &Server, run: i64, want: &str, timeout: Duration) -> Option<Duration> {
    let mut s = TcpStream::connect(&server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    write!(
        s,
        "GET /api/runs/{run}/live HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let started = Instant::now();
    let mut seen = String::new();
    let mut buf = [0u8; 4096];
    while started.elapsed() < timeout {
        if let Ok(n) = s.read(&mut buf) {
            seen.push_str(&String::from_utf8_lossy(&buf[..n]));
            if seen.contains(&format!("event: {want}")) {
                return Some(started.elapsed());
            }
        }
    }
    None
}

#[test]
fn tags_route_runs_real_time_runs_on_a_dead_agent_end_interrupted_and_agents_need_their_token() {
    let pg = PgCluster::start("fleet-rt");
    let url = pg.url();
    let a = replica(&url, "fleet-rt-a");
    let b = replica(&url, "fleet-rt-b");
    let plain = agent(&[&a], "plain", "lab");
    let mut rt = agent(&[&a], "timer", "lab,rt");
    // A host with a serial device (one that is not plugged in: the run errors opening it,
    // where the routing is what is tested).
    let board_config = temp_config(
        "fleet-board",
        "[[serial]]\nname = \"board\"\npath = \"/dev/wiprig-fleet-no-such-tty\"\n",
    );
    let board = agent_with(
        &[&b],
        "board-host",
        "lab",
        &["--config", board_config.to_str().unwrap()],
    );
    wait_rigs(&b, 3);

    // `serial:NAME` goes to the agent that has device NAME; a name no rig has is a 400.
    let serial = submit(
        &a,
        r#"{"spec": {"name": "board", "link": "serial:board@460800",
            "scenarios": [{"name": "stand", "duration_s": 1}]}}"#,
    );
    let done = wait_done(&b, serial);
    assert_eq!(done["runs"][0]["rig"], "board-host", "{done}");
    assert!(
        done["runs"][0]["error"]
            .as_str()
            .unwrap_or_default()
            .contains("board"),
        "{done}"
    );
    let (status, v) = authed(
        &a,
        "POST",
        "/api/campaigns",
        r#"{"spec": {"name": "ghost", "link": "serial:ghost@460800",
            "scenarios": [{"name": "stand", "duration_s": 1}]}}"#,
    );
    assert_eq!(
        (status, v["error"]["field"].as_str()),
        (400, Some("link")),
        "{v}"
    );

    // Security: the agent routes take the agent token only; a report needs the lease.
    let register = r#"{"name": "intruder", "tags": [], "devices": [], "links": [], "firmwares": [], "host": null, "version": "0.1.0"}"#;
    for token in ["wrong-token-123", USER_TOKEN] {
        let auth = format!("Authorization: Bearer {token}");
        let (status, _) = a.request_with("POST", "/api/agent/register", Some(register), &[&auth]);
        assert_eq!(status, 401, "{token}");
    }
    let auth = format!("Authorization: Bearer {AGENT_TOKEN}");
    let (status, reg) = a.request_with("POST", "/api/agent/register", Some(register), &[&auth]);
    assert_eq!(status, 200, "{reg}");
    assert!(!reg.contains(USER_TOKEN), "agents never see the user token");
    let reg: serde_json::Value = serde_json::from_str(&reg).unwrap();
    let who = [
        auth.as_str(),
        "X-Wiprig-Agent: intruder",
        &format!("X-Wiprig-Session: {}", reg["session"].as_str().unwrap()),
    ];

    // A tag no rig has: the campaign waits and says why.
    let nobody = submit(
        &a,
        r#"{"spec": {"name": "gpu", "link": "in-process", "requires": ["gpu"],
            "scenarios": [{"name": "stand", "duration_s": 0.5}]}}"#,
    );
    // A real-time run that only `timer` may take, long enough to store a chunk (8192 samples).
    let rt_id = submit(
        &a,
        r#"{"spec": {"name": "rt", "link": "in-process", "requires": ["rt"],
            "timing": {"mode": "realtime", "rate_hz": 1000},
            "scenarios": [{"name": "stand", "duration_s": 30}]}}"#,
    );
    let run = common::wait_running_run(&b, rt_id);
    let (_, v) = b.json("GET", &format!("/api/runs/{run}"), None);
    assert_eq!(v["run"]["rig"], "timer", "{v}");
    // Its rows reach a viewer on the other replica (the agent reports to `a`).
    let first = first_event(&b, run, "samples", Duration::from_secs(3));
    assert!(
        first.is_some_and(|d| d < Duration::from_secs(1)),
        "{first:?}"
    );

    // An agent that does not hold the run may not report on it.
    let (status, body) = a.request_with(
        "POST",
        &format!("/api/agent/runs/{run}/renew"),
        Some(""),
        &who,
    );
    assert_eq!(status, 403, "{body}");

    let (_, waiting) = b.json("GET", &format!("/api/campaigns/{nobody}"), None);
    assert_eq!(waiting["runs"][0]["status"], "queued", "{waiting}");
    let why = waiting["waiting"][0].as_str().unwrap_or_default();
    assert!(why.contains("gpu"), "{waiting}");

    // Kill the real-time agent once a chunk is stored: interrupted, the chunk kept.
    let deadline = Instant::now() + Duration::from_secs(40);
    while common::stored_samples(&b, run) == 0 {
        assert!(Instant::now() < deadline, "no chunk stored");
        std::thread::sleep(Duration::from_millis(200));
    }
    rt.0.kill().unwrap();
    rt.0.wait().unwrap();
    let v = common::wait_run_stopped(&b, run, Duration::from_secs(15));
    assert_eq!(v["run"]["status"], "interrupted", "{v}");
    assert!(common::stored_samples(&b, run) >= 8192);
    // Cancel reaches a real-time run on an agent: it stops at the agent's next renewal,
    // interrupted with its data so far, and the campaign ends cancelled.
    let stopped = submit(
        &a,
        r#"{"spec": {"name": "rt-cancel", "link": "in-process", "requires": ["lab"],
            "timing": {"mode": "realtime", "rate_hz": 1000},
            "scenarios": [{"name": "stand", "duration_s": 30}]}}"#,
    );
    let victim = common::wait_running_run(&b, stopped);
    std::thread::sleep(Duration::from_millis(500));
    let (status, v) = authed(&b, "POST", &format!("/api/campaigns/{stopped}/cancel"), "");
    assert_eq!(status, 202, "{v}");
    // Cancel reached the run when it stops.
    let v = common::wait_run_stopped(&b, victim, Duration::from_secs(10));
    assert_eq!(v["run"]["status"], "interrupted", "{v}");
    assert!(
        v["run"]["error"]
            .as_str()
            .unwrap_or_default()
            .contains("cancelled"),
        "{v}"
    );
    let (_, c) = b.json("GET", &format!("/api/campaigns/{stopped}"), None);
    assert_eq!(c["campaign"]["status"], "cancelled", "{c}");

    // The untagged-enough agent never took either campaign's runs.
    let (_, v) = b.json("GET", &format!("/api/campaigns/{nobody}"), None);
    assert_eq!(v["runs"][0]["status"], "queued", "{v}");
    let (_, rigs) = b.json("GET", "/api/rigs", None);
    assert!(
        rigs["rigs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["name"] == "plain" && r["state"] == "idle"),
        "{rigs}"
    );
    drop((plain, board));
}
