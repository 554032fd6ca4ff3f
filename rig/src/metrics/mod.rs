//! Online run metrics: every figure is updated sample by sample in O(1) memory, so a 60 s run
//! at 10 kHz never holds its series twice (the recorder owns the series; metrics own only
//! running sums). Means and spreads use Welford's update, which stays accurate where the naive
//! `sum(x^2) - n mean^2` cancels catastrophically (a 40 N estimate with 0.1 N of noise).
//!
//! Names of the scalar metrics are the DESIGN.md vocabulary; criteria refer to them by name via
//! [`RunMetrics::get`] and [`TimingMetrics::get`]. Each is one row of [`table::METRICS`].

mod config;
mod lag;
pub mod table;

pub use config::*;
pub use table::{METRICS, MetricDef, metric_values};

use serde::{Deserialize, Serialize};

/// Welford's running mean and (population) variance.
#[derive(Debug, Clone, Copy, Default)]
struct Welford {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Welford {
    fn add(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }
    fn mean(&self) -> Option<f64> {
        (self.n > 0).then_some(self.mean)
    }
    /// Population std (divide by n): the spread of the samples we have, and it keeps
    /// rms^2 = mean^2 + std^2 exact. At control rates n is large enough that n-1 is moot.
    fn std(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.m2 / self.n as f64).max(0.0).sqrt())
    }
    fn rms(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.mean * self.mean + (self.m2 / self.n as f64).max(0.0)).sqrt())
    }
}

#[derive(Debug, Clone, Default)]
struct StepAcc {
    window: StepWindow,
    fd_hat: Welford,
    td_hat: Welford,
    td_true: Welford,
}

/// Per-step estimation statistics over `[start_s + estimate_settle_s, end_s)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    pub start_s: f64,
    /// The configured end, or the run's end for an open last step.
    pub end_s: f64,
    pub true_force_n: f64,
    /// Mean of the true T_d over the step's settled samples (`true_force_n * d` if none).
    pub true_torque_nm: f64,
    pub mean_fd_hat_n: Option<f64>,
    pub std_fd_hat_n: Option<f64>,
    pub mean_td_hat_nm: Option<f64>,
    pub std_td_hat_nm: Option<f64>,
    pub samples: u64,
}

/// Figures of one run (or one window of it). When `samples` is 0 the numeric fields are 0 and
/// meaningless; [`RunMetrics::get`] then answers `None` so no criterion passes vacuously.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    pub max_tilt_rad: f64,
    pub max_tilt_deg: f64,
    pub tilt_limit_deg: f64,
    /// max |theta| < limit (strictly), no fall, and no non-finite sample.
    pub tilt_bound_held: bool,
    pub fell: bool,
    pub fd_error_mean_n: f64,
    pub fd_error_std_n: f64,
    pub fd_error_rms_n: f64,
    pub fd_error_max_abs_n: f64,
    pub td_error_rms_nm: f64,
    /// Time from the first change of the true force (`fd_change_onset_s`) until the estimate
    /// covers `lag_threshold_fraction` of it; see [`MetricsAccumulator`].
    pub fd_estimate_lag_s: Option<f64>,
    /// Time of the first sample whose true force differs from the first sample's by more than
    /// `lag_min_change_n`; tells a "no change" run from an estimate that never caught up.
    pub fd_change_onset_s: Option<f64>,
    pub steps: Vec<StepStats>,
    pub final_phi_rad: f64,
    pub max_abs_phi_rad: f64,
    pub max_abs_voltage_v: f64,
    pub saturation_fraction: f64,
    pub samples: u64,
    /// Samples with a NaN/inf value: counted, excluded from statistics, and they void the bound.
    pub nonfinite_samples: u64,
    pub duration_s: f64,
    /// The run's robustness: its smallest criterion margin (see [`crate::robustness`]), set once
    /// the criteria are judged; `None` for a window's figures and for a run without criteria.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robustness: Option<f64>,
}

