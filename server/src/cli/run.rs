//! `wiprig run <campaign.json | preset>`: runs a campaign on the rig and judges it.
//! Exit 0 when every criterion of every run passed, 1 when one failed, 2 on an error.

use super::progress::Progress;
use super::run_report::{Finished, junit_xml, results_json, summary_table, verdict_word};
use crate::rig::campaign;
use crate::rig::link::{LinkKind, SerialDevices};
use crate::rig::lockstep::{RunResult, RunVerdict};
use crate::rig::plan::{Limits, Plan, PlannedRun};
use crate::rig::presets;
use crate::rig::sink::{RunSink, SeriesChunk, SeriesCollector};
use crate::rig::spec::{CampaignSpec, TimingMode};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
#[command(after_help = super::EXIT_CODES, allow_negative_numbers = true)]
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
    /// Test this firmware build in every scenario (`rust`; `c`: the fixed-point C build, or
    /// `mcu`: the bare-metal Cortex-M3 image under QEMU, both on the pty link, which they
    /// imply when the campaign's link is in-process or wire and no --link is given).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(crate::rig::spec::FIRMWARES))]
    firmware: Option<String>,
    /// Override the timing mode.
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    mode: Option<String>,
    /// Put every scenario over an emulated UART: `BAUD` or `BAUD:COMPUTE_US` (the DUT's
    /// compute per frame, e.g. `446429:150`), or `none` to run without one (docs/line.md).
    #[arg(long, value_name = "BAUD[:COMPUTE_US]", value_parser = line_flag)]
    line: Option<LineFlag>,
    /// Override the control rate (Hz).
    #[arg(long)]
    rate_hz: Option<u32>,
    /// Override the seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Write the results as JSON to this file (`-` for stdout; the summary table, which goes
    /// to stdout otherwise, then goes to stderr).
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
    /// Write each run as an MCAP file (Foxglove, PlotJuggler, ...) into this folder.
    #[arg(long, value_name = "DIR")]
    mcap: Option<PathBuf>,
}

/// `--line`'s value: a line, or none (clap reads a bare `Option<Option<_>>` as a flag whose
/// value may be left out, which `--line` must not be).
#[derive(Debug, Clone, Copy)]
struct LineFlag(Option<crate::rig::line::LineSpec>);

fn line_flag(text: &str) -> Result<LineFlag, String> {
    crate::rig::line::parse_flag(text).map(LineFlag)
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
        // `--firmware c` on a campaign whose link runs the firmware in this process
        // (in-process, wire): the user asked for a build that only runs as a process, so the
        // link follows, unless `--link` was given too (then the spec's refusal stands).
        let built_in =
            spec.link.capabilities().firmware == crate::rig::link::FirmwareChoice::BuiltIn;
        if firmware != crate::rig::spec::BUILT_IN_FIRMWARE && args.link.is_none() && built_in {
            eprintln!(
                "wiprig: the `{firmware}` firmware runs as a process: --link pty (the campaign said {})",
                spec.link
            );
            spec.link = LinkKind::Pty;
        }
    }
    if let Some(LineFlag(line)) = args.line {
        spec.line = line;
        for s in &mut spec.scenarios {
            s.line = None;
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
/// (a failure to write is kept, and reported after the summary); the progress of its rig time;
/// and when it started (the sink is made as its run starts), for the run's wall time.
struct CsvSink {
    progress: Progress,
    started: Instant,
    path: Option<PathBuf>,
    /// With `--mcap`, where the run's MCAP file goes.
    mcap: Option<super::mcap_out::McapOut>,
    series: SeriesCollector,
    error: Option<anyhow::Error>,
}

impl RunSink for CsvSink {
    fn chunk(&mut self, chunk: SeriesChunk) -> Result<(), SeriesChunk> {
        self.progress.samples(chunk.len() as u64);
        match (&self.path, &self.mcap) {
            (None, None) => Ok(()),
            _ => self.series.chunk(chunk),
        }
    }

    fn finish(&mut self, result: &RunResult) {
        if let Some(mcap) = &self.mcap {
            self.error = mcap.write(&self.series.series(), result).err();
        }
        let Some(path) = &self.path else { return };
        if let Err(e) = std::fs::write(path, self.series.series().to_csv()) {
            self.error =
                Some(anyhow::Error::new(e).context(format!("cannot write {}", path.display())));
        }
    }
}

pub fn run(args: &RunArgs) -> anyhow::Result<Outcome> {
    let plan = Plan::build(load(args)?, &Limits::default()).context("campaign")?;
    let spec = &plan.spec;
    let periods: f64 = (plan.runs.iter())
        .map(|r| r.spec().scenarios[0].duration_s * f64::from(r.spec().timing.rate_hz))
        .sum();
    let progress = Progress::new(periods as u64);
    let workers = args.workers.unwrap_or_else(|| plan.max_workers());
    if let Some(dir) = &args.csv_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    if let Some(dir) = &args.mcap {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let csv_sink = |run: &PlannedRun| CsvSink {
        progress: progress.clone(),
        started: Instant::now(),
        path: (args.csv_dir.as_ref()).map(|d| d.join(format!("{}-{}.csv", spec.name, run.label))),
        mcap: (args.mcap.as_deref()).map(|d| super::mcap_out::McapOut::new(d, &spec.name, run)),
        series: SeriesCollector::default(),
        error: None,
    };
    // When each run ended (by ordinal), from the collecting thread as the workers hand them in.
    let mut ended: std::collections::HashMap<u32, Instant> = Default::default();
    let finished = campaign::run_all(
        &plan,
        workers,
        &SerialDevices::Paths,
        csv_sink,
        |done, total, run, r| {
            ended.insert(run.ordinal, Instant::now());
            let status = match r {
                Ok(r) => verdict_word(r),
                Err(_) => "ERROR",
            };
            let mode = run.spec().timing.mode;
            progress.run_done(done, total, &run.label, status, r.as_ref().ok(), mode);
        },
    );
    progress.finish();
    let mut results: Vec<Finished> = Vec::with_capacity(finished.len());
    let mut csv_error = None;
    for f in finished {
        let run = &plan.runs[f.run];
        let wall = ended.get(&run.ordinal).map_or(Duration::ZERO, |end| {
            end.saturating_duration_since(f.sink.started)
        });
        csv_error = csv_error.or(f.sink.error);
        results.push((run, f.result, wall));
    }
    // The table is the command's output, on stdout, unless stdout carries the JSON report
    // (`--json -`): then it goes to stderr, as the progress does.
    let table = summary_table(&results);
    if args.json.as_deref().is_some_and(|p| p.as_os_str() == "-") {
        eprint!("{table}");
    } else {
        super::emit(&table)?;
    }
    if let Some(e) = csv_error {
        return Err(e);
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&results_json(spec, &results))? + "\n";
        super::write_output(path, &text)?;
    }
    if let Some(path) = &args.junit {
        std::fs::write(path, junit_xml(spec, &results))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some((plan, Err(e), _)) = results.iter().find(|(_, r, _)| r.is_err()) {
        anyhow::bail!("run {} could not be carried out: {e}", plan.label);
    }
    let verdicts: Vec<RunVerdict> = results
        .iter()
        .filter_map(|(_, r, _)| r.as_ref().ok().map(RunResult::verdict))
        .collect();
    Ok(if verdicts.contains(&RunVerdict::Fail) {
        Outcome::SomeFailed
    } else if verdicts.contains(&RunVerdict::Invalid) {
        Outcome::SomeInvalid
    } else {
        Outcome::AllPassed
    })
}
