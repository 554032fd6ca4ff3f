//! `wiprig gate --baseline A.json --candidate B.json`: the statistical regression gate of a CI
//! job over two `wiprig run --json` reports (see [`crate::rig::gate`] for the rule). Exit 0
//! when no metric regressed, 1 when one did (each named on stderr), 2 on bad input.

use super::xml_escape;
use crate::rig::gate::{self, Comparison, Kind, MetricComparison, Options, Stat, Verdict, report};
use anyhow::Context;
use clap::Args;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Debug, Args)]
#[command(after_help = super::EXIT_CODES)]
pub struct GateArgs {
    /// The report to hold the candidate to (`wiprig run --json`, e.g. committed to the repo).
    #[arg(long, value_name = "A.json")]
    baseline: PathBuf,
    /// The report under test; its campaign's `gate` section overrides the table's tolerances.
    #[arg(long, value_name = "B.json")]
    candidate: PathBuf,
    /// Write JUnit XML: one testcase per (scenario, metric), a failure for each regression.
    #[arg(long, value_name = "FILE")]
    junit: Option<PathBuf>,
    /// Write the full comparison as JSON (`-` for stdout).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// The bootstrap's seed (the same reports and seed always give the same verdicts).
    #[arg(long, default_value_t = Options::default().seed)]
    seed: u64,
    /// Bootstrap resamples per metric.
    #[arg(long, default_value_t = gate::RESAMPLES as u64, value_parser = clap::value_parser!(u64).range(100..=1_000_000))]
    resamples: u64,
}

