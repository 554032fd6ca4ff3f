//! Lossless encodings of a chunk of f64 samples (the `encoding` column of `series_chunks`).

use super::StoreError;

/// Raw IEEE 754 little-endian, 8 bytes per sample.
pub const RAW: &str = "f64le";
/// Raw, deflate-compressed.
pub const DEFLATE: &str = "f64le+deflate";
/// Each value's bits XOR the previous value's, bytes transposed, then deflate (what the store
/// writes: a smooth signal's sign, exponent and high mantissa bytes become long zero runs).
pub const XOR_SHUFFLE_DEFLATE: &str = "f64le+xor+shuffle+deflate";

/// Each value's bits XOR the previous value's, bytes transposed as in [`XOR_SHUFFLE_DEFLATE`],
/// then runs of zero octets replaced by counts (what the store writes since migration 0002).
/// A tenth of the CPU of deflate both ways, about the same size on the rig's channels: the
/// octets deflate could squeeze are mostly those zero runs (the sign, exponent and high mantissa
/// planes of smooth signals, and every plane of a value that repeats); the low mantissa planes
/// of the truth channels are noise to any entropy coder.
///
/// Token stream, until the `8 n` octets of the transposed planes are produced:
/// - `0x00..=0x7F c`: `c + 1` literal octets follow;
/// - `0x80..=0xFE c`: `c - 0x7F` zero octets (1..=127);
/// - `0xFF`: zero octets, their count as an unsigned LEB128 after the token.
pub const XOR_SHUFFLE_ZRLE: &str = "f64le+xor+shuffle+zrle";

/// [`XOR_SHUFFLE_ZRLE`] but each value's bits XOR its linear extrapolation from the two before
/// (`2 x[k-1] - x[k-2]`, exact IEEE 754 arithmetic, so the decoder forms the same prediction;
/// the previous value where that or its inputs are not finite, and for the second sample; 0 for
/// the first). A smooth signal sampled at 1 kHz agrees with its extrapolation to ~7 digits,
/// against ~4 with the previous value: two to three more zero planes.
pub const XOR2_SHUFFLE_ZRLE: &str = "f64le+xor2+shuffle+zrle";

/// Zero runs shorter than this stay inside a literal (a run costs a token and splits the
/// literal: two octets).
const MIN_ZERO_RUN: usize = 3;

/// Encodes `values` as the smaller of [`XOR_SHUFFLE_ZRLE`] (best where values repeat: the
/// scaled integers the DUT reports) and [`XOR2_SHUFFLE_ZRLE`] (best on smooth signals: the
/// plant's state, time); [`RAW`] when neither saves anything (e.g. one sample).
pub fn encode(values: &[f64]) -> (&'static str, Vec<u8>) {
    // Zero octets are what the run-length stage removes: count them instead of packing both.
    let prev = xor_shuffle::<false>(values);
    let linear = xor_shuffle::<true>(values);
    let zeros = |b: &[u8]| b.iter().filter(|&&x| x == 0).count();
    let (encoding, shuffled) = if zeros(&linear) > zeros(&prev) {
        (XOR2_SHUFFLE_ZRLE, linear)
    } else {
        (XOR_SHUFFLE_ZRLE, prev)
    };
    let packed = pack_planes(&shuffled, values.len());
    let raw_len = values.len() * 8;
    if packed.len() * 2 > raw_len {
        // Little structure left for the planes: the DUT's scaled integers with noise, where
        // whole 8-octet values recur and deflate's matches find them.
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let plain = deflate(&raw);
        if plain.len() < packed.len() && plain.len() < raw_len {
            return (DEFLATE, plain);
        }
    }
    if packed.len() < raw_len {
        (encoding, packed)
    } else {
        (RAW, values.iter().flat_map(|v| v.to_le_bytes()).collect())
    }
}

/// The prediction of the next value's bits from the last two values (see [`XOR2_SHUFFLE_ZRLE`]).
#[inline]
fn extrapolate(a: f64, b: f64, k: usize) -> u64 {
    if k < 2 {
        return if k == 0 { 0 } else { a.to_bits() };
    }
    let p = 2.0 * a - b;
    if a.is_finite() && b.is_finite() && p.is_finite() {
        p.to_bits()
    } else {
        a.to_bits()
    }
}

