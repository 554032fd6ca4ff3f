use super::stats::{Rng, bootstrap_diff, median_p95, quantile_select, quantile_sorted};
use super::*;
use crate::spec::CampaignSpec;

/// A standard normal draw (Box-Muller), from the gate's own generator so the data are fixed.
fn normal(rng: &mut Rng) -> f64 {
    let u1 = 1.0 - rng.uniform();
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn draws(seed: u64, n: usize, mean: f64, sd: f64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| mean + sd * normal(&mut rng)).collect()
}

/// Runs of one scenario with `metric` set to each value, and the length fields every run has.
fn runs(scenario: &str, metric: &str, values: &[f64]) -> Vec<Sample> {
    (values.iter().enumerate())
        .map(|(i, v)| Sample {
            label: format!("{scenario}[push_scale={i}]"),
            scenario: scenario.to_string(),
            metrics: BTreeMap::from([
                (metric.to_string(), *v),
                ("duration_s".to_string(), 30.0),
                ("samples".to_string(), 30_000.0),
            ]),
        })
        .collect()
}

fn metric<'a>(c: &'a Comparison, name: &str) -> &'a MetricComparison {
    (c.groups[0].metrics.iter())
        .find(|m| m.metric == name)
        .unwrap_or_else(|| panic!("{name} not compared: {c:?}"))
}

fn gate(json: &str) -> GateSpec {
    serde_json::from_str(json).unwrap()
}

#[test]
fn median_and_p95_match_a_sorted_array_reference() {
    let mut rng = Rng::new(7);
    for n in 1..60 {
        let v: Vec<f64> = (0..n).map(|_| normal(&mut rng)).collect();
        let mut s = v.clone();
        s.sort_by(f64::total_cmp);
        // The median the textbook way: the middle value, or the mean of the two middle ones.
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            (s[n / 2 - 1] + s[n / 2]) / 2.0
        };
        // The p95 by the definition: rank h = 0.95 (n - 1), interpolated between its neighbours.
        let h = 0.95 * (n - 1) as f64;
        let (k, f) = (h as usize, h.fract());
        let p95 = if k + 1 < n {
            s[k] * (1.0 - f) + s[k + 1] * f
        } else {
            s[k]
        };
        let (m, p) = median_p95(&v);
        assert!((m - median).abs() < 1e-12, "n {n}: median {m} vs {median}");
        assert!((p - p95).abs() < 1e-12, "n {n}: p95 {p} vs {p95}");
        // Selection (what the bootstrap uses) gives the same figures as sorting.
        for q in [0.0, 0.5, 0.95, 1.0] {
            let mut w = v.clone();
            assert_eq!(
                quantile_select(&mut w, q),
                quantile_sorted(&s, q),
                "n {n} q {q}"
            );
        }
    }
    // Known values: 21 values 0..=20 have median 10 and p95 19; 101 values 0..=100, 50 and 95.
    let v: Vec<f64> = (0..=20).map(f64::from).collect();
    assert_eq!(median_p95(&v), (10.0, 19.0));
    let v: Vec<f64> = (0..=100).rev().map(f64::from).collect();
    assert_eq!(median_p95(&v), (50.0, 95.0));
}

