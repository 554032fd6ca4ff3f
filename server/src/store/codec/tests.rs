//! The codec's tests: every encoding round-trips bit for bit, refuses what it must, and packs
//! as well as its choice promises.

use super::*;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Extremes the extrapolation overflows on, signed zeros, NaN payloads.
pub(super) const EDGE: [f64; 12] = [
    f64::MAX,
    -f64::MAX,
    f64::MAX,
    0.0,
    -0.0,
    f64::from_bits(0x7ff8_dead_beef_0001),
    1.0,
    -f64::INFINITY,
    3.0,
    5.0,
    7.0,
    f64::MIN_POSITIVE / 3.0,
];

/// A smooth signal plus 24 bits of noise in its mantissa (what the sensor-noise channels
/// look like).
pub(super) fn noisy(n: usize) -> Vec<f64> {
    let mut x = 1u64;
    (0..n)
        .map(|k| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (k as f64 * 1e-3).sin() + ((x >> 40) as f64) * 1e-9
        })
        .collect()
}

#[test]
fn every_encoding_round_trips_bit_exactly() {
    let v: Vec<f64> = (0..1000)
        .map(|k| (k as f64 * 0.01).sin() * 3.0)
        .chain([f64::NAN, -0.0, f64::INFINITY, f64::MIN_POSITIVE, 0.0])
        .collect();
    let raw: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    assert_eq!(bits(&decode(RAW, &raw, v.len()).unwrap()), bits(&v));
    assert_eq!(
        bits(&decode(DEFLATE, &flate::deflate(&raw), v.len()).unwrap()),
        bits(&v)
    );
    let old = flate::deflate(&xor_shuffle::<false>(&v));
    assert_eq!(
        bits(&decode(XOR_SHUFFLE_DEFLATE, &old, v.len()).unwrap()),
        bits(&v)
    );
    let (encoding, data) = encode(&v);
    assert_eq!(bits(&decode(encoding, &data, v.len()).unwrap()), bits(&v));
    // Noise-free repeats compress; a single sample does not, and stays raw.
    let (encoding, data) = encode(&[0.25; 4096]);
    assert!(
        encoding != RAW && data.len() < 200,
        "{encoding}: {}",
        data.len()
    );
    assert_eq!(encode(&[std::f64::consts::PI]).0, RAW);
    assert!(decode(RAW, &raw[1..], v.len()).is_err());
    assert!(decode("zstd", &raw, v.len()).is_err());
}

#[test]
fn both_zstd_predictors_round_trip_the_edges() {
    let edge = EDGE;
    for (encoding, shuffled) in [
        (XOR_SHUFFLE_ZSTD, xor_shuffle::<false>(&edge)),
        (DELTA2_SHUFFLE_ZSTD, {
            let mut planes = Vec::new();
            shuffle_into(&edge, Predictor::Delta2, &mut planes);
            planes
        }),
    ] {
        let data = zstd_compress(&shuffled).unwrap();
        assert_eq!(
            bits(&decode(encoding, &data, edge.len()).unwrap()),
            bits(&edge),
            "{encoding}"
        );
    }
}

