//! The one table of scalar metrics: each metric is one [`MetricDef`] row of [`METRICS`] with its
//! name, unit, better direction, whether it is a headline figure, a description, and how it is
//! read from [`RunMetrics`] or [`TimingMetrics`]. Everything that lists metrics reads this
//! table (criteria via [`RunMetrics::NAMES`] / [`RunMetrics::get`], the stored metric rows via
//! [`metric_values`], the CLI summary, the API's campaign rows and comparisons, and the
//! dashboard through `GET /api/metrics`), so a new metric is one new row, not five edits that
//! can drift apart.
//!
//! Order matters: the run metrics come first, then the timing metrics, and within each group
//! the rows are in [`RunMetrics::NAMES`] / [`TimingMetrics::NAMES`] order (those two are built
//! from this table at compile time), which is the order of a run's stored metric rows.

use super::{RunMetrics, StepStats};
use crate::timing::TimingMetrics;

/// Which way a change of a metric is good, for comparisons (a regression or an improvement).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Better {
    Lower,
    Higher,
    /// Informational: a change is neither (a wheel travel, a run's length).
    None,
}

impl Better {
    pub fn as_str(self) -> &'static str {
        match self {
            Better::Lower => "lower",
            Better::Higher => "higher",
            Better::None => "none",
        }
    }
}

/// Which struct a metric is read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// [`RunMetrics`]: per run or per window.
    Run,
    /// [`TimingMetrics`]: whole run only.
    Timing,
}

impl Group {
    pub fn as_str(self) -> &'static str {
        match self {
            Group::Run => "run",
            Group::Timing => "timing",
        }
    }
}

/// When a run metric has a value at all. A run (or window) without usable samples holds zeros
/// that mean nothing; answering `None` for them is what keeps a criterion from passing
/// vacuously.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Needs {
    /// Always: a configured figure or a count, meaningful even for an empty window.
    Nothing,
    /// At least one sample, finite or not (a fall or a saturation is seen on any sample).
    Samples,
    /// At least one finite sample (statistics exclude the non-finite ones).
    FiniteSamples,
}

impl Needs {
    fn met(self, m: &RunMetrics) -> bool {
        match self {
            Needs::Nothing => true,
            Needs::Samples => m.samples > 0,
            Needs::FiniteSamples => m.samples.saturating_sub(m.nonfinite_samples) > 0,
        }
    }
}

/// How a metric is read: the field (or derived figure) as the struct holds it. `None` from the
/// function is a figure that was not measured (no lag, no timed step, a lockstep run's jitter).
#[derive(Clone, Copy)]
pub enum Getter {
    Run {
        needs: Needs,
        value: fn(&RunMetrics) -> Option<f64>,
    },
    Timing(fn(&TimingMetrics) -> Option<f64>),
}

/// A column of the run summaries (the CLI's table, a campaign's run rows in the API and the
/// dashboard). Two labels because the terminal's is ASCII and fixed-width, the page's is not.
/// Only a field of [`RunMetrics`] can be one: the API reads it from the stored run record.
#[derive(Debug, Clone, Copy)]
pub struct Headline {
    /// Left to right, from 0.
    pub order: u8,
    /// The dashboard's column heading.
    pub title: &'static str,
    /// The CLI summary's column heading.
    pub cli_label: &'static str,
    /// The CLI column's width in characters, value and unit included.
    pub cli_width: usize,
}

/// One scalar metric.
#[derive(Clone, Copy)]
pub struct MetricDef {
    /// The DESIGN.md name criteria use; also the stored row's name.
    pub name: &'static str,
    /// Its unit symbol; a dimensionless figure says what it is: `(count)`, `(0/1)` for a bool,
    /// `(ratio)`, `(fraction)`.
    pub unit: &'static str,
    pub better: Better,
    /// The practical tolerance of a comparison, absolute, in [`unit`](Self::unit): a change no
    /// larger than this is `same`, however certain (a 0.006 % change of the tilt is not an
    /// improvement anyone can use). `wiprig gate` and `GET /api/compare` judge every change
    /// against it (a campaign's `gate` section may override it). `None`: no sensible figure (a
    /// configured value, a count of what was recorded); such a metric is reported, never gated.
    /// On a metric whose `better` is `None` it only tells `same` from `changed`.
    pub gate_tolerance: Option<f64>,
    /// One of the few figures a run summary shows.
    pub headline: Option<Headline>,
    pub description: &'static str,
    pub get: Getter,
}

