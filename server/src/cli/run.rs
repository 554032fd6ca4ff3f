//! `wiprig run <campaign.json | preset>`: runs a campaign on the rig and judges it.
//! Exit 0 when every criterion of every run passed, 1 when one failed, 2 on an error.

use crate::rig::campaign;
use crate::rig::link::{LinkKind, SerialDevices};
use crate::rig::lockstep::{RigError, RunEnd, RunResult, RunVerdict};
use crate::rig::metrics;
use crate::rig::plan::{Limits, Plan, PlannedRun};
use crate::rig::presets;
use crate::rig::sink::{RunSink, SeriesChunk, SeriesCollector};
use crate::rig::spec::{CampaignSpec, TimingMode};
use anyhow::Context;
use clap::Args;
use serde_json::json;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Debug, Args)]
#[command(after_help = super::EXIT_CODES)]
pub struct RunArgs {
    /// A campaign file (JSON) or a preset name (`wiprig presets` lists them).
    #[arg(
        required_unless_present = "from_search",
        conflicts_with = "from_search"
    )]
    campaign: Option<String>,
    /// Replay a case a search found (`wiprig search --json OUT`): its scenario at that point,
    /// on this command's link and firmware (`--link pty --firmware c`, a serial board, ...).
    #[arg(long, value_name = "OUT.json")]
    from_search: Option<PathBuf>,
    /// Which case of `--from-search`: `worst` (the least robust point) or `minimal` (the
    /// smallest falsifying value of the shrunk axis).
    #[arg(long, value_parser = ["worst", "minimal"], default_value = "worst", requires = "from_search")]
    pick: String,
    /// Override the link: in-process, wire, pty, serial:PATH[@BAUD].
    #[arg(long)]
    link: Option<LinkKind>,
    /// Test this firmware build in every scenario (`rust`, or `c`: the fixed-point C build,
    /// on the pty link).
    #[arg(long, value_parser = ["rust", "c"])]
    firmware: Option<String>,
    /// Override the timing mode.
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    mode: Option<String>,
    /// Override the control rate (Hz).
    #[arg(long)]
    rate_hz: Option<u32>,
    /// Override the seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Write the results as JSON to this file (`-` for stdout).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write JUnit XML (one testcase per run and per criterion).
    #[arg(long, value_name = "FILE")]
    junit: Option<PathBuf>,
    /// Lockstep runs at once (default: one per core; real-time and serial runs go one by one).
    #[arg(long)]
    workers: Option<usize>,
    /// Write each run's full-rate series as CSV into this folder.
    #[arg(long, value_name = "DIR")]
    csv_dir: Option<PathBuf>,
}

/// Outcome for the exit code (an error is the `Err` of [`run`]: exit 2).
pub enum Outcome {
    /// Exit 0: every run passed.
    AllPassed,
    /// Exit 1: a run failed (its criteria, or its link).
    SomeFailed,
    /// Exit 3: no run failed, but in at least one the rig broke its own timing budget, so the
    /// DUT was not judged there.
    SomeInvalid,
}

fn load(args: &RunArgs) -> anyhow::Result<CampaignSpec> {
    let mut spec = match (&args.from_search, args.campaign.as_deref()) {
        (Some(report), _) => from_search(report, &args.pick)?,
        (None, Some(name)) => match presets::preset(name) {
            Some(spec) => spec,
            None => {
                let text = std::fs::read_to_string(name).with_context(|| {
                    let names: Vec<_> = presets::PRESETS.iter().map(|(n, _)| *n).collect();
                    format!(
                        "`{name}` is neither a preset ({}) nor a readable campaign file",
                        names.join(", ")
                    )
                })?;
                // The same refusal the server makes: a key named twice means different things
                // to different parsers.
                crate::json_strict::check_unique_keys(&text).with_context(|| name.to_string())?;
                CampaignSpec::parse(&text).with_context(|| name.to_string())?
            }
        },
        (None, None) => anyhow::bail!("give a campaign, or --from-search"),
    };
    if let Some(link) = &args.link {
        spec.link = link.clone();
    }
    if let Some(firmware) = &args.firmware {
        spec.firmware = Some(firmware.clone());
        for s in &mut spec.scenarios {
            s.firmware = None;
        }
    }
    if let Some(mode) = &args.mode {
        spec.timing.mode = if mode == "realtime" {
            TimingMode::Realtime
        } else {
            TimingMode::Lockstep
        };
    }
    if let Some(rate) = args.rate_hz {
        spec.timing.rate_hz = rate;
    }
    if let Some(seed) = args.seed {
        spec.seed = seed;
    }
    Ok(spec)
}

