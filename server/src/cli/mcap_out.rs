//! `wiprig run --mcap DIR`: each run as an MCAP file (`docs/mcap.md`), written when the run
//! ends from the series `wiprig run`'s sink collected.

use crate::rig::export::mcap::McapExport;
use crate::rig::export::{Event, RunDocuments};
use crate::rig::lockstep::RunResult;
use crate::rig::plan::PlannedRun;
use crate::rig::series::Series;
use anyhow::Context;
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Where one run's MCAP goes, and what the run's result does not say of it.
pub(super) struct McapOut {
    path: PathBuf,
    /// `campaign/label`.
    name: String,
    /// The run's own spec (one scenario, no sweep), as the server stores it.
    spec: Value,
}

impl McapOut {
    /// The file for run `run` of campaign `campaign` in `dir`: `<campaign>-<label>.mcap`, as
    /// the CSV's name, with what a file name cannot hold replaced.
    pub(super) fn new(dir: &Path, campaign: &str, run: &PlannedRun) -> Self {
        Self {
            path: dir.join(format!(
                "{}.mcap",
                file_stem(&format!("{campaign}-{}", run.label))
            )),
            name: format!("{campaign}/{}", run.label),
            // A spec is plain data: it always serializes (a non-finite number becomes null).
            spec: serde_json::to_value(run.spec()).unwrap_or(Value::Null),
        }
    }

    /// Writes the run: its series, its result's documents and events.
    pub(super) fn write(&self, series: &Series, result: &RunResult) -> anyhow::Result<()> {
        let what = || format!("cannot write {}", self.path.display());
        let docs = documents(&self.name, self.spec.clone(), result)?;
        let file = std::fs::File::create(&self.path).with_context(what)?;
        let mut export =
            McapExport::new(std::io::BufWriter::new(file), &docs).with_context(what)?;
        let columns: Vec<&[f64]> = series.columns().iter().map(Vec::as_slice).collect();
        export.write_columns(&columns).with_context(what)?;
        let mut out = export.finish().with_context(what)?;
        out.flush().with_context(what)
    }
}

/// A file name's stem from a run's name: the path separators, control characters and the
/// characters other systems refuse become `_`; a leading dot too (no hidden files). Letters,
/// digits, brackets, `=` and `,` stay, so two runs' names stay apart.
pub(super) fn file_stem(name: &str) -> String {
    let stem: String = name
        .chars()
        .enumerate()
        .map(|(i, c)| match c {
            '/' | '\\' | ':' | '*' | '?' | '"' | '<' | '>' | '|' => '_',
            '.' if i == 0 => '_',
            c if c.is_control() || c.is_whitespace() => '_',
            c => c,
        })
        .collect();
    if stem.is_empty() { "run".into() } else { stem }
}

/// What the MCAP file says of a run besides its samples.
fn documents(name: &str, spec: Value, r: &RunResult) -> anyhow::Result<RunDocuments> {
    let json = |what: &str, v: Result<Value, serde_json::Error>| {
        v.with_context(|| format!("{name}: {what}"))
    };
    let mut extra = Vec::new();
    if let Some(budget) = &r.budget {
        extra.push((
            "budget".into(),
            json("budget", serde_json::to_value(budget))?,
        ));
    }
    if let Some(realtime) = &r.realtime {
        extra.push((
            "realtime".into(),
            json("realtime", serde_json::to_value(realtime))?,
        ));
    }
    if let Some(host) = &r.host {
        extra.push(("host".into(), json("host", serde_json::to_value(host))?));
    }
    if !r.dut_reports.is_empty() {
        let reports = serde_json::to_value(&r.dut_reports);
        extra.push(("dut_reports".into(), json("dut_reports", reports)?));
    }
    let mut events: Vec<Event> = (r.budget.iter())
        .flat_map(|b| b.stalls.iter().map(Event::stall))
        .collect();
    events.extend(
        r.dut_reports
            .iter()
            .map(|(t, what)| Event::dut_report(*t, what)),
    );
    Ok(RunDocuments {
        name: name.to_string(),
        seed: r.seed,
        status: r.end.status().to_string(),
        verdict: Some(r.verdict().as_str().to_string()),
        spec,
        criteria: json("criteria", serde_json::to_value(&r.criteria))?,
        firmware: json("firmware", serde_json::to_value(&r.firmware))?,
        timing: json("timing", serde_json::to_value(&r.timing))?,
        metrics: json("metrics", serde_json::to_value(&r.metrics))?,
        end: json("end", serde_json::to_value(&r.end))?,
        extra,
        events,
    })
}

#[cfg(test)]
mod tests {
    use super::file_stem;

    #[test]
    fn file_stems_keep_labels_apart_and_refuse_paths() {
        assert_eq!(
            file_stem("paper-b-push[f=20,d=0.3]"),
            "paper-b-push[f=20,d=0.3]"
        );
        assert_eq!(file_stem("../a/b c"), "_._a_b_c");
        assert_eq!(file_stem(""), "run");
    }
}
