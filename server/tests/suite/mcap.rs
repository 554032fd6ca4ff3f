//! The MCAP export against the real binary: `GET /api/runs/{id}/series.mcap` and `wiprig run
//! --mcap DIR`, each file read with the `mcap` crate and with the reference Python reader
//! (`scripts/check-mcap.py`, in a venv under `target/` made once with pinned packages), and
//! compared with the same run's CSV: every channel, every sample, bit for bit, and the times.

use crate::common;

use common::{Server, TempDir, create, temp_db, wait_done};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use wiprig_server::rig::series::CHANNELS;

/// The reference reader and what it needs, pinned so a new release cannot change the verdict.
const PYTHON_PACKAGES: [&str; 3] = ["mcap==1.6.0", "zstandard==0.26.0", "lz4==4.4.5"];

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn has_reader(python: &Path) -> bool {
    let check = "import importlib.metadata as m, mcap.reader; assert m.version('mcap') == '1.6.0'";
    Command::new(python)
        .args(["-c", check])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The venv's python, made on first use: in a folder of this process's own, then renamed into
/// place, so tests running at once never see a half-made venv (the loser of the rename uses
/// the winner's). A machine that cannot make it fails the test, loudly: CI must have it.
fn python() -> PathBuf {
    let target = workspace().join("target");
    let venv = target.join("mcap-venv");
    let python = venv.join("bin").join("python");
    if has_reader(&python) {
        return python;
    }
    let tmp = target.join(format!("mcap-venv.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let out = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&tmp)
        .output()
        .expect("python3 is needed for the MCAP reference reader");
    assert!(
        out.status.success(),
        "`python3 -m venv` failed (Debian needs the python3-venv package): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(tmp.join("bin").join("python"))
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
        ])
        .args(PYTHON_PACKAGES)
        .output()
        .expect("the venv's python runs");
    assert!(
        out.status.success(),
        "`pip install {}` failed, so the reference MCAP reader cannot check the export: {}{}",
        PYTHON_PACKAGES.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if !has_reader(&python) {
        // A venv of other pins: ours replaces it.
        let _ = std::fs::remove_dir_all(&venv);
    }
    if std::fs::rename(&tmp, &venv).is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    assert!(has_reader(&python), "no reader in {}", venv.display());
    python
}

/// `scripts/check-mcap.py FILES...`: its summary of each file.
fn python_summary(files: &[PathBuf]) -> BTreeMap<String, Value> {
    let out = Command::new(python())
        .arg(workspace().join("scripts").join("check-mcap.py"))
        .args(files)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check-mcap.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("check-mcap.py prints JSON")
}

/// The CSV's columns, in its header's order (the channels').
fn csv_columns(csv: &str) -> Vec<Vec<f64>> {
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(CHANNELS.join(",").as_str()));
    let mut columns = vec![Vec::new(); CHANNELS.len()];
    for line in lines {
        for (c, x) in line.split(',').enumerate() {
            columns[c].push(x.parse::<f64>().expect("a number"));
        }
    }
    columns
}

/// What JSON can say of a sample: a number, or null where it was not finite.
fn json_bits(x: f64) -> u64 {
    if x.is_finite() {
        x.to_bits()
    } else {
        0x7ff8_0000_0000_0000
    }
}

/// The digest `check-mcap.py` prints (its docstring says how).
fn digest(values: impl Iterator<Item = u64>) -> String {
    let h = values.fold(14_695_981_039_346_656_037u64, |h, x| {
        h.wrapping_mul(1_099_511_628_211).wrapping_add(x)
    });
    format!("{h:016x}")
}

fn log_time(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

/// A summary of `check-mcap.py` against the CSV's columns: every channel topic and every field
/// of `/wiprig/state`, every sample, bit for bit; log times the samples' times.
fn check_python(summary: &Value, cols: &[Vec<f64>], name: &str) {
    let n = cols[0].len();
    assert!(n > 0);
    let topics = &summary["topics"];
    let times = digest(cols[0].iter().map(|t| log_time(*t)));
    for (c, channel) in CHANNELS.iter().enumerate() {
        let want = digest(cols[c].iter().map(|x| json_bits(*x)));
        let state = &topics["/wiprig/state"]["fields"][channel];
        assert_eq!(state["digest"], want.as_str(), "{name}: state.{channel}");
        assert_eq!(state["count"], n);
        if c == 0 {
            continue;
        }
        let topic = &topics[format!("/wiprig/{channel}")];
        assert_eq!(topic["count"], n, "{name}: {channel}");
        assert_eq!(topic["message_encoding"], "json");
        assert_eq!(topic["schema_encoding"], "jsonschema");
        assert!(topic["publish_equals_log"].as_bool().unwrap());
        assert!(topic["sequences_in_order"].as_bool().unwrap());
        assert_eq!(topic["first_log_time"], log_time(cols[0][0]));
        assert_eq!(topic["last_log_time"], log_time(cols[0][n - 1]));
        assert_eq!(
            topic["log_time_digest"],
            times.as_str(),
            "{name}: {channel}"
        );
        assert_eq!(
            topic["fields"]["value"]["digest"],
            want.as_str(),
            "{name}: {channel}"
        );
        let description = topic["schema"]["properties"]["value"]["description"]
            .as_str()
            .unwrap();
        assert!(
            description.starts_with(&format!("{channel} in ")),
            "{description}"
        );
    }
    assert_eq!(topics["/wiprig/state"]["log_time_digest"], times.as_str());
    assert_eq!(summary["compression"], serde_json::json!(["zstd"]));
    let channels = summary["channels"].as_array().unwrap();
    assert_eq!(channels.len(), 13, "{channels:?}");
    assert_eq!(summary["message_count"], 12 * n as u64, "{name}: no events");
    for m in [
        "wiprig.run",
        "wiprig.metrics",
        "wiprig.criteria",
        "wiprig.timing",
    ] {
        assert!(summary["metadata"][m].is_object(), "{name}: {m}");
    }
    assert_eq!(summary["metadata"]["wiprig.run"]["name"], name);
    for a in ["spec", "criteria", "firmware", "timing", "metrics", "end"] {
        let a = &summary["attachments"][format!("{a}.json")];
        assert_eq!(a["media_type"], "application/json", "{name}");
        assert_eq!(a["json"], true);
    }
}

/// The file read with the `mcap` crate: every message against the CSV, in order.
fn check_crate(file: &[u8], cols: &[Vec<f64>]) {
    let mut next = [0usize; CHANNELS.len() + 1];
    for m in mcap::MessageStream::new(file).expect("an MCAP file") {
        let m = m.expect("a message");
        let topic = m.channel.topic.strip_prefix("/wiprig/").unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        let (slot, values): (usize, Vec<(usize, &Value)>) = match topic {
            "state" => (
                CHANNELS.len(),
                (CHANNELS.iter().enumerate())
                    .map(|(c, ch)| (c, &v[ch]))
                    .collect(),
            ),
            ch => {
                let c = CHANNELS.iter().position(|x| *x == ch).expect("a channel");
                (c, vec![(c, &v["value"])])
            }
        };
        let k = next[slot];
        next[slot] += 1;
        assert_eq!(m.log_time, log_time(cols[0][k]), "{topic}[{k}]");
        assert_eq!(m.publish_time, m.log_time);
        for (c, x) in values {
            let got = x.as_f64().map_or(json_bits(f64::NAN), f64::to_bits);
            assert_eq!(got, json_bits(cols[c][k]), "{topic}[{k}].{}", CHANNELS[c]);
        }
    }
    assert!(next[1..].iter().all(|k| *k == cols[0].len()), "{next:?}");
}

#[test]
fn the_api_exports_each_run_as_mcap_equal_to_its_csv() {
    let dir = TempDir::new("mcap-api");
    // One worker: the second run waits while the first runs, so its file is one without samples.
    let server = Server::start_with(&temp_db("mcap-api"), &["--workers", "1"]);
    let id = create(&server, r#"{"preset": "paper-b", "link": "in-process"}"#);
    let (_, campaign) = server.json("GET", &format!("/api/campaigns/{id}"), None);
    let last = campaign["runs"].as_array().unwrap().last().unwrap()["id"]
        .as_i64()
        .unwrap();
    let status =
        |run: i64| server.json("GET", &format!("/api/runs/{run}"), None).1["run"]["status"].clone();
    let before = status(last);
    let (code, headers, empty) = server.get_raw(&format!("/api/runs/{last}/series.mcap"));
    assert_eq!(code, 200);
    let summary = mcap::Summary::read(&empty).unwrap().expect("a summary");
    assert_eq!(summary.channels.len(), 13);
    let counts = &summary.stats.as_ref().unwrap().channel_message_counts;
    eprintln!("the last run was {before} while exported: {counts:?}");
    if before == "queued" && status(last) == "queued" {
        assert_eq!(counts.values().sum::<u64>(), 0, "{counts:?}");
    }
    let header = |name: &str| {
        headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.clone())
    };
    assert_eq!(
        header("content-type").as_deref(),
        Some("application/octet-stream")
    );
    assert_eq!(
        header("content-disposition"),
        Some(format!("attachment; filename=\"run-{last}.mcap\""))
    );

    let done = wait_done(&server, id);
    assert_eq!(done["campaign"]["status"], "completed", "{done}");
    let mut files = Vec::new();
    let mut expected = Vec::new();
    for run in done["runs"].as_array().unwrap() {
        let run_id = run["id"].as_i64().unwrap();
        let (code, _, file) = server.get_raw(&format!("/api/runs/{run_id}/series.mcap"));
        assert_eq!(code, 200);
        let (code, _, csv) = server.get_raw(&format!("/api/runs/{run_id}/series.csv"));
        assert_eq!(code, 200);
        let cols = csv_columns(std::str::from_utf8(&csv).unwrap());
        check_crate(&file, &cols);
        let path = dir.0.join(format!("run-{run_id}.mcap"));
        std::fs::write(&path, &file).unwrap();
        files.push(path);
        expected.push((cols, format!("paper-b/{}", run["label"].as_str().unwrap())));
    }
    let summaries = python_summary(&files);
    for (path, (cols, name)) in files.iter().zip(&expected) {
        let summary = &summaries[path.to_str().unwrap()];
        check_python(summary, cols, name);
        assert_eq!(summary["metadata"]["wiprig.run"]["verdict"], "pass");
        assert_eq!(summary["metadata"]["wiprig.run"]["status"], "completed");
    }

    let (code, body) = server.json("GET", "/api/runs/999999/series.mcap", None);
    assert_eq!(code, 404, "{body}");
    let (code, body) = server.json("GET", "/api/runs/x1/series.mcap", None);
    assert_eq!(code, 400, "{body}");
    assert_eq!(body["error"]["field"], "id");
}

#[test]
fn wiprig_run_writes_an_mcap_file_per_run() {
    let dir = TempDir::new("mcap-cli");
    let out = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(["run", "paper-b", "--link", "in-process", "--mcap"])
        .arg(dir.0.join("mcap"))
        .arg("--csv-dir")
        .arg(&dir.0)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut files = Vec::new();
    let mut expected = Vec::new();
    for label in ["hfmc-off", "hfmc-on"] {
        let csv = std::fs::read_to_string(dir.0.join(format!("paper-b-{label}.csv"))).unwrap();
        let cols = csv_columns(&csv);
        let path = dir.0.join("mcap").join(format!("paper-b-{label}.mcap"));
        check_crate(&std::fs::read(&path).unwrap(), &cols);
        files.push(path);
        expected.push((cols, format!("paper-b/{label}")));
    }
    let summaries = python_summary(&files);
    assert_eq!(summaries.len(), 2);
    for (path, (cols, name)) in files.iter().zip(&expected) {
        let summary = &summaries[path.to_str().unwrap()];
        check_python(summary, cols, name);
        let seed = summary["metadata"]["wiprig.run"]["seed"].as_str().unwrap();
        assert!(seed.parse::<u64>().is_ok(), "{seed}");
    }
}
