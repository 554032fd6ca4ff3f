//! The `wiprig` binary as a user runs it: outputs, exit codes and error messages.

use std::process::{Command, Output};

use crate::common;

fn wiprig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(args)
        .output()
        .expect("spawn wiprig")
}

fn temp_file(name: &str, contents: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("wiprig-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

#[test]
fn model_prints_the_reference_linearization_as_json() {
    let out = wiprig(&["model", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["A"][1][2].as_f64().unwrap() + 24.13).abs() < 0.01);
    assert!((v["B"][1].as_f64().unwrap() - 34.575).abs() < 0.01);
    assert!((v["W"][3].as_f64().unwrap() + 0.1465).abs() < 1e-4);
    let poles = v["open_loop_poles"].as_array().unwrap();
    assert_eq!(poles.len(), 4);
    assert!((poles[0]["re"].as_f64().unwrap() - 3.32).abs() < 0.01);
    assert_eq!(v["params"]["M"], 25.0);
}

#[test]
fn model_with_a_params_file_uses_it_and_bad_files_exit_2_naming_the_key() {
    let good = temp_file("heavy.toml", "base = \"reference\"\nupper_weight_kg = 10\n");
    let out = wiprig(&["model", "--json", "--params", good.to_str().unwrap()]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["params"]["M"], 30.0);

    let bad = temp_file("bad.json", r#"{"base": "reference", "R_m": -1}"#);
    let out = wiprig(&["model", "--params", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("R_m") && err.contains("greater than zero"),
        "{err}"
    );

    let out = wiprig(&["model", "--params", "/nonexistent/params.json"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn simulate_csv_has_a_header_and_one_row_per_sample() {
    let out = wiprig(&[
        "simulate",
        "--csv",
        "--duration",
        "0.1",
        "--dt",
        "0.001",
        "--x0",
        "0,0,0.01,0",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,phi,phi_dot,theta,theta_dot,fd,voltage")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 101);
    assert_eq!(rows[0][3], 0.01);
    assert!(rows[100][3] > 0.01, "open loop: the tilt grows");
    assert!((rows[100][0] - 0.1).abs() < 1e-12);
}

#[test]
fn simulate_json_applies_a_disturbance_script_and_a_voltage_profile() {
    let script = temp_file(
        "push.json",
        r#"{"segments": [{"type": "half_sine", "start_s": 0.0, "duration_s": 0.2, "peak_n": 50}]}"#,
    );
    let volts = temp_file("v.csv", "t_s,voltage_v\n0,0\n0.05,30\n");
    let out = wiprig(&[
        "simulate",
        "--json",
        "--duration",
        "0.2",
        "--dt",
        "0.001",
        "--disturbance",
        script.to_str().unwrap(),
        "--voltage-csv",
        volts.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let fd = v["fd"].as_array().unwrap();
    assert!(
        (fd[100].as_f64().unwrap() - 50.0).abs() < 1e-9,
        "peak at the middle"
    );
    let volts = v["voltage"].as_array().unwrap();
    assert_eq!(volts[10], 0.0);
    assert_eq!(volts[60], 24.0, "30 V is saturated at V_max");
}

#[test]
fn simulate_rejects_bad_options_with_exit_2() {
    for args in [
        &["simulate", "--csv", "--duration", "-1"][..],
        &["simulate", "--csv", "--duration", "1", "--dt", "0"],
        &["simulate", "--csv", "--duration", "1", "--x0", "1,2,3"],
        &["simulate", "--csv", "--duration", "1", "--x0", "a,0,0,0"],
        &["simulate", "--duration", "1"],
        &["simulate", "--csv"],
    ] {
        let out = wiprig(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(!out.stderr.is_empty(), "{args:?} must say why");
    }
    let script = temp_file("bad-push.json", r#"[{"type": "shove", "start_s": 0}]"#);
    let out = wiprig(&[
        "simulate",
        "--csv",
        "--duration",
        "1",
        "--disturbance",
        script.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("shove"));
}

#[test]
fn serve_answers_health_over_real_http() {
    let dir = common::TempDir::new("cli-serve");
    let server = common::Server::start(&dir.0.join("wiprig.db"));
    let (status, health) = server.request("GET", "/api/health", None);
    assert!(
        status == 200 && health.contains("\"ok\""),
        "{status} {health}"
    );
    let (status, model) = server.request("GET", "/api/model", None);
    assert!(
        status == 200 && model.contains("open_loop_poles"),
        "{status} {model}"
    );
}

#[test]
fn design_prints_gains_poles_residual_and_observer() {
    let out = wiprig(&[
        "design",
        "--json",
        "--rate-hz",
        "500",
        "--observer-gain",
        "min-norm",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["K"].as_array().unwrap().len(), 4);
    assert_eq!(v["K_d"].as_array().unwrap().len(), 4);
    assert!(v["residual"].as_f64().unwrap() < 1e-9);
    let poles = v["closed_loop_poles"].as_array().unwrap();
    assert!(
        poles.iter().all(|p| p["re"].as_f64().unwrap() < 0.0),
        "stable: {poles:?}"
    );
    let discrete = v["discrete_closed_loop_poles"].as_array().unwrap();
    assert!(discrete.iter().all(|p| p["abs"].as_f64().unwrap() < 1.0));
    assert_eq!(v["observer"]["choice"], "min-norm");
    assert_eq!(v["spec"]["rate_hz"], 500.0);
}

#[test]
fn design_emits_a_c_header_that_gcc_compiles() {
    let out = wiprig(&["design", "--emit", "c-header"]);
    assert!(out.status.success());
    let header = temp_file("wiprig_design.h", &String::from_utf8(out.stdout).unwrap());
    let main = temp_file(
        "use_header.c",
        "#include \"wiprig_design.h\"\nint main(void) { return WIPRIG_DESIGN_RATE_HZ == 1000L ? 0 : 1; }\n",
    );
    let exe = header.with_file_name("use_header");
    let Ok(status) = Command::new("gcc")
        .args(["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-o"])
        .arg(&exe)
        .arg(&main)
        .status()
    else {
        eprintln!("note: gcc not available; header compile check skipped");
        return;
    };
    assert!(status.success(), "gcc rejected the generated header");
    assert!(Command::new(&exe).status().unwrap().success());
}

#[test]
fn design_refuses_bad_specs_with_exit_2() {
    for args in [
        &["design", "--rate-hz=-5"][..],
        &["design", "--r", "0"],
        &["design", "--observer-pole", "0"],
    ] {
        let out = wiprig(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(!out.stderr.is_empty());
    }
}

const FAILING_CAMPAIGN: &str = r#"{
  "name": "strict",
  "link": "in-process",
  "scenarios": [{
    "name": "push",
    "duration_s": 3.0,
    "disturbance": [{"type": "half_sine", "start_s": 0.5, "duration_s": 1.0, "peak_n": 30}],
    "criteria": [
      {"metric": "max_tilt_deg", "op": "<", "limit": 0.5},
      {"metric": "fell", "op": "==", "limit": 0}
    ]
  }]
}"#;

#[test]
fn run_a_preset_exits_0_and_writes_json_and_junit() {
    let junit = temp_file("paper-b.xml", "");
    let out = wiprig(&[
        "run",
        "paper-b",
        "--link",
        "in-process",
        "--json",
        "-",
        "--junit",
        junit.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["campaign"]["name"], "paper-b");
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert!(runs.iter().all(|r| r["verdict"] == "pass"));
    assert!(
        runs.iter().all(|r| r["rig"] == "local"),
        "where each run ran"
    );
    assert!(runs[1]["metrics"]["max_tilt_rad"].as_f64().unwrap() <= 0.35);
    assert_eq!(runs[1]["criteria"][0]["metric"], "tilt_bound_held");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains(
            "<testsuite name=\"paper-b\" tests=\"7\" failures=\"0\" errors=\"0\" skipped=\"0\">"
        ),
        "{xml}"
    );
    let summary = String::from_utf8_lossy(&out.stderr);
    assert!(
        summary.contains("hfmc-on") && summary.contains("pass"),
        "{summary}"
    );
}

#[test]
fn run_exits_1_when_a_criterion_fails_and_says_which() {
    let campaign = temp_file("strict.json", FAILING_CAMPAIGN);
    let junit = temp_file("strict.xml", "");
    let csv_dir = campaign.with_file_name("csv");
    let out = wiprig(&[
        "run",
        campaign.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
        "--csv-dir",
        csv_dir.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The summary table is the command's output (stdout).
    assert!(String::from_utf8_lossy(&out.stdout).contains("max_tilt_deg"));
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains("failures=\"2\""),
        "the run and its criterion fail: {xml}"
    );
    let csv = std::fs::read_to_string(csv_dir.join("strict-push.csv")).unwrap();
    assert!(csv.starts_with(
        "t,phi,phi_dot,theta,theta_dot,theta_hat,fd_true,fd_hat,td_true,td_hat,voltage,phi_ref\n"
    ));
    assert_eq!(csv.lines().count(), 3001);
}

#[test]
fn run_exits_2_on_a_bad_campaign_naming_the_field() {
    let bad = temp_file(
        "bad-campaign.json",
        &FAILING_CAMPAIGN.replace("\"duration_s\": 3.0", "\"duration_s\": 0"),
    );
    let out = wiprig(&["run", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("scenarios[0].duration_s"));
    let out = wiprig(&["run", "no-such-preset"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("paper-a"),
        "lists the presets"
    );
    let out = wiprig(&["presets"]);
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("paper-b"));
}

#[test]
fn run_firmware_c_needs_the_pty_link_and_exits_2_naming_the_field() {
    let out = wiprig(&["run", "paper-b", "--link", "in-process", "--firmware", "c"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("firmware") && err.contains("pty"), "{err}");
}

#[test]
fn an_agent_without_a_token_or_with_a_bad_name_exits_2_naming_it() {
    let out = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(["agent", "--server", "http://127.0.0.1:9", "--name", "rig-1"])
        .env_remove("WIPRIG_AGENT_TOKEN")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--token"));
    let out = wiprig(&[
        "agent",
        "--server",
        "http://127.0.0.1:9",
        "--token",
        "agent-secret",
        "--name",
        "no spaces",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--name"));
    let out = wiprig(&[
        "agent",
        "--server",
        "https://x",
        "--token",
        "agent-secret",
        "--name",
        "rig-1",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--server"));
}
