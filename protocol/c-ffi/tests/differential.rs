//! Differential tests: the C99 library (`protocol/c`, through
//! `wiprig-protocol-cffi`) against the Rust reference crate `wiprig-protocol`.
//!
//! - random messages of every type: identical octets from both encoders, and
//!   each side decodes the other's frames to the same fields;
//! - arbitrary, mutated and CRC-valid-but-wrong frames: the same frame or the
//!   same rejection class from both one-shot decoders;
//! - random streams of frames, damaged frames, garbage and delimiters, fed to
//!   both streaming decoders in the same random chunking (and octet by octet):
//!   the same results in the same order, the same counters and the same
//!   pending count after every step;
//! - CRC, COBS (against corncobs), sizes and the link budget agree;
//! - the golden vectors decode alike on both sides.

use proptest::collection::vec;
use proptest::prelude::*;
use wiprig_protocol as rs;
use wiprig_protocol::{
    ActuatorFrame, Capabilities, Command, CommandKind, ConfigField, ConfigFields, Configure,
    ConfigureAck, ConfigureRefused, DeadZone, Decoder, DutHeartbeat, Fault, FaultCode,
    FirmwareName, FirmwareVersion, Frame, Hello, HelloAck, HelloStatus, Message, MsgType,
    ObserverKind, RefuseReason, RigHeartbeat, SensorFrame, StatusFlags,
};
use wiprig_protocol_cffi as c;
use wiprig_protocol_cffi::{CDecoder, Reject, classify};

// ---------------------------------------------------------------------------
// Strategies
// ---------------------------------------------------------------------------

fn arb_hello() -> impl Strategy<Value = Hello> {
    (
        any::<u8>(),
        any::<u32>(),
        any::<u32>(),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(
            |(protocol_version, sample_rate_hz, encoder_counts_per_rev, gyro, accel)| Hello {
                protocol_version,
                sample_rate_hz,
                encoder_counts_per_rev,
                gyro_nrad_s_per_lsb: gyro,
                accel_nm_s2_per_lsb: accel,
            },
        )
}

fn arb_configure() -> impl Strategy<Value = Configure> {
    (
        proptest::option::of(any::<bool>()),
        proptest::option::of(any::<u8>().prop_map(ObserverKind::from_u8)),
        proptest::option::of(any::<i32>()),
        proptest::option::of((any::<u32>(), any::<u32>())),
        proptest::option::of(any::<i32>()),
    )
        .prop_map(|(hfmc, observer, h_gain, dz, pole)| Configure {
            hfmc_enabled: hfmc,
            observer,
            h_gain_urad_per_ns: h_gain,
            dead_zone: dz.map(|(lower_mn, upper_mn)| DeadZone { lower_mn, upper_mn }),
            observer_pole_mrad_s: pole,
        })
}

fn arb_hello_ack() -> impl Strategy<Value = HelloAck> {
    (
        any::<u8>(),
        any::<u8>(),
        prop_oneof![
            any::<[u8; 16]>(),
            "[ -~]{0,16}".prop_map(|s| FirmwareName::new(s.as_bytes()).0),
        ],
        (any::<u8>(), any::<u8>(), any::<u16>()),
        any::<u32>(),
    )
        .prop_map(
            |(protocol_version, status, name, (major, minor, patch), caps)| HelloAck {
                protocol_version,
                status: HelloStatus::from_u8(status),
                firmware_name: FirmwareName(name),
                firmware_version: FirmwareVersion {
                    major,
                    minor,
                    patch,
                },
                capabilities: Capabilities(caps),
            },
        )
}

fn arb_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        arb_hello().prop_map(Message::Hello),
        arb_configure().prop_map(Message::Configure),
        (any::<u8>(), any::<u16>()).prop_map(|(k, w)| Message::Command(Command {
            kind: CommandKind::from_u8(k),
            watchdog_ms: w,
        })),
        (
            any::<i32>(),
            any::<i32>(),
            any::<i16>(),
            any::<i16>(),
            any::<i16>(),
            any::<u32>()
        )
            .prop_map(|(el, er, g, ax, az, t)| Message::SensorFrame(SensorFrame {
                encoder_left: el,
                encoder_right: er,
                gyro: g,
                accel_x: ax,
                accel_z: az,
                rig_tick_us: t,
            })),
        any::<u32>().prop_map(|u| Message::RigHeartbeat(RigHeartbeat { uptime_ms: u })),
        arb_hello_ack().prop_map(Message::HelloAck),
        any::<u16>().prop_map(|m| Message::ConfigureAck(ConfigureAck {
            applied: ConfigFields(m),
        })),
        (
            any::<u8>(),
            // 0xFF on the wire means "no field", so Some(Unknown(0xFF)) has no encoding.
            prop_oneof![Just(None), (0u8..=254).prop_map(Some)]
        )
            .prop_map(|(r, f)| Message::ConfigureRefused(ConfigureRefused {
                reason: RefuseReason::from_u8(r),
                field: f.map(ConfigField::from_u8),
            })),
        (
            any::<i16>(),
            any::<i16>(),
            any::<i32>(),
            any::<i32>(),
            any::<i32>(),
            any::<u16>()
        )
            .prop_map(
                |(l, r, fd, th, phi, st)| Message::ActuatorFrame(ActuatorFrame {
                    motor_left_mv: l,
                    motor_right_mv: r,
                    fd_hat_mn: fd,
                    theta_hat_urad: th,
                    phi_ref_urad: phi,
                    status: StatusFlags(st),
                })
            ),
        (any::<u8>(), any::<u32>()).prop_map(|(code, detail)| Message::Fault(Fault {
            code: FaultCode::from_u8(code),
            detail,
        })),
        (any::<u32>(), any::<u16>()).prop_map(|(u, s)| Message::DutHeartbeat(DutHeartbeat {
            uptime_ms: u,
            status: StatusFlags(s),
        })),
    ]
}

