//! Feeds on one sample per period: the whole-run and per-criterion-window metrics, the series
//! (preallocated for the run, so recording never allocates in the loop) and the run's sink
//! (live rows, full chunks). At the end it judges the run and hands the sink what it has not
//! taken yet.

use super::budget::{BudgetReport, OnBudget};
use super::criteria;
use super::emulation::Emulation;
use super::host::HostFacts;
use super::metrics::{
    MetricsAccumulator, MetricsConfig, Sample, StepWindow, TimingMetrics, Window, torque_nm_cos,
};
use super::result::{FirmwareIdentity, RealtimeSetup, RunEnd, RunResult};
use super::series::{CHANNELS, Row, Series};
use super::sink::{CHUNK_SAMPLES, LIVE_RATE_HZ, RunSink, SeriesChunk};
use super::spec::CampaignSpec;
use wiprig_plant_emulator::DisturbanceScript;

/// What a loop hands over at the end, besides the recorded samples.
pub(crate) struct Outcome {
    pub(crate) end: RunEnd,
    pub(crate) timing: TimingMetrics,
    pub(crate) firmware: FirmwareIdentity,
    pub(crate) dut_reports: Vec<(f64, String)>,
    pub(crate) realtime: Option<RealtimeSetup>,
    pub(crate) budget: Option<BudgetReport>,
    pub(crate) host: Option<HostFacts>,
}

/// Metrics, series and sink of one run, fed once per sample.
pub(crate) struct Recorder<'s> {
    whole: MetricsAccumulator,
    windowed: Vec<(Window, MetricsAccumulator)>,
    series: Series,
    sink: &'s mut dyn RunSink,
    /// Chunk buffers ready to fill (allocated up front, refilled from the sink's returns).
    spare: Vec<Vec<Vec<f64>>>,
    /// Chunks the sink has taken, by index (the others go to it after the loop).
    taken: Vec<bool>,
    live_every: usize,
    /// Chunks that waited for the end of the run: no buffer was free, or the sink was busy.
    /// Logged when the run ends; the loop never waits for the sink.
    deferred: u64,
}

impl<'s> Recorder<'s> {
    pub(crate) fn new(emulation: &Emulation<'_>, sink: &'s mut dyn RunSink) -> Self {
        let scenario = emulation.scenario;
        let config = MetricsConfig {
            tilt_limit_deg: scenario.tilt_limit_deg,
            push_height_m: emulation.params.d,
            sample_period_s: emulation.dt,
            v_max: emulation.params.V_max,
            staircase_steps: staircase_windows(&emulation.script, scenario.duration_s),
            ..MetricsConfig::default()
        };
        let windowed = criteria::windows(&scenario.criteria)
            .into_iter()
            .map(|w| (w, MetricsAccumulator::with_window(config.clone(), w)))
            .collect();
        let spare = (0..sink.chunk_buffers())
            .map(|_| {
                (0..CHANNELS.len())
                    .map(|_| Vec::with_capacity(CHUNK_SAMPLES))
                    .collect()
            })
            .collect();
        Self {
            whole: MetricsAccumulator::new(config),
            windowed,
            series: Series::with_capacity(emulation.steps),
            spare,
            taken: Vec::with_capacity(emulation.steps.div_ceil(CHUNK_SAMPLES)),
            live_every: (emulation.rate_hz / LIVE_RATE_HZ).max(1) as usize,
            deferred: 0,
            sink,
        }
    }

