//! Streaming decoder: octets in arbitrary chunks in, frames out.
//!
//! A UART hands over whatever its FIFO held, so frames arrive split and glued at
//! random points. The decoder accumulates octets up to the next 0x00 delimiter in
//! a fixed buffer and then decodes that chunk as one frame. Because COBS
//! guarantees 0x00 only ever ends a frame, any garbage costs at most the frame it
//! hits: the decoder is back in sync at the next delimiter, with no timers and no
//! state beyond the buffer. Bad chunks are counted by kind in [`DecoderStats`]
//! rather than returned as errors, since a control loop must go on after line
//! noise; the rig reports the counts as run metrics.

use crate::error::DecodeError;
use crate::frame::{Frame, MAX_ENCODED_LEN, decode_cobs_in_place};

/// Counters of everything the decoder has seen. Every 0x00 octet fed ends
/// exactly one chunk, and every chunk is counted in exactly one field, so
/// `delimiters() == frames + errors() + empty` holds at all times.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct DecoderStats {
    /// Octets fed, delimiters included.
    pub bytes: u64,
    /// Valid frames delivered.
    pub frames: u64,
    /// Empty chunks (two delimiters in a row). Not an error: a sender may emit a
    /// lone 0x00 to flush a receiver's partial garbage before its first frame.
    pub empty: u64,
    /// Chunks longer than the buffer ([`DecodeError::Oversize`]).
    pub oversize: u64,
    /// Chunks that are not valid COBS ([`DecodeError::Cobs`]).
    pub cobs_errors: u64,
    /// Chunks shorter than header + CRC ([`DecodeError::Runt`]).
    pub runts: u64,
    /// Chunks whose CRC does not match ([`DecodeError::Crc`]).
    pub crc_errors: u64,
    /// Frames of another protocol version ([`DecodeError::VersionMismatch`]).
    pub version_mismatch: u64,
    /// Frames of an undefined message type ([`DecodeError::UnknownType`]).
    pub unknown_type: u64,
    /// Frames whose payload length does not match their type
    /// ([`DecodeError::BadLength`]).
    pub bad_length: u64,
}

impl DecoderStats {
    /// Chunks rejected, all kinds together.
    pub const fn errors(&self) -> u64 {
        self.oversize
            + self.cobs_errors
            + self.runts
            + self.crc_errors
            + self.version_mismatch
            + self.unknown_type
            + self.bad_length
    }

    /// Chunks ended so far (= 0x00 octets fed).
    pub const fn delimiters(&self) -> u64 {
        self.frames + self.errors() + self.empty
    }

    fn count(&mut self, result: &Result<Frame, DecodeError>) {
        let field = match result {
            Ok(_) => &mut self.frames,
            Err(DecodeError::Oversize) => &mut self.oversize,
            Err(DecodeError::Cobs) => &mut self.cobs_errors,
            Err(DecodeError::Runt { .. }) => &mut self.runts,
            Err(DecodeError::Crc { .. }) => &mut self.crc_errors,
            Err(DecodeError::VersionMismatch { .. }) => &mut self.version_mismatch,
            Err(DecodeError::UnknownType { .. }) => &mut self.unknown_type,
            Err(DecodeError::BadLength { .. }) => &mut self.bad_length,
        };
        *field += 1;
    }
}

/// Streaming frame decoder with an `N`-octet accumulator (no allocation).
///
/// `N` must hold the longest COBS-encoded frame expected, without its
/// delimiter; the default, [`MAX_ENCODED_LEN`] (35), holds every message type
/// and makes the decoder classify exactly like [`decode_frame`](crate::decode_frame)
/// and SPEC.md. A receiver that only needs one direction's messages may use a
/// smaller `N`; longer chunks are then counted as `oversize`.
///
/// The decoder starts in sync, so opening a port in the middle of a frame costs
/// one counted error; senders therefore emit a lone 0x00 before their first frame.
#[derive(Clone, Debug)]
pub struct Decoder<const N: usize = MAX_ENCODED_LEN> {
    buf: [u8; N],
    len: usize,
    /// The current chunk outgrew `buf`; drop octets until the next delimiter.
    overflow: bool,
    stats: DecoderStats,
}

