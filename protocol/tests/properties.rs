//! Property tests of the framing and the streaming decoder.

mod support;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use support::{decode_naive, encode_to_vec};
use wiprig_protocol::*;

fn arb_status() -> impl Strategy<Value = StatusFlags> {
    any::<u16>().prop_map(StatusFlags)
}

fn arb_configure() -> impl Strategy<Value = Configure> {
    (
        any::<Option<bool>>(),
        any::<Option<u8>>().prop_map(|o| o.map(ObserverKind::from_u8)),
        any::<Option<i32>>(),
        any::<Option<(u32, u32)>>()
            .prop_map(|o| o.map(|(lower_mn, upper_mn)| DeadZone { lower_mn, upper_mn })),
        any::<Option<i32>>(),
    )
        .prop_map(|(hfmc, observer, h, dz, pole)| Configure {
            hfmc_enabled: hfmc,
            observer,
            h_gain_urad_per_ns: h,
            dead_zone: dz,
            observer_pole_mrad_s: pole,
        })
}

/// Any message, with enum codes in canonical form (`Unknown` only for undefined
/// codes, and never `Some(ConfigField::Unknown(0xff))`, which is the wire's "no
/// field").
fn arb_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (any::<u8>(), any::<[u32; 4]>()).prop_map(|(v, s)| Message::Hello(Hello {
            protocol_version: v,
            sample_rate_hz: s[0],
            encoder_counts_per_rev: s[1],
            gyro_nrad_s_per_lsb: s[2],
            accel_nm_s2_per_lsb: s[3],
        })),
        arb_configure().prop_map(Message::Configure),
        (any::<u8>(), any::<u16>()).prop_map(|(k, w)| Message::Command(Command {
            kind: CommandKind::from_u8(k),
            watchdog_ms: w,
        })),
        (any::<[i32; 2]>(), any::<[i16; 3]>(), any::<u32>()).prop_map(|(e, s, t)| {
            Message::SensorFrame(SensorFrame {
                encoder_left: e[0],
                encoder_right: e[1],
                gyro: s[0],
                accel_x: s[1],
                accel_z: s[2],
                rig_tick_us: t,
            })
        }),
        any::<u32>().prop_map(|u| Message::RigHeartbeat(RigHeartbeat { uptime_ms: u })),
        (
            any::<[u8; 4]>(),
            any::<[u8; 16]>(),
            any::<u16>(),
            any::<u32>()
        )
            .prop_map(|(b, name, patch, caps)| Message::HelloAck(HelloAck {
                protocol_version: b[0],
                status: HelloStatus::from_u8(b[1]),
                firmware_name: FirmwareName(name),
                firmware_version: FirmwareVersion {
                    major: b[2],
                    minor: b[3],
                    patch,
                },
                capabilities: Capabilities(caps),
            })),
        any::<u16>().prop_map(|m| Message::ConfigureAck(ConfigureAck {
            applied: ConfigFields(m),
        })),
        (any::<u8>(), proptest::option::of(0u8..=254)).prop_map(|(r, f)| {
            Message::ConfigureRefused(ConfigureRefused {
                reason: RefuseReason::from_u8(r),
                field: f.map(ConfigField::from_u8),
            })
        }),
        (any::<[i16; 2]>(), any::<[i32; 3]>(), arb_status()).prop_map(|(m, t, s)| {
            Message::ActuatorFrame(ActuatorFrame {
                motor_left_mv: m[0],
                motor_right_mv: m[1],
                fd_hat_mn: t[0],
                theta_hat_urad: t[1],
                phi_ref_urad: t[2],
                status: s,
            })
        }),
        (any::<u8>(), any::<u32>()).prop_map(|(c, d)| Message::Fault(Fault {
            code: FaultCode::from_u8(c),
            detail: d,
        })),
        (any::<u32>(), arb_status()).prop_map(|(u, s)| Message::DutHeartbeat(DutHeartbeat {
            uptime_ms: u,
            status: s,
        })),
    ]
}

/// Frames of the current version; the frozen types also with any version.
fn arb_frame() -> impl Strategy<Value = Frame> {
    (any::<u32>(), arb_message(), any::<u8>()).prop_map(|(seq, message, v)| Frame {
        version: if message.msg_type().is_frozen() {
            v
        } else {
            PROTOCOL_VERSION
        },
        seq,
        message,
    })
}

/// Octets with plenty of 0x00 so chunks of every length occur.
fn arb_garbage(max: usize) -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(prop_oneof![4 => any::<u8>(), 1 => Just(0u8)], 0..max)
}