/// Runs the gate and maps its outcome to the exit code.
pub fn main(args: &GateArgs) -> ExitCode {
    match run(args) {
        Ok(c) if c.regressions > 0 => {
            for (g, m) in c.regressed() {
                eprintln!(
                    "wiprig gate: REGRESSION: {}",
                    regression_line(&g.scenario, m)
                );
            }
            eprintln!(
                "wiprig gate: {} regression(s): the candidate is worse than the baseline beyond tolerance and noise",
                c.regressions
            );
            ExitCode::from(1)
        }
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wiprig gate: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn load(path: &Path) -> anyhow::Result<report::Report> {
    let what = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {what}"))?;
    report::parse(&text).with_context(|| format!("{what}: not a usable report"))
}

fn run(args: &GateArgs) -> anyhow::Result<Comparison> {
    let (base, cand) = (load(&args.baseline)?, load(&args.candidate)?);
    for (path, r) in [(&args.baseline, &base), (&args.candidate, &cand)] {
        for why in &r.left_out {
            eprintln!("wiprig gate: {}: left out: {why}", path.display());
        }
        if r.samples.is_empty() {
            anyhow::bail!("{}: runs: no run with figures to compare", path.display());
        }
    }
    let opts = Options {
        seed: args.seed,
        resamples: args.resamples as usize,
        ..Options::default()
    };
    let c = gate::compare(&base.samples, &cand.samples, &cand.gate, &opts);
    if c.groups.is_empty() {
        let names = |r: &report::Report| {
            let mut n: Vec<_> = r.samples.iter().map(|s| s.scenario.as_str()).collect();
            n.dedup();
            n.join(", ")
        };
        anyhow::bail!(
            "runs: no scenario in common between {} ({}) and {} ({})",
            args.baseline.display(),
            names(&base),
            args.candidate.display(),
            names(&cand)
        );
    }
    for name in &c.only_in_baseline {
        eprintln!("wiprig gate: warning: scenario {name} is only in the baseline: not compared");
    }
    for name in &c.only_in_candidate {
        eprintln!("wiprig gate: warning: scenario {name} is only in the candidate: not compared");
    }
    for w in &c.warnings {
        eprintln!("wiprig gate: warning: {w}");
    }
    super::emit(&table(&c))?;
    if let Some(path) = &args.json {
        let out = json!({
            "baseline": {"file": args.baseline, "campaign": base.campaign, "left_out": base.left_out},
            "candidate": {"file": args.candidate, "campaign": cand.campaign, "left_out": cand.left_out, "gate": cand.gate},
            "comparison": c,
        });
        let text = serde_json::to_string_pretty(&out)? + "\n";
        super::write_output(path, &text)?;
    }
    if let Some(path) = &args.junit {
        std::fs::write(path, junit_xml(&c))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(c)
}

/// A figure with the precision a table shows.
fn fig(x: f64) -> String {
    if x == 0.0 || (1e-3..1e6).contains(&x.abs()) {
        format!("{x:.4}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    } else {
        format!("{x:.3e}")
    }
}

fn signed(x: f64) -> String {
    if x > 0.0 {
        format!("+{}", fig(x))
    } else {
        fig(x)
    }
}

/// `+7.2 [+6.9, +7.6]`: a difference and its interval.
fn delta(s: &Stat) -> String {
    match s.ci {
        Some([lo, hi]) => format!("{} [{}, {}]", signed(s.delta), signed(lo), signed(hi)),
        None => signed(s.delta),
    }
}

fn tolerance(s: &Stat, unit: &str) -> String {
    match s.tolerance {
        Some(t) => format!("{} {unit}", fig(t.value)),
        None => "-".into(),
    }
}

/// What stderr says of a regression: metric, scenario, baseline vs candidate, CI, tolerance.
fn regression_line(scenario: &str, m: &MetricComparison) -> String {
    let u = m.unit;
    let which: Vec<(&str, &Stat, f64, f64)> = match &m.p95 {
        None => vec![("value", &m.median, m.baseline.median, m.candidate.median)],
        Some(p) => vec![
            ("median", &m.median, m.baseline.median, m.candidate.median),
            ("p95", p, m.baseline.p95, m.candidate.p95),
        ],
    };
    let parts: Vec<String> = (which.into_iter())
        .filter(|(_, s, _, _)| s.verdict == Verdict::Regression)
        .map(|(name, s, a, b)| {
            let ci = match s.ci {
                Some([lo, hi]) => format!(
                    ", 95 % CI of the difference [{}, {}] {u}",
                    signed(lo),
                    signed(hi)
                ),
                None => String::new(),
            };
            format!(
                "{name} {} -> {} {u} (difference {} {u}{ci}; tolerance {}, {} is better)",
                fig(a),
                fig(b),
                signed(s.delta),
                tolerance(s, u),
                m.better
            )
        })
        .collect();
    format!("{} in scenario {scenario}: {}", m.metric, parts.join("; "))
}

/// The readable table: one line per compared metric and scenario.
fn table(c: &Comparison) -> String {
    let mut out = String::new();
    for g in &c.groups {
        let how = match g.kind {
            Kind::Single => "one run a side".to_string(),
            Kind::Distribution => format!(
                "{} vs {} runs: median and p95, {} % bootstrap CI of the difference",
                g.baseline_runs,
                g.candidate_runs,
                c.confidence * 100.0
            ),
        };
        out.push_str(&format!(
            "{} ({how}): {} regression(s), {} improvement(s)\n",
            g.scenario, g.regressions, g.improvements
        ));
        out.push_str(&format!(
            "  {:<26} {:>22} {:>22} {:>34} {:>34} {:>12}  {}\n",
            "metric",
            "baseline med / p95",
            "candidate med / p95",
            "Δ median [CI]",
            "Δ p95 [CI]",
            "tolerance",
            "verdict"
        ));
        for m in &g.metrics {
            let side = |s: &gate::Summary| match g.kind {
                Kind::Single => fig(s.median),
                Kind::Distribution => format!("{} / {}", fig(s.median), fig(s.p95)),
            };
            out.push_str(&format!(
                "  {:<26} {:>22} {:>22} {:>34} {:>34} {:>12}  {}\n",
                format!("{} [{}]", m.metric, m.unit),
                side(&m.baseline),
                side(&m.candidate),
                delta(&m.median),
                m.p95.as_ref().map_or("-".into(), delta),
                tolerance(&m.median, m.unit),
                match m.verdict {
                    Verdict::Regression => "REGRESSION",
                    Verdict::Improvement => "improvement",
                    Verdict::Changed => "changed (not gated)",
                    Verdict::Same if m.gated => "same",
                    Verdict::Same => "same (not gated)",
                }
            ));
        }
    }
    out.push_str(&format!(
        "{} regression(s), {} improvement(s) over {} scenario(s)\n",
        c.regressions,
        c.improvements,
        c.groups.len()
    ));
    out
}

/// JUnit XML: a testcase per (scenario, metric), classname the scenario; a regression is a
/// `<failure>` with the same sentence stderr prints.
fn junit_xml(c: &Comparison) -> String {
    let (mut tests, mut failures) = (0, 0);
    let mut cases = String::new();
    for g in &c.groups {
        for m in &g.metrics {
            tests += 1;
            let head = format!(
                "  <testcase classname=\"gate.{}\" name=\"{}\"",
                xml_escape(&g.scenario),
                xml_escape(&m.metric)
            );
            if m.verdict == Verdict::Regression {
                failures += 1;
                cases.push_str(&format!(
                    "{head}><failure type=\"regression\" message=\"{}\"/></testcase>\n",
                    xml_escape(&regression_line(&g.scenario, m))
                ));
            } else {
                cases.push_str(&format!("{head}/>\n"));
            }
        }
    }
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuite name=\"wiprig gate\" tests=\"{tests}\" failures=\"{failures}\" errors=\"0\" skipped=\"0\">\n{cases}</testsuite>\n"
    )
}
