//! Cycle cost of the controller on the Cortex-M3: run under QEMU with `-icount shift=0`
//! (every instruction takes 1 ns of virtual time), it times the controller step, and the whole
//! per-period path (decode a sensor frame, run the session, encode the reply), with SysTick,
//! and prints instructions per step over semihosting:
//!
//!     qemu-system-arm -M lm3s6965evb -nographic -monitor none -icount shift=0 \
//!       -semihosting-config enable=on,target=native \
//!       -kernel firmware/mcu/target/thumbv7m-none-eabi/release/wiprig-mcu-cycles
//!
//! SysTick ticks at the core clock, so one tick is several instructions; the ratio is measured
//! first with a loop of known length instead of assumed from QEMU's clock model. QEMU counts
//! instructions, not cycles: a real M3 adds flash wait states, and the soft-float routines'
//! multi-cycle multiplies and branches cost more cycles than instructions.
//!
//! The inputs are a synthetic closed-loop-like trajectory (tilt, wheel angle and their rates
//! as a balancing robot shows them, never zero: soft-float has fast paths for zeros), past
//! the gyro-bias calibration.

#![no_std]
#![no_main]

use core::arch::asm;
use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use wiprig_firmware::controller::{Controller, ControllerConfig, RawSample, SensingConfig};
use wiprig_firmware::session::{GainSchedule, Session};
use wiprig_mcu::board;
use wiprig_mcu::firmware::{SPEC, TableGains};
use wiprig_protocol::{
    Command, CommandKind, Decoder, Frame, Hello, MAX_FRAME_LEN, Message, PROTOCOL_VERSION,
    SensorFrame, encode_frame,
};

const RATE_HZ: u32 = 1000;
const COUNTS_PER_REV: u32 = 4 * 1024 * 14;
const GYRO_NRAD_PER_LSB: u32 = 1_000_000;
const ACCEL_NM_PER_LSB: u32 = 9_810_000;
const WARMUP: u32 = 1000;
const MEASURED: u32 = 2000;

/// SysTick as a free-running 24-bit down-counter (no interrupt).
fn start_counter(syst: &mut SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();
}

fn ticks_between(start: u32, end: u32) -> u32 {
    start.wrapping_sub(end) & 0x00FF_FFFF
}

/// Runs `2 * n` instructions (a `subs`/`bne` pair per iteration) plus the few around them.
#[inline(never)]
fn known_loop(n: u32) {
    // SAFETY: touches only the register it is given.
    unsafe {
        asm!("1:", "subs {0}, #1", "bne 1b", inout(reg) n => _, options(nomem, nostack));
    }
}

fn sample(k: u32) -> RawSample {
    let t = f64::from(k) / f64::from(RATE_HZ);
    let two_pi = 2.0 * core::f64::consts::PI;
    let theta = 0.05 * libm::sin(two_pi * 0.5 * t) + 0.003;
    let theta_dot = 0.05 * two_pi * 0.5 * libm::cos(two_pi * 0.5 * t);
    let phi = 0.8 * libm::sin(two_pi * 0.3 * t) + 0.2 * t;
    let counts = (phi - theta) / two_pi * f64::from(COUNTS_PER_REV);
    let g = 9.81 / (f64::from(ACCEL_NM_PER_LSB) / 1e9);
    RawSample {
        encoder_left: counts as i32,
        encoder_right: counts as i32 + (k % 3) as i32 - 1,
        gyro: (theta_dot / (f64::from(GYRO_NRAD_PER_LSB) / 1e9)) as i16 + 7,
        accel_x: (g * libm::sin(theta)) as i16 + (k % 5) as i16 - 2,
        accel_z: (g * libm::cos(theta)) as i16,
    }
}

struct Stats {
    sum: u64,
    min: u32,
    max: u32,
}

impl Stats {
    fn new() -> Self {
        Self {
            sum: 0,
            min: u32::MAX,
            max: 0,
        }
    }
    fn add(&mut self, ticks: u32) {
        self.sum += u64::from(ticks);
        self.min = self.min.min(ticks);
        self.max = self.max.max(ticks);
    }
}

