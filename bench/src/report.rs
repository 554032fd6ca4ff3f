//! The figures of a bench invocation: value, baseline measured in the same invocation, their
//! ratio, the target and whether it is met; printed as a table or as JSON.

use serde::Serialize;

/// A threshold on a figure's value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "op", content = "limit")]
pub enum Target {
    #[serde(rename = "<=")]
    AtMost(f64),
    #[serde(rename = ">=")]
    AtLeast(f64),
}

impl Target {
    pub fn met(self, value: f64) -> bool {
        match self {
            Target::AtMost(l) => value <= l,
            Target::AtLeast(l) => value >= l,
        }
    }

    fn text(self) -> String {
        match self {
            Target::AtMost(l) => format!("<= {}", num(l)),
            Target::AtLeast(l) => format!(">= {}", num(l)),
        }
    }
}

/// One measured figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// The item of the figures list (1-6) the figure belongs to.
    pub item: u8,
    pub name: String,
    pub value: f64,
    pub unit: &'static str,
    /// What the value is compared with, measured in the same invocation.
    pub baseline_label: Option<String>,
    pub baseline: Option<f64>,
    /// `value / baseline`, or its inverse where smaller is better (see `ratio_label`).
    pub ratio: Option<f64>,
    pub ratio_label: Option<&'static str>,
    pub target: Option<Target>,
    /// Whether `target` holds the ratio rather than the value.
    pub target_on_ratio: bool,
    pub met: Option<bool>,
    pub note: Option<String>,
}

impl Figure {
    pub fn new(item: u8, name: impl Into<String>, value: f64, unit: &'static str) -> Self {
        Self {
            item,
            name: name.into(),
            value,
            unit,
            baseline_label: None,
            baseline: None,
            ratio: None,
            ratio_label: None,
            target: None,
            target_on_ratio: false,
            met: None,
            note: None,
        }
    }

    /// Compares with `baseline`; the ratio is `value / baseline`.
    pub fn vs(mut self, label: impl Into<String>, baseline: f64) -> Self {
        self.baseline_label = Some(label.into());
        self.baseline = Some(baseline);
        self.ratio = (baseline != 0.0).then(|| self.value / baseline);
        self.ratio_label = Some("value/baseline");
        self
    }

    /// Compares with `baseline` where smaller is better; the ratio is `baseline / value` (the
    /// speed-up).
    pub fn vs_faster(mut self, label: impl Into<String>, baseline: f64) -> Self {
        self.baseline_label = Some(label.into());
        self.baseline = Some(baseline);
        self.ratio = (self.value != 0.0).then(|| baseline / self.value);
        self.ratio_label = Some("baseline/value");
        self
    }

    pub fn target(mut self, target: Target) -> Self {
        self.target = Some(target);
        self.met = Some(self.value.is_finite() && target.met(self.value));
        self
    }

    /// A target on the ratio to the baseline (set the baseline first).
    pub fn target_ratio(mut self, target: Target) -> Self {
        self.target = Some(target);
        self.target_on_ratio = true;
        self.met = Some(self.ratio.is_some_and(|r| r.is_finite() && target.met(r)));
        self
    }

    pub fn note(mut self, note: impl Into<String>) -> Self {
        self.note = Some(note.into());
        self
    }
}

/// Every figure of one invocation.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub quick: bool,
    pub machine: Machine,
    pub figures: Vec<Figure>,
    pub notes: Vec<String>,
}

/// Where the figures were measured.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpus: usize,
    pub cpu_model: String,
    pub os: String,
}

impl Machine {
    fn here() -> Self {
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, m)| m.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        Self {
            cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            cpu_model,
            os: std::env::consts::OS.into(),
        }
    }
}

impl Report {
    pub fn new(quick: bool) -> Self {
        Self {
            quick,
            machine: Machine::here(),
            figures: Vec::new(),
            notes: Vec::new(),
        }
    }

    pub fn extend(&mut self, figures: impl IntoIterator<Item = Figure>) {
        self.figures.extend(figures);
    }

    pub fn note(&mut self, note: impl Into<String>) {
        self.notes.push(note.into());
    }

    /// Targets met and targets given.
    pub fn score(&self) -> (usize, usize) {
        let judged: Vec<bool> = self.figures.iter().filter_map(|f| f.met).collect();
        (judged.iter().filter(|m| **m).count(), judged.len())
    }

    /// A plain-text table, one figure per line.
    pub fn to_text(&self) -> String {
        let m = &self.machine;
        let mut out = format!(
            "wiprig bench{} on {} CPUs ({}, {})\n\n",
            if self.quick { " --quick" } else { "" },
            m.cpus,
            m.cpu_model,
            m.os
        );
        let header = ["#", "figure", "value", "baseline", "ratio", "target", "met"];
        let mut rows: Vec<[String; 7]> = vec![header.map(String::from)];
        for f in &self.figures {
            let baseline = match (&f.baseline_label, f.baseline) {
                (Some(l), Some(b)) => format!("{} ({l})", num(b)),
                _ => String::new(),
            };
            rows.push([
                f.item.to_string(),
                f.name.clone(),
                format!("{} {}", num(f.value), f.unit),
                baseline,
                f.ratio.map(|r| format!("{}x", num(r))).unwrap_or_default(),
                f.target
                    .map(|t| {
                        let what = if f.target_on_ratio { "ratio " } else { "" };
                        format!("{what}{}", t.text())
                    })
                    .unwrap_or_default(),
                match f.met {
                    Some(true) => "met".into(),
                    Some(false) => "NOT met".into(),
                    None => String::new(),
                },
            ]);
        }
        let widths: Vec<usize> = (0..7)
            .map(|i| rows.iter().map(|r| r[i].chars().count()).max().unwrap_or(0))
            .collect();
        for r in &rows {
            let line: Vec<String> = r
                .iter()
                .zip(&widths)
                .map(|(c, w)| format!("{c:<w$}"))
                .collect();
            out.push_str(line.join("  ").trim_end());
            out.push('\n');
        }
        let noted: Vec<&Figure> = self.figures.iter().filter(|f| f.note.is_some()).collect();
        if !noted.is_empty() {
            out.push('\n');
            for f in noted {
                out.push_str(&format!(
                    "  {} {}: {}\n",
                    f.item,
                    f.name,
                    f.note.as_deref().unwrap_or("")
                ));
            }
        }
        for n in &self.notes {
            out.push_str(&format!("note: {n}\n"));
        }
        let (met, judged) = self.score();
        out.push_str(&format!("\ntargets met: {met} of {judged}\n"));
        out
    }
}

/// A number with about 4 significant digits, without exponent noise for everyday sizes.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e7).contains(&a) {
        format!("{v:.3e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.4}")
    }
}
