//! `wiprig check-host` as a user runs it: every field of the JSON report present (null only
//! where this machine lacks the file), and a verdict that follows from the report's own
//! per-rate figures and budget.

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};
use wiprig_server::rig::host::HostReport;

fn wiprig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(args)
        .output()
        .expect("spawn wiprig")
}

fn check_json(args: &[&str]) -> Value {
    let out = wiprig(args);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON document");
    // The library type reads it back: what the server will store with a run.
    let _: HostReport = serde_json::from_value(v.clone()).expect("a HostReport");
    v
}

/// `obj` has exactly `keys`; those in `nullable` may be null, the others may not.
fn fields(obj: &Value, keys: &[&str], nullable: &[&str], what: &str) {
    let map = obj
        .as_object()
        .unwrap_or_else(|| panic!("{what} is no object"));
    let mut have: Vec<&str> = map.keys().map(String::as_str).collect();
    let mut want = keys.to_vec();
    have.sort_unstable();
    want.sort_unstable();
    assert_eq!(have, want, "{what}: fields");
    for k in keys {
        if !nullable.contains(k) {
            assert!(!map[*k].is_null(), "{what}.{k} is null");
        }
    }
}

/// A null fact is allowed only when the file it comes from cannot be read here, and it has
/// its reason in `null_reasons`.
fn null_only_if_absent(facts: &Value, field: &str, path: &str) {
    if facts[field].is_null() {
        assert!(
            std::fs::read_to_string(path).is_err(),
            "{field} is null but {path} reads"
        );
        assert!(
            facts["null_reasons"][field].is_string(),
            "{field} is null without a reason"
        );
    }
}

