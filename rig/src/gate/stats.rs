//! The statistics of the gate: quantiles of a sample and a seeded percentile bootstrap of the
//! difference of two samples' medians and p95s. Written here rather than taken from a crate
//! because the gate's verdicts must be bit-for-bit the same on every host and every version of
//! a dependency: a CI job that flips on a rebuild is worse than none.

/// The `q` quantile (0..=1) of `sorted` (ascending, non-empty), by linear interpolation between
/// the closest ranks (Hyndman and Fan's type 7, what R, NumPy and a spreadsheet use by default).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let Some(&first) = sorted.first() else {
        return f64::NAN;
    };
    if sorted.len() == 1 {
        return first;
    }
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The median and the p95 of `values` (any order, non-empty, finite).
pub fn median_p95(values: &[f64]) -> (f64, f64) {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    (quantile_sorted(&v, 0.5), quantile_sorted(&v, 0.95))
}

/// SplitMix64: small, fast, and the same sequence everywhere for a seed.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (n > 0), by the multiply-shift reduction (no modulo bias to speak of).
    pub fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A seed for one (scenario, metric): each comparison gets its own stream, so adding a metric
/// or a scenario does not move the intervals of the others.
pub fn seed_for(seed: u64, parts: &[&str]) -> u64 {
    // FNV-1a over the parts, then one SplitMix step to spread it.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ seed;
    for p in parts {
        for b in p.bytes().chain([0xff]) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    Rng::new(h).next_u64()
}

/// The `q` quantile of `v` (non-empty) by selection, reordering `v`: a resample needs its
/// quantiles, not its order, and selection is linear where sorting is not.
pub fn quantile_select(v: &mut [f64], q: f64) -> f64 {
    let h = (v.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let (_, &mut x_lo, above) = v.select_nth_unstable_by(lo, f64::total_cmp);
    let frac = h - lo as f64;
    if frac == 0.0 || above.is_empty() {
        return x_lo;
    }
    let x_hi = above.iter().copied().fold(f64::INFINITY, f64::min);
    x_lo + frac * (x_hi - x_lo)
}

/// Percentile-bootstrap confidence intervals of `median(b) - median(a)` and of
/// `p95(b) - p95(a)`: `resamples` times, each side is drawn again with replacement (the sides
/// independently: a baseline run and a candidate run share no noise); the interval is the
/// central `confidence` share of the differences. `a` and `b` are non-empty.
pub fn bootstrap_diff(
    a: &[f64],
    b: &[f64],
    resamples: usize,
    confidence: f64,
    seed: u64,
) -> ([f64; 2], [f64; 2]) {
    let mut rng = Rng::new(seed);
    let (mut ra, mut rb) = (vec![0.0; a.len()], vec![0.0; b.len()]);
    let mut d_median = Vec::with_capacity(resamples);
    let mut d_p95 = Vec::with_capacity(resamples);
    for _ in 0..resamples.max(1) {
        for x in ra.iter_mut() {
            *x = a[rng.below(a.len())];
        }
        for x in rb.iter_mut() {
            *x = b[rng.below(b.len())];
        }
        // The p95 first: selecting it leaves the lower part below it, where the median is.
        let (pa, pb) = (
            quantile_select(&mut ra, 0.95),
            quantile_select(&mut rb, 0.95),
        );
        let (ma, mb) = (quantile_select(&mut ra, 0.5), quantile_select(&mut rb, 0.5));
        d_median.push(mb - ma);
        d_p95.push(pb - pa);
    }
    let tail = (1.0 - confidence.clamp(0.0, 1.0)) / 2.0;
    let interval = |d: &mut Vec<f64>| {
        d.sort_by(f64::total_cmp);
        [quantile_sorted(d, tail), quantile_sorted(d, 1.0 - tail)]
    };
    (interval(&mut d_median), interval(&mut d_p95))
}