/// XOR with the prediction (previous value, or with `LINEAR` its extrapolation), then byte
/// planes: all octets 0, all octets 1, ...
fn xor_shuffle<const LINEAR: bool>(values: &[f64]) -> Vec<u8> {
    let n = values.len();
    let mut shuffled = vec![0u8; n * 8];
    let (p0, rest) = shuffled.split_at_mut(n);
    let (p1, rest) = rest.split_at_mut(n);
    let (p2, rest) = rest.split_at_mut(n);
    let (p3, rest) = rest.split_at_mut(n);
    let (p4, rest) = rest.split_at_mut(n);
    let (p5, rest) = rest.split_at_mut(n);
    let (p6, p7) = rest.split_at_mut(n);
    let (mut prev, mut a, mut b) = (0u64, 0.0, 0.0);
    for (k, v) in values.iter().enumerate() {
        let bits = v.to_bits();
        let pred = if LINEAR { extrapolate(a, b, k) } else { prev };
        let x = (bits ^ pred).to_le_bytes();
        prev = bits;
        (b, a) = (a, *v);
        p0[k] = x[0];
        p1[k] = x[1];
        p2[k] = x[2];
        p3[k] = x[3];
        p4[k] = x[4];
        p5[k] = x[5];
        p6[k] = x[6];
        p7[k] = x[7];
    }
    shuffled
}

/// Octets of the zero run starting at `bytes[i]` (0 when `bytes[i] != 0`).
#[inline]
fn zero_run(bytes: &[u8], i: usize) -> usize {
    let rest = &bytes[i..];
    let mut n = 0;
    // Eight at a time while whole words are zero.
    while n + 8 <= rest.len()
        && u64::from_ne_bytes(rest[n..n + 8].try_into().expect("8 octets")) == 0
    {
        n += 8;
    }
    while n < rest.len() && rest[n] == 0 {
        n += 1;
    }
    n
}

/// Bits per octet of `plane`'s octet histogram (0 constant ..= 8 uniform noise).
fn entropy_bits(plane: &[u8]) -> f64 {
    let mut hist = [0u32; 256];
    for &b in plane {
        hist[usize::from(b)] += 1;
    }
    let n = plane.len() as f64;
    hist.iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = f64::from(c) / n;
            -p * p.log2()
        })
        .sum()
}

/// Planes whose zero runs leave more than this fraction are offered to deflate...
const DEFLATE_ABOVE: f64 = 0.3;
/// ...unless their octets are this close to noise (8 bits), where deflate cannot win.
const NOISE_BITS: f64 = 7.95;

/// The byte planes of `shuffled` (`n` octets each) one after the other, each as a mode octet
/// (0 zero-run tokens, 1 deflate), its length (u32 LE) and its data. Zero runs for the planes
/// that are mostly zeros; deflate only for a plane with some structure besides zeros (noise
/// in the high mantissa planes: a few distinct octets), where its Huffman codes pay.
fn pack_planes(shuffled: &[u8], n: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(shuffled.len() / 2 + 64);
    for plane in shuffled.chunks(n.max(1)) {
        let z = zrle(plane);
        let (mode, data) =
            if z.len() as f64 > DEFLATE_ABOVE * n as f64 && entropy_bits(plane) < NOISE_BITS {
                let d = deflate(plane);
                if d.len() < z.len() { (1u8, d) } else { (0, z) }
            } else {
                (0, z)
            };
        out.push(mode);
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(&data);
    }
    out
}

fn unpack_planes(data: &[u8], n: usize) -> Result<Vec<u8>, StoreError> {
    let bad = |why: &str| StoreError::Corrupt(format!("series chunk planes: {why}"));
    let mut out = Vec::with_capacity(n * 8);
    let mut i = 0;
    while out.len() < n * 8 {
        let head = data
            .get(i..i + 5)
            .ok_or_else(|| bad("truncated plane header"))?;
        let len = u32::from_le_bytes(head[1..5].try_into().expect("4 octets")) as usize;
        let body = data
            .get(i + 5..i + 5 + len)
            .ok_or_else(|| bad("plane past the end"))?;
        let plane = match head[0] {
            0 => unzrle(body, n)?,
            1 => inflate(body, n)?,
            m => return Err(bad(&format!("unknown plane mode {m}"))),
        };
        if plane.len() != n {
            return Err(bad("a plane decodes to the wrong length"));
        }
        out.extend_from_slice(&plane);
        i += 5 + len;
    }
    if i != data.len() {
        return Err(bad("octets after the last plane"));
    }
    Ok(out)
}