/// Mostly the current version; sometimes any (frozen types decode anyway, the
/// others must be version mismatches on both sides).
fn arb_version() -> impl Strategy<Value = u8> {
    prop_oneof![4 => Just(rs::PROTOCOL_VERSION), 1 => any::<u8>()]
}

fn arb_frame() -> impl Strategy<Value = Frame> {
    (arb_version(), any::<u32>(), arb_message()).prop_map(|(version, seq, message)| Frame {
        version,
        seq,
        message,
    })
}

/// Damage done to an encoded frame.
#[derive(Clone, Debug)]
enum Mutation {
    Flip(usize, u8),
    Set(usize, u8),
    Delete(usize),
    Insert(usize, u8),
    Truncate(usize),
}

fn arb_mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => (any::<usize>(), 0u8..8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        2 => (any::<usize>(), any::<u8>()).prop_map(|(i, v)| Mutation::Set(i, v)),
        1 => any::<usize>().prop_map(Mutation::Delete),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, v)| Mutation::Insert(i, v)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
    ]
}

fn mutate(bytes: &mut Vec<u8>, m: &Mutation) {
    if bytes.is_empty() {
        return;
    }
    let n = bytes.len();
    match *m {
        Mutation::Flip(i, bit) => bytes[i % n] ^= 1 << bit,
        Mutation::Set(i, v) => bytes[i % n] = v,
        Mutation::Delete(i) => {
            bytes.remove(i % n);
        }
        Mutation::Insert(i, v) => bytes.insert(i % (n + 1), v),
        Mutation::Truncate(i) => bytes.truncate(i % n),
    }
}

/// A raw frame with a correct CRC but arbitrary version, type and payload length.
fn raw_with_crc(version: u8, ty: u8, seq: u32, payload: &[u8]) -> Vec<u8> {
    let mut raw = vec![version, ty];
    raw.extend_from_slice(&seq.to_le_bytes());
    raw.extend_from_slice(payload);
    let crc = rs::crc16(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    raw
}

/// COBS with delimiter, by corncobs (independent of both implementations' framing).
fn cobs(raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; corncobs::max_encoded_len(raw.len())];
    let n = corncobs::encode_buf(raw, &mut out);
    out.truncate(n);
    out
}

/// Type codes, biased towards defined ones so CRC-valid frames reach the later checks.
fn arb_type_code() -> impl Strategy<Value = u8> {
    prop_oneof![
        3 => proptest::sample::select(MsgType::ALL.map(MsgType::code).to_vec()),
        1 => any::<u8>(),
    ]
}

/// A frame whose CRC is right but whose header or length may be wrong.
fn arb_crc_valid_raw() -> impl Strategy<Value = Vec<u8>> {
    (
        arb_version(),
        arb_type_code(),
        any::<u32>(),
        vec(any::<u8>(), 0..=30),
    )
        .prop_map(|(v, t, seq, payload)| raw_with_crc(v, t, seq, &payload))
}