fn decode_all<const N: usize>(d: &mut Decoder<N>, bytes: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    d.push(bytes, |f| out.push(f));
    out
}

fn is_subsequence(needle: &[Frame], hay: &[Frame]) -> bool {
    let mut it = hay.iter();
    needle.iter().all(|n| it.any(|h| h == n))
}

proptest! {
    #[test]
    fn round_trip(frame in arb_frame()) {
        let wire = encode_to_vec(&frame);
        prop_assert_eq!(wire.len(), frame.message.msg_type().wire_len());
        prop_assert!(wire.len() <= MAX_FRAME_LEN);
        // COBS: the delimiter is the only 0x00.
        prop_assert_eq!(wire.iter().position(|&b| b == 0), Some(wire.len() - 1));
        prop_assert_eq!(decode_frame(&wire), Ok(frame));
        let mut d: Decoder = Decoder::new();
        prop_assert_eq!(decode_all(&mut d, &wire), vec![frame]);
    }

    #[test]
    fn encode_checks_the_buffer(frame in arb_frame(), len in 0usize..=MAX_FRAME_LEN) {
        let mut buf = vec![0u8; len];
        let needed = frame.message.msg_type().wire_len();
        match encode_frame(&frame, &mut buf) {
            Ok(n) => prop_assert!(len >= needed && n == needed),
            Err(EncodeError::BufferTooSmall { needed: n, available }) => {
                prop_assert!(len < needed && n == needed && available == len);
            }
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_stats_add_up(bytes in arb_garbage(600)) {
        let zeros = bytes.iter().filter(|&&b| b == 0).count() as u64;
        let mut d: Decoder = Decoder::new();
        let frames = decode_all(&mut d, &bytes).len() as u64;
        let s = *d.stats();
        prop_assert_eq!(s.bytes, bytes.len() as u64);
        prop_assert_eq!(s.delimiters(), zeros);
        prop_assert_eq!(s.frames, frames);
        // A tiny accumulator overflows a lot; the books must still balance.
        let mut small: Decoder<4> = Decoder::new();
        decode_all(&mut small, &bytes);
        prop_assert_eq!(small.stats().delimiters(), zeros);
        prop_assert_eq!(small.stats().frames, 0);
        let _ = decode_frame(&bytes);
    }

    #[test]
    fn frames_in_garbage_are_recovered(
        items in proptest::collection::vec((arb_garbage(50), any::<bool>(), arb_frame()), 1..12)
    ) {
        let mut stream = Vec::new();
        let mut expected = Vec::new();
        for (garbage, resync, frame) in &items {
            stream.extend_from_slice(garbage);
            if *resync {
                stream.push(0);
            }
            // A frame is only guaranteed when a delimiter precedes it; otherwise
            // the garbage glues onto it and both are dropped together.
            if stream.last().is_none_or(|&b| b == 0) {
                expected.push(*frame);
            }
            stream.extend_from_slice(&encode_to_vec(frame));
        }
        let mut d: Decoder = Decoder::new();
        let got = decode_all(&mut d, &stream);
        prop_assert!(is_subsequence(&expected, &got), "expected {:?}\n got {:?}", expected, got);
        prop_assert_eq!(d.stats().delimiters(), stream.iter().filter(|&&b| b == 0).count() as u64);
    }

    #[test]
    fn chunking_does_not_matter(
        items in proptest::collection::vec((arb_garbage(20), arb_frame()), 0..8),
        cuts in proptest::collection::vec(0usize..40, 0..40),
    ) {
        let mut stream = Vec::new();
        for (garbage, frame) in &items {
            stream.extend_from_slice(garbage);
            stream.extend_from_slice(&encode_to_vec(frame));
        }
        let collect = |d: &mut Decoder, chunk: &[u8], out: &mut Vec<_>| {
            d.push_results(chunk, |r| out.push(r));
        };
        let mut whole = Vec::new();
        let mut d1: Decoder = Decoder::new();
        collect(&mut d1, &stream, &mut whole);

        let mut chunked = Vec::new();
        let mut d2: Decoder = Decoder::new();
        let mut rest = &stream[..];
        for cut in cuts {
            let (head, tail) = rest.split_at(cut.min(rest.len()));
            collect(&mut d2, head, &mut chunked);
            rest = tail;
        }
        collect(&mut d2, rest, &mut chunked);

        let mut bytewise = Vec::new();
        let mut d3: Decoder = Decoder::new();
        for &b in &stream {
            bytewise.extend(d3.feed(b));
        }
        prop_assert_eq!(&whole, &chunked);
        prop_assert_eq!(&whole, &bytewise);
        prop_assert_eq!(d1.stats(), d2.stats());
        prop_assert_eq!(d1.stats(), d3.stats());
        prop_assert_eq!(d1.pending(), d3.pending());
    }

    #[test]
    fn one_shot_and_streaming_classify_alike(
        chunk in proptest::collection::vec(1u8..=255, 0..48),
        frame in arb_frame(),
        as_frame in any::<bool>(),
    ) {
        // Either a valid frame or arbitrary zero-free octets (any length, so
        // the oversize boundary at MAX_ENCODED_LEN is crossed).
        let chunk = if as_frame {
            let wire = encode_to_vec(&frame);
            wire[..wire.len() - 1].to_vec()
        } else {
            chunk
        };
        let mut d: Decoder = Decoder::new();
        let mut results = Vec::new();
        let mut stream = chunk.clone();
        stream.push(0);
        d.push_results(&stream, |r| results.push(r));
        if chunk.is_empty() {
            prop_assert!(results.is_empty());
            prop_assert_eq!(d.stats().empty, 1);
        } else {
            prop_assert_eq!(results, vec![decode_frame(&chunk)]);
        }
    }

    /// A flip of any octet that is not a COBS code octet is a single-bit error in
    /// the raw frame (or a 0x00 that splits it, or a lost delimiter), which the
    /// CRC and the fixed lengths always catch.
    #[test]
    fn single_bit_flips_of_data_octets_are_detected(frame in arb_frame()) {
        let wire = encode_to_vec(&frame);
        let codes = code_octets(&wire);
        for bit in 0..wire.len() * 8 {
            if codes.contains(&(bit / 8)) {
                continue;
            }
            prop_assert_eq!(decode_flipped(&wire, bit), Vec::<Frame>::new(), "bit {}", bit);
        }
    }
}

proptest! {
    // Fixed seed: see `single_bit_flips_of_code_octets_are_detected`.
    #![proptest_config(Config {
        rng_seed: RngSeed::Fixed(0x5eed_c0b5),
        cases: 512,
        failure_persistence: None,
        ..Config::default()
    })]

    /// A flip of a COBS code octet moves where the decoder re-inserts 0x00, so
    /// several raw octets can change at once while the length stays the same:
    /// the CRC is the only guard. Most such errors are short bursts (<= 16 bits,
    /// always caught); only longer ones are caught with the CRC's generic
    /// 1 - 2^-16 (SPEC.md, "Error detection"). A one-off measurement over 1.6e8
    /// code-octet flips of random control frames (2.3e7 of them reaching the CRC
    /// check) found no escape, but it is not a guarantee, so the seed is fixed:
    /// the test stays deterministic and never fails spuriously.
    #[test]
    fn single_bit_flips_of_code_octets_are_detected(frame in arb_frame()) {
        let wire = encode_to_vec(&frame);
        for i in code_octets(&wire) {
            for b in 0..8 {
                let bit = i * 8 + b;
                prop_assert_eq!(decode_flipped(&wire, bit), Vec::<Frame>::new(), "bit {}", bit);
            }
        }
    }
}

