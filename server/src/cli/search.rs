//! `wiprig search FILE [--json OUT] [--budget N] [--workers N]`: a campaign's worst-case search
//! (its `search` section), every evaluation a lockstep run on this host's cores.

use crate::rig::search::{LocalRuns, SearchReport};
use crate::rig::spec::CampaignSpec;
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SearchArgs {
    /// A campaign file (JSON) with a `search` section.
    campaign: PathBuf,
    /// Write the report as JSON to this file (`-` for stdout).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Override the search's budget of runs.
    #[arg(long)]
    budget: Option<u32>,
    /// Runs at once (default: one per core).
    #[arg(long)]
    workers: Option<usize>,
}

pub fn run(args: &SearchArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.campaign)
        .with_context(|| format!("cannot read {}", args.campaign.display()))?;
    crate::json_strict::check_unique_keys(&text)
        .with_context(|| args.campaign.display().to_string())?;
    let mut spec =
        CampaignSpec::parse(&text).with_context(|| args.campaign.display().to_string())?;
    let Some(mut search) = spec.search.take() else {
        anyhow::bail!(
            "{}: search: the campaign has no `search` section",
            args.campaign.display()
        );
    };
    if let Some(budget) = args.budget {
        search.budget = budget;
    }
    let scenario = search
        .validate(&spec, &crate::rig::plan::Limits::default())
        .context("campaign")?;
    let workers = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let started = std::time::Instant::now();
    let mut runs = LocalRuns {
        spec: &spec,
        scenario,
        workers,
    };
    let report: SearchReport =
        crate::rig::search::run(&search, workers, &mut runs).map_err(|e| anyhow::anyhow!(e))?;
    summarize(&report, started.elapsed());
    if let Some(path) = &args.json {
        // With the campaign and the scenario, so `wiprig run --from-search` can replay a case
        // on another link or firmware.
        let mut out = serde_json::to_value(&report)?;
        let mut campaign = serde_json::to_value(&spec)?;
        campaign["search"] = serde_json::to_value(&search)?;
        out["campaign"] = campaign;
        out["scenario"] = scenario.into();
        super::write_output(path, &(serde_json::to_string_pretty(&out)? + "\n"))?;
    }
    Ok(())
}

fn summarize(report: &SearchReport, took: std::time::Duration) {
    let point = |e: &crate::rig::search::Evaluated| {
        (e.point.iter())
            .map(|(n, v)| format!("{n}={v:.6}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    // The method as the spec and the report spell it (`cmaes`), from its serde name.
    let method = serde_json::to_value(report.method)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    eprintln!(
        "search ({method}): {} runs in {:.1} s; {}",
        report.evaluations,
        took.as_secs_f64(),
        if report.falsified {
            "FALSIFIED"
        } else {
            "not falsified"
        }
    );
    if let Some(w) = &report.worst {
        eprintln!("  worst:   {} (robustness {:.4})", point(w), w.robustness);
    }
    if let Some(m) = &report.minimal {
        eprintln!("  minimal: {} (robustness {:.4})", point(m), m.robustness);
    }
    for b in &report.envelope {
        eprintln!(
            "  envelope at {}: boundary {}{}",
            b.x,
            b.boundary.map_or("none".into(), |v| format!("{v:.6}")),
            if b.monotone {
                ""
            } else {
                " (not monotone on the grid)"
            }
        );
    }
}