/// One piece of a test stream.
#[derive(Clone, Debug)]
enum Piece {
    Frame(Frame),
    Damaged(Frame, Vec<Mutation>),
    CrcValid(Vec<u8>),
    /// Valid COBS of fewer than 8 raw octets.
    Runt(Vec<u8>),
    Garbage(Vec<u8>),
    Zeros(usize),
    LongJunk(usize, u8),
}

fn arb_piece() -> impl Strategy<Value = Piece> {
    prop_oneof![
        6 => arb_frame().prop_map(Piece::Frame),
        3 => (arb_frame(), vec(arb_mutation(), 1..3)).prop_map(|(f, m)| Piece::Damaged(f, m)),
        2 => arb_crc_valid_raw().prop_map(Piece::CrcValid),
        1 => vec(any::<u8>(), 0..8).prop_map(Piece::Runt),
        2 => vec(any::<u8>(), 0..20).prop_map(Piece::Garbage),
        1 => (1usize..4).prop_map(Piece::Zeros),
        1 => (30usize..80, 1u8..=255).prop_map(|(n, b)| Piece::LongJunk(n, b)),
    ]
}

fn render(pieces: &[Piece]) -> Vec<u8> {
    let mut out = Vec::new();
    for p in pieces {
        match p {
            Piece::Frame(f) => out.extend(rust_encode(f)),
            Piece::Damaged(f, muts) => {
                let mut b = rust_encode(f);
                for m in muts {
                    mutate(&mut b, m);
                }
                out.extend(b);
            }
            Piece::CrcValid(raw) | Piece::Runt(raw) => out.extend(cobs(raw)),
            Piece::Garbage(g) => out.extend_from_slice(g),
            Piece::Zeros(n) => out.extend(std::iter::repeat_n(0u8, *n)),
            Piece::LongJunk(n, b) => out.extend(std::iter::repeat_n(*b, *n)),
        }
    }
    out
}

/// What to do with the next part of a stream.
#[derive(Clone, Debug)]
enum Step {
    /// Push the next n octets (n > 0, so the stream always advances).
    Push(usize),
    /// Push an empty slice.
    PushEmpty,
    Clear,
    ResetStats,
}

/// A cycle of steps containing at least one `Push`.
fn arb_steps() -> impl Strategy<Value = Vec<Step>> {
    (
        1usize..70,
        vec(
            prop_oneof![
                20 => (1usize..70).prop_map(Step::Push),
                1 => Just(Step::PushEmpty),
                1 => Just(Step::Clear),
                1 => Just(Step::ResetStats),
            ],
            0..40,
        ),
    )
        .prop_map(|(first, mut rest)| {
            rest.insert(0, Step::Push(first));
            rest
        })
}

fn rust_encode(f: &Frame) -> Vec<u8> {
    let mut out = [0u8; rs::MAX_FRAME_LEN];
    let n = rs::encode_frame(f, &mut out).expect("MAX_FRAME_LEN fits");
    out[..n].to_vec()
}

fn rust_push(d: &mut Decoder, bytes: &[u8]) -> Vec<Result<Frame, Reject>> {
    let mut out = Vec::new();
    d.push_results(bytes, |r| out.push(classify(&r)));
    out
}

fn proptest_config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        ..ProptestConfig::default()
    }
}

