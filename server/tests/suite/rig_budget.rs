//! Real-time runs judge the rig's own timing before the DUT: a stall over the budget makes the
//! run `invalid` (named, exit 3), and what the emulator does with a stall is physical: the
//! plant integrates the elapsed time with the held command, and the DUT gets one current frame,
//! never a burst of stale ones.

use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use wiprig_plant_emulator::{Input, Params, Plant, PlantConfig, PlantState, Push};
use wiprig_protocol::Frame;
use wiprig_server::rig::campaign::{CollectedRun, open_link};
use wiprig_server::rig::link::{Link, LinkError, SerialDevices};
use wiprig_server::rig::lockstep::RunVerdict;
use wiprig_server::rig::sink::SeriesCollector;
use wiprig_server::rig::spec::CampaignSpec;

fn realtime_spec(duration_s: f64, timing_extra: &str) -> String {
    format!(
        r#"{{"name": "budget", "link": "in-process",
            "timing": {{"mode": "realtime"{timing_extra}}},
            "scenarios": [{{"name": "stand", "duration_s": {duration_s}}}]}}"#
    )
}

fn temp_file(name: &str, text: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("wiprig-budget-{}-{name}", std::process::id()));
    std::fs::write(&path, text).unwrap();
    path
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// `wiprig run` of `spec`, frozen from outside with SIGSTOP for `freeze` after `at`; its exit
/// code and its JSON report's one run.
fn run_cli(
    name: &str,
    spec: &str,
    freeze: Option<(Duration, Duration)>,
) -> (i32, serde_json::Value) {
    let file = temp_file(&format!("{name}.json"), spec);
    let report = std::env::temp_dir().join(format!(
        "wiprig-budget-{}-{name}.out.json",
        std::process::id()
    ));
    let mut child = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .arg("run")
        .arg(&file)
        .arg("--json")
        .arg(&report)
        .spawn()
        .unwrap();
    if let Some((at, length)) = freeze {
        std::thread::sleep(at);
        signal(child.id(), "-STOP");
        std::thread::sleep(length);
        signal(child.id(), "-CONT");
    }
    let code = child.wait().unwrap().code().expect("exited, not killed");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    (code, v["runs"][0].clone())
}