fn check_facts(f: &Value) {
    fields(
        f,
        &[
            "kernel_release",
            "kernel_version",
            "preempt_rt",
            "cpus",
            "loop_cpu",
            "isolated_cpus",
            "nohz_full_cpus",
            "cmdline_rt_params",
            "loop_cpu_isolated",
            "loop_cpu_nohz_full",
            "cpufreq_governor",
            "cpuidle_driver",
            "rights",
            "null_reasons",
        ],
        &[
            "loop_cpu",
            "isolated_cpus",
            "nohz_full_cpus",
            "cmdline_rt_params",
            "loop_cpu_isolated",
            "loop_cpu_nohz_full",
            "cpufreq_governor",
            "cpuidle_driver",
        ],
        "facts",
    );
    let single_core = f["cpus"] == 1;
    assert_eq!(f["loop_cpu"].is_null(), single_core);
    let cpu = f["loop_cpu"].as_u64().unwrap_or(0);
    null_only_if_absent(f, "isolated_cpus", "/sys/devices/system/cpu/isolated");
    null_only_if_absent(f, "nohz_full_cpus", "/sys/devices/system/cpu/nohz_full");
    null_only_if_absent(f, "cmdline_rt_params", "/proc/cmdline");
    let governor = format!("/sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor");
    null_only_if_absent(f, "cpufreq_governor", &governor);
    let idle = "/sys/devices/system/cpu/cpuidle/current_driver";
    null_only_if_absent(f, "cpuidle_driver", idle);
    for (derived, list) in [
        ("loop_cpu_isolated", "isolated_cpus"),
        ("loop_cpu_nohz_full", "nohz_full_cpus"),
    ] {
        assert_eq!(
            f[derived].is_null(),
            f[list].is_null() || single_core,
            "{derived}"
        );
    }
    let version = f["kernel_version"].as_str().unwrap();
    let rt_flag = std::fs::read_to_string("/sys/kernel/realtime").is_ok_and(|s| s.trim() == "1");
    assert_eq!(
        f["preempt_rt"].as_bool().unwrap(),
        rt_flag || version.contains("PREEMPT_RT")
    );

    let r = &f["rights"];
    fields(
        r,
        &[
            "how",
            "sched_fifo",
            "memory_locked",
            "cpu_latency_held",
            "cpu_latency_us",
            "pinned_cpu",
        ],
        &["cpu_latency_us", "pinned_cpu"],
        "rights",
    );
    // Claimed by the timer's threads, so known.
    assert_eq!(r["how"], "claimed");
    assert_eq!(
        r["cpu_latency_us"].is_null(),
        r["cpu_latency_held"] == false
    );
    if r["cpu_latency_held"] == false {
        let writable = std::fs::File::options()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .is_ok();
        assert!(
            !writable,
            "/dev/cpu_dma_latency is writable but was not held"
        );
    }
    assert_eq!(r["pinned_cpu"].is_null(), single_core);
    // Every null, and only the nulls, explained.
    let mut nulls: Vec<String> = f
        .as_object()
        .unwrap()
        .iter()
        .filter(|(_, x)| x.is_null())
        .map(|(k, _)| k.clone())
        .collect();
    nulls.extend(
        r.as_object()
            .unwrap()
            .iter()
            .filter(|(_, x)| x.is_null())
            .map(|(k, _)| format!("rights.{k}")),
    );
    nulls.sort();
    let reasons: Vec<String> = f["null_reasons"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    assert_eq!(nulls, reasons);
}

/// Whether one rate's figures are within the budget, from the JSON alone.
fn holds(rate: &Value, budget: &Value) -> bool {
    let n = rate["samples"].as_u64().unwrap();
    let late_max = rate["late_max_us"].as_f64().unwrap();
    let overruns = rate["overruns"].as_u64().unwrap() as f64;
    n > 0
        && late_max <= budget["max_stall_ms"].as_f64().unwrap() * 1e3
        && overruns <= budget["max_overrun_rate"].as_f64().unwrap() * n as f64
}

/// The whole report: its fields, and the verdict recomputed from its own figures.
fn check_report(v: &Value, seconds: f64, rates: &[u32]) {
    fields(
        v,
        &[
            "facts",
            "seconds_per_rate",
            "steal_cpu",
            "steal_ms",
            "budget",
            "rates",
            "verdict",
        ],
        &["steal_ms"],
        "report",
    );
    check_facts(&v["facts"]);
    assert_eq!(v["seconds_per_rate"].as_f64(), Some(seconds));
    let stat = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let steal_known = stat
        .lines()
        .find(|l| l.starts_with(&format!("cpu{} ", v["steal_cpu"])))
        .is_some_and(|l| l.split_whitespace().count() > 8);
    assert_eq!(v["steal_ms"].is_null(), !steal_known);

    let b = &v["budget"];
    let budget_keys = [
        "plant",
        "unstable_pole",
        "max_tilt_mode_growth",
        "max_stall_ms",
        "max_overrun_rate",
    ];
    fields(b, &budget_keys, &[], "budget");
    // The stall budget is the one the unstable pole gives (rig::budget).
    let lambda = b["unstable_pole"].as_f64().unwrap();
    let growth = b["max_tilt_mode_growth"].as_f64().unwrap();
    let stall_ms = b["max_stall_ms"].as_f64().unwrap();
    assert!(((1.0 + growth).ln() / lambda * 1e3 - stall_ms).abs() < 1e-9);
    assert!((lambda - 3.318).abs() < 1e-3, "{lambda}");

    let figures = v["rates"].as_array().unwrap();
    let got: Vec<u64> = figures
        .iter()
        .map(|f| f["rate_hz"].as_u64().unwrap())
        .collect();
    let want: Vec<u64> = rates.iter().map(|&r| u64::from(r)).collect();
    assert_eq!(got, want, "rates, lowest first");
    for f in figures {
        let rate_keys = [
            "rate_hz",
            "period_us",
            "seconds",
            "samples",
            "late_p50_us",
            "late_p99_us",
            "late_max_us",
            "overruns",
            "overrun_rate",
            "steal_ms",
            "held",
            "breach",
        ];
        let nullable: &[&str] = if steal_known {
            &["breach"]
        } else {
            &["breach", "steal_ms"]
        };
        fields(f, &rate_keys, nullable, "rate");
        let hz = f["rate_hz"].as_f64().unwrap();
        let n = f["samples"].as_u64().unwrap();
        assert_eq!(n, (seconds * hz).floor() as u64, "samples at {hz} Hz");
        let (p50, p99, max) = (
            f["late_p50_us"].as_f64().unwrap(),
            f["late_p99_us"].as_f64().unwrap(),
            f["late_max_us"].as_f64().unwrap(),
        );
        assert!(0.0 <= p50 && p50 <= p99 && p99 <= max, "{f}");
        let overruns = f["overruns"].as_u64().unwrap();
        assert!((f["overrun_rate"].as_f64().unwrap() - overruns as f64 / n as f64).abs() < 1e-12);
        // A wake a whole period late is an overrun: none without a max that late.
        assert!(overruns == 0 || max >= 1e6 / hz, "{f}");
        let held = holds(f, b);
        assert_eq!(f["held"].as_bool(), Some(held), "{f}");
        assert_eq!(f["breach"].is_null(), held, "{f}");
    }

    // The verdict: the highest rate that held with every lower one.
    let expected = figures
        .iter()
        .take_while(|f| holds(f, b))
        .last()
        .map(|f| f["rate_hz"].clone())
        .unwrap_or(Value::Null);
    let verdict = &v["verdict"];
    fields(
        verdict,
        &["max_rate_hz", "reason"],
        &["max_rate_hz"],
        "verdict",
    );
    assert_eq!(verdict["max_rate_hz"], expected, "{v}");
    let reason = verdict["reason"].as_str().unwrap();
    if expected.is_null() {
        assert!(reason.starts_with("no rate held"), "{reason}");
    }
}

#[test]
fn the_report_has_every_field_and_its_verdict_follows_from_its_figures() {
    // One test, run in turn: two checks at once would share the loop's core and measure each
    // other.
    let one = check_json(&[
        "check-host",
        "--seconds",
        "1",
        "--rate-hz",
        "1000",
        "--json",
    ]);
    check_report(&one, 1.0, &[1000]);
    let all = check_json(&["check-host", "--seconds", "0.5", "--json"]);
    check_report(&all, 0.5, &[1000, 2000, 5000, 10_000]);

    // The table, for people: the verdict and unknowns spelled out.
    let out = wiprig(&["check-host", "--seconds", "0.2", "--rate-hz", "2000"]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("verdict: "), "{text}");
    assert!(text.contains("2000"), "{text}");
    if !Path::new("/sys/devices/system/cpu/nohz_full").exists() {
        assert!(text.contains("unknown"), "{text}");
    }
}

#[test]
fn bad_arguments_exit_2_naming_the_option() {
    for bad in ["0", "-1", "60.5", "abc", "nan"] {
        let out = wiprig(&["check-host", "--seconds", bad, "--json"]);
        assert_eq!(out.status.code(), Some(2), "--seconds {bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--seconds"), "{err}");
        assert!(out.stdout.is_empty());
    }
    for bad in ["0", "10001", "-5"] {
        let out = wiprig(&["check-host", "--rate-hz", bad]);
        assert_eq!(out.status.code(), Some(2), "--rate-hz {bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--rate-hz"));
    }
    let help = wiprig(&["check-host", "--help"]);
    assert_eq!(help.status.code(), Some(0));
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(
        text.contains("Exit codes: 0") && text.contains("2 an error"),
        "{text}"
    );
}

