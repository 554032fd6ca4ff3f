//! Golden vectors: the checked-in files under `vectors/` are the contract the C
//! implementation is tested against, so here they are checked in both directions
//! and compared with the cases in `support/mod.rs`, never regenerated.

mod support;

use std::collections::BTreeSet;
use support::*;
use wiprig_protocol::*;

fn read(name: &str) -> String {
    let path = format!("{}/vectors/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn assert_same_text(file: &str, generated: String) {
    let checked_in = read(file);
    if checked_in != generated {
        let first = checked_in
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(checked_in.lines().count().min(generated.lines().count()));
        panic!(
            "vectors/{file} differs from the cases in tests/support/mod.rs (first at line {}). \
             If the change is intended, regenerate with `cargo run -p wiprig-protocol --example \
             gen_vectors -- {}`, review the diff and run vectors/verify_vectors.py.",
            first + 1,
            file.trim_end_matches(".txt")
        );
    }
}

#[test]
fn files_match_the_cases() {
    assert_same_text("vectors.txt", vectors_file());
    assert_same_text("invalid.txt", invalid_file());
    assert_same_text("lenient.txt", lenient_file());
}

#[test]
fn vectors_encode_to_their_octets_and_decode_to_their_fields() {
    let vectors = parse_vectors(&read("vectors.txt"));
    assert!(vectors.len() >= MsgType::ALL.len());
    let mut seen = BTreeSet::new();
    for v in &vectors {
        let frame = frame_from_vector(v);
        seen.insert(frame.message.msg_type());
        assert_eq!(encode_to_vec(&frame), v.bytes, "{}: encode", v.name);
        assert_eq!(
            v.bytes.len(),
            frame.message.msg_type().wire_len(),
            "{}",
            v.name
        );
        let decoded = decode_frame(&v.bytes).unwrap_or_else(|e| panic!("{}: {e}", v.name));
        assert_eq!(decoded, frame, "{}: decode", v.name);
        let fields: Vec<(String, String)> = wire_fields(&decoded)
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        assert_eq!(fields, v.fields, "{}: decoded fields", v.name);
        // The streaming decoder agrees with the one-shot one.
        let mut d: Decoder = Decoder::new();
        let mut got = Vec::new();
        d.push(&v.bytes, |f| got.push(f));
        assert_eq!(got, [frame], "{}: stream", v.name);
    }
    let missing: Vec<_> = MsgType::ALL.iter().filter(|t| !seen.contains(t)).collect();
    assert!(missing.is_empty(), "types without a vector: {missing:?}");
}

#[test]
fn vectors_exercise_cobs() {
    // At least one frame whose raw form is full of 0x00 and one without any, so
    // both ends of COBS are pinned.
    let vectors = parse_vectors(&read("vectors.txt"));
    let zeros = |v: &Vector| decode_naive(&v.bytes).iter().filter(|&&b| b == 0).count();
    assert!(vectors.iter().any(|v| zeros(v) >= 15));
    assert!(vectors.iter().any(|v| zeros(v) == 0));
}

#[test]
fn invalid_vectors_are_rejected_with_their_kind() {
    for v in parse_invalid(&read("invalid.txt")) {
        let err = decode_frame(&v.bytes).expect_err(&v.name);
        let kind = match err {
            DecodeError::Oversize => "oversize",
            DecodeError::Cobs => "cobs",
            DecodeError::Runt { .. } => "runt",
            DecodeError::Crc { .. } => "crc",
            DecodeError::VersionMismatch { .. } => "version_mismatch",
            DecodeError::UnknownType { .. } => "unknown_type",
            DecodeError::BadLength { .. } => "bad_length",
        };
        assert_eq!(kind, v.error, "{}: {err}", v.name);

        // The streaming decoder counts it under the same name and stays in sync.
        let mut d: Decoder = Decoder::new();
        let mut frames = 0;
        d.push(&v.bytes, |_| frames += 1);
        assert_eq!(frames, 0, "{}", v.name);
        let s = d.stats();
        let counted = [
            ("oversize", s.oversize),
            ("cobs", s.cobs_errors),
            ("runt", s.runts),
            ("crc", s.crc_errors),
            ("version_mismatch", s.version_mismatch),
            ("unknown_type", s.unknown_type),
            ("bad_length", s.bad_length),
        ];
        for (name, count) in counted {
            assert_eq!(count, u64::from(name == v.error), "{}: {name}", v.name);
        }
        let good = encode_to_vec(&Frame::new(1, RigHeartbeat { uptime_ms: 5 }.into()));
        d.push(&good, |_| frames += 1);
        assert_eq!(frames, 1, "{}: resync", v.name);
    }
}

#[test]
fn lenient_vectors_decode_to_their_fields() {
    for v in parse_vectors(&read("lenient.txt")) {
        let decoded = decode_frame(&v.bytes).unwrap_or_else(|e| panic!("{}: {e}", v.name));
        assert_eq!(decoded.message.msg_type().name(), v.msg_type, "{}", v.name);
        let fields = wire_fields(&decoded);
        for (k, want) in &v.fields {
            let got = fields.iter().find(|(f, _)| f == k).map(|(_, v)| v);
            assert_eq!(got, Some(want), "{}: {k}", v.name);
        }
        assert_ne!(
            encode_to_vec(&decoded),
            v.bytes,
            "{}: not canonical",
            v.name
        );
    }
}

#[test]
fn crc_hand_verified() {
    // Check value of the catalogue entry.
    assert_eq!(crc16(b"123456789"), 0x29b1);
    // Vector `sensor_typical`: its raw frame (header + payload, before COBS) was
    // checked independently of this crate with a bitwise loop in Python:
    //   c=0xFFFF
    //   for b in bytes.fromhex('01040a00000040e201000f04f6ff24fae8f4073f10270000'):
    //       c ^= b << 8
    //       for _ in range(8): c = ((c << 1) ^ 0x1021) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
    //   -> 0x4bd1, sent little-endian as d1 4b (the last two octets before the 00).
    // vectors/verify_vectors.py repeats this for every vector.
    let raw = [
        0x01, 0x04, 0x0a, 0x00, 0x00, 0x00, 0x40, 0xe2, 0x01, 0x00, 0x0f, 0x04, 0xf6, 0xff, 0x24,
        0xfa, 0xe8, 0xf4, 0x07, 0x3f, 0x10, 0x27, 0x00, 0x00,
    ];
    assert_eq!(crc16(&raw), 0x4bd1);
    let v = parse_vectors(&read("vectors.txt"))
        .into_iter()
        .find(|v| v.name == "sensor_typical")
        .unwrap();
    let n = v.bytes.len();
    assert_eq!(&v.bytes[n - 3..], [0xd1, 0x4b, 0x00]);
}