/// Positions of the COBS code octets of an encoded frame.
fn code_octets(wire: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < wire.len() - 1 {
        out.push(i);
        i += wire[i] as usize;
    }
    out
}

/// Frames decoded from `wire` with `bit` flipped, framed by delimiters on both
/// sides as in a stream.
fn decode_flipped(wire: &[u8], bit: usize) -> Vec<Frame> {
    let mut bad = wire.to_vec();
    bad[bit / 8] ^= 1 << (bit % 8);
    let mut stream = vec![0];
    stream.extend_from_slice(&bad);
    stream.push(0);
    let mut d: Decoder = Decoder::new();
    decode_all(&mut d, &stream)
}

#[test]
fn single_bit_flips_of_every_golden_vector_are_detected() {
    for (name, frame) in support::cases() {
        let wire = encode_to_vec(&frame);
        for bit in 0..wire.len() * 8 {
            assert!(decode_flipped(&wire, bit).is_empty(), "{name}: bit {bit}");
        }
    }
}

#[test]
fn naive_cobs_agrees() {
    // The test-side naive COBS decoder (used to build invalid vectors) agrees
    // with the crate on every golden vector.
    for (name, frame) in support::cases() {
        let wire = encode_to_vec(&frame);
        let raw = decode_naive(&wire);
        assert_eq!(support::cobs(&raw), wire, "{name}");
    }
}
