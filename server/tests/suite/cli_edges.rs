//! What a new user of the `wiprig` binary runs into first: the comma form of `--q`, negative
//! numbers reaching the validator, a format that must be chosen, the presets list and `presets
//! show`, the summary table on stdout, the JUnit times, a link error said once, a JSON syntax
//! error's place, the binary being the firmware the pty link starts, and an installed binary
//! running the C firmware it carries.

use std::process::{Command, Output};

use crate::common;

fn wiprig(args: &[&str]) -> Output {
    wiprig_with(args, &[])
}

fn wiprig_with(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_wiprig"));
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("spawn wiprig")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn design_takes_the_comma_form_of_q_and_shows_its_name_once() {
    let out = wiprig(&["design", "--q", "1000,100,1,1"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["spec"]["q"], serde_json::json!([1000.0, 100.0, 1.0, 1.0]));
    let out = wiprig(&["design", "--q", "1,2"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("needs 4 comma-separated numbers"),
        "{}",
        text(&out.stderr)
    );
    let help = text(&wiprig(&["design", "--help"]).stdout);
    let q = help
        .lines()
        .find(|l| l.trim_start().starts_with("--q"))
        .unwrap();
    assert_eq!(q.matches("Q_THETADOT").count(), 1, "{q}");
    assert!(q.len() < 60, "the description is not pushed right: {q:?}");
}

#[test]
fn negative_numbers_reach_the_validator_and_a_format_must_be_chosen() {
    let out = wiprig(&["simulate", "--json", "--duration", "-1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains("duration") && err.contains("must be > 0"),
        "{err}"
    );
    let out = wiprig(&["simulate", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.contains("--json") && err.contains("--csv"), "{err}");
}

#[test]
fn presets_are_aligned_and_show_prints_a_spec_that_runs() {
    let out = text(&wiprig(&["presets"]).stdout);
    let starts: Vec<usize> = out
        .lines()
        .map(|l| {
            let name_end = l.find(' ').unwrap();
            name_end + l[name_end..].find(|c: char| c != ' ').unwrap()
        })
        .collect();
    assert!(
        starts.len() >= 3 && starts.windows(2).all(|w| w[0] == w[1]),
        "{out}"
    );
    let shown = wiprig(&["presets", "show", "paper-b"]);
    assert_eq!(shown.status.code(), Some(0));
    let dir = common::TempDir::new("presets-show");
    let path = dir.0.join("mine.json");
    std::fs::write(&path, &shown.stdout).unwrap();
    let run = wiprig(&["run", path.to_str().unwrap(), "--link", "in-process"]);
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    let bad = wiprig(&["presets", "show", "paper-z"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        text(&bad.stderr).contains("paper-b"),
        "names the known ones"
    );
}

#[test]
fn the_table_is_on_stdout_and_junit_times_are_wall_times() {
    let dir = common::TempDir::new("cli-junit");
    let junit = dir.0.join("run.xml");
    let out = wiprig(&[
        "run",
        "paper-b",
        "--link",
        "in-process",
        "--junit",
        junit.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let table = text(&out.stdout);
    assert!(
        table.starts_with("scenario") && table.contains("hfmc-on"),
        "{table}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    // hfmc-on simulates 60 s; lockstep takes well under that.
    let case = xml
        .lines()
        .find(|l| l.contains("paper-b.hfmc-on") && l.contains("name=\"run\""))
        .unwrap();
    let time: f64 = case
        .split("time=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(time > 0.0 && time < 60.0, "{case}");
    assert!(
        case.contains("<property name=\"sim_duration_s\" value=\"60\"/>"),
        "{case}"
    );
    // With the JSON on stdout, the table moves to stderr.
    let out = wiprig(&["run", "paper-b", "--link", "in-process", "--json", "-"]);
    serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("stdout is the JSON alone");
    assert!(text(&out.stderr).contains("hfmc-on"));
}

#[test]
fn a_link_error_is_said_once_with_the_command_that_fixes_it() {
    let out = wiprig_with(
        &["run", "firmware-compare"],
        &[("WIPRIG_FIRMWARE_C", "/nonexistent/wiprig-fw-c")],
    );
    assert_eq!(out.status.code(), Some(2));
    let all = text(&out.stdout) + &text(&out.stderr);
    assert_eq!(all.matches("No such file or directory").count(), 1, "{all}");
    assert!(all.contains("make -C firmware/c"), "{all}");
}

#[test]
fn a_json_syntax_error_names_its_place_without_a_question_mark() {
    let dir = common::TempDir::new("cli-syntax");
    let path = dir.0.join("c.json");
    std::fs::write(&path, r#"{"name": "c", "scenarios": [{"name": "a",}]}"#).unwrap();
    let out = wiprig(&["run", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains("scenarios[0]: not valid JSON") && !err.contains(".?"),
        "{err}"
    );
}

#[test]
fn the_binary_is_the_firmware_the_pty_link_starts() {
    // No firmware binary anywhere it could be found: the pty link runs `wiprig firmware`.
    let out = wiprig_with(
        &["run", "paper-b", "--link", "pty", "--json", "-"],
        &[("PATH", "/nonexistent")],
    );
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["firmware"]["name"] == "wiprig-rs")
    );
    let help = text(&wiprig(&["firmware", "--help"]).stdout);
    assert!(help.contains("--port"), "{help}");
}

#[test]
fn design_reports_the_delay_margin_checked_by_simulation() {
    let out = wiprig(&["design", "--rate-hz", "1000"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m = &v["delay_margin"];
    let periods = m["periods"].as_f64().expect("a finite margin");
    assert!(periods > 1.0, "{m}");
    assert!((m["seconds"].as_f64().unwrap() - periods * 1e-3).abs() < 1e-12);
    assert_eq!(m["check"]["inside"]["settles"], true, "{m}");
    assert_eq!(m["check"]["outside"]["settles"], false, "{m}");
}

#[test]
fn run_line_puts_every_scenario_over_a_uart_or_none() {
    let dir = common::TempDir::new("cli-line");
    let out = dir.0.join("out.json");
    let run = wiprig(&[
        "run",
        "paper-b-uart",
        "--line",
        "460800:200",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for r in v["runs"].as_array().unwrap() {
        // Both scenarios, the direct one too, over the command line's line.
        assert_eq!(r["timing"]["line"]["baud"], 460_800, "{r}");
        assert_eq!(r["timing"]["line"]["dut_compute_us"], 200.0);
    }
    assert!(text(&run.stderr).contains("line: 460800 baud at 1 kHz"));
    let none = wiprig(&[
        "run",
        "paper-b-uart",
        "--line",
        "none",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(none.status.code(), Some(0), "{}", text(&none.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(
        v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["timing"].get("line").is_none())
    );
    for (bad, says) in [
        ("fast", "the baud `fast` is not a whole number"),
        ("9600:x", "the compute time `x`"),
    ] {
        let out = wiprig(&["run", "paper-b", "--line", bad]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(
            text(&out.stderr).contains(says),
            "{bad}: {}",
            text(&out.stderr)
        );
    }
    let slow = wiprig(&["run", "paper-b", "--line", "115200"]);
    assert_eq!(slow.status.code(), Some(2));
    assert!(
        text(&slow.stderr).contains("line.baud: 115200 baud cannot carry 1000 Hz"),
        "{}",
        text(&slow.stderr)
    );
}

#[test]
fn an_installed_binary_runs_the_c_firmware_it_carries() {
    // A copy of the binary outside any source tree, as `cargo install` leaves it: no C
    // firmware next to it, above it, in a build directory or on PATH.
    let dir = common::TempDir::new("carried");
    let bin = dir.0.join("bin").join("wiprig");
    std::fs::create_dir_all(bin.parent().unwrap()).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_wiprig"), &bin).unwrap();
    let cache = dir.0.join("cache");
    let run = || {
        Command::new(&bin)
            .args(["run", "firmware-compare", "--json", "-"])
            .env("XDG_CACHE_HOME", &cache)
            .env("PATH", "/usr/bin:/bin")
            .env_remove("WIPRIG_FIRMWARE_C")
            .env_remove("WIPRIG_FIRMWARE")
            .output()
            .expect("spawn the copied wiprig")
    };
    let firmware_of = |out: &Output| -> Vec<(String, String)> {
        assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        (v["runs"].as_array().unwrap().iter())
            .map(|r| {
                let name = r["firmware"]["name"].as_str().unwrap_or("?").to_string();
                (name, r["verdict"].as_str().unwrap().to_string())
            })
            .collect()
    };
    let both = vec![
        ("wiprig-rs".to_string(), "pass".to_string()),
        ("wiprig-fw-c".to_string(), "pass".to_string()),
    ];
    assert_eq!(firmware_of(&run()), both);
    let written: Vec<_> = std::fs::read_dir(cache.join("wiprig"))
        .expect("the carried firmware is written to the user's cache")
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(written.len(), 1, "{written:?}");
    let file = &written[0];
    assert!(
        (file.file_name().unwrap().to_str().unwrap()).starts_with("wiprig-fw-c-"),
        "{file:?}"
    );
    // A damaged copy is never run: it is written again and the C firmware passes.
    let damaged = b"#!/bin/sh\nexit 1\n";
    std::fs::write(file, damaged).unwrap();
    assert_eq!(firmware_of(&run()), both);
    assert_ne!(std::fs::read(file).unwrap(), damaged);
}

#[test]
fn a_firmware_that_runs_as_a_process_brings_the_pty_link_unless_a_link_is_given() {
    // paper-b's link is wire (the default); `--firmware c` alone moves it to the pty link, and
    // says so.
    let out = wiprig(&["run", "paper-b", "--firmware", "c", "--json", "-"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr)
            .contains("the `c` firmware runs as a process: --link pty (the campaign said wire)"),
        "{}",
        text(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for run in v["runs"].as_array().unwrap() {
        assert_eq!(run["link"], "pty", "{run}");
        assert_eq!(run["firmware"]["name"], "wiprig-fw-c", "{run}");
    }
    // With --link given, the user's link stands and the refusal names the fix.
    let out = wiprig(&["run", "paper-b", "--firmware", "c", "--link", "wire"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("use the pty link"),
        "{}",
        text(&out.stderr)
    );
    // The Rust firmware runs in-process as before: no note.
    let out = wiprig(&["run", "paper-b", "--firmware", "rust"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        !text(&out.stderr).contains("--link pty"),
        "{}",
        text(&out.stderr)
    );
}
