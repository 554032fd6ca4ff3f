//! Item 1: the 60 s paper-b HFMC-on run in lockstep on one core, `in-process` and `wire`
//! links; real-time factor and ns per closed-loop step. The baseline is real time itself (the
//! 60 s the run stands for): the ratio is the real-time factor.

use super::{Figure, Options, Target, median};
use anyhow::Context;
use std::time::Instant;
use wiprig_rig::campaign;
use wiprig_rig::link::LinkKind;
use wiprig_rig::link::SerialDevices;
use wiprig_rig::lockstep::{self, RunResult};
use wiprig_rig::series::Series;
use wiprig_rig::sink::SeriesCollector;
use wiprig_rig::spec::CampaignSpec;

/// What item 1 measured; item 2 compares the peer with it.
pub struct Lockstep {
    pub duration_s: f64,
    pub steps: usize,
    /// Median wall time of the loop (handshake included, link opening not), per link.
    pub in_process_s: f64,
    pub wire_s: f64,
    /// The in-process result (for the peer's agreement check).
    pub result: RunResult,
}

/// Times one lockstep run of `spec` over a freshly opened `kind` link, keeping its series.
pub fn time_run(spec: &CampaignSpec, kind: &LinkKind) -> anyhow::Result<(f64, RunResult, Series)> {
    let mut link = campaign::open_link(kind, spec.firmware_of(0), &SerialDevices::Paths)
        .with_context(|| format!("opening the {kind} link"))?;
    let mut sink = SeriesCollector::default();
    let start = Instant::now();
    let result = lockstep::run(spec, 0, link.as_mut(), &mut sink).context("lockstep run")?;
    let wall = start.elapsed().as_secs_f64();
    Ok((wall, result, sink.series()))
}

pub fn measure(opts: &Options) -> anyhow::Result<Lockstep> {
    let spec = super::paper_b_hfmc_on();
    let reps = if opts.quick { 3 } else { 9 };
    let times = |kind: LinkKind| -> anyhow::Result<(f64, RunResult, Series)> {
        let mut walls = Vec::with_capacity(reps);
        let mut last = None;
        for _ in 0..reps {
            let (wall, result, series) = time_run(&spec, &kind)?;
            walls.push(wall);
            last = Some((result, series));
        }
        let (result, series) = last.expect("reps > 0");
        Ok((median(walls), result, series))
    };
    let (in_process_s, result, series) = times(LinkKind::InProcess)?;
    let (wire_s, wire, _) = times(LinkKind::Wire)?;
    anyhow::ensure!(
        result.metrics.max_tilt_rad == wire.metrics.max_tilt_rad
            && result.metrics.final_phi_rad == wire.metrics.final_phi_rad,
        "the in-process and wire runs disagree ({:?} vs {:?} rad max tilt)",
        result.metrics.max_tilt_rad,
        wire.metrics.max_tilt_rad
    );
    let duration_s = spec.scenarios[0].duration_s;
    Ok(Lockstep {
        duration_s,
        steps: series.len(),
        in_process_s,
        wire_s,
        result,
    })
}

impl Lockstep {
    pub fn figures(&self) -> Vec<Figure> {
        let per_step = |wall: f64| wall * 1e9 / self.steps as f64;
        vec![
            Figure::new(
                1,
                "lockstep real-time factor, wire link",
                self.duration_s / self.wire_s,
                "x",
            )
            .vs("real time, x", 1.0)
            .target(Target::AtLeast(5000.0))
            .note(format!(
                "60 s paper-b HFMC-on, {} steps in {:.2} ms (median); codec both ways in the loop",
                self.steps,
                self.wire_s * 1e3
            )),
            Figure::new(
                1,
                "lockstep real-time factor, in-process link",
                self.duration_s / self.in_process_s,
                "x",
            )
            .vs("real time, x", 1.0),
            Figure::new(
                1,
                "ns per closed-loop step, wire",
                per_step(self.wire_s),
                "ns",
            )
            .vs("in-process, ns", per_step(self.in_process_s))
            .target(Target::AtMost(1e9 / 1000.0 / 5000.0)),
            Figure::new(
                1,
                "ns per closed-loop step, in-process",
                per_step(self.in_process_s),
                "ns",
            ),
        ]
    }
}
