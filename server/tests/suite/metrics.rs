//! Run metrics and criteria against independent, direct computations on small hand-made series.

use wiprig_server::rig::criteria::{self, Criterion, CriterionError, Op};
use wiprig_server::rig::metrics::{
    LatencyHistogram, MetricsAccumulator, MetricsConfig, RunMetrics, Sample, StepWindow,
    TimingMetrics, Window, torque_nm,
};

const D: f64 = 0.70;

/// Deterministic pseudo-random numbers in [0, 1) (Knuth's MMIX LCG), no rand dependency.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn at(t: f64) -> Sample {
    Sample {
        t,
        ..Sample::default()
    }
}

fn config(dt: f64) -> MetricsConfig {
    MetricsConfig {
        sample_period_s: dt,
        push_height_m: D,
        ..MetricsConfig::default()
    }
}

fn run(cfg: MetricsConfig, samples: &[Sample]) -> RunMetrics {
    let mut acc = MetricsAccumulator::new(cfg);
    for s in samples {
        acc.push(s);
    }
    acc.finish()
}

/// Population mean and std by the textbook two-pass formula.
fn two_pass(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

#[test]
fn error_statistics_match_a_two_pass_computation() {
    let mut rng = Lcg(7);
    let samples: Vec<Sample> = (0..257)
        .map(|k| Sample {
            fd_true: 40.0 + 10.0 * rng.next(),
            fd_hat: 40.0 + 10.0 * rng.next() - 1.5,
            theta: 0.3 * (rng.next() - 0.5),
            theta_hat: 0.3 * (rng.next() - 0.5),
            ..at(k as f64 * 1e-3)
        })
        .collect();
    let m = run(config(1e-3), &samples);
    let err: Vec<f64> = samples.iter().map(|s| s.fd_hat - s.fd_true).collect();
    let (mean, std) = two_pass(&err);
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    let max_abs = err.iter().fold(0.0_f64, |a, e| a.max(e.abs()));
    assert!(
        close(m.fd_error_mean_n, mean, 1e-12),
        "{} vs {mean}",
        m.fd_error_mean_n
    );
    assert!(
        close(m.fd_error_std_n, std, 1e-12),
        "{} vs {std}",
        m.fd_error_std_n
    );
    assert!(
        close(m.fd_error_rms_n, rms, 1e-12),
        "{} vs {rms}",
        m.fd_error_rms_n
    );
    assert_eq!(m.fd_error_max_abs_n, max_abs);
    let td: Vec<f64> = samples
        .iter()
        .map(|s| s.fd_hat * D * s.theta_hat.cos() - s.fd_true * D * s.theta.cos())
        .collect();
    let td_rms = (td.iter().map(|e| e * e).sum::<f64>() / td.len() as f64).sqrt();
    assert!(close(m.td_error_rms_nm, td_rms, 1e-12));
    assert_eq!(m.samples, 257);
    assert!(close(m.duration_s, 0.257, 1e-12));
}

#[test]
fn welford_stays_accurate_over_a_long_run_with_a_large_offset() {
    // 60 s at 10 kHz: a 1 kN force with a 0.01 N alternating error. The naive sum of squares
    // loses this in cancellation; the run must also not store its samples to do it.
    let dt = 1e-4;
    let mut acc = MetricsAccumulator::new(config(dt));
    for k in 0..600_000u32 {
        let e = if k % 2 == 0 { 0.01 } else { -0.01 };
        acc.push(&Sample {
            fd_true: 1000.0,
            fd_hat: 1000.0 + 0.5 + e,
            ..at(f64::from(k) * dt)
        });
    }
    let m = acc.finish();
    assert_eq!(m.samples, 600_000);
    assert!(close(m.duration_s, 60.0, 1e-9), "{}", m.duration_s);
    assert!(close(m.fd_error_mean_n, 0.5, 1e-9), "{}", m.fd_error_mean_n);
    assert!(
        (m.fd_error_std_n - 0.01).abs() < 1e-9,
        "{}",
        m.fd_error_std_n
    );
}

#[test]
fn td_uses_cos_theta_true_and_cos_theta_hat_estimated() {
    // Equal forces, different angles: the torque error is purely the cos terms (eq. 9).
    let s = Sample {
        fd_true: 10.0,
        fd_hat: 10.0,
        theta: 0.5,
        theta_hat: 0.0,
        ..at(0.0)
    };
    let m = run(config(1e-3), &[s]);
    assert_eq!(m.fd_error_rms_n, 0.0);
    let want = (torque_nm(10.0, D, 0.0) - 10.0 * D * 0.5_f64.cos()).abs();
    assert!(
        close(m.td_error_rms_nm, want, 1e-12),
        "{} vs {want}",
        m.td_error_rms_nm
    );
    assert!(close(want, 7.0 * (1.0 - 0.5_f64.cos()), 1e-12));
}

#[test]
fn tilt_bound_is_strict_at_exactly_the_limit() {
    let limit = 20.0_f64.to_radians();
    let held = |theta: f64, fell: bool| {
        let s = [
            at(0.0),
            Sample {
                theta,
                fell,
                ..at(0.001)
            },
            at(0.002),
        ];
        run(config(1e-3), &s)
    };
    let m = held(limit, false);
    assert!(!m.tilt_bound_held, "exactly at the limit is not within it");
    assert_eq!(m.max_tilt_rad, limit);
    assert!(close(m.max_tilt_deg, 20.0, 1e-12));
    assert_eq!(m.get("tilt_bound_held"), Some(0.0));
    assert!(!held(-limit, false).tilt_bound_held, "either direction");
    let below = held(limit * (1.0 - 1e-12), false);
    assert!(below.tilt_bound_held);
    assert_eq!(below.get("tilt_bound_held"), Some(1.0));
    assert_eq!(below.get("fell"), Some(0.0));
    let fell = held(0.1, true);
    assert!(fell.fell && !fell.tilt_bound_held, "a fall voids the bound");
    assert_eq!(fell.get("fell"), Some(1.0));
}

#[test]
fn lag_of_a_first_order_estimate_is_tau_ln10_within_one_sample() {
    let (dt, tau, t_on) = (1e-3, 0.05, 1.0);
    for (f0, f1) in [(0.0, 10.0), (5.0, -5.0), (-2.0, 40.0)] {
        let samples: Vec<Sample> = (0..3000)
            .map(|k| {
                let t = k as f64 * dt;
                let (fd_true, fd_hat) = if t < t_on {
                    (f0, f0)
                } else {
                    (f1, f0 + (f1 - f0) * (1.0 - (-(t - t_on) / tau).exp()))
                };
                Sample {
                    fd_true,
                    fd_hat,
                    ..at(t)
                }
            })
            .collect();
        let m = run(config(dt), &samples);
        assert!(close(m.fd_change_onset_s.unwrap(), t_on, 1e-12));
        let lag = m.fd_estimate_lag_s.expect("lag measured");
        let want = tau * 10f64.ln();
        assert!((lag - want).abs() <= dt, "{f0}->{f1}: lag {lag} vs {want}");
        assert_eq!(m.get("fd_estimate_lag_s"), Some(lag));
    }
}

#[test]
fn lag_is_none_without_a_change_or_when_the_estimate_never_arrives() {
    let flat: Vec<Sample> = (0..100)
        .map(|k| Sample {
            fd_true: 3.0,
            fd_hat: 2.0,
            ..at(k as f64 * 1e-3)
        })
        .collect();
    let m = run(config(1e-3), &flat);
    assert_eq!((m.fd_change_onset_s, m.fd_estimate_lag_s), (None, None));
    assert!(
        m.missing_reason("fd_estimate_lag_s")
            .contains("never changed")
    );

    // The estimate stalls at 80 % of a 10 N step.
    let stalled: Vec<Sample> = (0..100)
        .map(|k| {
            let on = k >= 10;
            let f = if on { 10.0 } else { 0.0 };
            Sample {
                fd_true: f,
                fd_hat: 0.8 * f,
                ..at(k as f64 * 1e-3)
            }
        })
        .collect();
    let m = run(config(1e-3), &stalled);
    assert!(close(m.fd_change_onset_s.unwrap(), 0.01, 1e-12));
    assert_eq!(m.fd_estimate_lag_s, None);
    let c = Criterion {
        metric: "fd_estimate_lag_s".into(),
        op: Op::Lt,
        limit: 0.2,
        window: None,
    };
    let v = &criteria::evaluate(&[c], &m, &[], None)[0];
    assert!(
        !v.passed && v.value.is_none(),
        "a missing value never passes"
    );
    assert!(v.message.contains("never reached"), "{}", v.message);
}

#[test]
fn staircase_step_statistics_skip_the_settle_time_and_match_a_direct_computation() {
    let dt = 0.01;
    let steps = vec![
        StepWindow {
            start_s: 1.0,
            end_s: Some(3.0),
            true_force_n: 4.905,
        },
        StepWindow {
            start_s: 3.0,
            end_s: None,
            true_force_n: 9.81,
        },
    ];
    let settle = 0.5;
    let cfg = MetricsConfig {
        staircase_steps: steps.clone(),
        estimate_settle_s: settle,
        ..config(dt)
    };
    let noise = [0.2, -0.2, 0.1, -0.1, 0.05];
    let samples: Vec<Sample> = (0..500)
        .map(|k| {
            let t = k as f64 * dt;
            let (f, start) = match t {
                t if t < 1.0 => (0.0, 0.0),
                t if t < 3.0 => (4.905, 1.0),
                _ => (9.81, 3.0),
            };
            // A wild observer transient right after each step; it must not reach the stats.
            let fd_hat = if t - start < settle {
                100.0
            } else {
                f + 0.3 + noise[k % 5]
            };
            let theta = 0.05 * f / 4.905 + 0.001 * (k % 3) as f64;
            Sample {
                fd_true: f,
                fd_hat,
                theta,
                theta_hat: theta + 0.01,
                ..at(t)
            }
        })
        .collect();
    let m = run(cfg, &samples);
    assert_eq!(m.steps.len(), 2);
    for (st, w) in m.steps.iter().zip(&steps) {
        let end = w.end_s.unwrap_or(f64::INFINITY);
        let inside: Vec<&Sample> = samples
            .iter()
            .filter(|s| s.t >= w.start_s + settle && s.t < end)
            .collect();
        let fd: Vec<f64> = inside.iter().map(|s| s.fd_hat).collect();
        let td: Vec<f64> = inside
            .iter()
            .map(|s| s.fd_hat * D * s.theta_hat.cos())
            .collect();
        let td_true: Vec<f64> = inside
            .iter()
            .map(|s| s.fd_true * D * s.theta.cos())
            .collect();
        let ((fm, fs), (tm, ts), (true_m, _)) = (two_pass(&fd), two_pass(&td), two_pass(&td_true));
        assert_eq!(st.samples, inside.len() as u64);
        assert!(close(st.mean_fd_hat_n.unwrap(), fm, 1e-12));
        assert!(close(st.std_fd_hat_n.unwrap(), fs, 1e-9));
        assert!(close(st.mean_td_hat_nm.unwrap(), tm, 1e-12));
        assert!(close(st.std_td_hat_nm.unwrap(), ts, 1e-9));
        assert!(close(st.true_torque_nm, true_m, 1e-12));
        assert_eq!(st.true_force_n, w.true_force_n);
        assert!(st.mean_fd_hat_n.unwrap() < 20.0, "transient excluded");
    }
    assert_eq!(m.steps[0].end_s, 3.0);
    assert!(
        close(m.steps[1].end_s, 5.0, 1e-12),
        "open step ends with the run"
    );
    let worst = m
        .steps
        .iter()
        .map(|s| (s.mean_td_hat_nm.unwrap() - s.true_torque_nm).abs());
    let worst = worst.fold(0.0, f64::max);
    assert_eq!(m.get("step_td_error_max_abs_nm"), Some(worst));
    let rel = m.get("step_td_error_max_rel").unwrap();
    assert!(rel > 0.0 && rel < 0.2, "{rel}");
}

#[test]
fn saturation_fraction_counts_flags_and_samples_at_the_rail() {
    let samples: Vec<Sample> = (0..10)
        .map(|k| Sample {
            saturated: k < 3,
            voltage: if k == 5 { -24.0 } else { 3.0 },
            ..at(k as f64 * 1e-3)
        })
        .collect();
    let m = run(config(1e-3), &samples);
    assert!(close(m.saturation_fraction, 0.4, 1e-15));
    assert_eq!(m.max_abs_voltage_v, 24.0);
    let flags_only = run(
        MetricsConfig {
            v_max: f64::INFINITY,
            ..config(1e-3)
        },
        &samples,
    );
    assert!(close(flags_only.saturation_fraction, 0.3, 1e-15));
}

#[test]
fn windows_ignore_samples_outside_them() {
    let samples: Vec<Sample> = (0..300)
        .map(|k| {
            let t = k as f64 * 0.01;
            let inside = (1.0..2.0).contains(&t);
            let theta = if inside { 0.1 } else { 0.5 };
            Sample {
                theta,
                phi: t,
                fd_true: 1.0,
                fd_hat: if inside { 1.0 } else { 9.0 },
                ..at(t)
            }
        })
        .collect();
    let w = Window {
        from_s: Some(1.0),
        to_s: Some(2.0),
    };
    let mut acc = MetricsAccumulator::with_window(config(0.01), w);
    let mut whole = MetricsAccumulator::new(config(0.01));
    for s in &samples {
        acc.push(s);
        whole.push(s);
    }
    let (m, whole) = (acc.finish(), whole.finish());
    let inside = samples.iter().filter(|s| w.contains(s.t)).count() as u64;
    assert_eq!(m.samples, inside);
    assert_eq!(m.max_tilt_rad, 0.1);
    assert_eq!(m.fd_error_max_abs_n, 0.0);
    assert!(m.final_phi_rad < 2.0);
    assert!(close(m.duration_s, inside as f64 * 0.01, 1e-9));
    assert_eq!(whole.max_tilt_rad, 0.5);

    // A window the run never reaches has no values: its criteria fail, they do not pass.
    let late = Window {
        from_s: Some(10.0),
        to_s: None,
    };
    let mut empty = MetricsAccumulator::with_window(config(0.01), late);
    samples.iter().for_each(|s| empty.push(s));
    let empty = empty.finish();
    assert_eq!(empty.get("max_tilt_deg"), None);
    assert_eq!(empty.get("samples"), Some(0.0));
    let list: Vec<Criterion> = serde_json::from_str(
        r#"[{"metric": "max_tilt_deg", "op": "<", "limit": 20, "window": {"from_s": 1, "to_s": 2}},
            {"metric": "tilt_bound_held", "op": "==", "limit": 1, "window": {"from_s": 10}},
            {"metric": "max_tilt_deg", "op": "<", "limit": 20},
            {"metric": "fell", "op": "==", "limit": 0, "window": {"from_s": 1, "to_s": 2}}]"#,
    )
    .unwrap();
    criteria::validate(&list).unwrap();
    assert_eq!(
        criteria::windows(&list),
        vec![w, late],
        "distinct windows, first-use order"
    );
    let v = criteria::evaluate(&list, &whole, &[(w, m), (late, empty)], None);
    let passed: Vec<bool> = v.iter().map(|v| v.passed).collect();
    assert_eq!(passed, [true, false, false, true]);
    assert!(v[1].message.contains("no samples"), "{}", v[1].message);
    assert_eq!(v[0].window, Some(w));
    assert!(v[2].message.contains("FAIL") && v[2].value.is_some());
}

