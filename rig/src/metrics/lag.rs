//! The disturbance estimate's lag behind the true force, at the first change of the force.
//!
//! Measured as the delay between two crossings of one level: the first time the true force's
//! change reaches `fraction` of its peak, and the first time the estimate's change reaches the
//! same level *and stays there* for [`DWELL_SAMPLES`] samples. Both sides of one level, rather
//! than "when the estimate covers the fraction of the change so far", because the change so
//! far is tiny at the onset: a noisy estimate (a real-time run, a sensor with noise) covers
//! `fraction` of a 1 N change on its first sample, and the lag read as a sample period. The
//! peak makes the level as large as the push, and the dwell keeps one noisy sample from
//! counting. For a step both crossings' reference is the onset, so this is the estimate's t90.
//!
//! Only the first change counts: from the onset (the true force's first change larger than
//! `min_change` from its first value) to its end (back within `min_change`). The samples since
//! the onset are kept, at most [`WINDOW_SAMPLES`], so the crossings can be found against the
//! peak once it is known; the estimate may cross after the true force has ended.

/// Consecutive samples the estimate must stay past the level for its crossing to count.
pub const DWELL_SAMPLES: usize = 5;
/// Samples kept from the onset (60 s at 1 kHz): a change longer than that is measured on its
/// first minute.
pub const WINDOW_SAMPLES: usize = 60_000;

#[derive(Debug, Clone, Default)]
pub(super) struct LagTracker {
    /// The true force's first value, the baseline of a change.
    f0: Option<f64>,
    onset_t: Option<f64>,
    /// Whether the first change is still going on (its peak may still grow).
    open: bool,
    /// The first change's largest excursion from the baseline, signed.
    peak: f64,
    /// `(t, true - f0, estimate - f0)` since the onset.
    samples: Vec<(f64, f64, f64)>,
}

impl LagTracker {
    pub fn update(&mut self, t: f64, fd_true: f64, fd_hat: f64, min_change: f64) {
        let Some(f0) = self.f0 else {
            self.f0 = Some(fd_true);
            return;
        };
        let change = fd_true - f0;
        if self.onset_t.is_none() {
            if change.abs() <= min_change {
                return;
            }
            self.onset_t = Some(t);
            self.open = true;
        }
        if self.open {
            if change.abs() <= min_change {
                self.open = false;
            } else if change.abs() > self.peak.abs() {
                self.peak = change;
            }
        }
        if self.samples.len() < WINDOW_SAMPLES {
            self.samples.push((t, change, fd_hat - f0));
        }
    }

    pub fn onset(&self) -> Option<f64> {
        self.onset_t
    }

    /// The lag at `fraction` of the peak: none before a change, or when the estimate never
    /// reached the level and stayed (so far).
    pub fn lag(&self, fraction: f64) -> Option<f64> {
        let onset = self.onset_t?;
        let sign = self.peak.signum();
        let level = fraction * self.peak.abs();
        if level <= 0.0 {
            return None;
        }
        // Both as signed progress toward the peak.
        let true_at = crossing(&self.samples, level, 1, |(_, c, _)| sign * c, onset)?;
        let hat_at = crossing(
            &self.samples,
            level,
            DWELL_SAMPLES,
            |(_, _, h)| sign * h,
            onset,
        )?;
        Some((hat_at - true_at).max(0.0))
    }
}

/// The first time `value` reaches `level` and stays at or past it for `dwell` samples (or up
/// to the last sample), interpolated linearly with the sample before (the onset's value is
/// taken as 0 before the first sample).
fn crossing(
    samples: &[(f64, f64, f64)],
    level: f64,
    dwell: usize,
    value: impl Fn(&(f64, f64, f64)) -> f64,
    onset: f64,
) -> Option<f64> {
    let mut run_start: Option<usize> = None;
    for (i, s) in samples.iter().enumerate() {
        if value(s) >= level {
            let start = *run_start.get_or_insert(i);
            if i + 1 - start >= dwell {
                return Some(interpolate(samples, start, level, &value, onset));
            }
        } else {
            run_start = None;
        }
    }
    // Past the level at the end, for fewer samples than the dwell: not yet.
    None
}

fn interpolate(
    samples: &[(f64, f64, f64)],
    i: usize,
    level: f64,
    value: &impl Fn(&(f64, f64, f64)) -> f64,
    onset: f64,
) -> f64 {
    let (t1, v1) = (samples[i].0, value(&samples[i]));
    let (t0, v0) = match i.checked_sub(1) {
        Some(j) => (samples[j].0, value(&samples[j])),
        None => return t1.max(onset),
    };
    if v1 > v0 {
        t0 + (level - v0) / (v1 - v0) * (t1 - t0)
    } else {
        t1
    }
}