use crate::common;

#[test]
fn the_server_checks_its_host_at_start_and_health_shows_the_report() {
    let dir = common::TempDir::new("health-host");
    // The harness turns the check off; a later flag turns it on again.
    let server = common::Server::start_with(&dir.0.join("wiprig.db"), &["--host-check-s", "0.1"]);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let host = loop {
        let (status, v) = server.json("GET", "/api/health", None);
        assert_eq!(status, 200, "{v}");
        match v["host"]["status"].as_str() {
            Some("done") => break v["host"].clone(),
            Some("checking") => {}
            other => panic!("host check {other:?}: {v}"),
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the check never ended: {v}"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    let rates: Vec<u64> = host["rates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["rate_hz"].as_u64().unwrap())
        .collect();
    assert_eq!(rates, [1000, 2000, 5000, 10000], "{host}");
    assert!(host["verdict"]["reason"].is_string(), "{host}");
    assert!(host["facts"]["rights"]["sched_fifo"].is_boolean(), "{host}");
    // No run started while the check had the rig: a campaign submitted now runs.
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"spec": {"name": "after", "link": "in-process", "scenarios": [{"name": "s", "duration_s": 0.5}]}}"#),
    );
    assert_eq!(status, 202, "{v}");
    common::wait_done(&server, v["id"].as_i64().unwrap());
}
