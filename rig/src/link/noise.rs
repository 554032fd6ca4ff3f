//! Bit errors on a byte link, for the `link` fault.

use crate::faults::corrupt;
use wiprig_plant_emulator::rng::{NoiseRng, stream};

/// A line that flips bits with a probability per octet; its own random stream, fixed seed, so a
/// faulted run is as reproducible as a clean one.
pub(crate) struct LineNoise {
    pub(crate) p: f64,
    rng: NoiseRng,
}

impl Default for LineNoise {
    fn default() -> Self {
        Self {
            p: 0.0,
            rng: NoiseRng::new(0x5eed, stream::OTHER + 1),
        }
    }
}

impl LineNoise {
    pub(crate) fn apply(&mut self, bytes: &mut [u8]) {
        corrupt(bytes, self.p, &mut self.rng);
    }
}