impl MetricDef {
    pub const fn group(&self) -> Group {
        match self.get {
            Getter::Run { .. } => Group::Run,
            Getter::Timing(_) => Group::Timing,
        }
    }

    /// The metric's value as criteria and stored rows see it: `None` when not measured, and
    /// for a run metric also when its [`Needs`] are not met.
    pub fn value(&self, run: &RunMetrics, timing: &TimingMetrics) -> Option<f64> {
        match self.group() {
            Group::Run => self.run_value(run),
            Group::Timing => self.timing_value(timing),
        }
    }

    /// [`value`](Self::value) of a run metric; `None` for a timing metric.
    pub fn run_value(&self, run: &RunMetrics) -> Option<f64> {
        match self.get {
            Getter::Run { needs, value } => needs.met(run).then(|| value(run)).flatten(),
            Getter::Timing(_) => None,
        }
    }

    /// [`value`](Self::value) of a timing metric; `None` for a run metric.
    pub fn timing_value(&self, timing: &TimingMetrics) -> Option<f64> {
        match self.get {
            Getter::Timing(value) => value(timing),
            Getter::Run { .. } => None,
        }
    }

    /// The figure as the struct holds it, without the [`Needs`] rule: for a display that shows a
    /// run's fields as they are (the CLI summary prints an empty run's zeros, as it always did).
    pub fn field(&self, run: &RunMetrics, timing: &TimingMetrics) -> Option<f64> {
        match self.get {
            Getter::Run { value, .. } => value(run),
            Getter::Timing(value) => value(timing),
        }
    }
}

/// The row of `name`, if it is a metric.
pub fn find(name: &str) -> Option<&'static MetricDef> {
    METRICS.iter().find(|d| d.name == name)
}

/// The headline metrics, left to right.
pub fn headline() -> Vec<(&'static MetricDef, Headline)> {
    let mut out: Vec<_> = (METRICS.iter())
        .filter_map(|d| d.headline.map(|h| (d, h)))
        .collect();
    out.sort_by_key(|(_, h)| h.order);
    out
}

/// Every measured scalar of a run, [`RunMetrics::NAMES`] then [`TimingMetrics::NAMES`]: every
/// name whose value is `Some`. What a finished run stores as its metric rows.
pub fn metric_values(run: &RunMetrics, timing: &TimingMetrics) -> Vec<(&'static str, f64)> {
    (METRICS.iter())
        .filter_map(|d| d.value(run, timing).map(|v| (d.name, v)))
        .collect()
}

const fn count(group: Group) -> usize {
    let (mut i, mut n) = (0, 0);
    while i < METRICS.len() {
        if METRICS[i].group() as u8 == group as u8 {
            n += 1;
        }
        i += 1;
    }
    n
}

const fn names<const N: usize>(group: Group) -> [&'static str; N] {
    let mut out = [""; N];
    let (mut i, mut n) = (0, 0);
    while i < METRICS.len() {
        if METRICS[i].group() as u8 == group as u8 {
            out[n] = METRICS[i].name;
            n += 1;
        }
        i += 1;
    }
    out
}

/// [`RunMetrics::NAMES`], in table order.
pub(crate) const RUN_NAMES: [&str; count(Group::Run)] = names(Group::Run);
/// [`TimingMetrics::NAMES`], in table order.
pub(crate) const TIMING_NAMES: [&str; count(Group::Timing)] = names(Group::Timing);

const fn run(needs: Needs, value: fn(&RunMetrics) -> Option<f64>) -> Getter {
    Getter::Run { needs, value }
}

const fn bit(x: bool) -> Option<f64> {
    Some(if x { 1.0 } else { 0.0 })
}

