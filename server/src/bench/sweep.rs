//! Item 6: sweep scaling. 100 lockstep runs of the 60 s paper-b HFMC-on run (a Monte Carlo
//! sweep of the push scale) on 1 worker, then on 2; `--quick` does 20. Once over the wire link
//! (the codec in the loop, as CI runs campaigns) and once in-process (the controller called
//! directly). The baseline of the 2-worker wall time is the 1-worker one: the ratio is the
//! speed-up.

use super::{Figure, Options, Target};
use crate::rig::campaign;
use crate::rig::link::LinkKind;
use crate::rig::sweep::{MonteCarloSpec, SweepSpec};
use std::collections::BTreeMap;
use std::time::Instant;

pub fn measure(opts: &Options) -> anyhow::Result<Vec<Figure>> {
    let mut figures = Vec::new();
    for link in [LinkKind::Wire, LinkKind::InProcess] {
        figures.extend(measure_link(opts, link)?);
    }
    Ok(figures)
}

fn measure_link(opts: &Options, link: LinkKind) -> anyhow::Result<Vec<Figure>> {
    let runs: u32 = if opts.quick { 20 } else { 100 };
    let mut spec = super::paper_b_hfmc_on();
    spec.link = link.clone();
    spec.sweep = SweepSpec {
        cartesian: BTreeMap::new(),
        monte_carlo: Some(MonteCarloSpec {
            runs,
            seed: 8,
            ranges: BTreeMap::from([("push_scale".to_string(), [0.8, 1.2])]),
        }),
    };
    spec.validate()?;
    let wall = |workers: usize| -> anyhow::Result<f64> {
        opts.say(format!(
            "sweep: {runs} runs, {link} link, on {workers} worker(s)"
        ));
        let start = Instant::now();
        let results = campaign::run_campaign(&spec, workers, |_, _, _| {});
        let s = start.elapsed().as_secs_f64();
        anyhow::ensure!(
            results.len() == runs as usize,
            "{} of {runs} runs came back",
            results.len()
        );
        for (plan, r) in &results {
            if let Err(e) = r {
                anyhow::bail!("sweep run {}: {e}", plan.label);
            }
        }
        Ok(s)
    };
    let one = wall(1)?;
    let two = wall(2)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    Ok(vec![
        Figure::new(
            6,
            format!("sweep of {runs} runs, {link} link, 2 workers"),
            two,
            "s",
        )
        .vs_faster("1 worker, s", one)
        .target(Target::AtMost(2.0 * f64::from(runs) / 100.0))
        .note(format!(
            "60 s runs, {link} link, {cores} CPUs; speed-up target ~2x (>= 1.8x)"
        )),
        Figure::new(
            6,
            format!("sweep speed-up, {link} link, 2 workers vs 1"),
            one / two,
            "x",
        )
        .target(Target::AtLeast(1.8)),
    ])
}