impl RunMetrics {
    /// Every scalar [`get`](Self::get) answers, in [`table::METRICS`] order (built from it at
    /// compile time). The `step_*` names are derived from `steps` (worst step wins): |mean
    /// T_d_hat - true T_d| in N m, the same relative to |true T_d| (steps with zero true torque
    /// skipped: no relative error exists), and std of T_d_hat.
    pub const NAMES: &'static [&'static str] = &table::RUN_NAMES;

    /// A scalar metric by its DESIGN name (bools as 0/1); `None` for an unknown name, a figure
    /// that was not measured, or a run/window without usable samples (see [`table::Needs`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        table::find(name)?.run_value(self)
    }

    /// Why [`get`](Self::get) answered `None` for `name`, for a verdict's message.
    pub fn missing_reason(&self, name: &str) -> String {
        if !Self::NAMES.contains(&name) {
            return format!("`{name}` is not a run metric");
        }
        if self.samples == 0 {
            return "no samples were recorded (in this window)".into();
        }
        if self.samples <= self.nonfinite_samples {
            return "every sample had a non-finite value".into();
        }
        match name {
            "fd_estimate_lag_s" | "fd_change_onset_s" => match self.fd_change_onset_s {
                None => "the true force never changed by more than the change threshold".into(),
                Some(t) => format!(
                    "the estimate never reached the lag fraction of the new force level after the change at {t} s"
                ),
            },
            n if n.starts_with("step_") => {
                "no staircase step had samples after its settle time".into()
            }
            _ => format!("`{name}` has no value"),
        }
    }
}

/// Feeds on [`Sample`]s and turns into [`RunMetrics`]; holds only running sums.
///
/// **Lag, precisely.** The first sample fixes the baseline force F0. The onset is the first
/// later sample k0 whose true force differs from F0 by more than `lag_min_change_n`; for a step
/// that is the first sample showing the new level F1 (the step happened within the preceding
/// period). From k0 on, progress p = (fd_hat - F0) / (fd_true - F0) is the fraction of the
/// change the estimate has covered; for a step fd_true = F1 is constant, so the lag is the time
/// from t(k0) until fd_hat first reaches F0 + 0.9 (F1 - F0), linearly interpolated between the
/// two samples that bracket the crossing (0 if already reached at k0). Dividing by the
/// *current* truth makes the same rule meaningful for a ramp or half-sine push. If the truth
/// falls back within the threshold of F0 before the crossing, or the run ends, the lag is
/// `None`. Only the first change is timed.
///
/// `Default` is an accumulator for the reference rig's [`MetricsConfig::default`].
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    config: MetricsConfig,
    window: Option<Window>,
    samples: u64,
    nonfinite: u64,
    saturated: u64,
    first_t: Option<f64>,
    last_t: f64,
    max_abs_theta: f64,
    fell: bool,
    fd_err: Welford,
    fd_err_max_abs: f64,
    td_err: Welford,
    final_phi: f64,
    max_abs_phi: f64,
    max_abs_v: f64,
    lag: lag::LagTracker,
    steps: Vec<StepAcc>,
}

impl MetricsAccumulator {
    /// Does not validate: a spec layer calls [`MetricsConfig::validate`] where it can name the
    /// offending field; nonsense values here only yield nonsense figures, never a panic.
    pub fn new(config: MetricsConfig) -> Self {
        let steps = (config.staircase_steps.iter())
            .map(|&window| StepAcc {
                window,
                ..StepAcc::default()
            })
            .collect();
        MetricsAccumulator {
            config,
            steps,
            ..Self::default()
        }
    }

    /// An accumulator that sees only samples inside `window`: a windowed criterion costs one
    /// of these, not a stored series. Everything (baseline, final phi, duration) is relative
    /// to the window.
    pub fn with_window(config: MetricsConfig, window: Window) -> Self {
        let mut acc = Self::new(config);
        acc.window = (!window.is_whole_run()).then_some(window);
        acc
    }

    pub fn window(&self) -> Option<Window> {
        self.window
    }

    pub fn config(&self) -> &MetricsConfig {
        &self.config
    }

    /// Takes one control sample. No allocation.
    pub fn push(&mut self, s: &Sample) {
        let d = self.config.push_height_m;
        self.push_inner(s, || {
            (
                torque_nm(s.fd_true, d, s.theta),
                torque_nm(s.fd_hat, d, s.theta_hat),
            )
        });
    }

    /// [`push`](Self::push) with the sample's `(td_true, td_hat)` already computed by the
    /// caller with [`torque_nm`] at this accumulator's `push_height_m` (the recorder computes
    /// them once per sample for the series and every accumulator).
    pub fn push_with_torques(&mut self, s: &Sample, td_true: f64, td_hat: f64) {
        debug_assert!({
            let want = torque_nm(s.fd_true, self.config.push_height_m, s.theta);
            want.to_bits() == td_true.to_bits() || (want.is_nan() && td_true.is_nan())
        });
        self.push_inner(s, || (td_true, td_hat));
    }