#[test]
fn the_predictor_is_chosen_by_its_zero_octets() {
    // A smooth signal picks the extrapolation and packs well below raw.
    let smooth: Vec<f64> = (0..8192).map(|k| (f64::from(k) * 1e-3).sin()).collect();
    let (encoding, data) = encode(&smooth);
    assert_eq!(encoding, DELTA2_SHUFFLE_ZSTD);
    assert_eq!(
        bits(&decode(encoding, &data, smooth.len()).unwrap()),
        bits(&smooth)
    );
    assert!(data.len() < 8192 * 8 * 6 / 10, "{}", data.len());
    // Held values (steps) and repeats: whichever is chosen, it packs no worse than the
    // other predictor would (within 10 %: the choice is made on a sample of the chunk).
    let steps: Vec<f64> = (0..8192)
        .map(|k| f64::from(k / 50) * std::f64::consts::PI)
        .collect();
    let mut x = 5u64;
    let levels = [
        std::f64::consts::PI,
        std::f64::consts::E,
        std::f64::consts::SQRT_2,
    ];
    let repeats: Vec<f64> = (0..8192)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            levels[(x % 3) as usize]
        })
        .collect();
    let size = |v: &[f64], p: Predictor| {
        let mut planes = Vec::new();
        shuffle_into(v, p, &mut planes);
        zstd_compress(&planes).unwrap().len()
    };
    for v in [&smooth[..], &steps[..], &repeats[..], &noisy(8192)[..]] {
        let (encoding, data) = encode(v);
        let best = size(v, Predictor::Previous).min(size(v, Predictor::Delta2));
        assert!(
            data.len() * 10 <= best * 11,
            "{encoding}: {} vs {best}",
            data.len()
        );
        assert_eq!(bits(&decode(encoding, &data, v.len()).unwrap()), bits(v));
    }
    assert_eq!(
        encode(&repeats).0,
        XOR_SHUFFLE_ZSTD,
        "levels repeat: XOR wins"
    );
    // Where the choice is clear, the sampled count makes the one that counting every zero
    // octet of both sets of planes makes (near a tie either packs alike, as checked above).
    let zeros = |v: &[f64], p: Predictor| {
        let mut planes = Vec::new();
        shuffle_into(v, p, &mut planes);
        planes.iter().filter(|&&x| x == 0).count()
    };
    for v in [&smooth[..], &repeats[..], &noisy(8192)[..]] {
        assert_eq!(
            prefers_delta2(v),
            zeros(v, Predictor::Delta2) > zeros(v, Predictor::Previous)
        );
    }
    assert!(!prefers_delta2(&[]) && !prefers_delta2(&[1.0, 2.0]));
    // Noise in the mantissa still round-trips and still compresses.
    let n = noisy(8192);
    let (encoding, data) = encode(&n);
    assert_ne!(encoding, RAW);
    assert_eq!(bits(&decode(encoding, &data, n.len()).unwrap()), bits(&n));
}

#[test]
fn every_predictor_inverts_on_any_bit_patterns() {
    let mut x = 0x2545_F491_4F6C_DD1Du64;
    let mut patterns: Vec<u64> = (0..2000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        })
        .collect();
    patterns.extend([
        0,
        u64::MAX,
        1 << 63,
        0x7FF0_0000_0000_0000,
        0x7FF8_0000_0000_0001,
    ]);
    for predictor in [
        Predictor::Previous,
        Predictor::Extrapolated,
        Predictor::Delta2,
    ] {
        let (mut a, mut b) = (0u64, 0u64);
        for (k, &bits) in patterns.iter().enumerate() {
            let r = predictor.residual(k, bits, a, b);
            assert_eq!(predictor.value(k, r, a, b), bits, "{predictor:?} at {k}");
            (b, a) = (a, bits);
        }
    }
}

#[test]
fn a_zstd_frame_of_the_wrong_length_is_refused() {
    let v: Vec<f64> = (0..100).map(|k| (f64::from(k) * 0.01).sin()).collect();
    let (encoding, data) = encode(&v);
    assert_eq!(encoding, DELTA2_SHUFFLE_ZSTD);
    assert!(
        decode(encoding, &data, v.len() - 1).is_err(),
        "longer than asked"
    );
    assert!(
        decode(encoding, &data, v.len() + 1).is_err(),
        "shorter than asked"
    );
    assert!(decode(encoding, &data[..data.len() - 1], v.len()).is_err());
}

/// Every decoder survives arbitrary bytes: an error or the right length, never a panic.
#[test]
fn arbitrary_bytes_never_panic_any_decoder() {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let v: Vec<f64> = (0..512).map(|k| (f64::from(k) * 0.01).sin()).collect();
    for encoding in [
        RAW,
        DEFLATE,
        XOR_SHUFFLE_DEFLATE,
        XOR_SHUFFLE_ZRLE,
        XOR2_SHUFFLE_ZRLE,
        XOR_SHUFFLE_ZSTD,
        DELTA2_SHUFFLE_ZSTD,
        SCALED_DELTA_ZSTD,
    ] {
        for trial in 0..300 {
            let len = (next() % 600) as usize;
            let mut data: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            if trial % 3 == 0 {
                // Mostly valid: a real encoding with a few octets flipped.
                let (_, good) = encode(&v);
                data = good;
                for _ in 0..3 {
                    let i = (next() as usize) % data.len();
                    data[i] ^= next() as u8 | 1;
                }
            }
            let n = (next() % 600) as usize;
            if let Ok(out) = decode(encoding, &data, n) {
                assert_eq!(out.len(), n);
            }
        }
    }
}