/// Against the closed form: for n draws of N(0, 1) a side, the sample median's standard error is
/// sqrt(pi / 2n) and the p95's sqrt(0.95 * 0.05 / n) / phi(1.645); the difference of two
/// independent sides has sqrt(2) times that, and a 95 % interval is 2 * 1.96 of it wide.
#[test]
fn the_bootstrap_interval_has_the_closed_form_width_and_covers_the_true_shift() {
    let n = 400;
    let (a, b) = (draws(1, n, 0.0, 1.0), draws(2, n, 0.5, 1.0));
    let (m, p) = bootstrap_diff(&a, &b, 4000, 0.95, 3);
    let se_median = (2.0 * std::f64::consts::PI / 2.0 / n as f64).sqrt();
    let phi = (-1.6449f64 * 1.6449 / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let se_p95 = (2.0 * 0.95 * 0.05 / n as f64).sqrt() / phi;
    let (w_median, w_p95) = (m[1] - m[0], p[1] - p[0]);
    let rel = |w: f64, se: f64| w / (2.0 * 1.96 * se);
    assert!(
        (0.8..1.2).contains(&rel(w_median, se_median)),
        "median width {w_median} vs {}",
        2.0 * 1.96 * se_median
    );
    assert!(
        (0.75..1.25).contains(&rel(w_p95, se_p95)),
        "p95 width {w_p95} vs {}",
        2.0 * 1.96 * se_p95
    );
    assert!(
        m[0] < 0.5 && 0.5 < m[1],
        "median interval {m:?} misses the shift 0.5"
    );
    assert!(
        p[0] < 0.5 && 0.5 < p[1],
        "p95 interval {p:?} misses the shift 0.5"
    );

    // A large-sample check of the coverage itself: over many experiments the 95 % interval of
    // the median's difference holds the true difference (0) about 95 % of the time.
    let trials = 300;
    let covered = (0..trials)
        .filter(|&t| {
            let (a, b) = (
                draws(100 + 2 * t, 60, 0.0, 1.0),
                draws(101 + 2 * t, 60, 0.0, 1.0),
            );
            let (m, _) = bootstrap_diff(&a, &b, 400, 0.95, t);
            m[0] <= 0.0 && 0.0 <= m[1]
        })
        .count();
    let share = covered as f64 / trials as f64;
    assert!((0.90..=0.99).contains(&share), "coverage {share}");
}

#[test]
fn the_same_seed_gives_the_same_intervals_and_another_seed_other_ones() {
    let (a, b) = (draws(4, 20, 14.3, 0.7), draws(5, 20, 14.4, 0.7));
    let once = bootstrap_diff(&a, &b, 2000, 0.95, 11);
    assert_eq!(once, bootstrap_diff(&a, &b, 2000, 0.95, 11));
    assert_ne!(once, bootstrap_diff(&a, &b, 2000, 0.95, 12));
    let (ra, rb) = (runs("s", "max_tilt_deg", &a), runs("s", "max_tilt_deg", &b));
    let c = compare(&ra, &rb, &GateSpec::new(), &Options::default());
    assert_eq!(c, compare(&ra, &rb, &GateSpec::new(), &Options::default()));
    let other = Options {
        seed: 99,
        ..Options::default()
    };
    let d = compare(&ra, &rb, &GateSpec::new(), &other);
    assert_ne!(
        metric(&c, "max_tilt_deg").median.ci,
        metric(&d, "max_tilt_deg").median.ci
    );
    assert_eq!(
        metric(&c, "max_tilt_deg").verdict,
        metric(&d, "max_tilt_deg").verdict
    );
}

/// Two Monte Carlo campaigns of the same controller: the spread of a max tilt of 14.3 deg
/// (0.7 deg), 20 runs a side, never a regression of the 0.5 deg tolerance.
#[test]
fn noise_is_not_a_regression() {
    for t in 0..40 {
        let a = runs("push", "max_tilt_deg", &draws(1000 + 2 * t, 20, 14.3, 0.7));
        let b = runs("push", "max_tilt_deg", &draws(1001 + 2 * t, 20, 14.3, 0.7));
        let c = compare(&a, &b, &GateSpec::new(), &Options::default());
        let m = metric(&c, "max_tilt_deg");
        assert_eq!(m.verdict, Verdict::Same, "trial {t}: {m:?}");
        assert_eq!(c.regressions, 0);
        assert_eq!(c.groups[0].kind, Kind::Distribution);
    }
}

#[test]
fn a_shift_well_beyond_the_tolerance_is_a_regression_and_the_reverse_an_improvement() {
    let a = runs("push", "max_tilt_deg", &draws(20, 20, 14.3, 0.7));
    let b = runs("push", "max_tilt_deg", &draws(21, 20, 21.5, 0.9));
    let c = compare(&a, &b, &GateSpec::new(), &Options::default());
    let m = metric(&c, "max_tilt_deg");
    assert_eq!(m.verdict, Verdict::Regression, "{m:?}");
    assert_eq!(m.median.verdict, Verdict::Regression);
    let ci = m.median.ci.unwrap();
    assert!(
        ci[0] > 0.5 && ci[0] <= m.median.delta && m.median.delta <= ci[1],
        "{ci:?}"
    );
    assert_eq!(m.median.tolerance.unwrap().value, 0.5);
    assert_eq!(m.median.tolerance.unwrap().source, "table");
    assert_eq!((c.regressions, c.regressed().count()), (1, 1));
    let back = compare(&b, &a, &GateSpec::new(), &Options::default());
    assert_eq!(metric(&back, "max_tilt_deg").verdict, Verdict::Improvement);
    // Higher is better: a robustness that dropped regressed.
    let a = runs("push", "robustness", &draws(22, 20, 0.28, 0.03));
    let b = runs("push", "robustness", &draws(23, 20, -0.08, 0.05));
    let c = compare(&a, &b, &GateSpec::new(), &Options::default());
    assert_eq!(metric(&c, "robustness").verdict, Verdict::Regression);
}

#[test]
fn single_runs_compare_the_difference_with_the_tolerance() {
    let one = |v: f64| runs("push", "max_tilt_deg", &[v]);
    let verdict = |a: f64, b: f64| {
        let c = compare(&one(a), &one(b), &GateSpec::new(), &Options::default());
        assert_eq!(c.groups[0].kind, Kind::Single);
        assert_eq!(metric(&c, "max_tilt_deg").median.ci, None);
        metric(&c, "max_tilt_deg").verdict
    };
    // A -0.006 % change of the tilt is no improvement; half a degree is the line.
    assert_eq!(verdict(14.3, 14.3 * (1.0 - 6e-5)), Verdict::Same);
    assert_eq!(verdict(14.3, 14.7), Verdict::Same);
    assert_eq!(verdict(14.3, 14.9), Verdict::Regression);
    assert_eq!(verdict(14.3, 13.7), Verdict::Improvement);
    // No direction: `changed` beyond its tolerance, never gated.
    let phi = |a: f64, b: f64| {
        let (a, b) = (
            runs("p", "final_phi_rad", &[a]),
            runs("p", "final_phi_rad", &[b]),
        );
        let c = compare(&a, &b, &GateSpec::new(), &Options::default());
        (
            metric(&c, "final_phi_rad").verdict,
            metric(&c, "final_phi_rad").gated,
            c.regressions,
        )
    };
    assert_eq!(phi(-12.4, -12.5), (Verdict::Same, false, 0));
    assert_eq!(phi(-12.4, -6.0), (Verdict::Changed, false, 0));
}

#[test]
fn the_campaign_gate_section_overrides_the_table() {
    let a = runs("push", "max_tilt_deg", &draws(30, 20, 14.3, 0.7));
    let b = runs("push", "max_tilt_deg", &draws(31, 20, 16.3, 0.7));
    let judge = |g: &GateSpec| {
        let c = compare(&a, &b, g, &Options::default());
        let m = metric(&c, "max_tilt_deg").clone();
        (m.median.verdict, m.p95.unwrap().verdict, m.verdict)
    };
    use Verdict::{Regression, Same};
    assert_eq!(
        judge(&GateSpec::new()),
        (Regression, Regression, Regression)
    );
    let loose_p95 = gate(r#"{"max_tilt_deg": {"p95_worse_by_at_most": 5}}"#);
    assert_eq!(judge(&loose_p95), (Regression, Same, Regression));
    let loose =
        gate(r#"{"max_tilt_deg": {"p95_worse_by_at_most": 5, "median_worse_by_at_most": 5}}"#);
    assert_eq!(judge(&loose), (Same, Same, Same));
    let c = compare(&a, &b, &loose, &Options::default());
    assert_eq!(
        metric(&c, "max_tilt_deg").median.tolerance.unwrap().source,
        "campaign"
    );
    // A single run is held to the stricter of the two.
    let (a1, b1) = (
        runs("p", "max_tilt_deg", &[14.0]),
        runs("p", "max_tilt_deg", &[15.0]),
    );
    let g =
        gate(r#"{"max_tilt_deg": {"p95_worse_by_at_most": 2, "median_worse_by_at_most": 0.8}}"#);
    assert_eq!(
        metric(&compare(&a1, &b1, &g, &Options::default()), "max_tilt_deg").verdict,
        Regression
    );
}

#[test]
fn the_gate_section_is_validated_naming_the_field() {
    let spec = |gate: &str| {
        CampaignSpec::from_json(&format!(
            r#"{{"name": "g", "scenarios": [{{"name": "s", "duration_s": 1}}], "gate": {gate}}}"#
        ))
    };
    assert!(spec(r#"{"max_tilt_deg": {"p95_worse_by_at_most": 0.5}}"#).is_ok());
    for (gate, field) in [
        (
            r#"{"max_tilt": {"p95_worse_by_at_most": 0.5}}"#,
            "gate.max_tilt",
        ),
        (
            r#"{"max_tilt_deg": {"p95_worse_by_at_most": -1}}"#,
            "gate.max_tilt_deg.p95_worse_by_at_most",
        ),
        (
            r#"{"max_tilt_deg": {"median_worse_by_at_most": -0.1}}"#,
            "gate.max_tilt_deg.median_worse_by_at_most",
        ),
        (
            r#"{"duration_s": {"median_worse_by_at_most": 1}}"#,
            "gate.duration_s",
        ),
        (
            r#"{"max_tilt_deg": {"p99_worse_by_at_most": 1}}"#,
            "gate.max_tilt_deg.p99_worse_by_at_most",
        ),
    ] {
        let e = spec(gate).unwrap_err();
        assert_eq!(e.field, field, "{gate}: {e}");
    }
    // Non-finite values cannot be written in JSON; the check still refuses them.
    let inf = GateSpec::from([(
        "max_tilt_deg".to_string(),
        GateRule {
            median_worse_by_at_most: Some(f64::INFINITY),
            p95_worse_by_at_most: None,
        },
    )]);
    assert_eq!(
        spec::validate(&inf).unwrap_err().field,
        "gate.max_tilt_deg.median_worse_by_at_most"
    );
    // Left out of a spec without one: a stored spec reads back the same.
    let plain =
        CampaignSpec::from_json(r#"{"name": "g", "scenarios": [{"name": "s", "duration_s": 1}]}"#)
            .unwrap();
    assert!(!serde_json::to_string(&plain).unwrap().contains("gate"));
}

#[test]
fn runs_group_by_scenario_without_their_sweep_point() {
    assert_eq!(
        scenario_name("push[push_scale=1.2,params.K_t=0.07]", true),
        "push"
    );
    assert_eq!(scenario_name("odd[name]", false), "odd[name]");
    assert_eq!(scenario_name("push", true), "push");
    let mut a = runs("push", "max_tilt_deg", &[14.0, 14.2]);
    a.extend(runs("gone", "max_tilt_deg", &[1.0]));
    let mut b = runs("push", "max_tilt_deg", &[14.1]);
    b.extend(runs("new", "max_tilt_deg", &[1.0]));
    let c = compare(&a, &b, &GateSpec::new(), &Options::default());
    assert_eq!(c.groups.len(), 1);
    assert_eq!(
        (c.groups[0].baseline_runs, c.groups[0].candidate_runs),
        (2, 1)
    );
    assert_eq!(c.only_in_baseline, ["gone"]);
    assert_eq!(c.only_in_candidate, ["new"]);
}

#[test]
fn runs_of_different_lengths_are_compared_with_a_warning() {
    let a = runs("push", "max_tilt_deg", &[14.0]);
    let mut b = runs("push", "max_tilt_deg", &[14.0]);
    b[0].metrics.insert("duration_s".into(), 10.0);
    b[0].metrics.insert("samples".into(), 10_000.0);
    let c = compare(&a, &b, &GateSpec::new(), &Options::default());
    assert_eq!(c.warnings.len(), 2, "{:?}", c.warnings);
    assert!(
        c.warnings[0].starts_with("push: runs of different lengths: baseline 30 s, candidate 10 s"),
        "{:?}",
        c.warnings
    );
    assert!(
        compare(&a, &a, &GateSpec::new(), &Options::default())
            .warnings
            .is_empty()
    );
}

#[test]
fn a_report_is_refused_naming_the_field() {
    for (text, field) in [
        ("[]", "campaign"),
        (r#"{"campaign": {"name": "x"}}"#, "runs"),
        (
            r#"{"campaign": {"name": "x"}, "runs": [{"verdict": "pass"}]}"#,
            "runs[0].scenario",
        ),
        (
            r#"{"campaign": {"name": "x"}, "runs": [{"scenario": "s", "verdict": "pass"}]}"#,
            "runs[0].metrics",
        ),
        (
            r#"{"campaign": {"name": "x"}, "runs": [{"scenario": "s", "metrics": {"max_tilt_deg": "x"}}]}"#,
            "runs[0].metrics.max_tilt_deg",
        ),
        (
            r#"{"campaign": {"name": "x", "gate": {"max_tilt_deg": {"p95_worse_by_at_most": -2}}}, "runs": []}"#,
            "campaign.gate.max_tilt_deg.p95_worse_by_at_most",
        ),
        (
            r#"{"campaign": {"name": "x", "gate": {"max_tilt_deg": {"p9": 1}}}, "runs": []}"#,
            "campaign.gate.max_tilt_deg",
        ),
        ("not json", "report"),
    ] {
        let e = report::parse(text).unwrap_err();
        assert!(e.field.starts_with(field), "{text}: {e}");
    }
    // An errored or invalid run is left out with its reason.
    let r = report::parse(r#"{"campaign": {"name": "x"}, "runs": [{"scenario": "s", "verdict": "error", "error": "no DUT"}, {"scenario": "t", "verdict": "invalid", "invalid": "late"}]}"#).unwrap();
    assert!(r.samples.is_empty());
    assert_eq!(r.left_out.len(), 2);
    assert!(
        r.left_out[0].contains("no DUT") && r.left_out[1].contains("late"),
        "{:?}",
        r.left_out
    );
}
