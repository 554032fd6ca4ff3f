//! The C firmware against design headers for parameter sets other than the reference one.
//!
//! The design header (`design::c_header`) must carry everything design-dependent, so the
//! fixed-point C firmware (`firmware/c`) built against a header designed for *any* parameter
//! set runs that design. For robots other than the reference (another upper weight, wheel
//! radius, push height, motor), each observer choice and a non-default pole, this builds the C
//! core with gcc against the header (`firmware/c/test/test_header.c`, which also checks itself
//! against the header's own integers), and compares every coefficient the core computed with
//! the Rust design's floats: the observer coefficients of all three choices (from the continuous
//! model, `ObserverDesign`, not from the basis the header carries), K_d, r, the filter gains and
//! the HFMC defaults. Skipped (with a note) without gcc.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use wiprig_firmware::controller::{HfmcConfig, SensingConfig};
use wiprig_firmware::design::{DesignSpec, ObserverChoice, c_header, design};
use wiprig_plant_emulator::Params;

fn have_gcc() -> bool {
    Command::new("gcc")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

fn firmware_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Builds test_header.c and the core against `header` in `dir`, runs it, and returns its
/// values by name ("coef moment l0", "cfg wheel_r", "default h_urad_per_ns", ...).
fn run_c_core(header: &str, dir: &Path) -> HashMap<String, f64> {
    std::fs::create_dir_all(dir).unwrap();
    let h = dir.join("wiprig_gains.h");
    std::fs::write(&h, header).unwrap();
    let fw = firmware_dir();
    let c = fw.join("c");
    let proto = fw.join("../protocol/c");
    let mut srcs: Vec<PathBuf> = ["wfw_q.c", "wfw_controller.c", "wfw_session.c"]
        .iter()
        .map(|f| c.join("src").join(f))
        .collect();
    let mut proto_srcs: Vec<PathBuf> = std::fs::read_dir(proto.join("src"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "c"))
        .collect();
    proto_srcs.sort();
    srcs.extend(proto_srcs);
    srcs.push(c.join("test/test_header.c"));
    let exe = dir.join("test_header");
    let out = Command::new("gcc")
        .args([
            "-std=c99",
            "-pedantic",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-Wconversion",
            "-O1",
        ])
        .arg(format!("-I{}", c.join("include").display()))
        .arg(format!("-I{}", c.join("generated").display()))
        .arg(format!("-I{}", proto.join("include").display()))
        .arg(format!("-DWFW_GAINS_HEADER=\"{}\"", h.display()))
        .args(&srcs)
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "gcc against {}: {}",
        h.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let run = Command::new(&exe).output().unwrap();
    assert!(
        run.status.success(),
        "test_header against {}: {}",
        h.display(),
        String::from_utf8_lossy(&run.stderr)
    );
    let mut values = HashMap::new();
    for line in String::from_utf8(run.stdout).unwrap().lines() {
        let t: Vec<&str> = line.split_whitespace().collect();
        let (key, value) = match t.len() {
            3 => (t[..2].join(" "), t[2].parse::<f64>().unwrap()),
            4 | 5 => {
                let n = t.len() - 2;
                let m: f64 = t[n].parse().unwrap();
                let q: i32 = t[n + 1].parse().unwrap();
                (t[..n].join(" "), m * 2f64.powi(-q))
            }
            _ => panic!("unexpected line {line:?}"),
        };
        values.insert(key, value);
    }
    values
}

/// |got - want| within `rel` of the largest |value| of its group (`scale`), or 1e-12.
fn assert_close(what: &str, got: f64, want: f64, scale: f64, rel: f64) {
    let tol = (rel * scale.abs()).max(1e-12);
    assert!(
        (got - want).abs() <= tol,
        "{what}: C {got:e}, Rust {want:e} (tolerance {tol:e})"
    );
}

fn other_robots() -> Vec<(&'static str, Params)> {
    [
        (
            "10 kg upper weight, r = 0.17 m, d = 0.8 m",
            r#"{"base": "reference", "upper_weight_kg": 10.0, "r": 0.17, "d": 0.8}"#,
        ),
        (
            "no upper weight, R_m = 0.14 ohm, n = 12, 30 V",
            r#"{"base": "reference", "upper_weight_kg": 0.0, "R_m": 0.14, "n": 12.0, "V_max": 30.0}"#,
        ),
    ]
    .into_iter()
    .map(|(label, json)| (label, Params::from_json(json).unwrap()))
    .collect()
}

#[test]
fn c_firmware_runs_a_header_designed_for_other_parameters() {
    if !have_gcc() {
        println!("note: gcc not found; skipping the C firmware header test");
        return;
    }
    let root = std::env::temp_dir().join(format!("wiprig-c-header-{}", std::process::id()));
    let reference = Params::reference();
    let hfmc = HfmcConfig::default();
    let sensing = SensingConfig::default();
    for (label, params) in other_robots() {
        assert_ne!(params, reference);
        for choice in ObserverChoice::ALL {
            let spec = DesignSpec {
                observer_gain: choice,
                observer_pole: 35.0,
                ..DesignSpec::default()
            };
            let d = design(&params, &spec).unwrap();
            let dir = root.join(format!("{}-{choice}", label.len()));
            let got = run_c_core(&c_header(&d), &dir);
            let g = |k: &str| {
                *got.get(k)
                    .unwrap_or_else(|| panic!("{label}, {choice}: no {k:?} from test_header"))
            };
            let what = |k: &str| format!("{label}, header for {choice}: {k}");
            let t = spec.period();

            // The observer coefficients of every choice at the header's pole, against the
            // design's own discrete coefficients of that choice (continuous model + ZOH).
            for other in ObserverChoice::ALL {
                let want = design(
                    &params,
                    &DesignSpec {
                        observer_gain: other,
                        ..spec
                    },
                )
                .unwrap()
                .observer
                .discrete;
                let refd = design(
                    &reference,
                    &DesignSpec {
                        observer_gain: other,
                        ..spec
                    },
                )
                .unwrap()
                .observer
                .discrete;
                let c = other.as_str();
                let l_scale = want.l.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                let gy_scale = want.g_y.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                let mut moved = 0.0_f64;
                for i in 0..4 {
                    let key = format!("coef {c} l{i}");
                    assert_close(&what(&key), g(&key), want.l[i], l_scale, 1e-7);
                    let key = format!("coef {c} g_y{i}");
                    assert_close(&what(&key), g(&key), want.g_y[i], gy_scale, 1e-7);
                    moved = moved.max((g(&key) - refd.g_y[i]).abs() / gy_scale);
                }
                let key = format!("coef {c} g_u");
                let gu_scale = want.g_u.abs().max(refd.g_u.abs()).max(gy_scale);
                assert_close(&what(&key), g(&key), want.g_u, gu_scale, 1e-7);
                let key = format!("coef {c} k_z");
                assert_close(&what(&key), g(&key), 1.0 - want.a_z, 1.0 - want.a_z, 1e-7);
                // Not vacuous: these robots' coefficients are far from the reference ones.
                assert!(
                    moved > 1e-3,
                    "{label}, {c}: g_y is the reference one ({moved:e})"
                );
            }

            let k_scale = d.k_d.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            for i in 0..4 {
                let key = format!("cfg k{i}");
                assert_close(&what(&key), g(&key), d.k_d[i], k_scale, 1e-8);
            }
            assert_close(&what("r"), g("cfg wheel_r"), params.r, params.r, 1e-8);
            assert_eq!(
                g("cfg v_max_q24"),
                (params.V_max * 16_777_216.0).round(),
                "{}",
                what("V_max")
            );
            for (key, tau) in [
                ("cfg comp_1ma", sensing.complementary_tau_s),
                ("cfg rate_b", sensing.rate_filter_tau_s),
                ("cfg axle_c", sensing.axle_accel_tau_s),
            ] {
                let want = t / (tau + t);
                assert_close(&what(key), g(key), want, want, 1e-6);
            }
            assert_eq!(
                g("cfg bias_samples"),
                f64::from(sensing.bias_calibration_samples)
            );
            assert_eq!(g("default hfmc_enabled"), f64::from(u8::from(hfmc.enabled)));
            assert_eq!(g("default h_urad_per_ns"), (hfmc.h * 1e6).round());
            assert_close(&what("H T"), g("cfg h_dt"), hfmc.h * t, hfmc.h * t, 1e-7);
            assert_eq!(
                g("default dead_zone_lower_mn"),
                (hfmc.dead_zone_lower_n * 1e3).round()
            );
            assert_eq!(
                g("default dead_zone_upper_mn"),
                (hfmc.dead_zone_upper_n * 1e3).round()
            );
            assert_eq!(g("default observer"), choice.index() as f64);
            assert_eq!(g("default observer_pole_mrad_s"), 35_000.0);
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn c_firmware_runs_the_checked_in_header() {
    // The checked-in header is the reference design (the freshness check in `make test`
    // compares it with `wiprig design --emit c-header`); the same checks on it.
    if !have_gcc() {
        println!("note: gcc not found; skipping the C firmware header test");
        return;
    }
    let header =
        std::fs::read_to_string(firmware_dir().join("c/generated/wiprig_gains.h")).unwrap();
    let d = design(&Params::reference(), &DesignSpec::default()).unwrap();
    assert_eq!(
        header,
        c_header(&d),
        "firmware/c/generated/wiprig_gains.h is stale: regenerate it with \
         `cargo run --release --bin wiprig -- design --emit c-header > firmware/c/generated/wiprig_gains.h`"
    );
    let dir = std::env::temp_dir().join(format!("wiprig-c-header-ref-{}", std::process::id()));
    let got = run_c_core(&header, &dir);
    let want = d.observer.discrete;
    let scale = want.g_y.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    for i in 0..4 {
        let key = format!("coef moment g_y{i}");
        assert_close(&key, got[&key], want.g_y[i], scale, 1e-7);
    }
    assert_close("r", got["cfg wheel_r"], 0.15, 0.15, 1e-8);
    let _ = std::fs::remove_dir_all(&dir);
}
