//! The zero-run plane container of [`XOR_SHUFFLE_ZRLE`] and [`XOR2_SHUFFLE_ZRLE`] (migration
//! 0002). The store no longer writes it (zstd replaced it in migration 0003) but every row
//! written with it still decodes; the encoder is kept for the tests that prove that.

use super::super::StoreError;
#[cfg(test)]
use super::MIN_ZERO_RUN;
use super::XOR_SHUFFLE_ZRLE;

#[cfg(test)]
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

#[cfg(test)]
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

#[cfg(test)]
/// Planes whose zero runs leave more than this fraction are offered to deflate...
const DEFLATE_ABOVE: f64 = 0.3;
#[cfg(test)]
/// ...unless their octets are this close to noise (8 bits), where deflate cannot win.
const NOISE_BITS: f64 = 7.95;

#[cfg(test)]
/// The byte planes of `shuffled` (`n` octets each) one after the other, each as a mode octet
/// (0 zero-run tokens, 1 deflate), its length (u32 LE) and its data. Zero runs for the planes
/// that are mostly zeros; deflate only for a plane with some structure besides zeros (noise
/// in the high mantissa planes: a few distinct octets), where its Huffman codes pay.
pub(super) fn pack_planes(shuffled: &[u8], n: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(shuffled.len() / 2 + 64);
    for plane in shuffled.chunks(n.max(1)) {
        let z = zrle(plane);
        let (mode, data) =
            if z.len() as f64 > DEFLATE_ABOVE * n as f64 && entropy_bits(plane) < NOISE_BITS {
                let d = super::flate::deflate(plane);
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

pub(super) fn unpack_planes(data: &[u8], n: usize) -> Result<Vec<u8>, StoreError> {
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
            1 => super::flate::inflate(body, n)?,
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

#[cfg(test)]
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
mod tests {
    use super::super::tests::{EDGE, noisy};
    use super::super::{XOR2_SHUFFLE_ZRLE, decode, xor_shuffle};
    use super::*;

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
    fn rows_of_both_predictors_still_decode() {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        // Noisy (its middle planes take the deflate mode) and edge values.
        let noisy = noisy(8192);
        let edge = EDGE;
        for v in [&noisy[..], &edge[..]] {
            let prev = pack_planes(&xor_shuffle::<false>(v), v.len());
            let linear = pack_planes(&xor_shuffle::<true>(v), v.len());
            assert_eq!(
                bits(&decode(XOR_SHUFFLE_ZRLE, &prev, v.len()).unwrap()),
                bits(v)
            );
            assert_eq!(
                bits(&decode(XOR2_SHUFFLE_ZRLE, &linear, v.len()).unwrap()),
                bits(v)
            );
        }
    }

    #[test]
    fn corrupt_zrle_is_refused() {
        let v: Vec<f64> = (0..100).map(|k| f64::from(k) * 0.5).collect();
        let data = pack_planes(&xor_shuffle::<false>(&v), v.len());
        let encoding = XOR_SHUFFLE_ZRLE;
        assert!(decode(encoding, &data[..data.len() - 1], v.len()).is_err());
        assert!(decode(encoding, &data, v.len() - 1).is_err());
        assert!(decode(encoding, &[0, 3, 0, 0, 0, 0x05, 1, 2], 1).is_err());
        assert!(decode(encoding, &[0, 3, 0, 0, 0, 0xFF, 0x80, 0x80], 1).is_err());
        assert!(decode(encoding, &[7, 0, 0, 0, 0], 1).is_err());
    }
}