    /// Whether the run's owner asked it to end now (checked once per period).
    pub(crate) fn stop_requested(&self) -> Option<&'static str> {
        self.sink.stop_requested()
    }

    /// Records sample `s`; `d` is the push height and `cos_theta` is `cos(s.theta)`.
    pub(crate) fn record(&mut self, s: &Sample, d: f64, cos_theta: f64) {
        // The true and estimated torques once, for the series and every accumulator (whose
        // push height is `d`, see `new`).
        let td_true = torque_nm_cos(s.fd_true, d, cos_theta);
        let td_hat = torque_nm_cos(s.fd_hat, d, s.theta_hat.cos());
        self.whole.push_with_torques(s, td_true, td_hat);
        for (_, acc) in &mut self.windowed {
            acc.push_with_torques(s, td_true, td_hat);
        }
        let row = Row([
            s.t,
            s.phi,
            s.phi_dot,
            s.theta,
            s.theta_dot,
            s.theta_hat,
            s.fd_true,
            s.fd_hat,
            td_true,
            td_hat,
            s.voltage,
            s.phi_ref,
        ]);
        let k = self.series.len();
        self.series.push(&row);
        if k.is_multiple_of(self.live_every) {
            self.sink.live(&row);
        }
        if (k + 1).is_multiple_of(CHUNK_SAMPLES) {
            self.offer_chunk((k + 1) / CHUNK_SAMPLES - 1);
        }
    }

    /// Offers full chunk `index` to the sink, in a buffer that was allocated before the run.
    fn offer_chunk(&mut self, index: usize) {
        self.spare
            .extend(std::iter::from_fn(|| self.sink.recycled()));
        let taken = match self.spare.pop() {
            // No buffer free: the sink is behind; the chunk waits for the end of the run.
            None => false,
            Some(buffer) => match self.sink.chunk(self.cut(index, buffer)) {
                Ok(()) => true,
                Err(chunk) => {
                    self.spare.push(chunk.columns);
                    false
                }
            },
        };
        if !taken {
            self.deferred += 1;
        }
        self.taken.push(taken);
    }

    /// Chunk `index` of the series, copied into `buffer`.
    fn cut(&self, index: usize, mut buffer: Vec<Vec<f64>>) -> SeriesChunk {
        let first_sample = index * CHUNK_SAMPLES;
        let end = (first_sample + CHUNK_SAMPLES).min(self.series.len());
        buffer.resize_with(CHANNELS.len(), Vec::new);
        for (dst, src) in buffer.iter_mut().zip(self.series.columns()) {
            dst.clear();
            dst.extend_from_slice(&src[first_sample..end]);
        }
        SeriesChunk {
            index,
            first_sample,
            columns: buffer,
        }
    }

    /// Judges the run, hands the sink every chunk it has not taken, and assembles the result.
    pub(crate) fn finish(
        mut self,
        spec: &CampaignSpec,
        emulation: &Emulation<'_>,
        outcome: Outcome,
    ) -> RunResult {
        let Outcome {
            end,
            timing,
            firmware,
            dut_reports,
            realtime,
            budget,
            host,
        } = outcome;
        let samples = self.series.len();
        for index in 0..samples.div_ceil(CHUNK_SAMPLES) {
            if !self.taken.get(index).copied().unwrap_or(false) {
                let buffer = self.spare.pop().unwrap_or_default();
                let chunk = self.cut(index, buffer);
                self.sink.last_chunk(chunk);
            }
        }
        if self.deferred > 0 && self.sink.chunk_buffers() > 0 {
            // Nothing waited for a slow sink; say what it cost (the sink has every chunk
            // either way, these only later). A sink with no buffers asked for its chunks at
            // the end: nothing to say.
            eprintln!(
                "wiprig: run of {}: {} chunk(s) handed over after the run instead of during it",
                emulation.scenario.name, self.deferred
            );
        }
        let mut metrics = self.whole.finish();
        let windows: Vec<_> = self
            .windowed
            .into_iter()
            .map(|(w, acc)| (w, acc.finish()))
            .collect();
        let verdicts = criteria::evaluate(
            &emulation.scenario.criteria,
            &metrics,
            &windows,
            Some(&timing),
        );
        let passed = matches!(end, RunEnd::Completed) && verdicts.iter().all(|v| v.passed);
        // A run that did not complete failed, whatever its criteria said of the part it ran.
        let ended_early = (!matches!(end, RunEnd::Completed) && !verdicts.is_empty())
            .then_some(crate::robustness::UNMEASURED);
        metrics.robustness =
            crate::robustness::of_run(verdicts.iter().map(|v| v.robustness).chain(ended_early));
        let invalid = budget.as_ref().and_then(|b| {
            let judged_anyway = b.budget.on_budget == OnBudget::Continue;
            b.breach
                .as_ref()
                .filter(|_| !judged_anyway)
                .map(|x| x.to_string())
        });
        let result = RunResult {
            scenario: emulation.scenario.name.clone(),
            seed: spec.seed,
            link: spec.link.to_string(),
            end,
            passed,
            metrics,
            criteria: verdicts,
            timing,
            firmware,
            dut_reports,
            realtime,
            budget,
            invalid,
            host,
            samples,
        };
        self.sink.finish(&result);
        result
    }
}

/// The staircase steps of a script as metric windows, clipped to the run: only the steps that
/// start within it are built (validation bounds how many, `spec::MAX_STEP_STATS`).
fn staircase_windows(script: &DisturbanceScript, duration_s: f64) -> Vec<StepWindow> {
    script
        .staircase_steps(duration_s)
        .into_iter()
        .map(|s| StepWindow {
            start_s: s.start_s,
            end_s: Some(s.end_s.unwrap_or(duration_s).min(duration_s)),
            true_force_n: s.force_n,
        })
        .collect()
}

#[cfg(test)]
mod tests;
