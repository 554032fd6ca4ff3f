//! Lossless encodings of a chunk of f64 samples (the `encoding` column of `series_chunks`).
//!
//! The store writes [`SCALED_DELTA_ZSTD`], [`XOR_SHUFFLE_ZSTD`] or [`DELTA2_SHUFFLE_ZSTD`]; every
//! older encoding still
//! decodes, so a database from any earlier version reads unchanged.

mod flate;
mod planes;
mod scaled;

use super::StoreError;

/// Raw IEEE 754 little-endian, 8 bytes per sample.
pub const RAW: &str = "f64le";
/// Raw, deflate-compressed (written before migration 0003).
pub const DEFLATE: &str = "f64le+deflate";
/// Each value's bits XOR the previous value's, bytes transposed, then deflate (what the store
/// wrote until migration 0002: a smooth signal's sign, exponent and high mantissa bytes become long zero runs).
pub const XOR_SHUFFLE_DEFLATE: &str = "f64le+xor+shuffle+deflate";

/// Each value's bits XOR the previous value's, bytes transposed as in [`XOR_SHUFFLE_DEFLATE`],
/// then runs of zero octets replaced by counts (what the store wrote from migration 0002 to 0003).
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
#[cfg(test)]
const MIN_ZERO_RUN: usize = 3;

/// The byte planes of [`XOR_SHUFFLE_ZRLE`] (XOR with the previous value, 8 planes) as one zstd
/// frame (RFC 8878, level [`ZSTD_LEVEL`], content size in the header, no checksum: SQLite's
/// pages are the integrity layer). What the store writes since migration 0003. zstd finds the
/// planes' zero runs as matches and Huffman-codes the octets of the noisy mid-mantissa planes
/// that zero runs leave (what deflate did for some planes before), about 4x faster than the
/// zero-run + deflate container on the rig's channels, both ways, at the same size.
pub const XOR_SHUFFLE_ZSTD: &str = "f64le+xor+shuffle+zstd";

/// [`XOR_SHUFFLE_ZSTD`], but each value's bit pattern, as a u64, minus its linear extrapolation
/// in the integer domain (`2 a - b`, wrapping, over the two bit patterns before; the previous
/// pattern for the second sample, 0 for the first), zigzag coded. Within a binade a float's
/// bit pattern is linear in its value, so smooth signals leave residuals as small as
/// [`XOR2_SHUFFLE_ZRLE`]'s float extrapolation does (5 % smaller overall on the rig's
/// channels), and decoding is a chain of integer adds instead of float arithmetic with
/// finiteness checks (a fifth less decode time).
pub const DELTA2_SHUFFLE_ZSTD: &str = "f64le+delta2+shuffle+zstd";

/// Every value an integer over a fixed scale (the DUT's telemetry in wire units): the scale as
/// f64 LE, then one zstd frame of the byte planes of the integers' first differences, zigzag
/// coded (`(d << 1) ^ (d >> 63)`, as u64 LE). See `codec/scaled.rs`.
pub const SCALED_DELTA_ZSTD: &str = "f64le+scaled+delta+shuffle+zstd";

/// zstd level 1: measured on a paper-b run's 96 chunks, levels 1 and 3 store 2.05 and 2.01 MB
/// (raw 5.76 MB) at 10.8 and 13.4 ms of one core; negative levels save little time and lose
/// 2-10 % of size.
const ZSTD_LEVEL: i32 = 1;

/// Encodes `values` as [`SCALED_DELTA_ZSTD`] when they are integers over a scale, else with the
/// predictor that leaves more zero octets: the previous value (best where values repeat) or
/// the second difference (best on smooth signals: the plant's state, time); [`RAW`] when
/// compression saves nothing (e.g. one sample).
pub fn encode(values: &[f64]) -> (&'static str, Vec<u8>) {
    let raw_len = values.len() * 8;
    if let Some(packed) = scaled::encode(values).filter(|p| p.len() < raw_len) {
        return (SCALED_DELTA_ZSTD, packed);
    }
    let (encoding, predictor) = if prefers_delta2(values) {
        (DELTA2_SHUFFLE_ZSTD, Predictor::Delta2)
    } else {
        (XOR_SHUFFLE_ZSTD, Predictor::Previous)
    };
    let packed = SHUFFLED.with(|buf| {
        let mut shuffled = buf.borrow_mut();
        shuffle_into(values, predictor, &mut shuffled);
        zstd_compress(&shuffled)
    });
    match packed {
        Some(packed) if packed.len() < raw_len => (encoding, packed),
        _ => (RAW, values.iter().flat_map(|v| v.to_le_bytes()).collect()),
    }
}

/// Zero octets in `x` (SWAR: 0x80 in each zero octet of the mask, exactly).
#[inline]
fn zero_octets(x: u64) -> u32 {
    const LOW7: u64 = 0x7F7F_7F7F_7F7F_7F7F;
    (!(((x & LOW7).wrapping_add(LOW7)) | x | LOW7)).count_ones()
}

