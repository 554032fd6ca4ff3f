//! Item 6: sweep scaling. 100 lockstep runs of the 60 s paper-b HFMC-on run (a Monte Carlo
//! sweep of the push scale) on 1 worker, then on 2; `--quick` does 20. Once over the wire link
//! (the codec in the loop, as CI runs campaigns) and once in-process (the controller called
//! directly). The baseline of the 2-worker wall time is the 1-worker one: the ratio is the
//! speed-up.

use super::{Figure, Options, Target};
use std::collections::BTreeMap;
use std::time::Instant;
use wiprig_rig::campaign;
use wiprig_rig::link::{LinkKind, SerialDevices};
use wiprig_rig::plan::{Limits, Plan};
use wiprig_rig::sink::NoSink;
use wiprig_rig::sweep::{MonteCarloSpec, SweepSpec};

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
    let plan = Plan::build(spec, &Limits::default())?;
    let wall = |workers: usize| -> anyhow::Result<f64> {
        opts.say(format!(
            "sweep: {runs} runs, {link} link, on {workers} worker(s)"
        ));
        let start = Instant::now();
        let results = campaign::run_all(
            &plan,
            workers,
            &SerialDevices::Paths,
            |_| NoSink,
            |_, _, _, _| {},
        );
        let s = start.elapsed().as_secs_f64();
        anyhow::ensure!(
            results.len() == runs as usize,
            "{} of {runs} runs came back",
            results.len()
        );
        for f in &results {
            if let Err(e) = &f.result {
                anyhow::bail!("sweep run {}: {e}", plan.runs[f.run].label);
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
