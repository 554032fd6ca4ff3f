//! `wiprig run`'s progress on stderr. On a terminal, one redrawing bar over the rig time of all
//! the runs (fed by the runs' chunks as they are recorded, so a minute-long real-time run moves
//! too) with the runs done so far; otherwise (a CI log, a pipe) one plain line per run as it
//! ends. Either way a real-time run ends with its timing summary.

use crate::rig::lockstep::RunResult;
use crate::rig::spec::TimingMode;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// The progress of one `wiprig run`; cheap to clone into each run's sink.
#[derive(Clone)]
pub(super) struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    /// `samples` is the total number of periods the runs will record.
    pub fn new(samples: u64) -> Self {
        if !std::io::stderr().is_terminal() {
            return Self { bar: None };
        }
        let bar = ProgressBar::with_draw_target(Some(samples), ProgressDrawTarget::stderr());
        let style = ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:32} {percent:>3}% of the rig time  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
        Self { bar: Some(bar) }
    }

    /// `n` more periods were recorded (a chunk of some run).
    pub fn samples(&self, n: u64) {
        if let Some(bar) = &self.bar {
            bar.inc(n);
        }
    }

    /// A run ended: `status` is its verdict word, `result` its result if it had one.
    pub fn run_done(
        &self,
        done: usize,
        total: usize,
        label: &str,
        status: &str,
        result: Option<&RunResult>,
        mode: TimingMode,
    ) {
        let timing = result
            .filter(|_| mode == TimingMode::Realtime)
            .map(timing_summary);
        // A run over an emulated line, in either mode: what the line gave the loop.
        let timing = match (timing, result.and_then(line_summary)) {
            (Some(t), Some(l)) => Some(format!("{t}\n    {l}")),
            (t, l) => t.or(l),
        };
        match &self.bar {
            Some(bar) => {
                bar.set_message(format!("{done}/{total} runs, last: {label} {status}"));
                if let Some(t) = timing {
                    bar.println(format!("{label}: {t}"));
                }
            }
            None => {
                eprintln!("[{done}/{total}] {label} ... {status}");
                if let Some(t) = timing {
                    eprintln!("    {t}");
                }
            }
        }
    }

    /// Clears the bar before the summary is printed.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// The line a run emulated, in one line: its budget and the delay it gave.
fn line_summary(r: &RunResult) -> Option<String> {
    let l = r.timing.line.as_ref()?;
    let applied = l.applied_delay_max_periods.map_or(String::new(), |max| {
        let unit = if max == 1.0 { "period" } else { "periods" };
        format!(", each command applied at most {max:.0} {unit} after its frame")
    });
    Some(format!(
        "line: {}; emulated loop delay {:.2} periods (max {:.2}){applied}",
        l.budget, l.transport_delay_mean_periods, l.transport_delay_max_periods
    ))
}

/// A real-time run's timing in one line: the loop's wake-up jitter, the round trip to the DUT,
/// and what went wrong on the link.
fn timing_summary(r: &RunResult) -> String {
    let t = &r.timing;
    let us = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0} µs"));
    format!(
        "timing: period jitter p50 {} p99 {} max {}, {} overruns; round trip p50 {} p99 {}; \
         {} late replies, {} frames lost, {} CRC errors",
        us(t.period_jitter_p50_us),
        us(t.period_jitter_p99_us),
        us(t.period_jitter_max_us),
        t.overruns.unwrap_or(0),
        us(t.rtt_p50_us),
        us(t.rtt_p99_us),
        t.late_replies,
        t.frames_lost,
        t.crc_errors
    )
}