// ---------------------------------------------------------------------------
// Properties
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(proptest_config(1024))]

    /// C and Rust produce identical octets for every message, of any header version.
    #[test]
    fn same_octets(frame in arb_frame()) {
        let rust = rust_encode(&frame);
        let cbytes = c::encode_frame(&frame);
        prop_assert_eq!(&cbytes, &rust);
        prop_assert_eq!(rust.len(), frame.message.msg_type().wire_len());
        if frame.version == rs::PROTOCOL_VERSION {
            prop_assert_eq!(c::encode(&frame.message, frame.seq), rust);
        }
    }

    /// Rust decodes C's frames and C decodes Rust's frames, to the same fields (or both
    /// reject a non-frozen type of another version as a version mismatch).
    #[test]
    fn cross_decode(frame in arb_frame()) {
        let ty = frame.message.msg_type();
        let want = if frame.version == rs::PROTOCOL_VERSION || ty.is_frozen() {
            Ok(frame)
        } else {
            Err(Reject::VersionMismatch)
        };
        let from_c = c::encode_frame(&frame);
        let from_rust = rust_encode(&frame);
        prop_assert_eq!(classify(&rs::decode_frame(&from_c)), want);
        prop_assert_eq!(c::decode_frame(&from_rust), want);
        // Streaming, octet by octet, on the C side.
        let mut d = CDecoder::new();
        let got: Vec<_> = from_rust.iter().filter_map(|&b| d.feed(b)).collect();
        prop_assert_eq!(got, vec![want]);
        // The C decoder yields exactly what Rust put in, re-encoding identically.
        if let Ok(decoded) = c::decode_frame(&from_rust) {
            prop_assert_eq!(c::encode_frame(&decoded), from_rust);
        }
    }

    /// A buffer one octet short is refused by both encoders.
    #[test]
    fn buffer_too_small(frame in arb_frame(), short in 1usize..=36) {
        let need = frame.message.msg_type().wire_len();
        let cap = need.saturating_sub(short);
        let mut out = vec![0u8; cap];
        prop_assert!(rs::encode_frame(&frame, &mut out).is_err());
        prop_assert_eq!(c::encode_frame_cap(&frame, cap), None);
        prop_assert!(c::encode_frame_cap(&frame, need).is_some());
    }

    /// Arbitrary octets: same frame or same rejection from both one-shot decoders.
    #[test]
    fn decode_arbitrary(bytes in vec(any::<u8>(), 0..48)) {
        prop_assert_eq!(c::decode_frame(&bytes), classify(&rs::decode_frame(&bytes)));
    }

    /// Damaged frames: same classification.
    #[test]
    fn decode_damaged(frame in arb_frame(), muts in vec(arb_mutation(), 1..4)) {
        let mut bytes = rust_encode(&frame);
        for m in &muts {
            mutate(&mut bytes, m);
        }
        prop_assert_eq!(c::decode_frame(&bytes), classify(&rs::decode_frame(&bytes)));
    }

    /// Frames with a right CRC and a wrong version, type or length: same classification,
    /// also when the C side gets the raw frame directly.
    #[test]
    fn decode_crc_valid(raw in arb_crc_valid_raw()) {
        let wire = cobs(&raw);
        let rust = classify(&rs::decode_frame(&wire));
        prop_assert_eq!(c::decode_frame(&wire), rust);
        if wire.len() - 1 <= rs::MAX_ENCODED_LEN {
            prop_assert_eq!(c::decode_raw(&raw), rust);
        }
    }

    /// Random streams in random chunks (with clear / reset_stats in between): both
    /// decoders give the same results in order, the same counters and the same pending
    /// count after every step.
    #[test]
    fn streams_agree(pieces in vec(arb_piece(), 0..40), steps in arb_steps()) {
        let stream = render(&pieces);
        let mut rd: Decoder = Decoder::new();
        let mut cd = CDecoder::new();
        let mut pos = 0;
        let mut i = 0;
        while pos < stream.len() {
            let step = &steps[i % steps.len()];
            i += 1;
            match *step {
                Step::Push(n) => {
                    let end = (pos + n).min(stream.len());
                    let chunk = &stream[pos..end];
                    pos = end;
                    prop_assert_eq!(cd.push(chunk), rust_push(&mut rd, chunk));
                }
                Step::PushEmpty => {
                    prop_assert_eq!(cd.push(&[]), rust_push(&mut rd, &[]));
                }
                Step::Clear => {
                    rd.clear();
                    cd.clear();
                }
                Step::ResetStats => {
                    rd.reset_stats();
                    cd.reset_stats();
                }
            }
            prop_assert_eq!(cd.stats(), *rd.stats());
            prop_assert_eq!(cd.pending(), rd.pending());
            prop_assert_eq!(cd.errors(), rd.stats().errors());
            prop_assert_eq!(cd.delimiters(), rd.stats().delimiters());
        }
    }

    /// The same streams octet by octet through both `feed`s.
    #[test]
    fn feed_agrees(pieces in vec(arb_piece(), 0..40)) {
        let stream = render(&pieces);
        let mut rd: Decoder = Decoder::new();
        let mut cd = CDecoder::new();
        for &b in &stream {
            prop_assert_eq!(cd.feed(b), rd.feed(b).map(|r| classify(&r)));
            prop_assert_eq!(cd.pending(), rd.pending());
        }
        prop_assert_eq!(cd.stats(), *rd.stats());
        prop_assert_eq!(cd.delimiters(), stream.iter().filter(|&&b| b == 0).count() as u64);
    }

    /// CRC of arbitrary data, in one go and in two parts.
    #[test]
    fn crc_agrees(data in vec(any::<u8>(), 0..300), cut in any::<usize>()) {
        let want = rs::crc16(&data);
        prop_assert_eq!(c::crc16(&data), want);
        let cut = cut % (data.len() + 1);
        prop_assert_eq!(c::crc16_update(c::crc16(&data[..cut]), &data[cut..]), want);
    }

    /// COBS of arbitrary data (also blocks of 254+ octets) equals corncobs, and decodes back.
    #[test]
    fn cobs_agrees(data in vec(prop_oneof![3 => 1u8..=255, 1 => Just(0u8)], 0..700)) {
        let want = cobs(&data);
        let cap = corncobs::max_encoded_len(data.len());
        let enc = c::cobs_encode(&data, cap).expect("max_encoded_len fits");
        prop_assert_eq!(&want[..want.len() - 1], &enc[..]);
        prop_assert_eq!(c::cobs_encode(&data, enc.len() - 1), None);
        prop_assert_eq!(c::cobs_decode(&enc), Some(data.clone()));
        prop_assert_eq!(c::cobs_max_encoded_len(data.len()), cap);
    }

    /// COBS decoding of arbitrary zero-free input agrees with corncobs (Ok/Err and bytes).
    #[test]
    fn cobs_decode_agrees(data in vec(1u8..=255, 0..600)) {
        let mut buf = data.clone();
        let want = corncobs::decode_in_place(&mut buf).ok().map(|n| buf[..n].to_vec());
        prop_assert_eq!(c::cobs_decode(&data), want);
    }

    /// Link budget: the same required bit rate, margin and verdict per direction and
    /// for the standard control loop.
    #[test]
    fn budget_agrees(baud in any::<u32>(), rate in any::<u32>(), octets in any::<u16>()) {
        let n = usize::from(octets);
        prop_assert_eq!(c::required_bps(rate, octets), rs::min_baud(rate, n));
        let b = rs::link_budget(baud, rate, n, n);
        prop_assert_eq!(c::margin_bps(baud, rate, octets), b.rig_to_dut.margin_bps());
        prop_assert_eq!(c::link_fits(baud, rate, octets), b.rig_to_dut.fits());
        let cl = rs::control_loop_budget(baud, rate);
        prop_assert_eq!(c::control_loop_fits(baud, rate), cl.fits());
        prop_assert_eq!(c::control_loop_margin_bps(baud, rate), cl.margin_bps());
    }
}