#[entry]
fn main() -> ! {
    board::init_clock();
    let mut core = cortex_m::Peripherals::take().expect("first and only take");
    start_counter(&mut core.SYST);

    // Instructions per SysTick tick, and what reading the counter twice costs.
    const LOOP: u32 = 500_000;
    let a = SYST::get_current();
    known_loop(LOOP);
    let b = SYST::get_current();
    let per_tick = f64::from(2 * LOOP) / f64::from(ticks_between(a, b));
    let mut overhead = u32::MAX;
    for _ in 0..16 {
        let a = SYST::get_current();
        let b = SYST::get_current();
        overhead = overhead.min(ticks_between(a, b));
    }
    let instructions = |ticks: f64| (ticks - f64::from(overhead)) * per_tick;

    // The controller as the session builds it after Hello (session.rs controller_config).
    let dt = 1.0 / f64::from(RATE_HZ);
    let config = ControllerConfig {
        sample_rate_hz: f64::from(RATE_HZ),
        k: TableGains.gains_for_rate(RATE_HZ).expect("1 kHz gains"),
        v_max: SPEC.v_max,
        push_height_m: SPEC.push_height_m,
        sensing: SensingConfig {
            counts_per_wheel_rev: f64::from(COUNTS_PER_REV),
            gyro_rad_s_per_lsb: f64::from(GYRO_NRAD_PER_LSB) / 1e9,
            accel_m_s2_per_lsb: f64::from(ACCEL_NM_PER_LSB) / 1e9,
            ..SPEC.sensing
        },
        observer: SPEC.observers[SPEC.defaults.observer.index()]
            .coefficients(SPEC.defaults.observer_pole, dt),
        hfmc: SPEC.defaults.hfmc,
    };
    let mut controller = Controller::new(config);
    let mut step = Stats::new();
    for k in 0..WARMUP + MEASURED {
        let raw = sample(k);
        let a = SYST::get_current();
        let out = controller.step(&raw);
        let b = SYST::get_current();
        core::hint::black_box(out);
        if k >= WARMUP {
            step.add(ticks_between(a, b));
        }
    }

    // The whole period: the sensor frame's octets through the decoder, the session (which
    // steps its own controller) and the reply's encoding.
    let mut session = Session::new(SPEC, TableGains);
    let mut decoder: Decoder = Decoder::new();
    let mut reply = [0u8; MAX_FRAME_LEN];
    let mut replied = 0usize;
    let mut feed = |session: &mut Session<TableGains>, seq: u32, message: Message, now: u64| {
        let mut wire = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(&Frame::new(seq, message), &mut wire).expect("encodes");
        let a = SYST::get_current();
        decoder.push(&wire[..n], |frame| {
            session.on_frame(&frame, now, &mut |r| {
                replied = encode_frame(&r, &mut reply).unwrap_or(0);
            });
        });
        let b = SYST::get_current();
        ticks_between(a, b)
    };
    let hello = Hello {
        protocol_version: PROTOCOL_VERSION,
        sample_rate_hz: RATE_HZ,
        encoder_counts_per_rev: COUNTS_PER_REV,
        gyro_nrad_s_per_lsb: GYRO_NRAD_PER_LSB,
        accel_nm_s2_per_lsb: ACCEL_NM_PER_LSB,
    };
    feed(&mut session, 1, Message::Hello(hello), 0);
    let start = Command {
        kind: CommandKind::Start,
        watchdog_ms: 0,
    };
    feed(&mut session, 2, Message::Command(start), 0);
    let mut period = Stats::new();
    for k in 0..WARMUP + MEASURED {
        let raw = sample(k);
        let sensors = SensorFrame {
            encoder_left: raw.encoder_left,
            encoder_right: raw.encoder_right,
            gyro: raw.gyro,
            accel_x: raw.accel_x,
            accel_z: raw.accel_z,
            ..SensorFrame::default()
        };
        let now = u64::from(k) * 1000;
        let ticks = feed(&mut session, 3 + k, Message::SensorFrame(sensors), now);
        if k >= WARMUP {
            period.add(ticks);
        }
    }

    let n = f64::from(MEASURED);
    hprintln!(
        "wiprig-mcu-cycles: {} instructions per SysTick tick (measured), {} ticks overhead",
        per_tick,
        overhead
    );
    hprintln!(
        "controller step: mean {} min {} max {} instructions ({} steps at {} Hz)",
        instructions(step.sum as f64 / n) as u32,
        instructions(f64::from(step.min)) as u32,
        instructions(f64::from(step.max)) as u32,
        MEASURED,
        RATE_HZ
    );
    hprintln!(
        "sensor frame -> reply (decode, session, encode): mean {} min {} max {} instructions; reply {} octets",
        instructions(period.sum as f64 / n) as u32,
        instructions(f64::from(period.min)) as u32,
        instructions(f64::from(period.max)) as u32,
        replied
    );
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}