fn zrle(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len() / 2 + 16);
    let mut i = 0;
    let mut lit = 0; // start of the pending literal
    let flush = |out: &mut Vec<u8>, lit: &[u8]| {
        for part in lit.chunks(128) {
            out.push((part.len() - 1) as u8);
            out.extend_from_slice(part);
        }
    };
    while i < bytes.len() {
        // Skip literal octets a word at a time while a word holds no zero octet.
        while i + 8 <= bytes.len() {
            let w = u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 octets"));
            if (w.wrapping_sub(0x0101_0101_0101_0101) & !w & 0x8080_8080_8080_8080) != 0 {
                break;
            }
            i += 8;
        }
        while i < bytes.len() && bytes[i] != 0 {
            i += 1;
        }
        if i == bytes.len() {
            break;
        }
        let run = zero_run(bytes, i);
        if run < MIN_ZERO_RUN && i + run < bytes.len() {
            i += run;
            continue;
        }
        flush(&mut out, &bytes[lit..i]);
        if run <= 127 {
            out.push(0x7F + run as u8);
        } else {
            out.push(0xFF);
            let mut v = run;
            while v >= 0x80 {
                out.push((v as u8) | 0x80);
                v >>= 7;
            }
            out.push(v as u8);
        }
        i += run;
        lit = i;
    }
    flush(&mut out, &bytes[lit..]);
    out
}

fn unzrle(data: &[u8], expect: usize) -> Result<Vec<u8>, StoreError> {
    let bad = |why: &str| StoreError::Corrupt(format!("series chunk ({XOR_SHUFFLE_ZRLE}): {why}"));
    let mut out = Vec::with_capacity(expect);
    let mut i = 0;
    while i < data.len() {
        let c = data[i];
        i += 1;
        match c {
            0x00..=0x7F => {
                let n = usize::from(c) + 1;
                let lit = data
                    .get(i..i + n)
                    .ok_or_else(|| bad("literal past the end"))?;
                out.extend_from_slice(lit);
                i += n;
            }
            0x80..=0xFE => out.resize(out.len() + usize::from(c - 0x7F), 0),
            0xFF => {
                let (mut n, mut shift) = (0usize, 0u32);
                loop {
                    let b = *data.get(i).ok_or_else(|| bad("run length past the end"))?;
                    i += 1;
                    if shift > 42 {
                        return Err(bad("run length too long"));
                    }
                    n |= usize::from(b & 0x7F) << shift;
                    shift += 7;
                    if b & 0x80 == 0 {
                        break;
                    }
                }
                out.resize(out.len() + n, 0);
            }
        }
        if out.len() > expect {
            return Err(bad("more octets than the samples need"));
        }
    }
    Ok(out)
}

#[cfg(test)]
fn xor_shuffle_deflate(values: &[f64]) -> Vec<u8> {
    deflate(&xor_shuffle::<false>(values))
}

thread_local! {
    /// One compressor per encoding thread, reset between chunks: a fresh one allocates and
    /// zeroes its ~300 KB of hash tables each time, which cost more than compressing a plane.
    static COMPRESSOR: std::cell::RefCell<flate2::Compress> =
        std::cell::RefCell::new(flate2::Compress::new(flate2::Compression::fast(), false));
}

fn deflate(bytes: &[u8]) -> Vec<u8> {
    use flate2::{FlushCompress, Status};
    COMPRESSOR.with(|c| {
        let mut c = c.borrow_mut();
        c.reset();
        let mut out = Vec::with_capacity(bytes.len() / 2 + 64);
        loop {
            let consumed = c.total_in() as usize;
            let status = c
                .compress_vec(&bytes[consumed..], &mut out, FlushCompress::Finish)
                .expect("deflating into a Vec cannot fail");
            if status == Status::StreamEnd {
                return out;
            }
            out.reserve(out.capacity().max(64));
        }
    })
}