/// Whether the second difference leaves more zero octets than the previous value, judged on
/// every [`PREDICTOR_STRIDE`]-th sample (the zero octets are what the entropy stage removes):
/// a tenth of the encoder's time instead of a quarter, and the same choice on every channel of
/// the rig (a channel is smooth or steppy throughout a chunk, not by the sample).
fn prefers_delta2(values: &[f64]) -> bool {
    let (mut zeros_prev, mut zeros_delta2) = (0u64, 0u64);
    for k in (2..values.len()).step_by(PREDICTOR_STRIDE) {
        let (a, b) = (values[k - 1].to_bits(), values[k - 2].to_bits());
        let bits = values[k].to_bits();
        zeros_prev += u64::from(zero_octets(Predictor::Previous.residual(k, bits, a, b)));
        zeros_delta2 += u64::from(zero_octets(Predictor::Delta2.residual(k, bits, a, b)));
    }
    zeros_delta2 > zeros_prev
}

/// Samples between two that [`prefers_delta2`] looks at.
const PREDICTOR_STRIDE: usize = 4;

thread_local! {
    /// One zstd context per encoding or decoding thread: creating one allocates its tables,
    /// which would cost as much as compressing a chunk.
    static ZSTD_COMPRESSOR: std::cell::RefCell<Option<zstd::bulk::Compressor<'static>>> =
        std::cell::RefCell::new(zstd::bulk::Compressor::new(ZSTD_LEVEL).ok());
    static ZSTD_DECOMPRESSOR: std::cell::RefCell<Option<zstd::bulk::Decompressor<'static>>> =
        std::cell::RefCell::new(zstd::bulk::Decompressor::new().ok());
}

