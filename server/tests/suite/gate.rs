//! `wiprig gate` end to end: the CI script of docs/ci.md against the committed baseline (on
//! the pty link with the C firmware, as the examples run it), and the gate's verdicts on
//! campaigns that differ by their Monte Carlo seed (passes) or by a worse HFMC gain (fails,
//! naming the metric), run in lockstep in-process to stay fast. Then the API's compare with the
//! same tolerances, and its warning for runs of different lengths.

use crate::common;

use common::{Server, temp_db, wait_done};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_wiprig");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wiprig-gate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn text(out: &Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn wiprig(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

/// The CI campaign with `edit` applied, written to `dir/name.json`.
fn campaign(dir: &Path, name: &str, edit: impl FnOnce(&mut Value)) -> PathBuf {
    let text = std::fs::read_to_string(root().join("ci/gate-campaign.json")).unwrap();
    let mut spec: Value = serde_json::from_str(&text).unwrap();
    edit(&mut spec);
    let path = dir.join(format!("{name}.json"));
    std::fs::write(&path, spec.to_string()).unwrap();
    path
}

/// Runs a campaign in lockstep in-process on the Rust firmware: its report's path.
fn report(dir: &Path, spec: &Path) -> PathBuf {
    let out_path = spec.with_extension("report.json");
    let out = wiprig(&[
        "run",
        spec.to_str().unwrap(),
        "--link",
        "in-process",
        "--firmware",
        "rust",
        "--json",
        out_path.to_str().unwrap(),
    ]);
    // 1: a criterion failed (the worse gain tips the robot past 20 deg); still a report.
    assert!(matches!(out.status.code(), Some(0 | 1)), "{}", text(&out));
    let _ = dir;
    out_path
}

fn gate(dir: &Path, baseline: &Path, candidate: &Path) -> (Output, Value, String) {
    let (json_out, junit) = (dir.join("gate.json"), dir.join("gate.xml"));
    let _ = std::fs::remove_file(&json_out);
    let out = wiprig(&[
        "gate",
        "--baseline",
        baseline.to_str().unwrap(),
        "--candidate",
        candidate.to_str().unwrap(),
        "--json",
        json_out.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
    ]);
    let v = std::fs::read_to_string(&json_out)
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(Value::Null);
    (out, v, std::fs::read_to_string(&junit).unwrap_or_default())
}

/// The commands of a YAML block of docs/ci.md: its `run:` lines and `script:` items.
fn yaml_commands(block: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_script = false;
    for line in block.lines() {
        let t = line.trim();
        if let Some(cmd) = t
            .strip_prefix("- run: ")
            .or_else(|| t.strip_prefix("run: "))
        {
            out.push(cmd.to_string());
        }
        if t == "script:" {
            in_script = true;
            continue;
        }
        if in_script {
            match t.strip_prefix("- ") {
                Some(cmd) if line.starts_with("    ") => out.push(cmd.to_string()),
                _ => in_script = false,
            }
        }
    }
    out
}

#[test]
fn both_ci_examples_run_the_gate_script_and_it_passes_against_the_committed_baseline() {
    let doc = std::fs::read_to_string(root().join("docs/ci.md")).unwrap();
    let blocks: Vec<&str> = doc
        .split("```yaml")
        .skip(1)
        .map(|b| b.split("```").next().unwrap())
        .collect();
    assert_eq!(blocks.len(), 2, "a GitHub Actions and a GitLab CI example");
    for block in &blocks {
        assert_eq!(
            yaml_commands(block),
            ["cargo build --release --bin wiprig", "ci/gate.sh"],
            "{block}"
        );
        assert!(block.contains("WIPRIG: target/release/wiprig"), "{block}");
        assert!(block.contains("ci/out/"), "{block}");
    }
    // The script as the examples run it, with the binary this test built (not a release build)
    // and the reports in a temporary folder.
    let out_dir = temp_dir("ci");
    let out = Command::new("sh")
        .arg("ci/gate.sh")
        .current_dir(root())
        .env("WIPRIG", BIN)
        .env("OUT", &out_dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("0 regression(s)"), "{stdout}");
    for f in ["candidate.json", "run.xml", "gate.xml", "gate.json"] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    let junit = std::fs::read_to_string(out_dir.join("gate.xml")).unwrap();
    assert!(
        junit.contains("failures=\"0\"") && junit.contains("name=\"max_tilt_deg\""),
        "{junit}"
    );
    let candidate: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("candidate.json")).unwrap())
            .unwrap();
    assert_eq!(candidate["runs"].as_array().unwrap().len(), 20);
    assert_eq!(candidate["runs"][0]["firmware"]["name"], "wiprig-fw-c");
}

