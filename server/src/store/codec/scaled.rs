//! [`SCALED_DELTA_ZSTD`]: channels whose every value is an integer divided by a fixed scale.
//!
//! The DUT's telemetry reaches the rig as integers in wire units (mV, mN, urad) and is stored
//! as `f64::from(q) / 1e3` and the like. Sensor noise makes the low mantissa of such values
//! look random to a float predictor, so the XOR planes compress to ~0.9 of raw; the integers
//! themselves differ from one sample to the next by a few units. Recovering `q` exactly (checked
//! bit for bit) and storing its first differences takes such a channel to ~0.1-0.2 of raw.

use super::super::StoreError;
use super::{PLAIN, SCALED_DELTA_ZSTD, SHUFFLED, zstd_compress, zstd_decompress};

/// The scales tried, in order: the wire's milli and micro units. (The voltage channel, the mean
/// of the two motors' applied volts, is mV / 1e3 whenever both get the same command, as the
/// rig's controllers send; otherwise it falls to the float encodings.)
const SCALES: [f64; 2] = [1e3, 1e6];

/// Octets of the scale that heads the data (f64 LE).
const HEADER_LEN: usize = 8;

/// `q` with `values[k] == q[k] / scale` bit for bit, for the first scale of [`SCALES`] that
/// gives it; `None` when none does (most channels fail on their first value).
fn integers_of(values: &[f64], out: &mut Vec<i64>) -> Option<f64> {
    'scales: for scale in SCALES {
        out.clear();
        for &x in values {
            let q = (x * scale).round();
            // |q| < 2^53: exactly an i64 and back. Checked on what the decoder computes, from
            // the integer, and on the bits, not ==: -0.0 rounds to -0.0 but decodes as +0.0.
            if q.is_nan() || q.abs() >= 9.0e15 {
                continue 'scales;
            }
            let q = q as i64;
            if (q as f64 / scale).to_bits() != x.to_bits() {
                continue 'scales;
            }
            out.push(q);
        }
        return Some(scale);
    }
    None
}

/// Encoded data (scale, then the zstd frame of the zigzag first differences' byte planes), or
/// `None` when the values are not all integers over one scale.
pub(super) fn encode(values: &[f64]) -> Option<Vec<u8>> {
    // Not sized up front: most channels are floats and fail on their first value, and this
    // runs for every channel of every chunk.
    let mut q = Vec::new();
    let scale = integers_of(values, &mut q)?;
    let n = q.len();
    SHUFFLED.with(|buf| {
        let mut planes = buf.borrow_mut();
        planes.clear();
        planes.resize(n * 8, 0);
        let mut prev = 0i64;
        for (k, &x) in q.iter().enumerate() {
            let d = x.wrapping_sub(prev);
            prev = x;
            let z = ((d << 1) ^ (d >> 63)) as u64;
            for (j, octet) in z.to_le_bytes().into_iter().enumerate() {
                planes[j * n + k] = octet;
            }
        }
        let frame = zstd_compress(&planes)?;
        let mut out = Vec::with_capacity(HEADER_LEN + frame.len());
        out.extend_from_slice(&scale.to_le_bytes());
        out.extend_from_slice(&frame);
        Some(out)
    })
}

pub(super) fn decode(data: &[u8], n: usize) -> Result<Vec<f64>, StoreError> {
    let bad = |why: &str| StoreError::Corrupt(format!("series chunk ({SCALED_DELTA_ZSTD}): {why}"));
    let (head, frame) = data
        .split_at_checked(HEADER_LEN)
        .ok_or_else(|| bad("shorter than its scale"))?;
    let scale = f64::from_le_bytes(head.try_into().expect("8 octets"));
    if !(scale.is_finite() && scale > 0.0) {
        return Err(bad("the scale is not a positive number"));
    }
    PLAIN.with(|buf| {
        let mut planes = buf.borrow_mut();
        zstd_decompress(frame, n * 8, &mut planes)?;
        if planes.len() != n * 8 {
            return Err(bad("the planes do not hold the samples"));
        }
        let mut out = Vec::with_capacity(n);
        let mut q = 0i64;
        for k in 0..n {
            let mut z = 0u64;
            for j in (0..8).rev() {
                z = (z << 8) | u64::from(planes[j * n + k]);
            }
            let d = ((z >> 1) as i64) ^ -((z & 1) as i64);
            q = q.wrapping_add(d);
            out.push(q as f64 / scale);
        }
        Ok(out)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn wire_units_round_trip_bit_exactly_and_small() {
        let mut x = 3u64;
        let mut noise = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % 41) as i32 - 20
        };
        // A DUT's F_hat in mN, theta_hat in urad, a voltage in mV.
        let fd: Vec<f64> = (0..8192)
            .map(|k| f64::from(k * 3 + noise()) / 1e3)
            .collect();
        let theta: Vec<f64> = (0..8192)
            .map(|k| f64::from(-40_000 + k + noise()) / 1e6)
            .collect();
        let volts: Vec<f64> = (0..8192)
            .map(|k| {
                let mv = f64::from(k % 24_000 + noise()) / 1e3;
                0.5 * (mv + mv)
            })
            .collect();
        for v in [&fd, &theta, &volts] {
            let data = encode(v).expect("integers over a scale");
            assert!(
                data.len() < v.len() * 8 / 4,
                "{} of {}",
                data.len(),
                v.len() * 8
            );
            assert_eq!(bits(&decode(&data, v.len()).unwrap()), bits(v));
        }
        // Signed zero is kept apart from zero: -0.0 is not 0 / 1e3, so it is not this encoding's.
        assert!(encode(&[0.001, -0.0, 0.002]).is_none());
        assert!(encode(&[0.5e-3, 1.0, f64::NAN]).is_none());
        assert!(encode(&[std::f64::consts::PI]).is_none());
        assert!(encode(&[1e300]).is_none(), "too large for an exact integer");
    }

    #[test]
    fn a_bad_scale_or_frame_is_refused() {
        let v: Vec<f64> = (0..100).map(|k| f64::from(k) / 1e3).collect();
        let data = encode(&v).unwrap();
        assert!(decode(&data[..5], v.len()).is_err());
        for scale in [0.0, -1e3, f64::NAN, f64::INFINITY] {
            let mut bad = data.clone();
            bad[..8].copy_from_slice(&f64::to_le_bytes(scale));
            assert!(decode(&bad, v.len()).is_err(), "scale {scale}");
        }
        assert!(decode(&data, v.len() + 1).is_err());
        assert!(decode(&data, v.len() - 1).is_err());
    }
}
