//! Timing quality of a run: period jitter, overruns, round-trip times, link counters, with
//! percentiles from a fixed-memory histogram (a 60 s run at 10 kHz records 600 k intervals;
//! storing and sorting them is what this avoids).

use serde::{Deserialize, Serialize};

/// Values below this (us) get 1 us buckets: jitter and RTT of a healthy loop live here.
const LINEAR_LIMIT_US: u64 = 1 << 10;
/// Buckets per octave above the linear range: relative resolution 1/64 (< 1.6 %).
const SUB_BITS: u32 = 6;
/// Values at or above 2^17 us (131 ms) land in one overflow bucket; only the exact max is kept.
const TOP_BIT: u32 = 17;
const N_BUCKETS: usize = LINEAR_LIMIT_US as usize + (((TOP_BIT - 10) as usize) << SUB_BITS);

/// Online percentiles with fixed memory (1472 buckets, ~24 KB whatever the run length), in
/// the HDR-histogram style: exact 1 us buckets below 1024 us, then 64 log-spaced sub-buckets
/// per octave up to 131 ms, then an overflow bucket.
///
/// Each bucket also keeps the largest value it received, and a percentile reports that: it is
/// never below the true (nearest-rank) percentile and above it by less than one bucket width
/// ([`LatencyHistogram::resolution_us`]), and exact when the bucket's values are equal (e.g.
/// whole microseconds). Negative values count as 0; NaN and infinities are ignored.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    bucket_max: Vec<f64>,
    overflow: u64,
    count: u64,
    max: f64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    pub fn new() -> Self {
        LatencyHistogram {
            counts: vec![0; N_BUCKETS],
            bucket_max: vec![0.0; N_BUCKETS],
            overflow: 0,
            count: 0,
            max: 0.0,
        }
    }

    /// Bucket index of `v >= 0`, or `None` for the overflow bucket.
    fn index(v: f64) -> Option<usize> {
        let x = v as u64; // floor; saturates for huge values
        if x < LINEAR_LIMIT_US {
            return Some(x as usize);
        }
        let msb = 63 - x.leading_zeros();
        if msb >= TOP_BIT {
            return None;
        }
        let shift = msb - SUB_BITS;
        let sub = (x >> shift) - (1 << SUB_BITS);
        Some(LINEAR_LIMIT_US as usize + (((msb - 10) as usize) << SUB_BITS) + sub as usize)
    }

    /// Upper edge (exclusive) of bucket `i`, in us.
    fn upper_edge(i: usize) -> f64 {
        if i < LINEAR_LIMIT_US as usize {
            return (i + 1) as f64;
        }
        let k = i - LINEAR_LIMIT_US as usize;
        let shift = 10 + (k >> SUB_BITS) as u32 - SUB_BITS;
        let sub = (k & ((1 << SUB_BITS) - 1)) as u64;
        (((1 << SUB_BITS) + sub + 1) << shift) as f64
    }

    /// Width of the bucket holding `value_us`: the most a percentile can overstate it by.
    /// 1 us below 1024 us, `2^floor(log2 v) / 64` (< v/64) up to 131 ms; unbounded above.
    pub fn resolution_us(value_us: f64) -> f64 {
        match Self::index(value_us.max(0.0)) {
            Some(i) if i < LINEAR_LIMIT_US as usize => 1.0,
            Some(i) => Self::upper_edge(i) - Self::upper_edge(i - 1),
            None => f64::INFINITY,
        }
    }

    pub fn record(&mut self, value_us: f64) {
        if !value_us.is_finite() {
            return;
        }
        let v = value_us.max(0.0);
        self.count += 1;
        self.max = self.max.max(v);
        match Self::index(v) {
            Some(i) => {
                self.counts[i] += 1;
                self.bucket_max[i] = self.bucket_max[i].max(v);
            }
            None => self.overflow += 1,
        }
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn max(&self) -> Option<f64> {
        (self.count > 0).then_some(self.max)
    }

    /// Nearest-rank quantile, `q` in [0, 1]: the value at rank ceil(q n) (at least 1) of the
    /// sorted values, within the resolution above. `None` when empty.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(self.bucket_max[i]);
            }
        }
        Some(self.max) // in the overflow bucket
    }

    /// Non-empty buckets as `(upper_edge_us, count)`, ascending; the overflow bucket's edge is
    /// the exact maximum (JSON has no infinity).
    pub fn buckets(&self) -> Vec<(f64, u64)> {
        let mut out: Vec<(f64, u64)> = (self.counts.iter().enumerate())
            .filter(|&(_, &c)| c > 0)
            .map(|(i, &c)| (Self::upper_edge(i), c))
            .collect();
        if self.overflow > 0 {
            out.push((self.max, self.overflow));
        }
        out
    }
}

/// Link and loop timing of a run. `None` where a figure does not apply: a lockstep run has no
/// deadlines, hence no jitter and no overruns. Counters are plain fields the loop bumps;
/// percentiles come from [`LatencyHistogram`]s via the setters.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TimingMetrics {
    pub period_jitter_p50_us: Option<f64>,
    pub period_jitter_p99_us: Option<f64>,
    pub period_jitter_max_us: Option<f64>,
    pub overruns: Option<u64>,
    pub rtt_p50_us: Option<f64>,
    pub rtt_p99_us: Option<f64>,
    pub frames_lost: u64,
    pub crc_errors: u64,
    pub late_replies: u64,
    /// `(bucket_upper_us, count)` of the jitter histogram, non-empty buckets only.
    pub jitter_histogram: Vec<(f64, u64)>,
    /// The loop delay an emulated line gave (`crate::line`); none without a line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<crate::line::LineReport>,
}

impl TimingMetrics {
    /// Every scalar [`get`](Self::get) answers, in [`METRICS`](crate::metrics::METRICS) order
    /// (built from it at compile time).
    pub const NAMES: &'static [&'static str] = &crate::metrics::table::TIMING_NAMES;

    /// A timing metric by name; `None` for an unknown name or a figure that was not measured.
    pub fn get(&self, name: &str) -> Option<f64> {
        crate::metrics::table::find(name)?.timing_value(self)
    }

    /// Fills the jitter figures from a real-time loop's histogram of |period - nominal| (us)
    /// and its overrun count; a lockstep run never calls this, so they stay `None`.
    pub fn set_jitter(&mut self, jitter_us: &LatencyHistogram, overruns: u64) {
        self.period_jitter_p50_us = jitter_us.quantile(0.5);
        self.period_jitter_p99_us = jitter_us.quantile(0.99);
        self.period_jitter_max_us = jitter_us.max();
        self.overruns = Some(overruns);
        self.jitter_histogram = jitter_us.buckets();
    }

    /// Fills the round-trip figures (send of a sensor frame to receipt of its reply, us).
    pub fn set_rtt(&mut self, rtt_us: &LatencyHistogram) {
        self.rtt_p50_us = rtt_us.quantile(0.5);
        self.rtt_p99_us = rtt_us.quantile(0.99);
    }

    /// Why [`get`](Self::get) answered `None`, for a verdict's message.
    pub fn missing_reason(&self, name: &str) -> String {
        match name {
            n if n.starts_with("period_jitter") || n == "overruns" => {
                "not measured: the run had no real-time deadlines (lockstep)".into()
            }
            n if n.starts_with("rtt") => "no round trip was recorded".into(),
            n if n.starts_with("loop_delay") => "the run had no emulated line".into(),
            _ => format!("`{name}` is not a timing metric"),
        }
    }
}
