//! Deflate (RFC 1951) for the encodings of migrations 0001 and 0002: still decoded, no longer
//! written by the store (the tests and the benchmark's baseline write them).

use super::super::StoreError;

#[cfg(test)]
thread_local! {
    /// One compressor per encoding thread, reset between chunks: a fresh one allocates and
    /// zeroes its ~300 KB of hash tables each time, which cost more than compressing a plane.
    static COMPRESSOR: std::cell::RefCell<flate2::Compress> =
        std::cell::RefCell::new(flate2::Compress::new(flate2::Compression::fast(), false));
}

#[cfg(test)]
pub(super) fn deflate(bytes: &[u8]) -> Vec<u8> {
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
pub(super) fn inflate(data: &[u8], expect: usize) -> Result<Vec<u8>, StoreError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inflate_wants_exactly_the_expected_length() {
        // A deflate stream that inflates to more than asked for is refused.
        let long = deflate(&[7u8; 4096]);
        assert!(inflate(&long, 100).is_err());
        assert_eq!(inflate(&long, 4096).unwrap(), vec![7u8; 4096]);
        assert!(inflate(&long[..long.len() / 2], 4096).is_err());
    }
}
