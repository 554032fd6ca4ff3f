//! Sweeps: grid and Monte Carlo expansion, parameters really applied, reproducible draws, and
//! parallel runs equal to serial ones.

use wiprig_server::rig::campaign::{Finished, run_all};
use wiprig_server::rig::link::SerialDevices;
use wiprig_server::rig::plan::{Limits, Plan};
use wiprig_server::rig::sink::SeriesCollector;
use wiprig_server::rig::spec::CampaignSpec;

fn plan(spec: &CampaignSpec) -> Plan {
    Plan::build(spec.clone(), &Limits::default()).unwrap()
}

fn run(plan: &Plan, workers: usize) -> Vec<Finished<SeriesCollector>> {
    run_all(
        plan,
        workers,
        &SerialDevices::Paths,
        |_| SeriesCollector::default(),
        |_, _, _, _| {},
    )
}

fn spec(sweep_json: &str) -> CampaignSpec {
    let text = format!(
        r#"{{
  "name": "sweep", "link": "in-process", "seed": 3,
  "controller": {{"hfmc": false}},
  "scenarios": [{{
    "name": "push", "duration_s": 3.0,
    "disturbance": [{{"type": "half_sine", "start_s": 0.5, "duration_s": 1.0, "peak_n": 40}}]
  }}],
  "sweep": {sweep_json}
}}"#
    );
    CampaignSpec::from_json(&text).unwrap()
}

#[test]
fn a_grid_runs_every_combination_with_its_values_applied() {
    let s =
        spec(r#"{"cartesian": {"push_scale": [0.5, 1.0], "upper_weight_kg": [0.0, 5.0, 10.0]}}"#);
    let plan = plan(&s);
    let plans = &plan.runs;
    assert_eq!(plans.len(), 6);
    assert_eq!(plans[0].label, "push[push_scale=0.5,upper_weight_kg=0]");
    let results = run(&plan, 2);
    assert_eq!(results.len(), 6);
    let tilt = |i: usize| results[i].result.as_ref().unwrap().metrics.max_tilt_rad;
    // Half the push, less tilt, at every weight.
    for w in 0..3 {
        assert!(
            tilt(w) < tilt(3 + w),
            "weight index {w}: {} vs {}",
            tilt(w),
            tilt(3 + w)
        );
    }
    // The weight changes the plant: same push, different response.
    assert_ne!(tilt(3), tilt(4));
    assert_ne!(tilt(4), tilt(5));
    // A sweep point replays on its own: its spec is an ordinary campaign.
    let single = plans[4].spec();
    assert!(single.sweep.is_empty() && single.scenarios.len() == 1);
    assert_eq!(single.plant.params["upper_weight_kg"], 5.0);
}

#[test]
fn monte_carlo_draws_are_reproducible_from_their_seed() {
    let s = spec(
        r#"{"monte_carlo": {"runs": 5, "seed": 42, "ranges": {"push_scale": [0.5, 1.5], "params.K_t": [0.063, 0.077]}}}"#,
    );
    let (a, b) = (plan(&s).runs, plan(&s).runs);
    assert_eq!(a, b);
    assert_eq!(a.len(), 5);
    for p in &a {
        let v: std::collections::BTreeMap<_, _> = p.values.iter().cloned().collect();
        assert!(
            (0.5..=1.5).contains(&v["push_scale"]) && (0.063..=0.077).contains(&v["params.K_t"])
        );
    }
    let other =
        spec(r#"{"monte_carlo": {"runs": 5, "seed": 43, "ranges": {"push_scale": [0.5, 1.5]}}}"#);
    assert_ne!(
        plan(&other).runs[0].values[0].1,
        a[0].values
            .iter()
            .find(|(n, _)| n == "push_scale")
            .unwrap()
            .1
    );
}

#[test]
fn parallel_runs_give_the_serial_results_in_plan_order() {
    let s = spec(r#"{"cartesian": {"push_scale": [0.25, 0.5, 0.75, 1.0]}}"#);
    let plan = plan(&s);
    let serial = run(&plan, 1);
    let mut seen = 0;
    let parallel = run_all(
        &plan,
        2,
        &SerialDevices::Paths,
        |_| SeriesCollector::default(),
        |done, total, _, _| {
            seen += 1;
            assert!(done <= total);
        },
    );
    assert_eq!(seen, 4);
    for (a, b) in serial.iter().zip(&parallel) {
        assert_eq!(a.run, b.run);
        assert!(a.result.is_ok() && b.result.is_ok());
        assert_eq!(
            a.sink.series().channel("theta"),
            b.sink.series().channel("theta"),
            "{}",
            plan.runs[a.run].label
        );
    }
}

#[test]
fn bad_sweeps_are_refused_naming_the_parameter() {
    let base = |sweep: &str| {
        format!(
            r#"{{"name": "s", "link": "in-process", "scenarios": [{{"name": "x", "duration_s": 1}}], "sweep": {sweep}}}"#
        )
    };
    for (sweep, needle) in [
        (
            r#"{"cartesian": {"push_strength": [1]}}"#,
            "sweep.cartesian.push_strength",
        ),
        (
            r#"{"cartesian": {"push_scale": []}}"#,
            "sweep.cartesian.push_scale",
        ),
        (
            r#"{"monte_carlo": {"runs": 0, "ranges": {}}}"#,
            "sweep.monte_carlo.runs",
        ),
        (
            r#"{"monte_carlo": {"runs": 2, "ranges": {"params.K_t": [0.08, 0.06]}}}"#,
            "params.K_t",
        ),
        (r#"{"cartesian": {"params.Q": [1]}}"#, "params.Q"),
    ] {
        let err = Plan::build(
            CampaignSpec::parse(&base(sweep)).unwrap(),
            &Limits::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains(needle), "{needle}: {err}");
    }
    // A combination the body cannot take is refused when the plan is built, naming the key.
    let s = CampaignSpec::parse(&base(r#"{"cartesian": {"upper_weight_kg": [-1]}}"#)).unwrap();
    let err = Plan::build(s, &Limits::default()).unwrap_err().to_string();
    assert!(err.contains("upper_weight_kg"), "{err}");
}
