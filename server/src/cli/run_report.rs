//! What `wiprig run` writes about its runs: the summary table, the JSON report and the JUnit
//! XML. Each is built from the planned runs and their results (and, for JUnit, the wall time
//! each run took), and written by [`super::run`].

use super::xml_escape;
use crate::rig::lockstep::RunResult;
use crate::rig::metrics;
use crate::rig::plan::PlannedRun;
use crate::rig::result::{RunEnd, RunVerdict};
use crate::rig::spec::CampaignSpec;
use serde_json::json;
use std::time::Duration;

/// A run of the plan, its outcome, and the wall time it took.
pub(super) type Finished<'a> = (
    &'a PlannedRun,
    Result<RunResult, crate::rig::lockstep::RigError>,
    Duration,
);

/// The summary's word for a run's verdict: a failure shouts.
pub(super) fn verdict_word(r: &RunResult) -> &'static str {
    match r.verdict() {
        RunVerdict::Pass => "pass",
        RunVerdict::Fail => "FAIL",
        RunVerdict::Invalid => "INVALID",
    }
}

pub(super) fn results_json(spec: &CampaignSpec, results: &[Finished]) -> serde_json::Value {
    let runs: Vec<_> = results
        .iter()
        .map(|(plan, r, _)| match r {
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
pub(super) fn summary_table(results: &[Finished]) -> String {
    let headline = metrics::table::headline();
    let mut out = format!("{:<24} {:>7}", "scenario", "verdict");
    for (_, h) in &headline {
        out.push_str(&format!(" {:>w$}", h.cli_label, w = h.cli_width));
    }
    out.push_str("  criteria\n");
    for (plan, r, _) in results {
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
            // The error itself is printed once, as the command's error, after the table.
            Err(_) => out.push_str(&format!(
                "{:<24} {:>7}  could not be carried out (the error follows)\n",
                plan.label, "ERROR"
            )),
        }
    }
    out
}

/// JUnit XML: a testsuite per campaign, a testcase per run and one per criterion. An invalid
/// run is an `<error>` (the rig's fault, not the DUT's) and its criteria are `<skipped>`: they
/// were not judged. A run's `time` is the wall time it took (what a CI report sums up); the
/// rig time it simulated is its `sim_duration_s` property.
pub(super) fn junit_xml(spec: &CampaignSpec, results: &[Finished]) -> String {
    let mut cases = String::new();
    let (mut tests, mut failures, mut errors, mut skipped) = (0, 0, 0, 0);
    for (plan, r, wall) in results {
        let class = xml_escape(&format!("{}.{}", spec.name, plan.label));
        let time = format!("{:.3}", wall.as_secs_f64());
        tests += 1;
        match r {
            Ok(r) if r.invalid.is_some() => {
                errors += 1;
                let why = r.invalid.as_deref().unwrap_or_default();
                cases.push_str(&format!(
                    "  <testcase classname=\"{class}\" name=\"run\" time=\"{time}\">{}<error type=\"invalid\" message=\"{}\"/></testcase>\n",
                    sim_property(r),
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
                if r.passed {
                    cases.push_str(&format!(
                        "  <testcase classname=\"{class}\" name=\"run\" time=\"{time}\">{}</testcase>\n",
                        sim_property(r)
                    ));
                } else {
                    failures += 1;
                    let why = match &r.end {
                        RunEnd::LinkLost { message, .. } => format!("link lost: {message}"),
                        RunEnd::Interrupted { reason, .. } => format!("interrupted: {reason}"),
                        RunEnd::Completed => "a criterion failed".to_string(),
                    };
                    cases.push_str(&format!(
                        "  <testcase classname=\"{class}\" name=\"run\" time=\"{time}\">{}<failure message=\"{}\"/></testcase>\n",
                        sim_property(r),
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
                    "  <testcase classname=\"{class}\" name=\"run\" time=\"{time}\"><error message=\"{}\"/></testcase>\n",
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

/// The rig time a run simulated, as a JUnit property (its `time` is the wall time).
fn sim_property(r: &RunResult) -> String {
    format!(
        "<properties><property name=\"sim_duration_s\" value=\"{}\"/></properties>",
        r.metrics.duration_s
    )
}
