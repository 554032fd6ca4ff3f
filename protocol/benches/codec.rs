//! Encode and decode cost of the two control-loop frames, which the loop pays
//! every cycle on both sides (target: < 100 ns each on the rig's host).
//!
//! `cargo bench -p wiprig-protocol --bench codec -- --quick`

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use wiprig_protocol::{
    ActuatorFrame, Decoder, MAX_FRAME_LEN, Message, SensorFrame, StatusFlags, decode_frame, encode,
};

fn sensor() -> Message {
    Message::SensorFrame(SensorFrame {
        encoder_left: 123_456,
        encoder_right: -654_321,
        gyro: -1_500,
        accel_x: -2_840,
        accel_z: 16_135,
        rig_tick_us: 10_000,
    })
}

fn actuator() -> Message {
    Message::ActuatorFrame(ActuatorFrame {
        motor_left_mv: 12_000,
        motor_right_mv: 11_950,
        fd_hat_mn: -50_000,
        theta_hat_urad: 261_799,
        phi_ref_urad: -10_000_000,
        status: StatusFlags::RUNNING | StatusFlags::HFMC_ACTIVE,
    })
}

fn bench_message(c: &mut Criterion, name: &str, msg: Message) {
    let mut wire = [0u8; MAX_FRAME_LEN];
    let n = encode(&msg, 42, &mut wire).unwrap();
    let mut group = c.benchmark_group(name);
    group.bench_function("encode", |b| {
        let mut out = [0u8; MAX_FRAME_LEN];
        b.iter(|| encode(black_box(&msg), black_box(42), &mut out).unwrap())
    });
    group.bench_function("decode_frame", |b| {
        b.iter(|| decode_frame(black_box(&wire[..n])).unwrap())
    });
    group.bench_function("decoder_push", |b| {
        let mut d: Decoder = Decoder::new();
        b.iter(|| {
            let mut seq = 0;
            d.push(black_box(&wire[..n]), |f| seq = f.seq);
            seq
        })
    });
    group.bench_function("encode_then_decode", |b| {
        let mut out = [0u8; MAX_FRAME_LEN];
        let mut d: Decoder = Decoder::new();
        b.iter(|| {
            let n = encode(black_box(&msg), black_box(42), &mut out).unwrap();
            let mut seq = 0;
            d.push(&out[..n], |f| seq = f.seq);
            seq
        })
    });
    group.finish();
}

fn codec(c: &mut Criterion) {
    bench_message(c, "sensor_frame", sensor());
    bench_message(c, "actuator_frame", actuator());
}

criterion_group!(benches, codec);
criterion_main!(benches);