/// The campaign that replays case `pick` of a search report: the searched scenario alone, with
/// the case's point applied as the search applied it.
fn from_search(report: &std::path::Path, pick: &str) -> anyhow::Result<CampaignSpec> {
    let what = report.display().to_string();
    let text = std::fs::read_to_string(report).with_context(|| format!("cannot read {what}"))?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| what.clone())?;
    let campaign = v.get("campaign").ok_or_else(|| {
        anyhow::anyhow!("{what}: campaign: not a report of `wiprig search --json`")
    })?;
    let spec = CampaignSpec::parse(&campaign.to_string()).with_context(|| what.clone())?;
    let scenario = v["scenario"].as_u64().unwrap_or(0) as usize;
    let point: std::collections::BTreeMap<String, f64> = match v[pick]["point"].as_object() {
        Some(p) => p
            .iter()
            .map(|(k, x)| {
                Ok((
                    k.clone(),
                    x.as_f64()
                        .ok_or_else(|| anyhow::anyhow!("{what}: {pick}.point.{k}: not a number"))?,
                ))
            })
            .collect::<anyhow::Result<_>>()?,
        None => anyhow::bail!("{what}: {pick}: the search found no such case"),
    };
    crate::rig::search::replay_spec(&spec, scenario, &point, pick).with_context(|| what.clone())
}

/// `wiprig run`'s sink: with `--csv-dir`, each run's series, written as CSV when the run ends
/// (a failure to write is kept, and reported after the summary).
struct CsvSink {
    path: Option<PathBuf>,
    series: SeriesCollector,
    error: Option<anyhow::Error>,
}

impl RunSink for CsvSink {
    fn chunk(&mut self, chunk: SeriesChunk) -> Result<(), SeriesChunk> {
        match self.path {
            Some(_) => self.series.chunk(chunk),
            None => Ok(()),
        }
    }

    fn finish(&mut self, _result: &RunResult) {
        let Some(path) = &self.path else { return };
        if let Err(e) = std::fs::write(path, self.series.series().to_csv()) {
            self.error =
                Some(anyhow::Error::new(e).context(format!("cannot write {}", path.display())));
        }
    }
}

/// A run of the plan and its outcome.
type PlannedResult<'a> = (&'a PlannedRun, Result<RunResult, RigError>);

