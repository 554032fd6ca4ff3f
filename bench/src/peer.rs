//! Item 2: the same 60 s run done by the Python peer (`bench/peer/wip_peer.py`, numpy/scipy),
//! in the same invocation. Its virtualenv is created on demand (`python3 -m venv`, then `pip
//! install -r requirements.txt` from PyPI). The speed ratio counts only when the peer's max tilt
//! and final phi agree with ours (1 % and 2 %, the peer's own `--compare` tolerances).

use super::lockstep::Lockstep;
use super::{Figure, Options, Target};
use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Relative tolerances of the agreement check.
const TILT_TOL: f64 = 0.01;
const PHI_TOL: f64 = 0.02;

/// `bench/peer/` of the source tree: beside the current directory, else where this crate was
/// built from.
fn peer_dir() -> Option<PathBuf> {
    let here = PathBuf::from("bench/peer");
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/peer");
    [here, built]
        .into_iter()
        .find(|d| d.join("wip_peer.py").is_file())
}

fn found(program: &str) -> bool {
    Command::new(program)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// The virtualenv's python, creating the environment first when it is missing.
fn venv_python(opts: &Options, dir: &Path) -> anyhow::Result<PathBuf> {
    let venv = dir.join(".venv");
    let python = venv.join("bin/python");
    let ready = || {
        python.is_file()
            && Command::new(&python)
                .args(["-c", "import numpy, scipy"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
    };
    if ready() {
        return Ok(python);
    }
    eprintln!(
        "bench: creating the peer's virtualenv in {} (python3 -m venv; pip install -r requirements.txt from PyPI)",
        venv.display()
    );
    // Both tools' output goes to stderr: stdout is the report's (`--json -` must parse).
    let status = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .stdout(Stdio::from(std::io::stderr()))
        .status()
        .context("running python3 -m venv")?;
    anyhow::ensure!(status.success(), "python3 -m venv failed ({status})");
    let mut pip = Command::new(venv.join("bin/pip"));
    pip.args(["install", "--disable-pip-version-check", "-r"])
        .arg(dir.join("requirements.txt"));
    if !opts.verbose {
        pip.arg("--quiet");
    }
    let status =
        (pip.stdout(Stdio::from(std::io::stderr())).status()).context("running pip install")?;
    anyhow::ensure!(
        status.success(),
        "pip install -r requirements.txt failed ({status})"
    );
    anyhow::ensure!(
        ready(),
        "the peer's virtualenv cannot import numpy and scipy"
    );
    Ok(python)
}

pub fn measure(opts: &Options, ours: &Lockstep) -> anyhow::Result<Vec<Figure>> {
    let Some(dir) = peer_dir() else {
        return Ok(vec![
            Figure::new(2, "peer (Python) speed ratio", f64::NAN, "x")
                .note("skipped: bench/peer/wip_peer.py not found (run from the repository root)"),
        ]);
    };
    if !found("python3") {
        eprintln!("bench: python3 is missing: the peer comparison (item 2) is skipped");
        return Ok(vec![
            Figure::new(2, "peer (Python) speed ratio", f64::NAN, "x")
                .note("skipped: python3 is not installed on this machine"),
        ]);
    }
    let python = venv_python(opts, &dir)?;
    let out = Command::new(&python)
        .arg(dir.join("wip_peer.py"))
        .args(["--duration", &ours.duration_s.to_string(), "--json"])
        .stderr(Stdio::inherit())
        .output()
        .context("running the peer")?;
    anyhow::ensure!(out.status.success(), "the peer failed ({})", out.status);
    let peer: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("the peer's output is not JSON")?;
    let get = |k: &str| {
        peer.get(k)
            .and_then(serde_json::Value::as_f64)
            .with_context(|| format!("the peer's output lacks `{k}`"))
    };
    let (peer_tilt, peer_phi, peer_wall) =
        (get("max_tilt_rad")?, get("final_phi_rad")?, get("wall_s")?);
    let m = &ours.result.metrics;
    let rel = |a: f64, b: f64| (b - a).abs() / a.abs().max(1e-12);
    let (d_tilt, d_phi) = (
        rel(m.max_tilt_rad, peer_tilt),
        rel(m.final_phi_rad, peer_phi),
    );
    let agrees = d_tilt <= TILT_TOL && d_phi <= PHI_TOL;
    let agreement = format!(
        "max tilt {:.6} vs {:.6} rad (rel {:.1e}, tol {TILT_TOL}), final phi {:.6} vs {:.6} rad (rel {:.1e}, tol {PHI_TOL})",
        m.max_tilt_rad, peer_tilt, d_tilt, m.final_phi_rad, peer_phi, d_phi
    );
    let mut figures = vec![
        Figure::new(
            2,
            "peer agreement (max tilt, final phi)",
            f64::from(u8::from(agrees)),
            "",
        )
        .note(agreement),
    ];
    let ratio = |ours_s: f64, what: &str| {
        let f = Figure::new(
            2,
            format!("real-time factor vs the Python peer, {what}"),
            ours.duration_s / ours_s,
            "x",
        )
        .vs("peer, x", ours.duration_s / peer_wall);
        if agrees {
            f.target_ratio(Target::AtLeast(400.0))
        } else {
            Figure {
                ratio: None,
                ..f.target_ratio(Target::AtLeast(400.0))
                    .note("not counted: the peer's results disagree with ours")
            }
        }
    };
    figures.push(ratio(ours.in_process_s, "in-process").note(format!(
        "peer loop {:.2} s ({:.0} ns/step) vs ours {:.2} ms; same run, noise off, RK4 at 1 ms",
        peer_wall,
        peer_wall * 1e9 / ours.steps as f64,
        ours.in_process_s * 1e3
    )));
    figures.push(ratio(ours.wire_s, "wire (codec in the loop)"));
    Ok(figures)
}