thread_local! {
    /// One decompressor per thread, reset between chunks (as for the compressor).
    static DECOMPRESSOR: std::cell::RefCell<flate2::Decompress> =
        std::cell::RefCell::new(flate2::Decompress::new(false));
}

/// Inflates exactly `expect` octets; more or fewer is corruption.
fn inflate(data: &[u8], expect: usize) -> Result<Vec<u8>, StoreError> {
    use flate2::{FlushDecompress, Status};
    let corrupt =
        |why: String| StoreError::Corrupt(format!("series chunk does not inflate: {why}"));
    DECOMPRESSOR.with(|d| {
        let mut d = d.borrow_mut();
        d.reset(false);
        // One octet of room past `expect` tells "too long" from "exactly right".
        let mut out = Vec::with_capacity(expect + 1);
        loop {
            let consumed = d.total_in() as usize;
            let before = (d.total_in(), d.total_out());
            let status = d
                .decompress_vec(&data[consumed..], &mut out, FlushDecompress::Finish)
                .map_err(|e| corrupt(e.to_string()))?;
            if out.len() > expect {
                return Err(corrupt(format!("more than {expect} octets")));
            }
            match status {
                Status::StreamEnd => return Ok(out),
                _ if (d.total_in(), d.total_out()) == before => {
                    return Err(corrupt("truncated".into()));
                }
                _ => {}
            }
        }
    })
}

