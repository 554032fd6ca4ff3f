//! Robustness over a sweep that crosses the controller's limit: each run's robustness is
//! positive exactly when it passed, each criterion's margin is what its own figures give by
//! hand (the tilt bound's from the largest tilt against the bound, a threshold's from its value
//! against its limit), and a run's is its weakest criterion's.

use wiprig_server::rig::campaign::run_all;
use wiprig_server::rig::criteria::Op;
use wiprig_server::rig::link::{LinkKind, SerialDevices};
use wiprig_server::rig::plan::{Limits, Plan};
use wiprig_server::rig::presets::preset;
use wiprig_server::rig::sink::NoSink;
use wiprig_server::rig::spec::CampaignSpec;

/// paper-b's HFMC-on push, 6 s, swept in push scale from easy to far past the bound, judged
/// on the tilt bound, a tilt threshold and an estimate-error threshold.
fn sweep() -> CampaignSpec {
    let mut spec = preset("paper-b").unwrap();
    spec.link = LinkKind::InProcess;
    let on = spec
        .scenarios
        .iter()
        .position(|s| s.name.contains("on"))
        .unwrap();
    let mut scenario = spec.scenarios[on].clone();
    scenario.duration_s = 6.0;
    scenario.criteria = serde_json::from_value(serde_json::json!([
        {"metric": "tilt_bound_held", "op": "==", "limit": 1},
        {"metric": "max_tilt_deg", "op": "<", "limit": 16},
        {"metric": "fd_error_rms_n", "op": "<=", "limit": 30}
    ]))
    .unwrap();
    spec.scenarios = vec![scenario];
    spec.sweep = serde_json::from_value(serde_json::json!({
        "cartesian": {"push_scale": [0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0]}
    }))
    .unwrap();
    spec
}

#[test]
fn robustness_is_positive_exactly_when_a_run_passes_and_matches_its_figures() {
    let plan = Plan::build(sweep(), &Limits::default()).unwrap();
    let finished = run_all(&plan, 2, &SerialDevices::Paths, |_| NoSink, |_, _, _, _| {});
    let (mut passed, mut failed) = (0, 0);
    let mut seen = String::new();
    for f in finished {
        let r = f.result.unwrap();
        let m = &r.metrics;
        seen += &format!(
            "\n{}: tilt {:.2} deg, fd rms {:.2} N, end {:?}",
            r.scenario, m.max_tilt_deg, m.fd_error_rms_n, r.end
        );
        let robustness = m.robustness.expect("a run with criteria has a robustness");
        assert_eq!(robustness > 0.0, r.passed, "{}: {robustness}", r.scenario);
        if r.passed {
            passed += 1;
        } else {
            failed += 1;
        }
        // Each margin from the verdict's own figures, by hand.
        let mut weakest = f64::INFINITY;
        for v in &r.criteria {
            let expected = match (v.metric.as_str(), v.op) {
                ("tilt_bound_held", _) => (m.tilt_limit_deg - m.max_tilt_deg) / m.tilt_limit_deg,
                (_, Op::Lt | Op::Le) => (v.limit - v.value.unwrap()) / v.limit.abs(),
                _ => unreachable!(),
            };
            assert!(
                (v.robustness - expected).abs() <= 1e-12 * expected.abs().max(1.0),
                "{}: {} margin {} vs {expected}",
                r.scenario,
                v.metric,
                v.robustness
            );
            assert_eq!(
                v.robustness > 0.0,
                v.passed,
                "{}: {}",
                r.scenario,
                v.message
            );
            weakest = weakest.min(v.robustness);
        }
        assert_eq!(robustness, weakest);
    }
    // The sweep crosses the limit: both kinds of run are there.
    assert!(
        passed >= 2 && failed >= 2,
        "{passed} passed, {failed} failed:{seen}"
    );
}

#[test]
fn robustness_cannot_be_a_criterion() {
    let mut spec = sweep();
    spec.scenarios[0].criteria = serde_json::from_value(
        serde_json::json!([{"metric": "robustness", "op": ">", "limit": 0}]),
    )
    .unwrap();
    let e = Plan::build(spec, &Limits::default()).unwrap_err();
    assert!(e.to_string().contains("robustness"), "{e}");
}