pub fn run(args: &RunArgs) -> anyhow::Result<Outcome> {
    let plan = Plan::build(load(args)?, &Limits::default()).context("campaign")?;
    let spec = &plan.spec;
    let progress = std::io::stderr().is_terminal();
    let workers = args.workers.unwrap_or_else(|| plan.max_workers());
    if let Some(dir) = &args.csv_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let csv_sink = |run: &PlannedRun| CsvSink {
        path: (args.csv_dir.as_ref()).map(|d| d.join(format!("{}-{}.csv", spec.name, run.label))),
        series: SeriesCollector::default(),
        error: None,
    };
    let finished = campaign::run_all(
        &plan,
        workers,
        &SerialDevices::Paths,
        csv_sink,
        |done, total, run, r| {
            let status = match r {
                Ok(r) => verdict_word(r),
                Err(_) => "ERROR",
            };
            if progress {
                eprintln!("[{done}/{total}] {} ... {status}", run.label);
            }
        },
    );
    let mut results: Vec<PlannedResult> = Vec::with_capacity(finished.len());
    let mut csv_error = None;
    for f in finished {
        csv_error = csv_error.or(f.sink.error);
        results.push((&plan.runs[f.run], f.result));
    }
    eprint!("{}", summary_table(&results));
    if let Some(e) = csv_error {
        return Err(e);
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&results_json(spec, &results))? + "\n";
        if path.as_os_str() == "-" {
            super::emit(&text)?;
        } else {
            std::fs::write(path, text)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    if let Some(path) = &args.junit {
        std::fs::write(path, junit_xml(spec, &results))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some((plan, Err(e))) = results.iter().find(|(_, r)| r.is_err()) {
        anyhow::bail!("run {} could not be carried out: {e}", plan.label);
    }
    let verdicts: Vec<RunVerdict> = results
        .iter()
        .filter_map(|(_, r)| r.as_ref().ok().map(RunResult::verdict))
        .collect();
    Ok(if verdicts.contains(&RunVerdict::Fail) {
        Outcome::SomeFailed
    } else if verdicts.contains(&RunVerdict::Invalid) {
        Outcome::SomeInvalid
    } else {
        Outcome::AllPassed
    })
}

/// The summary's word for a run's verdict: a failure shouts.
fn verdict_word(r: &RunResult) -> &'static str {
    match r.verdict() {
        RunVerdict::Pass => "pass",
        RunVerdict::Fail => "FAIL",
        RunVerdict::Invalid => "INVALID",
    }
}

fn results_json(spec: &CampaignSpec, results: &[PlannedResult]) -> serde_json::Value {
    let runs: Vec<_> = results
        .iter()
        .map(|(plan, r)| match r {
            Ok(r) => json!({
                "name": format!("{}/{}", spec.name, r.scenario),
                "scenario": r.scenario,
                "sweep": plan.values,
                "verdict": r.verdict().as_str(),
                "invalid": r.invalid,
                "end": r.end,
                "metrics": r.metrics,
                "criteria": r.criteria,
                "timing": r.timing,
                "firmware": r.firmware,
                "dut_reports": r.dut_reports,
                "realtime": r.realtime,
                "budget": r.budget,
                "seed": r.seed,
                "link": r.link,
                // Where it ran, as a server's runs say it: `wiprig run` runs on this host.
                "rig": "local",
            }),
            Err(e) => json!({"name": format!("{}/{}", spec.name, plan.label), "scenario": plan.label, "sweep": plan.values, "verdict": "error", "error": e.to_string(), "rig": "local"}),
        })
        .collect();
    json!({"campaign": spec, "runs": runs})
}

/// One line per run: its verdict, the metrics table's headline figures with their units, and
/// its criteria.
fn summary_table(results: &[PlannedResult]) -> String {
    let headline = metrics::table::headline();
    let mut out = format!("{:<24} {:>7}", "scenario", "verdict");
    for (_, h) in &headline {
        out.push_str(&format!(" {:>w$}", h.cli_label, w = h.cli_width));
    }
    out.push_str("  criteria\n");
    for (plan, r) in results {
        match r {
            Ok(r) => {
                let failed: Vec<_> = r
                    .criteria
                    .iter()
                    .filter(|v| !v.passed)
                    .map(|v| v.message.clone())
                    .collect();
                let verdict = verdict_word(r);
                let end = match &r.end {
                    RunEnd::Completed => String::new(),
                    RunEnd::LinkLost { at_s, message } => {
                        format!(" (link lost at {at_s:.3} s: {message})")
                    }
                    RunEnd::Interrupted { at_s, reason } => {
                        format!(" (interrupted at {at_s:.3} s: {reason})")
                    }
                };
                let figures: String = (headline.iter())
                    .map(|(d, h)| {
                        let v = match d.field(&r.metrics, &r.timing) {
                            Some(v) => format!("{v:.2} {}", d.unit),
                            None => "-".into(),
                        };
                        format!(" {v:>w$}", w = h.cli_width)
                    })
                    .collect();
                out.push_str(&format!(
                    "{:<24} {:>7}{figures}  {}{}\n",
                    r.scenario,
                    verdict,
                    match &r.invalid {
                        Some(why) => format!("not judged: {why}"),
                        None if failed.is_empty() => format!("{} passed", r.criteria.len()),
                        None => failed.join("; "),
                    },
                    end
                ));
            }
            Err(e) => out.push_str(&format!("{:<24} {:>7}  {e}\n", plan.label, "ERROR")),
        }
    }
    out
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// JUnit XML: a testsuite per campaign, a testcase per run and one per criterion. An invalid
/// run is an `<error>` (the rig's fault, not the DUT's) and its criteria are `<skipped>`: they
/// were not judged.
fn junit_xml(spec: &CampaignSpec, results: &[PlannedResult]) -> String {
    let mut cases = String::new();
    let (mut tests, mut failures, mut errors, mut skipped) = (0, 0, 0, 0);
    for (plan, r) in results {
        let class = xml_escape(&format!("{}.{}", spec.name, plan.label));
        tests += 1;
        match r {
            Ok(r) if r.invalid.is_some() => {
                errors += 1;
                let time = r.metrics.duration_s;
                let why = r.invalid.as_deref().unwrap_or_default();
                cases.push_str(&format!(
                    "  <testcase classname=\"{class}\" name=\"run\" time=\"{time}\"><error type=\"invalid\" message=\"{}\"/></testcase>\n",
                    xml_escape(&format!("invalid, the DUT was not judged: {why}"))
                ));
                for v in &r.criteria {
                    tests += 1;
                    skipped += 1;
                    let name = xml_escape(&format!("{} {} {}", v.metric, v.op, v.limit));
                    cases.push_str(&format!(
                        "  <testcase classname=\"{class}\" name=\"{name}\"><skipped message=\"not judged: the rig broke its timing budget\"/></testcase>\n"
                    ));
                }
            }
            Ok(r) => {
                let time = r.metrics.duration_s;
                if r.passed {
                    cases.push_str(&format!(
                        "  <testcase classname=\"{class}\" name=\"run\" time=\"{time}\"/>\n"
                    ));
                } else {
                    failures += 1;
                    let why = match &r.end {
                        RunEnd::LinkLost { message, .. } => format!("link lost: {message}"),
                        RunEnd::Interrupted { reason, .. } => format!("interrupted: {reason}"),
                        RunEnd::Completed => "a criterion failed".to_string(),
                    };
                    cases.push_str(&format!(
                        "  <testcase classname=\"{class}\" name=\"run\" time=\"{time}\"><failure message=\"{}\"/></testcase>\n",
                        xml_escape(&why)
                    ));
                }
                for v in &r.criteria {
                    tests += 1;
                    let name = xml_escape(&format!("{} {} {}", v.metric, v.op, v.limit));
                    if v.passed {
                        cases.push_str(&format!(
                            "  <testcase classname=\"{class}\" name=\"{name}\"/>\n"
                        ));
                    } else {
                        failures += 1;
                        cases.push_str(&format!(
                            "  <testcase classname=\"{class}\" name=\"{name}\"><failure message=\"{}\"/></testcase>\n",
                            xml_escape(&v.message)
                        ));
                    }
                }
            }
            Err(e) => {
                errors += 1;
                cases.push_str(&format!(
                    "  <testcase classname=\"{class}\" name=\"run\"><error message=\"{}\"/></testcase>\n",
                    xml_escape(&e.to_string())
                ));
            }
        }
    }
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuite name=\"{}\" tests=\"{tests}\" failures=\"{failures}\" errors=\"{errors}\" skipped=\"{skipped}\">\n{cases}</testsuite>\n",
        xml_escape(&spec.name)
    )
}
