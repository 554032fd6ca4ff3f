use super::*;
use std::collections::HashSet;

/// A run where every figure was measured, each field a different value (so a getter reading the
/// wrong field shows).
fn full_run() -> RunMetrics {
    let step = |start_s: f64, true_torque_nm: f64, mean: f64, std: f64| StepStats {
        start_s,
        end_s: start_s + 5.0,
        true_force_n: true_torque_nm / 0.2,
        true_torque_nm,
        mean_fd_hat_n: Some(mean / 0.2),
        std_fd_hat_n: Some(std / 0.2),
        mean_td_hat_nm: Some(mean),
        std_td_hat_nm: Some(std),
        samples: 100,
    };
    RunMetrics {
        max_tilt_rad: 0.1,
        max_tilt_deg: 5.7,
        tilt_limit_deg: 20.0,
        tilt_bound_held: true,
        fell: false,
        fd_error_mean_n: 0.3,
        fd_error_std_n: 0.4,
        fd_error_rms_n: 0.5,
        fd_error_max_abs_n: 0.6,
        td_error_rms_nm: 0.7,
        fd_estimate_lag_s: Some(0.8),
        fd_change_onset_s: Some(0.9),
        steps: vec![step(0.0, 2.0, 2.15, 0.11), step(5.0, 4.0, 4.52, 0.33)],
        final_phi_rad: 1.1,
        max_abs_phi_rad: 1.2,
        max_abs_voltage_v: 1.3,
        saturation_fraction: 0.01,
        samples: 1000,
        nonfinite_samples: 12,
        duration_s: 1.4,
        robustness: Some(0.25),
    }
}

fn full_timing() -> TimingMetrics {
    TimingMetrics {
        period_jitter_p50_us: Some(2.0),
        period_jitter_p99_us: Some(3.0),
        period_jitter_max_us: Some(4.0),
        overruns: Some(5),
        rtt_p50_us: Some(6.0),
        rtt_p99_us: Some(7.0),
        frames_lost: 8,
        crc_errors: 9,
        late_replies: 10,
        jitter_histogram: vec![(1.0, 3)],
        line: Some(crate::line::LineReport {
            baud: 446_429,
            dut_compute_us: 150.0,
            budget: String::new(),
            transport_delay_mean_periods: 11.0,
            transport_delay_max_periods: 14.0,
            applied_delay_mean_periods: Some(1.0),
            applied_delay_max_periods: Some(1.0),
            replies: 13,
        }),
    }
}

#[test]
fn names_are_unique_snake_case_and_described() {
    let mut seen = HashSet::new();
    for d in METRICS {
        assert!(seen.insert(d.name), "{} is in the table twice", d.name);
        assert!(
            (d.name.bytes()).all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_'),
            "{}",
            d.name
        );
        assert!(
            !d.unit.is_empty() && !d.description.is_empty(),
            "{}",
            d.name
        );
    }
}

/// The stored row order and `NAMES` are table order only while the run rows come first.
#[test]
fn run_rows_come_before_timing_rows_and_names_follow_the_table() {
    let first_timing = METRICS.iter().position(|d| d.group() == Group::Timing);
    let first_timing = first_timing.unwrap_or(METRICS.len());
    assert!(
        METRICS[first_timing..]
            .iter()
            .all(|d| d.group() == Group::Timing)
    );
    let table: Vec<_> = METRICS.iter().map(|d| d.name).collect();
    let names: Vec<_> = (RunMetrics::NAMES.iter())
        .chain(TimingMetrics::NAMES)
        .copied()
        .collect();
    assert_eq!(table, names);
    assert_eq!(RunMetrics::NAMES.len(), first_timing);
}

#[test]
fn every_name_is_reachable_through_get() {
    let (run, timing) = (full_run(), full_timing());
    for d in METRICS {
        let v = d.value(&run, &timing);
        assert!(
            v.is_some(),
            "{}: no value from a fully measured run",
            d.name
        );
        assert_eq!(d.field(&run, &timing), v, "{}", d.name);
        let (by_run, by_timing) = (run.get(d.name), timing.get(d.name));
        match d.group() {
            Group::Run => assert_eq!((by_run, by_timing), (v, None), "{}", d.name),
            Group::Timing => assert_eq!((by_run, by_timing), (None, v), "{}", d.name),
        }
        assert_eq!(find(d.name).map(|f| f.name), Some(d.name));
    }
    // Every field-backed figure reads its own field (all differ in the fixture).
    let values: Vec<f64> = (METRICS.iter())
        .filter_map(|d| d.value(&run, &timing))
        .filter(|v| ![0.0, 1.0].contains(v))
        .collect();
    let distinct: HashSet<u64> = values.iter().map(|v| v.to_bits()).collect();
    assert_eq!(
        distinct.len(),
        values.len(),
        "two names read the same field: {values:?}"
    );
    assert_eq!(run.get("max_tilt_deg"), Some(5.7));
    let near = |name: &str, want: f64| {
        let v = run.get(name).unwrap();
        assert!((v - want).abs() < 1e-12, "{name}: {v} vs {want}");
    };
    near("step_td_error_max_abs_nm", 0.52);
    near("step_td_error_max_rel", 0.13);
    near("step_td_std_max_nm", 0.33);
    assert_eq!(timing.get("overruns"), Some(5.0));
    assert_eq!(run.get("no_such_metric"), None);
    assert_eq!(timing.get("no_such_metric"), None);
}

