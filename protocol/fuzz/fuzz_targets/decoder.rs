//! Feeds arbitrary octets to the streaming decoder (in chunks whose sizes the
//! input also chooses) and to `decode_frame`, and checks the invariants the rig
//! relies on: no panic, the statistics account for every delimiter, and every
//! frame that decodes re-encodes to a frame that decodes to the same value.

#![no_main]

use libfuzzer_sys::fuzz_target;
use wiprig_protocol::{Decoder, MAX_FRAME_LEN, decode_frame, encode_frame};

fuzz_target!(|data: &[u8]| {
    // First octet: chunk size for the push path (1..=64).
    let Some((&chunk, stream)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk % 64) + 1;

    let mut decoder: Decoder = Decoder::new();
    let mut frames = Vec::new();
    for part in stream.chunks(chunk) {
        decoder.push(part, |f| frames.push(f));
    }
    let stats = *decoder.stats();
    let zeros = stream.iter().filter(|&&b| b == 0).count() as u64;
    assert_eq!(stats.bytes, stream.len() as u64);
    assert_eq!(stats.delimiters(), zeros);
    assert_eq!(stats.frames, frames.len() as u64);

    // Octet-by-octet feeding gives the same frames.
    let mut bytewise: Decoder = Decoder::new();
    let mut frames2 = Vec::new();
    for &b in stream {
        if let Some(Ok(f)) = bytewise.feed(b) {
            frames2.push(f);
        }
    }
    assert_eq!(frames, frames2);
    assert_eq!(*bytewise.stats(), stats);

    for frame in frames {
        let mut out = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(&frame, &mut out).expect("MAX_FRAME_LEN fits every frame");
        assert_eq!(decode_frame(&out[..n]), Ok(frame));
    }

    let _ = decode_frame(stream);
});