/// The worst (largest) of a per-step figure over the staircase steps that have it.
fn worst_step(m: &RunMetrics, f: impl Fn(&StepStats) -> Option<f64>) -> Option<f64> {
    m.steps.iter().filter_map(f).reduce(f64::max)
}

use Better::{Higher, Lower};

/// Degrees to radians, for a tolerance stated in degrees on a metric in radians.
const DEG: f64 = std::f64::consts::PI / 180.0;
use Needs::{FiniteSamples as FINITE, Nothing as ALWAYS, Samples as ANY};

/// Every scalar metric: run metrics, then timing metrics.
pub const METRICS: &[MetricDef] = &[
    MetricDef {
        name: "max_tilt_rad",
        unit: "rad",
        better: Lower,
        gate_tolerance: Some(0.5 * DEG),
        headline: None,
        description: "Largest |pitch| over the run's finite samples.",
        get: run(FINITE, |m| Some(m.max_tilt_rad)),
    },
    MetricDef {
        name: "max_tilt_deg",
        unit: "°",
        better: Lower,
        gate_tolerance: Some(0.5),
        headline: Some(Headline {
            order: 0,
            title: "Max tilt",
            cli_label: "max tilt",
            cli_width: 10,
        }),
        description: "Largest |pitch| over the run's finite samples, in degrees.",
        get: run(FINITE, |m| Some(m.max_tilt_deg)),
    },
    MetricDef {
        name: "tilt_limit_deg",
        unit: "°",
        better: Better::None,
        gate_tolerance: None,
        headline: None,
        description: "The tilt bound the controller must respect (configured).",
        get: run(ALWAYS, |m| Some(m.tilt_limit_deg)),
    },
    MetricDef {
        name: "tilt_bound_held",
        unit: "(0/1)",
        better: Higher,
        gate_tolerance: Some(0.5),
        headline: None,
        description: "1 when |pitch| stayed strictly below the limit, the robot did not fall and no sample was non-finite.",
        get: run(FINITE, |m| bit(m.tilt_bound_held)),
    },
    MetricDef {
        name: "fell",
        unit: "(0/1)",
        better: Lower,
        gate_tolerance: Some(0.5),
        headline: None,
        description: "1 when the robot fell.",
        get: run(ANY, |m| bit(m.fell)),
    },
    MetricDef {
        name: "fd_error_mean_n",
        unit: "N",
        better: Lower,
        gate_tolerance: Some(0.1),
        headline: None,
        description: "Mean of the force estimate's error (estimated minus true disturbance force).",
        get: run(FINITE, |m| Some(m.fd_error_mean_n)),
    },
    MetricDef {
        name: "fd_error_std_n",
        unit: "N",
        better: Lower,
        gate_tolerance: Some(0.1),
        headline: None,
        description: "Standard deviation (population) of the force estimate's error.",
        get: run(FINITE, |m| Some(m.fd_error_std_n)),
    },
    MetricDef {
        name: "fd_error_rms_n",
        unit: "N",
        better: Lower,
        gate_tolerance: Some(0.1),
        headline: Some(Headline {
            order: 2,
            title: "F̂d error RMS",
            cli_label: "F_d rms err",
            cli_width: 12,
        }),
        description: "RMS of the force estimate's error.",
        get: run(FINITE, |m| Some(m.fd_error_rms_n)),
    },
    MetricDef {
        name: "fd_error_max_abs_n",
        unit: "N",
        better: Lower,
        gate_tolerance: Some(0.5),
        headline: None,
        description: "Largest |error| of the force estimate.",
        get: run(FINITE, |m| Some(m.fd_error_max_abs_n)),
    },
    MetricDef {
        name: "td_error_rms_nm",
        unit: "N·m",
        better: Lower,
        gate_tolerance: Some(0.05),
        headline: None,
        description: "RMS of the torque estimate's error (torques at the push height).",
        get: run(FINITE, |m| Some(m.td_error_rms_nm)),
    },
    MetricDef {
        name: "fd_estimate_lag_s",
        unit: "s",
        better: Lower,
        gate_tolerance: Some(0.02),
        headline: None,
        description: "How far the estimate lags the true force at its first change: from the true force reaching the lag fraction (0.9) of that change's peak to the estimate reaching the same level and staying there for 5 samples (for a step, the estimate's t90). Not measured when the force never changed or the estimate never caught up.",
        get: run(FINITE, |m| m.fd_estimate_lag_s),
    },
    MetricDef {
        name: "fd_change_onset_s",
        unit: "s",
        better: Better::None,
        gate_tolerance: None,
        headline: None,
        description: "Time of the first change of the true force (beyond the change threshold); not measured when it never changed.",
        get: run(FINITE, |m| m.fd_change_onset_s),
    },
    MetricDef {
        name: "step_td_error_max_abs_nm",
        unit: "N·m",
        better: Lower,
        gate_tolerance: Some(0.1),
        headline: None,
        description: "Worst staircase step's |mean torque estimate - true torque| after its settle time.",
        get: run(FINITE, |m| {
            worst_step(m, |s| {
                s.mean_td_hat_nm.map(|x| (x - s.true_torque_nm).abs())
            })
        }),
    },
    MetricDef {
        name: "step_td_error_max_rel",
        unit: "(ratio)",
        better: Lower,
        gate_tolerance: Some(0.02),
        headline: None,
        description: "Worst staircase step's torque estimate error relative to |true torque| (steps with no true torque skipped).",
        get: run(FINITE, |m| {
            worst_step(m, |s| {
                let x = s.mean_td_hat_nm.filter(|_| s.true_torque_nm.abs() > 1e-9)?;
                Some((x - s.true_torque_nm).abs() / s.true_torque_nm.abs())
            })
        }),
    },
    MetricDef {
        name: "step_td_std_max_nm",
        unit: "N·m",
        better: Lower,
        gate_tolerance: Some(0.05),
        headline: None,
        description: "Worst staircase step's standard deviation of the torque estimate after its settle time.",
        get: run(FINITE, |m| worst_step(m, |s| s.std_td_hat_nm)),
    },
    MetricDef {
        name: "final_phi_rad",
        unit: "rad",
        better: Better::None,
        gate_tolerance: Some(0.5),
        headline: Some(Headline {
            order: 1,
            title: "Final φ",
            cli_label: "final phi",
            cli_width: 12,
        }),
        description: "Wheel angle at the last finite sample.",
        get: run(FINITE, |m| Some(m.final_phi_rad)),
    },
    MetricDef {
        name: "max_abs_phi_rad",
        unit: "rad",
        better: Better::None,
        gate_tolerance: Some(0.5),
        headline: None,
        description: "Largest |wheel angle|.",
        get: run(FINITE, |m| Some(m.max_abs_phi_rad)),
    },
    MetricDef {
        name: "max_abs_voltage_v",
        unit: "V",
        better: Lower,
        gate_tolerance: Some(0.5),
        headline: None,
        description: "Largest |motor voltage| commanded.",
        get: run(FINITE, |m| Some(m.max_abs_voltage_v)),
    },
    MetricDef {
        name: "saturation_fraction",
        unit: "(fraction)",
        better: Lower,
        gate_tolerance: Some(0.01),
        headline: None,
        description: "Share of the samples with the voltage at its limit.",
        get: run(ANY, |m| Some(m.saturation_fraction)),
    },
    MetricDef {
        name: "samples",
        unit: "(count)",
        better: Better::None,
        gate_tolerance: None,
        headline: None,
        description: "Control samples recorded (in the window).",
        get: run(ALWAYS, |m| Some(m.samples as f64)),
    },
    MetricDef {
        name: "nonfinite_samples",
        unit: "(count)",
        better: Better::None,
        gate_tolerance: None,
        headline: None,
        description: "Samples with a NaN or infinite value: excluded from the statistics, and they void the tilt bound.",
        get: run(ALWAYS, |m| Some(m.nonfinite_samples as f64)),
    },
    MetricDef {
        name: "duration_s",
        unit: "s",
        better: Better::None,
        gate_tolerance: None,
        headline: None,
        description: "Time the finite samples cover (first to last, plus one period).",
        get: run(ALWAYS, |m| Some(m.duration_s)),
    },
    MetricDef {
        name: "robustness",
        unit: "(margin)",
        better: Higher,
        gate_tolerance: Some(0.05),
        headline: None,
        description: "The smallest criterion margin: how far the run was from failing its criteria, each margin scaled by its limit, positive exactly when the run passed (negative when it did not complete). Not a criterion itself.",
        get: run(ALWAYS, |m| m.robustness),
    },
    MetricDef {
        name: "period_jitter_p50_us",
        unit: "µs",
        better: Lower,
        gate_tolerance: Some(20.0),
        headline: None,
        description: "Median |period - nominal period| of the control loop; real-time runs only.",
        get: Getter::Timing(|t| t.period_jitter_p50_us),
    },
    MetricDef {
        name: "period_jitter_p99_us",
        unit: "µs",
        better: Lower,
        gate_tolerance: Some(100.0),
        headline: None,
        description: "99th percentile of |period - nominal period|; real-time runs only.",
        get: Getter::Timing(|t| t.period_jitter_p99_us),
    },
    MetricDef {
        name: "period_jitter_max_us",
        unit: "µs",
        better: Lower,
        gate_tolerance: Some(500.0),
        headline: None,
        description: "Largest |period - nominal period|; real-time runs only.",
        get: Getter::Timing(|t| t.period_jitter_max_us),
    },
    MetricDef {
        name: "overruns",
        unit: "(count)",
        better: Lower,
        gate_tolerance: Some(5.0),
        headline: None,
        description: "Periods that missed their deadline; real-time runs only.",
        get: Getter::Timing(|t| t.overruns.map(|n| n as f64)),
    },
    MetricDef {
        name: "rtt_p50_us",
        unit: "µs",
        better: Lower,
        gate_tolerance: Some(50.0),
        headline: None,
        description: "Median round trip from sending a sensor frame to receiving its reply.",
        get: Getter::Timing(|t| t.rtt_p50_us),
    },
    MetricDef {
        name: "rtt_p99_us",
        unit: "µs",
        better: Lower,
        gate_tolerance: Some(200.0),
        headline: None,
        description: "99th percentile of the round trip.",
        get: Getter::Timing(|t| t.rtt_p99_us),
    },
    MetricDef {
        name: "frames_lost",
        unit: "(count)",
        better: Lower,
        gate_tolerance: Some(2.0),
        headline: None,
        description: "Sensor frames that got no reply in time (the previous command stayed applied).",
        get: Getter::Timing(|t| Some(t.frames_lost as f64)),
    },
    MetricDef {
        name: "crc_errors",
        unit: "(count)",
        better: Lower,
        gate_tolerance: Some(0.5),
        headline: None,
        description: "Frames received with a bad CRC.",
        get: Getter::Timing(|t| Some(t.crc_errors as f64)),
    },
    MetricDef {
        name: "late_replies",
        unit: "(count)",
        better: Lower,
        gate_tolerance: Some(2.0),
        headline: None,
        description: "Replies whose round trip took more than one period longer than the line allows (the emulated line's round trip, a serial link's serialization time both ways, else none), and duplicates. A reply that takes as long as the line makes it is on time, even when that is more than one period.",
        get: Getter::Timing(|t| Some(t.late_replies as f64)),
    },
    MetricDef {
        name: "loop_delay_mean_periods",
        unit: "(periods)",
        better: Lower,
        gate_tolerance: Some(0.1),
        headline: None,
        description: "Mean delay an emulated line gave each reply, sensor frame sent to the reply's last octet in (serialization both ways and the DUT's compute); runs with a line only.",
        get: Getter::Timing(|t| t.line.as_ref().map(|l| l.transport_delay_mean_periods)),
    },
    MetricDef {
        name: "loop_delay_max_periods",
        unit: "(periods)",
        better: Lower,
        gate_tolerance: Some(0.1),
        headline: None,
        description: "Longest delay an emulated line gave a reply (see loop_delay_mean_periods).",
        get: Getter::Timing(|t| t.line.as_ref().map(|l| l.transport_delay_max_periods)),
    },
];

#[cfg(test)]
mod tests;