#[test]
fn criteria_work_in_both_directions_including_expected_falls() {
    let fell = run(
        config(1e-3),
        &[
            at(0.0),
            Sample {
                theta: 0.6,
                fell: true,
                ..at(0.001)
            },
        ],
    );
    let upright = run(
        config(1e-3),
        &[
            at(0.0),
            Sample {
                theta: 0.2,
                ..at(0.001)
            },
        ],
    );
    let list: Vec<Criterion> = serde_json::from_str(
        r#"[{"metric": "fell", "op": "==", "limit": 1},
            {"metric": "max_tilt_deg", "op": ">=", "limit": 20},
            {"metric": "max_tilt_deg", "op": "<", "limit": 20},
            {"metric": "max_tilt_rad", "op": "<=", "limit": 0.2},
            {"metric": "max_tilt_rad", "op": ">", "limit": 0.2}]"#,
    )
    .unwrap();
    criteria::validate(&list).unwrap();
    let verdicts = |m: &RunMetrics| -> Vec<bool> {
        criteria::evaluate(&list, m, &[], None)
            .iter()
            .map(|v| v.passed)
            .collect()
    };
    assert_eq!(verdicts(&fell), [true, true, false, false, true]);
    assert_eq!(verdicts(&upright), [false, false, true, true, false]);
    let v = &criteria::evaluate(&list, &fell, &[], None)[0];
    assert_eq!((v.value, v.op, v.limit), (Some(1.0), Op::Eq, 1.0));
    assert!(v.message.contains("pass"), "{}", v.message);
    assert!(criteria::all_passed(&[]));

    let json = serde_json::to_value(v).unwrap();
    assert_eq!(json["op"], "==");
    let bad: Result<Criterion, _> =
        serde_json::from_str(r#"{"metric": "fell", "op": "==", "limit": 1, "limt": 2}"#);
    assert!(bad.is_err(), "unknown fields are rejected");
    let bad_op: Result<Criterion, _> =
        serde_json::from_str(r#"{"metric": "fell", "op": "=", "limit": 1}"#);
    assert!(bad_op.is_err());
}

#[test]
fn unknown_metrics_and_bad_limits_are_rejected_with_useful_messages() {
    let ok = Criterion {
        metric: "fell".into(),
        op: Op::Eq,
        limit: 1.0,
        window: None,
    };
    let typo = Criterion {
        metric: "max_tilt_dge".into(),
        ..ok.clone()
    };
    let err = criteria::validate(&[ok.clone(), typo]).unwrap_err();
    assert!(matches!(
        &err,
        CriterionError::UnknownMetric { index: 1, .. }
    ));
    let msg = err.to_string();
    assert!(
        msg.contains("criteria[1]") && msg.contains("`max_tilt_dge`"),
        "{msg}"
    );
    assert!(msg.contains("did you mean `max_tilt_deg`"), "{msg}");
    for name in RunMetrics::NAMES.iter().chain(TimingMetrics::NAMES) {
        assert!(
            msg.contains(name),
            "valid names listed: {name} missing from {msg}"
        );
    }
    let nan = Criterion {
        limit: f64::NAN,
        ..ok.clone()
    };
    let msg = criteria::validate(&[nan]).unwrap_err().to_string();
    assert!(
        msg.contains("criteria[0]") && msg.contains("finite"),
        "{msg}"
    );
    let windowed_timing = Criterion {
        metric: "rtt_p99_us".into(),
        window: Some(Window {
            from_s: Some(1.0),
            to_s: None,
        }),
        ..ok.clone()
    };
    assert!(matches!(
        criteria::validate(&[windowed_timing]),
        Err(CriterionError::BadWindow { .. })
    ));
    let backwards = Criterion {
        window: Some(Window {
            from_s: Some(2.0),
            to_s: Some(1.0),
        }),
        ..ok
    };
    assert!(
        criteria::validate(&[backwards])
            .unwrap_err()
            .to_string()
            .contains("empty")
    );
}

#[test]
fn every_listed_name_is_answered_and_serialized_under_its_design_name() {
    let cfg = MetricsConfig {
        staircase_steps: vec![StepWindow {
            start_s: 0.0,
            end_s: None,
            true_force_n: 5.0,
        }],
        estimate_settle_s: 0.0,
        ..config(1e-3)
    };
    let samples: Vec<Sample> = (0..50)
        .map(|k| {
            let f = if k >= 10 { 5.0 } else { 0.0 };
            Sample {
                fd_true: f,
                fd_hat: f,
                ..at(k as f64 * 1e-3)
            }
        })
        .collect();
    let m = run(cfg, &samples);
    for name in RunMetrics::NAMES {
        // Set from the criteria's verdicts, after the accumulator (a run has it; this
        // accumulator's figures alone do not).
        if *name == "robustness" {
            assert_eq!(m.get(name), None);
            continue;
        }
        assert!(m.get(name).is_some(), "{name}: {}", m.missing_reason(name));
    }
    assert_eq!(m.get("no_such_metric"), None);
    let json = serde_json::to_value(&m).unwrap();
    let design = [
        "max_tilt_rad",
        "max_tilt_deg",
        "tilt_limit_deg",
        "tilt_bound_held",
        "fell",
        "fd_error_mean_n",
        "fd_error_std_n",
        "fd_error_rms_n",
        "fd_error_max_abs_n",
        "td_error_rms_nm",
        "fd_estimate_lag_s",
        "steps",
        "final_phi_rad",
        "max_abs_phi_rad",
        "max_abs_voltage_v",
        "saturation_fraction",
        "samples",
        "duration_s",
    ];
    for key in design {
        assert!(json.get(key).is_some(), "{key} missing from {json}");
    }
    let back: RunMetrics = serde_json::from_value(json).unwrap();
    assert_eq!(back, m);
}

#[test]
fn histogram_percentiles_match_sorting_within_the_documented_resolution() {
    let mut rng = Lcg(42);
    let mut h = LatencyHistogram::new();
    let mut raw = Vec::new();
    for i in 0..5000 {
        let u = rng.next();
        let v = match i % 10 {
            0..=6 => 800.0 * u,                    // the linear range
            7 | 8 => 1024.0 + 60_000.0 * u,        // the log range
            _ if u < 0.2 => 200_000.0 * (1.0 + u), // overflow
            _ => 50.0 * u,
        };
        h.record(v);
        raw.push(v);
    }
    raw.sort_by(f64::total_cmp);
    assert_eq!(h.count(), 5000);
    assert_eq!(h.max(), raw.last().copied());
    for q in [0.0, 0.01, 0.1, 0.5, 0.9, 0.95, 0.99, 0.999, 1.0] {
        let rank = ((q * raw.len() as f64).ceil() as usize).clamp(1, raw.len());
        let exact = raw[rank - 1];
        let got = h.quantile(q).unwrap();
        let res = LatencyHistogram::resolution_us(exact);
        assert!(
            got >= exact && got - exact < res,
            "q {q}: {got} vs {exact} (res {res})"
        );
        if exact < 1024.0 {
            assert!(got - exact < 1.0);
        } else if exact < 131_072.0 {
            assert!(got - exact <= exact / 64.0, "q {q}: relative resolution");
        }
    }
    let total: u64 = h.buckets().iter().map(|b| b.1).sum();
    assert_eq!(total, 5000);

    // Whole microseconds are reported exactly.
    let mut ints = LatencyHistogram::new();
    let mut vals: Vec<f64> = (0..3000).map(|_| (rng.next() * 900.0).floor()).collect();
    vals.iter().for_each(|&v| ints.record(v));
    vals.sort_by(f64::total_cmp);
    assert_eq!(ints.quantile(0.99), Some(vals[2969]));
    assert_eq!(ints.quantile(0.5), Some(vals[1499]));
    assert_eq!(LatencyHistogram::new().quantile(0.5), None);
}

#[test]
fn timing_metrics_answer_by_name_and_lockstep_jitter_fails_with_a_reason() {
    let mut lockstep = TimingMetrics {
        frames_lost: 2,
        ..TimingMetrics::default()
    };
    let mut rtt = LatencyHistogram::new();
    (1..=100).for_each(|v| rtt.record(f64::from(v)));
    lockstep.set_rtt(&rtt);
    assert_eq!(lockstep.get("rtt_p50_us"), Some(50.0));
    assert_eq!(lockstep.get("rtt_p99_us"), Some(99.0));
    assert_eq!(lockstep.get("frames_lost"), Some(2.0));
    assert_eq!(lockstep.get("period_jitter_p99_us"), None);

    let m = run(config(1e-3), &[at(0.0)]);
    let list: Vec<Criterion> = serde_json::from_str(
        r#"[{"metric": "period_jitter_p99_us", "op": "<", "limit": 100},
            {"metric": "frames_lost", "op": "<=", "limit": 2},
            {"metric": "rtt_p99_us", "op": "<", "limit": 50}]"#,
    )
    .unwrap();
    let v = criteria::evaluate(&list, &m, &[], Some(&lockstep));
    assert_eq!(
        v.iter().map(|v| v.passed).collect::<Vec<_>>(),
        [false, true, false]
    );
    assert!(v[0].message.contains("lockstep"), "{}", v[0].message);
    assert!(
        !criteria::evaluate(&list[1..2], &m, &[], None)[0].passed,
        "no timing at all"
    );

    let mut real_time = lockstep.clone();
    let mut jitter = LatencyHistogram::new();
    [3.0, 7.0, 12.0, 2000.0]
        .iter()
        .for_each(|&v| jitter.record(v));
    real_time.set_jitter(&jitter, 1);
    assert_eq!(real_time.get("period_jitter_max_us"), Some(2000.0));
    assert_eq!(real_time.get("overruns"), Some(1.0));
    assert_eq!(real_time.jitter_histogram.len(), 4);
    assert!(!criteria::evaluate(&list[..1], &m, &[], Some(&real_time))[0].passed);
}

