//! The fixed-point C firmware against the rig, as the TMS320 would sit on its UART: a process
//! on a pseudo-terminal. Same push as paper-b against the float Rust firmware (also a process on
//! a PTY): same verdicts, and the estimation statistics side by side within what fixed-point
//! quantization explains.
//!
//! Why these bounds are quantization: fed the same recorded sensor frames open loop (`make -C
//! firmware/c test`, tools/diff_vs_rust.py), the two builds' replies differ by at most one unit
//! of the wire (1 mV, 1 mN, 1 urad; 6 urad of phi_ref). Closed loop, such a difference can flip
//! one encoder count a sample earlier or later, which moves the differentiated encoder rate and
//! so F_hat by up to about 1 N for a few samples, and the trajectories by far less than the
//! criteria's margins. A bug (a wrong gain, a sign, a filter off by a sample) shows as tens of
//! newtons of F_hat or degrees of tilt.

use crate::common;

use common::{Server, temp_db, wait_done};
use wiprig_server::rig::campaign::{CollectedRun, run_scenario};
use wiprig_server::rig::lockstep::RunResult;
use wiprig_server::rig::presets;

/// Builds the C firmware (what `scripts/test` also does first), so `cargo test` alone works.
fn build_c_firmware() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../firmware/c");
    let out = std::process::Command::new("make")
        .args(["-C", dir, "-s"])
        .output()
        .expect("run make");
    assert!(
        out.status.success(),
        "make -C firmware/c failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_c_firmware_passes_paper_b_like_the_rust_one_within_quantization() {
    build_c_firmware();
    let spec = presets::preset("firmware-compare").unwrap();
    let rust = run_scenario(&spec, 0).unwrap();
    let c = run_scenario(&spec, 1).unwrap();
    assert_eq!(rust.firmware.name, "wiprig-rs");
    assert_eq!(c.firmware.name, "wiprig-fw-c");
    assert!(
        rust.passed && c.passed,
        "rust {:?}\nc {:?}",
        rust.criteria,
        c.criteria
    );
    let verdicts = |r: &RunResult| r.criteria.iter().map(|v| v.passed).collect::<Vec<_>>();
    assert_eq!(verdicts(&rust), verdicts(&c));

    let (mr, mc) = (&rust.metrics, &c.metrics);
    println!("metric                 rust          c             |c - rust|");
    for (name, a, b) in [
        ("max_tilt_rad", mr.max_tilt_rad, mc.max_tilt_rad),
        ("final_phi_rad", mr.final_phi_rad, mc.final_phi_rad),
        ("fd_error_mean_n", mr.fd_error_mean_n, mc.fd_error_mean_n),
        ("fd_error_std_n", mr.fd_error_std_n, mc.fd_error_std_n),
        ("fd_error_rms_n", mr.fd_error_rms_n, mc.fd_error_rms_n),
        (
            "fd_error_max_abs_n",
            mr.fd_error_max_abs_n,
            mc.fd_error_max_abs_n,
        ),
        ("td_error_rms_nm", mr.td_error_rms_nm, mc.td_error_rms_nm),
    ] {
        println!("{name:<22} {a:<13.6} {b:<13.6} {:.2e}", (a - b).abs());
    }
    // Summary statistics: measured 2e-6 rad, 4e-5 rad and 2e-4 N apart; the bounds leave
    // room for a changed seed, not for a bug.
    assert!((mr.max_tilt_rad - mc.max_tilt_rad).abs() < 1e-4);
    assert!((mr.final_phi_rad - mc.final_phi_rad).abs() < 0.01);
    assert!((mr.fd_error_rms_n - mc.fd_error_rms_n).abs() < 0.005);
    assert!((mr.fd_error_std_n - mc.fd_error_std_n).abs() < 0.005);
    assert!((mr.fd_error_mean_n - mc.fd_error_mean_n).abs() < 0.005);

    // Sample by sample, same sensor noise stream (same seed): the estimates track each other.
    let ch = |r: &CollectedRun, n: &str| r.series.channel(n).unwrap().to_vec();
    assert_eq!(rust.series.len(), c.series.len());
    let fd = common::max_abs_diff(&ch(&rust, "fd_hat"), &ch(&c, "fd_hat"));
    let theta_hat = common::max_abs_diff(&ch(&rust, "theta_hat"), &ch(&c, "theta_hat"));
    let theta = common::max_abs_diff(&ch(&rust, "theta"), &ch(&c, "theta"));
    let voltage = common::max_abs_diff(&ch(&rust, "voltage"), &ch(&c, "voltage"));
    println!(
        "max |c - rust| per sample: fd_hat {fd:.3} N, theta_hat {theta_hat:.2e} rad, theta {theta:.2e} rad, voltage {voltage:.3} V"
    );
    assert!(fd < 2.0, "fd_hat differs by {fd} N");
    assert!(theta_hat < 5e-4, "theta_hat differs by {theta_hat} rad");
    assert!(theta < 5e-4, "theta differs by {theta} rad");
    assert!(voltage < 0.5, "voltage differs by {voltage} V");
}

#[test]
fn one_campaign_runs_both_firmware_builds_and_compare_reports_their_differences() {
    build_c_firmware();
    let db = temp_db("c-firmware");
    let server = Server::start(&db);
    let (status, v) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"preset": "firmware-compare"}"#),
    );
    assert_eq!(status, 202, "{v}");
    let done = wait_done(&server, v["id"].as_i64().unwrap());
    let runs = done["runs"].as_array().unwrap();
    assert!(runs.iter().all(|r| r["passed"] == true), "{runs:?}");
    let id_of = |label: &str| {
        runs.iter().find(|r| r["label"] == label).unwrap()["id"]
            .as_i64()
            .unwrap()
    };
    let (rust, c) = (id_of("rust"), id_of("c"));
    let (_, run) = server.json("GET", &format!("/api/runs/{c}"), None);
    assert_eq!(run["run"]["firmware"]["name"], "wiprig-fw-c", "{run}");
    let (status, cmp) = server.json(
        "GET",
        &format!("/api/compare?a=run:{rust}&b=run:{c}&tolerance=0.02"),
        None,
    );
    assert_eq!(status, 200, "{cmp}");
    let rows = cmp["pairs"][0]["metrics"].as_array().unwrap();
    let row = |m: &str| rows.iter().find(|r| r["metric"] == m).unwrap().clone();
    // Within 2 %, the estimation statistics and the verdict metrics are the same.
    for m in [
        "fd_error_rms_n",
        "fd_error_std_n",
        "max_tilt_rad",
        "final_phi_rad",
    ] {
        assert_eq!(row(m)["change"], "same", "{m}: {}", row(m));
    }
}