/// Decodes `n` samples stored with `encoding`.
pub fn decode(encoding: &str, data: &[u8], n: usize) -> Result<Vec<f64>, StoreError> {
    let bytes = match encoding {
        RAW => data.to_vec(),
        DEFLATE | XOR_SHUFFLE_DEFLATE => inflate(data, n * 8)?,
        XOR_SHUFFLE_ZRLE | XOR2_SHUFFLE_ZRLE => unpack_planes(data, n)?,
        other => return Err(StoreError::Corrupt(format!("unknown encoding {other:?}"))),
    };
    if bytes.len() != n * 8 {
        return Err(StoreError::Corrupt(format!(
            "series chunk holds {} bytes, {n} samples need {}",
            bytes.len(),
            n * 8
        )));
    }
    if encoding == RAW || encoding == DEFLATE {
        return Ok(bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect());
    }
    // Un-transpose plane by plane (simple loops the compiler vectorizes), then undo the
    // prediction in one sequential pass.
    let mut residual = vec![0u64; n];
    for (plane, shift) in bytes.chunks_exact(n.max(1)).zip((0..64).step_by(8)) {
        for (r, &octet) in residual.iter_mut().zip(plane) {
            *r |= u64::from(octet) << shift;
        }
    }
    let linear = encoding == XOR2_SHUFFLE_ZRLE;
    let mut out: Vec<f64> = Vec::with_capacity(n);
    let (mut a, mut b) = (0.0, 0.0);
    for (k, r) in residual.into_iter().enumerate() {
        let pred = if linear {
            extrapolate(a, b, k)
        } else {
            a.to_bits()
        };
        let v = f64::from_bits(pred ^ r);
        out.push(v);
        (b, a) = (a, v);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_encoding_round_trips_bit_exactly() {
        let v: Vec<f64> = (0..1000)
            .map(|k| (k as f64 * 0.01).sin() * 3.0)
            .chain([f64::NAN, -0.0, f64::INFINITY, f64::MIN_POSITIVE, 0.0])
            .collect();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let raw: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        assert_eq!(bits(&decode(RAW, &raw, v.len()).unwrap()), bits(&v));
        assert_eq!(
            bits(&decode(DEFLATE, &deflate(&raw), v.len()).unwrap()),
            bits(&v)
        );
        assert_eq!(
            bits(&decode(XOR_SHUFFLE_DEFLATE, &xor_shuffle_deflate(&v), v.len()).unwrap()),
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
        assert_eq!(
            bits(
                &decode(
                    XOR_SHUFFLE_ZRLE,
                    &pack_planes(&xor_shuffle::<false>(&v), v.len()),
                    v.len()
                )
                .unwrap()
            ),
            bits(&v)
        );
        assert_eq!(
            bits(
                &decode(
                    XOR2_SHUFFLE_ZRLE,
                    &pack_planes(&xor_shuffle::<true>(&v), v.len()),
                    v.len()
                )
                .unwrap()
            ),
            bits(&v)
        );
        // Extremes the extrapolation overflows on, signed zeros, NaN payloads.
        let edge = [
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
        for enc in [XOR_SHUFFLE_ZRLE, XOR2_SHUFFLE_ZRLE] {
            let data = if enc == XOR_SHUFFLE_ZRLE {
                pack_planes(&xor_shuffle::<false>(&edge), edge.len())
            } else {
                pack_planes(&xor_shuffle::<true>(&edge), edge.len())
            };
            assert_eq!(
                bits(&decode(enc, &data, edge.len()).unwrap()),
                bits(&edge),
                "{enc}"
            );
        }
        // A smooth signal picks the extrapolation and packs well below raw.
        let smooth: Vec<f64> = (0..8192).map(|k| (f64::from(k) * 1e-3).sin()).collect();
        let (encoding, data) = encode(&smooth);
        assert_ne!(encoding, RAW);
        assert_eq!(
            bits(&decode(encoding, &data, smooth.len()).unwrap()),
            bits(&smooth)
        );
        assert!(data.len() < 8192 * 8 * 7 / 10, "{}", data.len());
        // A noisy signal: its middle planes go to deflate, and it still round-trips.
        let mut x = 1u64;
        let noisy: Vec<f64> = (0..8192)
            .map(|k| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (f64::from(k) * 1e-3).sin() + ((x >> 40) as f64) * 1e-9
            })
            .collect();
        let (encoding, data) = encode(&noisy);
        assert_eq!(
            bits(&decode(encoding, &data, noisy.len()).unwrap()),
            bits(&noisy)
        );
        assert!(decode(RAW, &raw[1..], v.len()).is_err());
        assert!(decode("zstd", &raw, v.len()).is_err());
    }

    #[test]
    fn zero_runs_of_every_length_round_trip() {
        for run in [
            0, 1, 2, 3, 7, 8, 9, 126, 127, 128, 129, 255, 16_383, 16_384, 100_000,
        ] {
            for tail in [0usize, 1, 2, 5] {
                let mut bytes = vec![7u8, 0, 9];
                bytes.extend(std::iter::repeat_n(0, run));
                bytes.extend((0..tail).map(|k| k as u8 + 1));
                bytes.extend(std::iter::repeat_n(0, tail));
                let packed = zrle(&bytes);
                assert_eq!(
                    unzrle(&packed, bytes.len()).unwrap(),
                    bytes,
                    "run {run} tail {tail}"
                );
            }
        }
        // Literals longer than one token.
        let noise: Vec<u8> = (0..1000u32).map(|k| (k * 37 % 251 + 1) as u8).collect();
        assert_eq!(unzrle(&zrle(&noise), noise.len()).unwrap(), noise);
    }

    #[test]
    fn corrupt_zrle_is_refused() {
        let v: Vec<f64> = (0..100).map(|k| f64::from(k) * 0.5).collect();
        let (encoding, data) = encode(&v);
        assert_ne!(encoding, RAW);
        assert!(decode(encoding, &data[..data.len() - 1], v.len()).is_err());
        assert!(decode(encoding, &data, v.len() - 1).is_err());
        assert!(decode(encoding, &[0, 3, 0, 0, 0, 0x05, 1, 2], 1).is_err());
        assert!(decode(encoding, &[0, 3, 0, 0, 0, 0xFF, 0x80, 0x80], 1).is_err());
        assert!(decode(encoding, &[7, 0, 0, 0, 0], 1).is_err());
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
        // A deflate stream that inflates to more than asked for is refused.
        let long = deflate(&[7u8; 4096]);
        assert!(inflate(&long, 100).is_err());
        assert_eq!(inflate(&long, 4096).unwrap(), vec![7u8; 4096]);
        assert!(inflate(&long[..long.len() / 2], 4096).is_err());
    }
}