/// The `None` rules criteria rely on: an empty window answers only its configured figures and
/// counts; one whose every sample was non-finite also the fall and the saturation.
#[test]
fn a_run_without_usable_samples_answers_only_what_needs_none() {
    let mut empty = full_run();
    (empty.samples, empty.nonfinite_samples) = (0, 0);
    let answered: Vec<_> = (RunMetrics::NAMES.iter())
        .filter(|n| empty.get(n).is_some())
        .copied()
        .collect();
    // The robustness is the criteria's judgement, set after them: an empty run's failed
    // criteria still have margins.
    let always = [
        "tilt_limit_deg",
        "samples",
        "nonfinite_samples",
        "duration_s",
        "robustness",
    ];
    assert_eq!(answered, always);

    let mut broken = full_run();
    (broken.samples, broken.nonfinite_samples) = (10, 10);
    let answered: Vec<_> = (RunMetrics::NAMES.iter())
        .filter(|n| broken.get(n).is_some())
        .copied()
        .collect();
    assert_eq!(
        answered,
        [
            "tilt_limit_deg",
            "fell",
            "saturation_fraction",
            "samples",
            "nonfinite_samples",
            "duration_s",
            "robustness"
        ]
    );
    // `field` shows the struct as it is, whatever the samples.
    assert_eq!(METRICS[1].field(&empty, &full_timing()), Some(5.7));
}

#[test]
fn metric_values_are_every_measured_name_in_names_order() {
    let lockstep = TimingMetrics {
        period_jitter_p50_us: None,
        period_jitter_p99_us: None,
        period_jitter_max_us: None,
        overruns: None,
        ..full_timing()
    };
    let mut no_lag = full_run();
    no_lag.fd_estimate_lag_s = None;
    for (run, timing) in [(full_run(), full_timing()), (no_lag, lockstep)] {
        let by_names: Vec<(&str, f64)> = (RunMetrics::NAMES.iter())
            .filter_map(|&n| run.get(n).map(|v| (n, v)))
            .chain((TimingMetrics::NAMES.iter()).filter_map(|&n| timing.get(n).map(|v| (n, v))))
            .collect();
        assert_eq!(metric_values(&run, &timing), by_names);
    }
}

#[test]
fn headline_columns_are_ordered_from_zero_and_fit_their_labels() {
    let cols = headline();
    assert!(!cols.is_empty());
    for (i, (d, h)) in cols.iter().enumerate() {
        assert_eq!(h.order as usize, i, "{}", d.name);
        assert!(
            h.cli_label.is_ascii() && h.cli_label.len() <= h.cli_width,
            "{}",
            d.name
        );
        assert!(!h.title.is_empty(), "{}", d.name);
    }
}

/// A campaign's run rows in the API read the headline figures from the stored run record's
/// fields, so a headline metric must be a field of [`RunMetrics`] (not a derived figure).
#[test]
fn headline_metrics_are_fields_of_the_run_record() {
    let record = serde_json::to_value(full_run()).unwrap();
    for (d, _) in headline() {
        assert_eq!(d.group(), Group::Run, "{}", d.name);
        assert!(record[d.name].is_number(), "{}", d.name);
    }
}

/// A tolerance is a positive, finite figure; a metric with a better direction has one (else the
/// gate could never judge it), and a configured figure or a count of what was recorded has none.
#[test]
fn gate_tolerances_are_positive_and_every_directed_metric_has_one() {
    for d in METRICS {
        if let Some(t) = d.gate_tolerance {
            assert!(t.is_finite() && t > 0.0, "{}: {t}", d.name);
        }
        if d.better != Better::None {
            assert!(
                d.gate_tolerance.is_some(),
                "{} has a direction but no tolerance",
                d.name
            );
        }
    }
    for name in [
        "tilt_limit_deg",
        "samples",
        "duration_s",
        "nonfinite_samples",
    ] {
        assert_eq!(find(name).unwrap().gate_tolerance, None, "{name}");
    }
    // The same half degree, whichever unit the tilt is read in.
    let (rad, deg) = (find("max_tilt_rad").unwrap(), find("max_tilt_deg").unwrap());
    assert!((rad.gate_tolerance.unwrap().to_degrees() - deg.gate_tolerance.unwrap()).abs() < 1e-12);
}
