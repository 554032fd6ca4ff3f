//! The worst-case search: on a stated task, how many runs CMA-ES needs to first falsify the
//! controller, against random search over the same box, as the median over seeds (the measure
//! ARCH-COMP's falsification reports use); and the wall time of an envelope of about 300 runs on
//! 2 workers, against the same envelope on 1.
//!
//! The task: paper-b's HFMC-on scenario (6 s) must keep the 20° tilt bound; the search varies
//! the push's scale in [0.2, 1.0] and the upper weight in [0, 10] kg. Only a corner of that box
//! (a strong push on a light upper body, about 3 % of it) tips the robot past the bound.

use super::{Figure, Options};
use std::time::Instant;
use wiprig_rig::presets::preset;
use wiprig_rig::search::{self, LocalRuns, SearchSpec};
use wiprig_rig::spec::CampaignSpec;

fn task() -> anyhow::Result<(CampaignSpec, usize)> {
    let mut spec = preset("paper-b").ok_or_else(|| anyhow::anyhow!("no paper-b preset"))?;
    spec.link = wiprig_rig::link::LinkKind::InProcess;
    let on = (spec.scenarios.iter())
        .position(|s| s.name.contains("on"))
        .ok_or_else(|| anyhow::anyhow!("no HFMC-on scenario"))?;
    let mut scenario = spec.scenarios[on].clone();
    scenario.duration_s = 6.0;
    scenario.criteria = serde_json::from_value(serde_json::json!([
        {"metric": "tilt_bound_held", "op": "==", "limit": 1}
    ]))?;
    spec.scenarios = vec![scenario];
    Ok((spec, 0))
}

fn search_spec(method: &str, budget: u32, seed: u64) -> anyhow::Result<SearchSpec> {
    Ok(serde_json::from_value(serde_json::json!({
        "scenario": 0, "method": method, "budget": budget, "seed": seed,
        "vary": {"push_scale": [0.2, 1.0], "upper_weight_kg": [0.0, 10.0]}
    }))?)
}

/// Runs to the first falsification (`budget + 1` when there was none).
fn first_falsification(spec: &CampaignSpec, s: &SearchSpec) -> anyhow::Result<u32> {
    let mut runs = LocalRuns {
        spec,
        scenario: 0,
        workers: 2,
    };
    let report = search::run(s, 2, &mut runs).map_err(|e| anyhow::anyhow!(e))?;
    Ok(report
        .history
        .iter()
        .find(|(_, r)| *r < 0.0)
        .map_or(s.budget + 1, |(n, _)| *n))
}

fn median(mut v: Vec<u32>) -> f64 {
    v.sort_unstable();
    let n = v.len();
    if n % 2 == 1 {
        f64::from(v[n / 2])
    } else {
        0.5 * f64::from(v[n / 2 - 1] + v[n / 2])
    }
}

pub fn measure(opts: &Options) -> anyhow::Result<Vec<Figure>> {
    let (spec, _) = task()?;
    let (seeds, budget) = if opts.quick { (3u64, 40) } else { (10u64, 100) };
    let mut per_method = Vec::new();
    for method in ["cmaes", "random"] {
        opts.say(format!("search: {method}, {seeds} seeds, budget {budget}"));
        let runs: Vec<u32> = (0..seeds)
            .map(|seed| first_falsification(&spec, &search_spec(method, budget, seed)?))
            .collect::<anyhow::Result<_>>()?;
        per_method.push(median(runs));
    }
    let mut figures = vec![
        Figure::new(
            8,
            format!("search: runs to first falsification, cmaes (median of {seeds} seeds)"),
            per_method[0],
            "runs",
        )
        .vs_faster("random search, same box and seeds", per_method[1])
        .note(format!(
            "a seed that never falsified counts {}; 20° bound, push scale 0.2-1.0, upper weight 0-10 kg",
            budget + 1
        )),
    ];
    // The envelope: the boundary in push scale at 15 upper weights, on 2 workers and on 1.
    let weights: Vec<f64> = (0..15).map(|i| i as f64 * 10.0 / 14.0).collect();
    let mut envelope: SearchSpec = search_spec("lhs", 1, 0)?;
    envelope.vary.remove("upper_weight_kg");
    // A push range wide enough that every weight has a boundary in it.
    envelope.vary.insert("push_scale".into(), [0.2, 3.0]);
    envelope.envelope = Some(serde_json::from_value(serde_json::json!({
        "x": {"upper_weight_kg": weights}, "y": "push_scale", "grid": 12
    }))?);
    let mut wall = Vec::new();
    let mut evaluations = 0;
    for workers in [2usize, 1] {
        opts.say(format!(
            "search: an envelope at 15 weights on {workers} worker(s)"
        ));
        let mut runs = LocalRuns {
            spec: &spec,
            scenario: 0,
            workers,
        };
        let t = Instant::now();
        let report = search::run(&envelope, workers, &mut runs).map_err(|e| anyhow::anyhow!(e))?;
        wall.push(t.elapsed().as_secs_f64());
        evaluations = report.evaluations;
    }
    figures.push(
        Figure::new(
            8,
            format!("search: envelope of {evaluations} runs, 2 workers"),
            wall[0],
            "s",
        )
        .vs_faster("the same envelope on 1 worker", wall[1]),
    );
    Ok(figures)
}