#[test]
fn a_rig_frozen_from_outside_makes_the_run_invalid_naming_the_stall_and_exits_3() {
    let spec = realtime_spec(4.0, "");
    let (code, run) = run_cli(
        "frozen",
        &spec,
        Some((Duration::from_millis(2000), Duration::from_millis(150))),
    );
    assert_eq!(code, 3, "{run}");
    assert_eq!(run["verdict"], "invalid", "{run}");
    let why = run["invalid"].as_str().unwrap();
    assert!(
        why.starts_with("the rig's loop woke ")
            && why.contains(" ms late at t = ")
            && why.contains("(budget 20.4 ms)"),
        "{why}"
    );
    // The stall is recorded with its time and length; the DUT's metrics are still there.
    let worst = run["budget"]["stalls"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["late_ms"].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert!(worst >= 140.0, "{worst}");
    assert!(run["metrics"]["max_tilt_deg"].is_number(), "{run}");
}

#[test]
fn the_same_run_without_a_freeze_is_judged() {
    let (code, run) = run_cli("quiet", &realtime_spec(2.0, ""), None);
    // On a quiet host it passes; a host stall over the budget may make it invalid, naming the
    // stall: never a failure the rig caused.
    match code {
        0 => assert_eq!(run["verdict"], "pass", "{run}"),
        3 => {
            assert_eq!(run["verdict"], "invalid", "{run}");
            assert!(run["invalid"].as_str().unwrap().contains("ms late at t ="));
            eprintln!("note: the host stalled: {}", run["invalid"]);
        }
        other => panic!("exit {other}: {run}"),
    }
}

#[test]
fn on_budget_abort_stops_the_run_at_once_and_continue_judges_it_anyway() {
    // A stall budget below what any host gives (1 ns) breaks at the first late wake.
    let (code, run) = run_cli(
        "abort",
        &realtime_spec(3.0, r#", "max_stall_ms": 0.000001, "on_budget": "abort""#),
        None,
    );
    assert_eq!(code, 3, "{run}");
    assert_eq!(run["end"]["status"], "interrupted", "{run}");
    assert!(
        run["end"]["reason"]
            .as_str()
            .unwrap()
            .starts_with("aborted: the rig broke its timing budget")
    );
    assert!(run["end"]["at_s"].as_f64().unwrap() < 2.9, "{run}");
    let (code, run) = run_cli(
        "continue",
        &realtime_spec(
            1.0,
            r#", "max_stall_ms": 0.000001, "on_budget": "continue""#,
        ),
        None,
    );
    assert_eq!(code, 0, "{run}");
    assert_eq!(run["verdict"], "pass", "{run}");
    assert!(
        run["budget"]["breach"].is_object(),
        "the breach is still recorded: {run}"
    );
}

/// The in-process link, but the rig's loop thread is held up `stall` in the first send after
/// `after` (a real stall of the loop: it sleeps in a call, as when the host preempts it). Every
/// send's wall time is kept.
struct StallingLink {
    inner: Box<dyn Link>,
    first: Option<Instant>,
    after: Duration,
    stall: Duration,
    stalled: bool,
    sends: Arc<Mutex<Vec<Instant>>>,
}

impl Link for StallingLink {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        let now = Instant::now();
        let first = *self.first.get_or_insert(now);
        if !self.stalled && now.duration_since(first) >= self.after {
            self.stalled = true;
            std::thread::sleep(self.stall);
        }
        self.sends.lock().unwrap().push(Instant::now());
        self.inner.send(frame)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        self.inner.recv(timeout)
    }

    fn set_time_us(&mut self, now_us: u64) {
        self.inner.set_time_us(now_us)
    }
}

fn stalled_run(stall: Duration) -> (CollectedRun, Vec<Instant>) {
    let spec = CampaignSpec::from_json(&realtime_spec(2.5, "")).unwrap();
    let sends = Arc::new(Mutex::new(Vec::new()));
    let mut link = StallingLink {
        inner: open_link(&spec.link, "rust", &SerialDevices::Paths).unwrap(),
        first: None,
        after: Duration::from_millis(1000),
        stall,
        stalled: false,
        sends: sends.clone(),
    };
    let mut sink = SeriesCollector::default();
    let result = wiprig_server::rig::realtime::run(&spec, 0, &mut link, &mut sink).unwrap();
    let sends = sends.lock().unwrap().clone();
    let series = sink.series();
    (CollectedRun { result, series }, sends)
}

#[test]
fn after_a_stall_the_plant_has_integrated_the_elapsed_time_with_the_held_command_and_no_burst_follows()
 {
    let (r, sends) = stalled_run(Duration::from_millis(120));
    assert_eq!(r.verdict(), RunVerdict::Invalid, "{:?}", r.invalid);
    let budget = r.budget.as_ref().unwrap();
    let stall = budget
        .stalls
        .iter()
        .max_by(|a, b| a.late_ms.total_cmp(&b.late_ms))
        .unwrap();
    assert!(stall.late_ms >= 115.0 && stall.missed >= 115, "{stall:?}");

    // No burst: the frames sent in the 20 ms after the stall are about 20, not the ~120
    // periods the stall swallowed sent back to back.
    let resumed = sends
        .windows(2)
        .position(|w| w[1].duration_since(w[0]) >= Duration::from_millis(100))
        .expect("the stall shows between two sends")
        + 1;
    let t0 = sends[resumed];
    let burst = sends[resumed..]
        .iter()
        .take_while(|t| t.duration_since(t0) < Duration::from_millis(20))
        .count();
    assert!(
        burst <= 25,
        "{burst} frames within 20 ms of the stall's end"
    );

    // The plant went through the stall's periods with the command held: one voltage all along,
    // and the state at the end is what integrating the whole elapsed time at once gives (RK4
    // with 400 steps over the stall, against the rig's one step per period).
    let col = |name: &str| r.series.channel(name).unwrap();
    let t = col("t");
    let dt = 1e-3;
    let k0 = t
        .iter()
        .position(|&x| (x - stall.at_s).abs() < dt / 2.0)
        .unwrap();
    let k1 = k0 + stall.missed as usize;
    let v = col("voltage");
    assert!(v[k0..k1].iter().all(|&x| x == v[k0]), "{:?}", &v[k0..k1]);
    let mut state = PlantState {
        phi: col("phi")[k0],
        phi_dot: col("phi_dot")[k0],
        theta: col("theta")[k0],
        theta_dot: col("theta_dot")[k0],
        ..PlantState::default()
    };
    let plant = Plant::new(PlantConfig {
        substeps: 400,
        ..PlantConfig::new(Params::reference())
    });
    let input = Input {
        voltage_v: [v[k0], v[k0]],
        push: Push::default(),
        amplifier_enabled: true,
    };
    plant
        .step(&mut state, stall.missed as f64 * dt, &input)
        .unwrap();
    for (name, got) in [
        ("phi", state.phi),
        ("phi_dot", state.phi_dot),
        ("theta", state.theta),
        ("theta_dot", state.theta_dot),
    ] {
        let want = col(name)[k1];
        assert!(
            (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
            "{name}: integrated {got}, rig {want}"
        );
    }
}

use crate::common;

#[test]
fn the_server_stores_an_invalid_run_counts_it_apart_and_compare_leaves_it_out() {
    let dir = common::TempDir::new("invalid");
    let server = common::Server::start(&dir.0.join("wiprig.db"));
    // Any lateness over 1 ns breaks this budget: the run is invalid on every host.
    let spec = realtime_spec(1.0, r#", "max_stall_ms": 0.000001"#);
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(&format!(r#"{{"spec": {spec}}}"#)),
    );
    assert_eq!(status, 202, "{v}");
    let done = common::wait_done(&server, v["id"].as_i64().unwrap());
    let c = &done["campaign"];
    assert_eq!(
        (
            &c["runs_invalid"],
            &c["runs_passed"],
            &c["runs_failed"],
            &c["runs_errored"]
        ),
        (&1.into(), &0.into(), &0.into(), &0.into()),
        "{done}"
    );
    let entry = &done["runs"][0];
    assert_eq!(entry["verdict"], "invalid", "{entry}");
    assert!(
        entry["invalid"].as_str().unwrap().contains("late at t ="),
        "{entry}"
    );
    let id = entry["id"].as_i64().unwrap();
    let (_, run) = server.json("GET", &format!("/api/runs/{id}"), None);
    assert_eq!(run["run"]["verdict"], "invalid", "{run}");
    assert_eq!(run["run"]["passed"], serde_json::Value::Null, "{run}");
    assert!(run["run"]["budget"]["breach"]["kind"] == "stall", "{run}");
    // The DUT's metrics are still there, and the host facts the run ran under.
    assert!(run["run"]["metrics"]["max_tilt_deg"].is_number(), "{run}");
    assert!(
        run["run"]["host"]["rights"]["sched_fifo"].is_boolean(),
        "{run}"
    );
    assert!(run["run"]["host"]["cpus"].as_u64().unwrap() >= 1, "{run}");
    let (status, cmp) = server.json("GET", &format!("/api/compare?a=run:{id}&b=run:{id}"), None);
    assert_eq!(status, 200, "{cmp}");
    assert_eq!(cmp["pairs"].as_array().unwrap().len(), 0, "{cmp}");
    assert_eq!(cmp["excluded"].as_array().unwrap().len(), 2, "{cmp}");
    assert!(
        cmp["excluded"][0]["reason"]
            .as_str()
            .unwrap()
            .starts_with("invalid: ")
    );
}

#[test]
fn in_junit_an_invalid_run_is_an_error_never_a_failure() {
    let spec = realtime_spec(1.0, r#", "max_stall_ms": 0.000001"#).replace(
        r#""duration_s": 1}"#,
        r#""duration_s": 1, "criteria": [{"metric": "max_tilt_deg", "op": "<", "limit": 20}]}"#,
    );
    let file = temp_file("junit.json", &spec);
    let xml = std::env::temp_dir().join(format!("wiprig-budget-{}-junit.xml", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .arg("run")
        .arg(&file)
        .arg("--junit")
        .arg(&xml)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let xml = std::fs::read_to_string(&xml).unwrap();
    assert!(
        xml.contains(r#"failures="0" errors="1" skipped="1""#),
        "{xml}"
    );
    assert!(
        xml.contains(
            r#"<error type="invalid" message="invalid, the DUT was not judged: the rig&apos;s loop"#
        ) || xml.contains(
            r#"<error type="invalid" message="invalid, the DUT was not judged: the rig's loop"#
        ),
        "{xml}"
    );
    assert!(!xml.contains("<failure"), "{xml}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("INVALID"));
}