impl<const N: usize> Default for Decoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Decoder<N> {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            overflow: false,
            stats: DecoderStats {
                bytes: 0,
                frames: 0,
                empty: 0,
                oversize: 0,
                cobs_errors: 0,
                runts: 0,
                crc_errors: 0,
                version_mismatch: 0,
                unknown_type: 0,
                bad_length: 0,
            },
        }
    }

    /// Feeds one octet. Returns `Some` when it was a delimiter ending a non-empty
    /// chunk: the frame, or why the chunk was rejected (also counted in the stats).
    pub fn feed(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        self.stats.bytes += 1;
        if byte != 0 {
            self.append(core::slice::from_ref(&byte));
            None
        } else {
            self.end_chunk()
        }
    }

    /// Feeds a chunk of octets and calls `on_frame` for each valid frame
    /// completed, in order. Rejected chunks are only counted in the stats.
    pub fn push(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Frame)) {
        self.push_results(bytes, |result| {
            if let Ok(frame) = result {
                on_frame(frame);
            }
        });
    }

    /// Like [`push`](Self::push), but also reports each rejected chunk, for a rig
    /// that logs line errors with their position in the run.
    pub fn push_results(
        &mut self,
        mut bytes: &[u8],
        mut on_result: impl FnMut(Result<Frame, DecodeError>),
    ) {
        self.stats.bytes += bytes.len() as u64;
        // Copy whole runs between delimiters instead of looping per octet: the
        // common case is one or more complete frames per call.
        while let Some(pos) = find_delimiter(bytes) {
            self.append(&bytes[..pos]);
            if let Some(result) = self.end_chunk() {
                on_result(result);
            }
            bytes = &bytes[pos + 1..];
        }
        self.append(bytes);
    }

    /// Counters since creation or the last [`reset_stats`](Self::reset_stats).
    pub const fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Zeroes the counters (e.g. after the handshake, so a run's error counts do
    /// not include the partial frame seen when the port was opened).
    pub fn reset_stats(&mut self) {
        self.stats = DecoderStats::default();
    }

    /// Drops any partial chunk, as if a delimiter had been seen, without counting.
    pub fn clear(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    /// Octets of the current partial chunk (0 right after a delimiter). Diagnostic only: while
    /// an oversize chunk is being discarded it depends on how the octets were delivered (one
    /// long `push` drops them at once, `feed` holds up to `N`); the frames, errors and counters
    /// never depend on chunking.
    pub const fn pending(&self) -> usize {
        self.len
    }

    fn append(&mut self, run: &[u8]) {
        if self.overflow || run.is_empty() {
            return;
        }
        if run.len() > N - self.len {
            self.overflow = true;
            return;
        }
        self.buf[self.len..self.len + run.len()].copy_from_slice(run);
        self.len += run.len();
    }

    fn end_chunk(&mut self) -> Option<Result<Frame, DecodeError>> {
        let result = if self.overflow {
            Err(DecodeError::Oversize)
        } else if self.len == 0 {
            self.stats.empty += 1;
            return None;
        } else {
            decode_cobs_in_place(&mut self.buf[..self.len])
        };
        self.clear();
        self.stats.count(&result);
        Some(result)
    }
}

/// Index of the first 0x00 in `bytes`. Eight octets per step (the exact zero-octet mask of a
/// word, as in the COBS encoder): a frame is ~30 octets, and the iterator's per-octet compare
/// and bounds bookkeeping were a fifth of the wire link's codec cost.
#[inline]
fn find_delimiter(bytes: &[u8]) -> Option<usize> {
    const LOW7: u64 = 0x7F7F_7F7F_7F7F_7F7F;
    let mut words = bytes.chunks_exact(8);
    let mut base = 0usize;
    for w in &mut words {
        let x = u64::from_le_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]]);
        let zeros = !(((x & LOW7).wrapping_add(LOW7)) | x | LOW7);
        if zeros != 0 {
            return Some(base + (zeros.trailing_zeros() / 8) as usize);
        }
        base += 8;
    }
    words
        .remainder()
        .iter()
        .position(|&b| b == 0)
        .map(|i| base + i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MAX_FRAME_LEN, Message, RigHeartbeat, encode};

    fn heartbeat(seq: u32) -> ([u8; MAX_FRAME_LEN], usize) {
        let mut out = [0u8; MAX_FRAME_LEN];
        let msg = Message::RigHeartbeat(RigHeartbeat {
            uptime_ms: seq * 100,
        });
        let n = encode(&msg, seq, &mut out).unwrap();
        (out, n)
    }

    #[test]
    fn find_delimiter_matches_position() {
        // Every length 0..=40, the zero at every place (and none), with 0x80 octets around it
        // (the mask's carry case) and plain ones.
        for len in 0..=40usize {
            for fill in [0x01u8, 0x80, 0xFF] {
                for at in 0..=len {
                    let mut v = [fill; 40];
                    if at < len {
                        v[at] = 0;
                        if at + 1 < len {
                            v[at + 1] = 0; // a second zero must not win
                        }
                    }
                    let bytes = &v[..len];
                    assert_eq!(
                        find_delimiter(bytes),
                        bytes.iter().position(|&b| b == 0),
                        "len {len} fill {fill:#x} at {at}"
                    );
                }
            }
        }
    }

    #[test]
    fn oversize_then_resync() {
        let mut d: Decoder<16> = Decoder::new();
        let mut frames = 0;
        d.push(&[0x55; 40], |_| frames += 1);
        assert_eq!(d.pending(), 0, "overflowing octets are dropped");
        let (f, n) = heartbeat(1);
        d.push(&f[..n], |_| frames += 1);
        assert_eq!(frames, 0, "the frame is glued to the garbage chunk");
        assert_eq!(d.stats().oversize, 1);
        d.push(&f[..n], |_| frames += 1);
        assert_eq!(frames, 1);
        assert_eq!(d.stats().delimiters(), 2);
    }

    #[test]
    fn exact_fit_is_not_oversize() {
        let (f, n) = heartbeat(2);
        let mut d: Decoder<13> = Decoder::new();
        assert_eq!(n - 1, 13);
        let mut got = None;
        for &b in &f[..n] {
            if let Some(r) = d.feed(b) {
                got = Some(r);
            }
        }
        assert!(matches!(got, Some(Ok(frame)) if frame.seq == 2));
    }

    #[test]
    fn empty_chunks_are_not_errors() {
        let mut d: Decoder = Decoder::new();
        assert_eq!(d.feed(0), None);
        d.push(&[0, 0, 0], |_| unreachable!());
        assert_eq!(d.stats().empty, 4);
        assert_eq!(d.stats().errors(), 0);
    }
}