thread_local! {
    /// The planes of the chunk being encoded, and zstd's output, reused (a chunk's 64 KiB, fresh
    /// for every channel, cost page faults and zeroing as a new allocation).
    static SHUFFLED: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
    static PACKED: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `None` only when zstd could not allocate its context; the caller stores the chunk raw.
fn zstd_compress(bytes: &[u8]) -> Option<Vec<u8>> {
    ZSTD_COMPRESSOR.with(|c| {
        let mut c = c.borrow_mut();
        let c = c.as_mut()?;
        PACKED.with(|out| {
            let mut out = out.borrow_mut();
            out.clear();
            out.reserve(zstd::zstd_safe::compress_bound(bytes.len()));
            let n = c.compress_to_buffer(bytes, &mut *out).ok()?;
            Some(out[..n].to_vec())
        })
    })
}

/// The frame's octets into `out` (replacing its contents), at most its capacity, which is at
/// least `expect`: a frame claiming more than that is refused before any of it is written, and
/// any other wrong length by the caller's check.
fn zstd_decompress(data: &[u8], expect: usize, out: &mut Vec<u8>) -> Result<(), StoreError> {
    let corrupt = |why: String| StoreError::Corrupt(format!("series chunk (zstd): {why}"));
    ZSTD_DECOMPRESSOR.with(|d| {
        let mut d = d.borrow_mut();
        let d = d
            .as_mut()
            .ok_or_else(|| corrupt("cannot allocate a zstd context".into()))?;
        out.clear();
        out.reserve(expect);
        d.decompress_to_buffer(data, out)
            .map_err(|e| corrupt(e.to_string()))?;
        Ok(())
    })
}

thread_local! {
    /// The planes of the chunk being decoded, reused as [`SHUFFLED`] is when encoding.
    static PLAIN: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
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

/// How a value is predicted from the two before it (as bit patterns), and how its residual is
/// formed: what distinguishes the byte-plane encodings.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Predictor {
    /// XOR with the previous value ([`XOR_SHUFFLE_ZSTD`], [`XOR_SHUFFLE_ZRLE`],
    /// [`XOR_SHUFFLE_DEFLATE`]).
    Previous,
    /// XOR with the float extrapolation ([`XOR2_SHUFFLE_ZRLE`]).
    Extrapolated,
    /// Zigzag of the difference from the integer extrapolation ([`DELTA2_SHUFFLE_ZSTD`]).
    Delta2,
}

impl Predictor {
    /// The residual stored for sample `k` of bits `bits`, after `a` (k - 1) and `b` (k - 2);
    /// both 0 before the first sample.
    #[inline]
    fn residual(self, k: usize, bits: u64, a: u64, b: u64) -> u64 {
        match self {
            Self::Previous => bits ^ a,
            Self::Extrapolated => bits ^ extrapolate(f64::from_bits(a), f64::from_bits(b), k),
            Self::Delta2 => {
                let d = bits.wrapping_sub(delta2_prediction(k, a, b)) as i64;
                ((d << 1) ^ (d >> 63)) as u64
            }
        }
    }

    /// Inverts [`residual`](Self::residual).
    #[inline]
    fn value(self, k: usize, residual: u64, a: u64, b: u64) -> u64 {
        match self {
            Self::Previous => residual ^ a,
            Self::Extrapolated => residual ^ extrapolate(f64::from_bits(a), f64::from_bits(b), k),
            Self::Delta2 => {
                let d = ((residual >> 1) as i64) ^ -((residual & 1) as i64);
                delta2_prediction(k, a, b).wrapping_add(d as u64)
            }
        }
    }
}

#[inline]
fn delta2_prediction(k: usize, a: u64, b: u64) -> u64 {
    if k < 2 {
        a
    } else {
        a.wrapping_mul(2).wrapping_sub(b)
    }
}

/// XOR with the prediction (previous value, or with `LINEAR` its float extrapolation), then
/// byte planes: all octets 0, all octets 1, ...
#[cfg(test)]
fn xor_shuffle<const LINEAR: bool>(values: &[f64]) -> Vec<u8> {
    let mut shuffled = Vec::new();
    let predictor = if LINEAR {
        Predictor::Extrapolated
    } else {
        Predictor::Previous
    };
    shuffle_into(values, predictor, &mut shuffled);
    shuffled
}

/// The residuals of `values` under `predictor` as 8 byte planes (all octets 0, all octets 1,
/// ...) into `shuffled`, replacing what it held.
fn shuffle_into(values: &[f64], predictor: Predictor, shuffled: &mut Vec<u8>) {
    let n = values.len();
    shuffled.clear();
    shuffled.resize(n * 8, 0);
    let (p0, rest) = shuffled.split_at_mut(n);
    let (p1, rest) = rest.split_at_mut(n);
    let (p2, rest) = rest.split_at_mut(n);
    let (p3, rest) = rest.split_at_mut(n);
    let (p4, rest) = rest.split_at_mut(n);
    let (p5, rest) = rest.split_at_mut(n);
    let (p6, p7) = rest.split_at_mut(n);
    let (mut a, mut b) = (0u64, 0u64);
    for (k, v) in values.iter().enumerate() {
        let bits = v.to_bits();
        let x = predictor.residual(k, bits, a, b).to_le_bytes();
        (b, a) = (a, bits);
        p0[k] = x[0];
        p1[k] = x[1];
        p2[k] = x[2];
        p3[k] = x[3];
        p4[k] = x[4];
        p5[k] = x[5];
        p6[k] = x[6];
        p7[k] = x[7];
    }
}

/// Decodes `n` samples stored with `encoding`.
pub fn decode(encoding: &str, data: &[u8], n: usize) -> Result<Vec<f64>, StoreError> {
    let zstd_planes = |predictor| {
        PLAIN.with(|buf| {
            let mut buf = buf.borrow_mut();
            zstd_decompress(data, n * 8, &mut buf)?;
            from_planes(&buf, n, predictor)
        })
    };
    match encoding {
        XOR_SHUFFLE_ZSTD => zstd_planes(Predictor::Previous),
        DELTA2_SHUFFLE_ZSTD => zstd_planes(Predictor::Delta2),
        SCALED_DELTA_ZSTD => scaled::decode(data, n),
        RAW => from_raw(data, n),
        DEFLATE => from_raw(&flate::inflate(data, n * 8)?, n),
        XOR_SHUFFLE_DEFLATE => from_planes(&flate::inflate(data, n * 8)?, n, Predictor::Previous),
        XOR_SHUFFLE_ZRLE => from_planes(&planes::unpack_planes(data, n)?, n, Predictor::Previous),
        XOR2_SHUFFLE_ZRLE => {
            from_planes(&planes::unpack_planes(data, n)?, n, Predictor::Extrapolated)
        }
        other => Err(StoreError::Corrupt(format!("unknown encoding {other:?}"))),
    }
}

fn check_len(bytes: &[u8], n: usize) -> Result<(), StoreError> {
    if bytes.len() == n * 8 {
        Ok(())
    } else {
        Err(StoreError::Corrupt(format!(
            "series chunk holds {} bytes, {n} samples need {}",
            bytes.len(),
            n * 8
        )))
    }
}

fn from_raw(bytes: &[u8], n: usize) -> Result<Vec<f64>, StoreError> {
    check_len(bytes, n)?;
    Ok(bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect())
}

/// Undoes [`shuffle_into`]: one pass gathering each value's 8 octets from the planes and
/// undoing the prediction (sequential anyway: each prediction needs the values before it).
fn from_planes(bytes: &[u8], n: usize, predictor: Predictor) -> Result<Vec<f64>, StoreError> {
    check_len(bytes, n)?;
    let (p0, rest) = bytes.split_at(n);
    let (p1, rest) = rest.split_at(n);
    let (p2, rest) = rest.split_at(n);
    let (p3, rest) = rest.split_at(n);
    let (p4, rest) = rest.split_at(n);
    let (p5, rest) = rest.split_at(n);
    let (p6, p7) = rest.split_at(n);
    let p7 = &p7[..n];
    let mut out: Vec<f64> = Vec::with_capacity(n);
    let (mut a, mut b) = (0u64, 0u64);
    for k in 0..n {
        let r = u64::from_le_bytes([p0[k], p1[k], p2[k], p3[k], p4[k], p5[k], p6[k], p7[k]]);
        let bits = predictor.value(k, r, a, b);
        out.push(f64::from_bits(bits));
        (b, a) = (a, bits);
    }
    Ok(out)
}

#[cfg(test)]
mod tests;