#[test]
fn lag_of_a_delayed_noisy_estimate_of_a_push_is_its_delay_not_a_sample() {
    // A 1 s half-sine push of 50 N; the estimate is the force 40 ms late plus noise of about
    // 3 N (a deterministic LCG, uniform in +-5 N): noise crosses any fraction of the change so
    // far at the onset, but not 90 % of the push's peak for 5 samples running.
    let (dt, delay, t_on) = (1e-3, 0.04, 0.5);
    let push = |t: f64| {
        if (t_on..t_on + 1.0).contains(&t) {
            50.0 * (std::f64::consts::PI * (t - t_on)).sin()
        } else {
            0.0
        }
    };
    let mut state: u64 = 12345;
    let mut noise = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 10.0
    };
    let samples: Vec<Sample> = (0..3000)
        .map(|k| {
            let t = k as f64 * dt;
            Sample {
                fd_true: push(t),
                fd_hat: push(t - delay) + noise(),
                ..at(t)
            }
        })
        .collect();
    let m = run(config(dt), &samples);
    let lag = m.fd_estimate_lag_s.expect("lag measured");
    // Noise moves the estimate's crossing by a few samples around the delay (the level is
    // crossed where the sine is flat, so a 5 N sample shifts it by up to ~20 ms): close to
    // 40 ms, and far from the one-sample lag the old reading gave.
    assert!((lag - delay).abs() < 0.025, "lag {lag}");
    assert!(lag > 10.0 * dt, "lag {lag}");
    // The same without noise is the delay to within a sample.
    let clean: Vec<Sample> = (0..3000)
        .map(|k| {
            let t = k as f64 * dt;
            Sample {
                fd_true: push(t),
                fd_hat: push(t - delay),
                ..at(t)
            }
        })
        .collect();
    let lag = run(config(dt), &clean).fd_estimate_lag_s.unwrap();
    assert!((lag - delay).abs() <= dt, "clean lag {lag}");
}
