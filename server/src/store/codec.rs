//! Lossless encodings of a chunk of f64 samples (the `encoding` column of `series_chunks`).

use super::StoreError;
use flate2::Compression;
use flate2::read::DeflateDecoder;
use flate2::write::DeflateEncoder;
use std::io::{Read, Write};

/// Raw IEEE 754 little-endian, 8 bytes per sample.
pub const RAW: &str = "f64le";
/// Raw, deflate-compressed.
pub const DEFLATE: &str = "f64le+deflate";
/// Each value's bits XOR the previous value's, bytes transposed, then deflate (what the store
/// writes: a smooth signal's sign, exponent and high mantissa bytes become long zero runs).
pub const XOR_SHUFFLE_DEFLATE: &str = "f64le+xor+shuffle+deflate";

/// Encodes `values` with whichever of [`DEFLATE`] and [`XOR_SHUFFLE_DEFLATE`] is smaller
/// ([`RAW`] if neither saves anything). Measured on a 60 s paper-b run: XOR + shuffle wins on
/// the full-precision truth channels (plant state), plain deflate on the channels the DUT
/// reports as scaled integers (estimates, voltage), where whole 8-byte values repeat.
pub fn encode(values: &[f64]) -> (&'static str, Vec<u8>) {
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let xor = xor_shuffle_deflate(values);
    let plain = deflate(&raw);
    if xor.len() <= plain.len() && xor.len() < raw.len() {
        (XOR_SHUFFLE_DEFLATE, xor)
    } else if plain.len() < raw.len() {
        (DEFLATE, plain)
    } else {
        (RAW, raw)
    }
}

fn xor_shuffle_deflate(values: &[f64]) -> Vec<u8> {
    let n = values.len();
    let mut shuffled = vec![0u8; n * 8];
    let mut prev = 0u64;
    for (k, v) in values.iter().enumerate() {
        let bits = v.to_bits();
        let x = (bits ^ prev).to_le_bytes();
        prev = bits;
        for (b, byte) in x.into_iter().enumerate() {
            shuffled[b * n + k] = byte;
        }
    }
    deflate(&shuffled)
}

fn deflate(bytes: &[u8]) -> Vec<u8> {
    let mut enc = DeflateEncoder::new(Vec::with_capacity(bytes.len() / 2), Compression::fast());
    enc.write_all(bytes).expect("writing to a Vec cannot fail");
    enc.finish().expect("writing to a Vec cannot fail")
}

fn inflate(data: &[u8], expect: usize) -> Result<Vec<u8>, StoreError> {
    let mut out = Vec::with_capacity(expect);
    DeflateDecoder::new(data)
        .take(expect as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| StoreError::Corrupt(format!("series chunk does not inflate: {e}")))?;
    Ok(out)
}

/// Decodes `n` samples stored with `encoding`.
pub fn decode(encoding: &str, data: &[u8], n: usize) -> Result<Vec<f64>, StoreError> {
    let bytes = match encoding {
        RAW => data.to_vec(),
        DEFLATE | XOR_SHUFFLE_DEFLATE => inflate(data, n * 8)?,
        other => return Err(StoreError::Corrupt(format!("unknown encoding {other:?}"))),
    };
    if bytes.len() != n * 8 {
        return Err(StoreError::Corrupt(format!(
            "series chunk holds {} bytes, {n} samples need {}",
            bytes.len(),
            n * 8
        )));
    }
    if encoding != XOR_SHUFFLE_DEFLATE {
        return Ok(bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect());
    }
    let mut out = Vec::with_capacity(n);
    let mut prev = 0u64;
    for k in 0..n {
        let mut x = [0u8; 8];
        for (b, byte) in x.iter_mut().enumerate() {
            *byte = bytes[b * n + k];
        }
        prev ^= u64::from_le_bytes(x);
        out.push(f64::from_bits(prev));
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
        assert!(decode(RAW, &raw[1..], v.len()).is_err());
        assert!(decode("zstd", &raw, v.len()).is_err());
    }
}
