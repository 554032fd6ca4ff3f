//! Named, reproducible noise source.
//!
//! Every noisy quantity in the emulator draws from its own [`NoiseRng`], identified by a run
//! `seed` and a `stream` number. ChaCha has 2^64 independent streams per key, so two sensors with
//! the same seed and different streams are uncorrelated, and — the reason for the design — adding
//! a new noise source (a new stream) never changes the series an existing one produces. A shared
//! RNG would make every recorded run shift as soon as someone adds a sensor.
//!
//! # Reproducibility contract
//!
//! The whole algorithm is part of the contract: same `(seed, stream)` => the same series of
//! [`NoiseRng::uniform`] and [`NoiseRng::gaussian`] values, bit for bit, on every platform. Stored
//! campaign results are re-run from their seed, so changing any of the following is a breaking
//! change that must be called out (and ideally versioned):
//!
//! - the generator: `ChaCha8Rng::seed_from_u64(seed)` (rand_core's PCG32 seed expansion) with
//!   `set_stream(stream)`;
//! - `uniform`: the top 53 bits of one `next_u64`, times 2^-53, giving `[0, 1)`;
//! - `gaussian`: Marsaglia's polar method on two `uniform`s mapped to `[-1, 1)`, rejecting
//!   `s >= 1` and `s == 0`, returning `u * m` and caching `v * m` for the next call
//!   (`m = sqrt(-2 ln s / s)`);
//! - the stream numbers assigned in [`stream`].
//!
//! Mixing `uniform` and `gaussian` calls on one `NoiseRng` interleaves them deterministically too,
//! but a cached gaussian survives a `uniform` call; keep one purpose per stream.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

/// Stream numbers of the emulator's noise sources. They are part of the reproducibility
/// contract: never renumber, only append. Ranges are reserved per module so that modules can add
/// sources without coordinating.
pub mod stream {
    /// Pitch-rate gyro white noise.
    pub const GYRO: u64 = 1;
    /// Accelerometer body-x axis white noise.
    pub const ACCEL_X: u64 = 2;
    /// Accelerometer body-z axis white noise.
    pub const ACCEL_Z: u64 = 3;
    /// First stream reserved for further sensor noise (16..=255 belong to `sensors`).
    pub const SENSORS_EXTRA: u64 = 16;
    /// First stream reserved for disturbance and fault scripts (256..=511).
    pub const SCRIPTS: u64 = 256;
    /// First stream reserved for anything else (e.g. parameter perturbation in sweeps).
    pub const OTHER: u64 = 512;
}

/// A seeded ChaCha8 stream with a standard-normal sampler. See the module docs for the
/// reproducibility contract.
#[derive(Debug, Clone)]
pub struct NoiseRng {
    rng: ChaCha8Rng,
    /// Second value of the last polar-method pair, returned by the next `gaussian` call.
    spare: Option<f64>,
}

impl NoiseRng {
    /// The generator for `stream` of run `seed`.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self { rng, spare: None }
    }

    /// Uniform in `[0, 1)` with 53 bits of resolution (every value is a multiple of 2^-53).
    pub fn uniform(&mut self) -> f64 {
        const SCALE: f64 = 1.0 / (1u64 << 53) as f64;
        (self.rng.next_u64() >> 11) as f64 * SCALE
    }

    /// Standard normal (mean 0, variance 1), Marsaglia's polar method. Pairs are generated two at
    /// a time; the second value is cached, so the cost is about one `ln` and one `sqrt` per two
    /// samples, and no trig.
    pub fn gaussian(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s < 1.0 && s > 0.0 {
                let m = (-2.0 * s.ln() / s).sqrt();
                self.spare = Some(v * m);
                return u * m;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_series_and_streams_differ() {
        let mut a = NoiseRng::new(7, stream::GYRO);
        let mut b = NoiseRng::new(7, stream::GYRO);
        let mut c = NoiseRng::new(7, stream::ACCEL_X);
        let sa: Vec<f64> = (0..100).map(|_| a.gaussian()).collect();
        let sb: Vec<f64> = (0..100).map(|_| b.gaussian()).collect();
        let sc: Vec<f64> = (0..100).map(|_| c.gaussian()).collect();
        assert_eq!(sa, sb);
        assert_ne!(sa, sc);
    }

    #[test]
    fn uniform_in_unit_interval_and_gaussian_moments() {
        let mut r = NoiseRng::new(1, 0);
        let n = 200_000;
        let mut sum = 0.0;
        let mut sum2 = 0.0;
        for _ in 0..n {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            let z = r.gaussian();
            sum += z;
            sum2 += z * z;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }

    /// Pins the first values so an accidental algorithm change (which would silently change every
    /// stored run) fails loudly. Update only with a deliberate, announced contract change.
    #[test]
    fn golden_values() {
        let mut r = NoiseRng::new(0, 0);
        let first: Vec<u64> = (0..3).map(|_| r.gaussian().to_bits()).collect();
        assert_eq!(
            first,
            [
                4610917216754080763,
                13822414932015080010,
                4594726829371073393
            ]
        );
    }
}