#[test]
fn another_monte_carlo_seed_passes_and_a_worse_hfmc_gain_fails_naming_the_metric() {
    let dir = temp_dir("verdicts");
    let baseline = report(&dir, &campaign(&dir, "baseline", |_| {}));
    let reseeded = report(
        &dir,
        &campaign(&dir, "reseeded", |s| {
            s["sweep"]["monte_carlo"]["seed"] = json!(2);
        }),
    );
    let (out, v, junit) = gate(&dir, &baseline, &reseeded);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let group = &v["comparison"]["groups"][0];
    assert_eq!(group["kind"], "distribution", "{v}");
    assert_eq!(
        (
            group["baseline_runs"].as_u64(),
            group["candidate_runs"].as_u64()
        ),
        (Some(20), Some(20))
    );
    assert!(junit.contains("failures=\"0\""), "{junit}");
    let tilt = |v: &Value| {
        (v["comparison"]["groups"][0]["metrics"]
            .as_array()
            .unwrap()
            .iter())
        .find(|m| m["metric"] == "max_tilt_deg")
        .unwrap()
        .clone()
    };
    let m = tilt(&v);
    eprintln!("seed change, max_tilt_deg: {m}");
    assert_eq!(m["verdict"], "same");
    assert_eq!(
        m["median"]["tolerance"]["source"], "campaign",
        "ci/gate-campaign.json sets it"
    );

    let worse = report(
        &dir,
        &campaign(&dir, "worse-gain", |s| {
            s["controller"]["h"] = json!(-0.2);
        }),
    );
    let (out, v, junit) = gate(&dir, &baseline, &worse);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("REGRESSION: max_tilt_deg in scenario hfmc-on-push"),
        "{stderr}"
    );
    assert!(stderr.contains("tolerance 0.5 °"), "{stderr}");
    let m = tilt(&v);
    eprintln!("h -0.4 -> -0.2, max_tilt_deg: {m}");
    assert_eq!(m["verdict"], "regression");
    let ci = m["median"]["ci"].as_array().unwrap();
    assert!(ci[0].as_f64().unwrap() > 3.0, "{m}");
    assert!(junit.contains("name=\"max_tilt_deg\"><failure"), "{junit}");

    // Bad input: exit 2, naming the file or the field.
    let spec = dir.join("baseline.json");
    for (args, says) in [
        (vec![dir.join("nope.json"), baseline.clone()], "nope.json"),
        (vec![spec.clone(), baseline.clone()], "campaign"),
        (
            vec![
                baseline.clone(),
                report(
                    &dir,
                    &campaign(&dir, "renamed", |s| {
                        s["scenarios"][0]["name"] = json!("other");
                    }),
                ),
            ],
            "no scenario in common",
        ),
    ] {
        let (out, _, _) = gate(&dir, &args[0], &args[1]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        assert!(stderr.contains(says), "{says}: {stderr}");
    }
}

#[test]
fn the_api_compares_with_the_tables_tolerances_and_warns_of_runs_of_different_lengths() {
    let db = temp_db("gate-api");
    let server = Server::start(&db);
    let (status, list) = server.json("GET", "/api/metrics", None);
    assert_eq!(status, 200);
    let tol = |name: &str| {
        (list.as_array().unwrap().iter())
            .find(|m| m["name"] == name)
            .unwrap()["gate_tolerance"]
            .clone()
    };
    assert_eq!(tol("max_tilt_deg"), json!(0.5));
    assert_eq!(tol("duration_s"), Value::Null);
    // Three runs of one stand: noise seeds 1 and 2 (a tiny change of the tilt), and a shorter one.
    let spec = |seed: u64, duration: f64| {
        json!({"spec": {"name": "stand", "seed": seed, "link": "in-process",
            "scenarios": [{"name": "stand", "duration_s": duration,
                "disturbance": {"segments": [{"type": "half_sine", "start_s": 0.5, "duration_s": 0.5, "peak_n": 10.0}]}}]}})
        .to_string()
    };
    let mut runs = Vec::new();
    for (seed, duration) in [(1, 3.0), (2, 3.0), (1, 2.0)] {
        let (status, v) = server.json("POST", "/api/campaigns", Some(&spec(seed, duration)));
        assert_eq!(status, 202, "{v}");
        let done = wait_done(&server, v["id"].as_i64().unwrap());
        runs.push(done["runs"][0]["id"].as_i64().unwrap());
    }
    let (status, cmp) = server.json(
        "GET",
        &format!("/api/compare?a=run:{}&b=run:{}", runs[0], runs[1]),
        None,
    );
    assert_eq!(status, 200, "{cmp}");
    let rows = cmp["pairs"][0]["metrics"].as_array().unwrap();
    let row = |m: &str| rows.iter().find(|r| r["metric"] == m).unwrap().clone();
    let tilt = row("max_tilt_deg");
    assert_ne!(
        tilt["delta"],
        json!(0.0),
        "the noise moved the tilt: {tilt}"
    );
    assert!(tilt["delta"].as_f64().unwrap().abs() < 0.5, "{tilt}");
    assert_eq!(tilt["change"], "same", "{tilt}");
    assert_eq!(tilt["tolerance"], json!(0.5));
    assert_eq!(cmp["groups"][0]["kind"], "single");
    assert_eq!(cmp["warnings"], json!([]), "{cmp}");
    let (status, cmp) = server.json(
        "GET",
        &format!("/api/compare?a=run:{}&b=run:{}", runs[0], runs[2]),
        None,
    );
    assert_eq!(status, 200, "{cmp}");
    let w = cmp["warnings"].as_array().unwrap();
    assert!(
        w.iter().any(|w| w
            .as_str()
            .unwrap()
            .contains("runs of different lengths: baseline 3 s, candidate 2 s")),
        "{cmp}"
    );
    assert_eq!(cmp["pairs"][0]["warnings"], cmp["groups"][0]["warnings"]);
}