// ---------------------------------------------------------------------------
// Exhaustive checks
// ---------------------------------------------------------------------------

#[test]
fn sizes_and_type_table_agree() {
    for code in 0..=255u8 {
        let ty = MsgType::from_u8(code);
        assert_eq!(
            c::payload_len(code),
            ty.map_or(0, MsgType::payload_len),
            "{code:#04x}"
        );
        assert_eq!(
            c::wire_len(code),
            ty.map_or(0, MsgType::wire_len),
            "{code:#04x}"
        );
        assert_eq!(
            c::is_frozen(code),
            ty.is_some_and(MsgType::is_frozen),
            "{code:#04x}"
        );
        assert_eq!(c::msg_type_name(code), ty.map(MsgType::name), "{code:#04x}");
    }
    for n in 0..3000 {
        assert_eq!(c::wire_len_for_payload(n), rs::wire_len(n), "payload {n}");
        assert_eq!(
            c::cobs_max_encoded_len(n),
            corncobs::max_encoded_len(n),
            "raw {n}"
        );
    }
    assert_eq!(c::sys::WP_MAX_PAYLOAD_LEN, rs::MAX_PAYLOAD_LEN);
    assert_eq!(c::sys::WP_MAX_RAW_LEN, rs::MAX_RAW_LEN);
    assert_eq!(c::sys::WP_MAX_FRAME_LEN, rs::MAX_FRAME_LEN);
    assert_eq!(c::sys::WP_MAX_ENCODED_LEN, rs::MAX_ENCODED_LEN);
    assert_eq!(
        c::wire_len(MsgType::SensorFrame.code()),
        rs::CONTROL_RIG_TO_DUT_BYTES
    );
    assert_eq!(
        c::wire_len(MsgType::ActuatorFrame.code()),
        rs::CONTROL_DUT_TO_RIG_BYTES
    );
}

