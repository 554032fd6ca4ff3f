//! Bit errors on a byte link, for the `link` fault. They live here, with the links, because
//! only a link that carries octets has any to flip; the fault only says how often (through
//! `Link::set_corruption`).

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

/// Flips one random bit in each octet with probability `p` (what a noisy UART does); returns
/// how many octets it damaged. Draws nothing at `p <= 0`, so a clean line leaves its stream
/// where it was.
fn corrupt(bytes: &mut [u8], p: f64, rng: &mut NoiseRng) -> u64 {
    let mut flipped = 0;
    if p <= 0.0 {
        return 0;
    }
    for b in bytes {
        if rng.uniform() < p {
            *b ^= 1 << ((rng.uniform() * 8.0) as u32).min(7);
            flipped += 1;
        }
    }
    flipped
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clean_line_touches_neither_the_octets_nor_its_stream() {
        let mut rng = NoiseRng::new(1, 0);
        let mut bytes = [0xa5u8; 16];
        assert_eq!(corrupt(&mut bytes, 0.0, &mut rng), 0);
        assert_eq!(bytes, [0xa5; 16]);
        assert_eq!(rng.uniform(), NoiseRng::new(1, 0).uniform());
    }

    #[test]
    fn a_certain_error_flips_exactly_one_bit_per_octet() {
        let mut rng = NoiseRng::new(2, 0);
        let mut bytes = [0u8; 64];
        assert_eq!(corrupt(&mut bytes, 1.0, &mut rng), 64);
        assert!(bytes.iter().all(|b| b.count_ones() == 1), "{bytes:?}");
    }
}