    #[inline]
    fn push_inner(&mut self, s: &Sample, torques: impl FnOnce() -> (f64, f64)) {
        if self.window.is_some_and(|w| !w.contains(s.t)) {
            return;
        }
        self.samples += 1;
        let v_max = self.config.v_max;
        if s.saturated || (v_max.is_finite() && s.voltage.abs() >= v_max * (1.0 - 1e-9)) {
            self.saturated += 1;
        }
        self.fell |= s.fell;
        let values = [
            s.t,
            s.phi,
            s.theta,
            s.theta_hat,
            s.fd_true,
            s.fd_hat,
            s.voltage,
        ];
        if !values.iter().all(|x| x.is_finite()) {
            self.nonfinite += 1;
            return;
        }
        self.first_t.get_or_insert(s.t);
        self.last_t = s.t;
        self.max_abs_theta = self.max_abs_theta.max(s.theta.abs());
        let err = s.fd_hat - s.fd_true;
        self.fd_err.add(err);
        self.fd_err_max_abs = self.fd_err_max_abs.max(err.abs());
        let (td_true, td_hat) = torques();
        self.td_err.add(td_hat - td_true);
        self.final_phi = s.phi;
        self.max_abs_phi = self.max_abs_phi.max(s.phi.abs());
        self.max_abs_v = self.max_abs_v.max(s.voltage.abs());
        self.update_lag(s);
        let settle = self.config.estimate_settle_s;
        for step in &mut self.steps {
            let w = step.window;
            if s.t >= w.start_s + settle && w.end_s.is_none_or(|e| s.t < e) {
                step.fd_hat.add(s.fd_hat);
                step.td_hat.add(td_hat);
                step.td_true.add(td_true);
            }
        }
    }

    fn update_lag(&mut self, s: &Sample) {
        (self.lag).update(s.t, s.fd_true, s.fd_hat, self.config.lag_min_change_n);
    }

    /// The figures so far (a live view can call this mid-run; allocates only `steps`).
    pub fn snapshot(&self) -> RunMetrics {
        let tilt_limit_rad = self.config.tilt_limit_deg.to_radians();
        let d = self.config.push_height_m;
        let period = self.config.sample_period_s;
        let end_t = self.first_t.map(|_| self.last_t + period);
        let (onset, lag) = (
            self.lag.onset(),
            self.lag.lag(self.config.lag_threshold_fraction),
        );
        let steps = self
            .steps
            .iter()
            .map(|st| StepStats {
                start_s: st.window.start_s,
                end_s: st.window.end_s.or(end_t).unwrap_or(st.window.start_s),
                true_force_n: st.window.true_force_n,
                true_torque_nm: st.td_true.mean().unwrap_or(st.window.true_force_n * d),
                mean_fd_hat_n: st.fd_hat.mean(),
                std_fd_hat_n: st.fd_hat.std(),
                mean_td_hat_nm: st.td_hat.mean(),
                std_td_hat_nm: st.td_hat.std(),
                samples: st.fd_hat.n,
            })
            .collect();
        RunMetrics {
            max_tilt_rad: self.max_abs_theta,
            max_tilt_deg: self.max_abs_theta.to_degrees(),
            tilt_limit_deg: self.config.tilt_limit_deg,
            tilt_bound_held: self.max_abs_theta < tilt_limit_rad
                && !self.fell
                && self.nonfinite == 0,
            fell: self.fell,
            fd_error_mean_n: self.fd_err.mean().unwrap_or(0.0),
            fd_error_std_n: self.fd_err.std().unwrap_or(0.0),
            fd_error_rms_n: self.fd_err.rms().unwrap_or(0.0),
            fd_error_max_abs_n: self.fd_err_max_abs,
            td_error_rms_nm: self.td_err.rms().unwrap_or(0.0),
            fd_estimate_lag_s: lag,
            fd_change_onset_s: onset,
            steps,
            final_phi_rad: self.final_phi,
            max_abs_phi_rad: self.max_abs_phi,
            max_abs_voltage_v: self.max_abs_v,
            saturation_fraction: if self.samples > 0 {
                self.saturated as f64 / self.samples as f64
            } else {
                0.0
            },
            samples: self.samples,
            nonfinite_samples: self.nonfinite,
            duration_s: match self.first_t {
                Some(t0) => self.last_t - t0 + period,
                None => 0.0,
            },
            robustness: None,
        }
    }

    pub fn finish(self) -> RunMetrics {
        self.snapshot()
    }
}

pub use super::timing::{LatencyHistogram, TimingMetrics};