#[test]
fn result_names_are_the_vector_classes() {
    use c::sys::*;
    let all = [
        (WP_ERR_OVERSIZE, Reject::Oversize),
        (WP_ERR_COBS, Reject::Cobs),
        (WP_ERR_RUNT, Reject::Runt),
        (WP_ERR_CRC, Reject::Crc),
        (WP_ERR_VERSION_MISMATCH, Reject::VersionMismatch),
        (WP_ERR_UNKNOWN_TYPE, Reject::UnknownType),
        (WP_ERR_BAD_LENGTH, Reject::BadLength),
    ];
    for (code, kind) in all {
        assert_eq!(c::result_name(code), kind.name());
    }
    assert_eq!(c::result_name(WP_OK), "ok");
    assert_eq!(c::result_name(WP_PENDING), "pending");
}

/// SPEC.md section 14's table, both sides.
#[test]
fn budget_table() {
    for (baud, rate) in [
        (230_400, 1_000),
        (446_429, 1_000),
        (460_800, 1_000),
        (921_600, 2_000),
        (3_000_000, 10_000),
        (3_125_000, 10_000),
    ] {
        let b = rs::control_loop_budget(baud, rate);
        assert_eq!(c::control_loop_fits(baud, rate), b.fits(), "{baud} {rate}");
        assert_eq!(
            c::control_loop_margin_bps(baud, rate),
            b.margin_bps(),
            "{baud} {rate}"
        );
    }
    assert!(!c::control_loop_fits(230_400, 1_000));
}

fn vector_lines(file: &str) -> Vec<Vec<String>> {
    let path = format!("{}/../vectors/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.split('|').map(|c| c.trim().to_string()).collect())
        .collect()
}

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).expect("hex octet"))
        .collect()
}

/// The golden vectors give the same result on both sides (the C test program checks
/// them against their fields; here the two implementations are compared).
#[test]
fn golden_vectors_agree() {
    let mut n = 0;
    for cols in vector_lines("vectors.txt") {
        let bytes = hex(&cols[3]);
        let rust = rs::decode_frame(&bytes).unwrap_or_else(|e| panic!("{}: {e}", cols[0]));
        assert_eq!(c::decode_frame(&bytes), Ok(rust), "{}", cols[0]);
        assert_eq!(rust.message.msg_type().name(), cols[1], "{}", cols[0]);
        assert_eq!(c::encode_frame(&rust), bytes, "{}", cols[0]);
        n += 1;
    }
    for cols in vector_lines("lenient.txt") {
        let bytes = hex(&cols[3]);
        let rust = rs::decode_frame(&bytes).unwrap_or_else(|e| panic!("{}: {e}", cols[0]));
        assert_eq!(c::decode_frame(&bytes), Ok(rust), "{}", cols[0]);
        assert_eq!(c::encode_frame(&rust), rust_encode(&rust), "{}", cols[0]);
        n += 1;
    }
    for cols in vector_lines("invalid.txt") {
        let bytes = hex(&cols[2]);
        let got = c::decode_frame(&bytes);
        assert_eq!(got, classify(&rs::decode_frame(&bytes)), "{}", cols[0]);
        assert_eq!(
            got.map_err(Reject::name),
            Err(cols[1].as_str()),
            "{}",
            cols[0]
        );
        n += 1;
    }
    assert!(n >= 50, "only {n} vectors");
}

/// The stream strategy reaches every decoder outcome (so `streams_agree` compares
/// every counter, not just frames and CRC errors).
#[test]
fn stream_strategy_covers_every_class() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let strategy = vec(arb_piece(), 0..40);
    let mut total = rs::DecoderStats::default();
    for _ in 0..200 {
        let pieces = strategy.new_tree(&mut runner).expect("tree").current();
        let mut d = CDecoder::new();
        d.push(&render(&pieces));
        let s = d.stats();
        total.frames += s.frames;
        total.empty += s.empty;
        total.oversize += s.oversize;
        total.cobs_errors += s.cobs_errors;
        total.runts += s.runts;
        total.crc_errors += s.crc_errors;
        total.version_mismatch += s.version_mismatch;
        total.unknown_type += s.unknown_type;
        total.bad_length += s.bad_length;
    }
    let all = [
        total.frames,
        total.empty,
        total.oversize,
        total.cobs_errors,
        total.runts,
        total.crc_errors,
        total.version_mismatch,
        total.unknown_type,
        total.bad_length,
    ];
    assert!(all.iter().all(|&n| n >= 10), "{total:?}");
}
