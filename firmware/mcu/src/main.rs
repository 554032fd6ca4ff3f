//! The DUT image: the session on UART0. Octets arrive by interrupt, the loop decodes them and
//! runs the session (the same `wiprig_firmware::session` as the host build, and so the same
//! controller and Configure handling), queues the replies for the TX interrupt, runs the
//! session's housekeeping every millisecond, feeds the watchdog, and sleeps (`wfi`) whenever
//! there is nothing to do.

#![no_std]
#![no_main]

use core::sync::atomic::Ordering;
use cortex_m_rt::{entry, exception};
use wiprig_firmware::session::Session;
use wiprig_mcu::fault::{LAST_RIG_SEQ, MOTOR_MV};
use wiprig_mcu::firmware::{SPEC, TableGains};
use wiprig_mcu::{board, clock, uart, watchdog};
use wiprig_protocol::{Decoder, Frame, MAX_FRAME_LEN, Message, encode_frame};

/// Housekeeping period (the session's watchdog and heartbeat resolution), as on the host.
const POLL_PERIOD_US: u64 = 1000;

fn send(frame: Frame) {
    if let Message::ActuatorFrame(a) = &frame.message {
        MOTOR_MV.store(i32::from(a.motor_left_mv), Ordering::Relaxed);
    }
    let mut wire = [0u8; MAX_FRAME_LEN];
    // Every message the session builds fits MAX_FRAME_LEN; a failure would be a bug here.
    let n = encode_frame(&frame, &mut wire).expect("a session frame encodes");
    uart::write_all(&wire[..n]);
}

#[entry]
fn main() -> ! {
    board::init_clock();
    let mut core = cortex_m::Peripherals::take().expect("first and only take");
    clock::start(&mut core.SYST);
    uart::init();
    watchdog::start();
    let mut session = Session::new(SPEC, TableGains);
    let mut decoder: Decoder = Decoder::new();
    let mut chunk = [0u8; 64];
    let mut next_poll = 0u64;
    loop {
        watchdog::feed();
        let n = uart::read(&mut chunk);
        if n > 0 {
            let now = clock::now_us();
            decoder.push(&chunk[..n], |frame| {
                LAST_RIG_SEQ.store(frame.seq, Ordering::Relaxed);
                session.on_frame(&frame, now, &mut send);
            });
        }
        let now = clock::now_us();
        if now >= next_poll {
            next_poll = now + POLL_PERIOD_US;
            session.poll(now, &mut send);
        }
        if n == 0 {
            // Asleep until the next interrupt (an octet, the millisecond tick). Checked with
            // interrupts masked: an octet landing between the check and `wfi` still wakes it.
            cortex_m::interrupt::free(|_| {
                if uart::rx_is_empty() {
                    cortex_m::asm::wfi();
                }
            });
        }
    }
}

#[exception]
fn SysTick() {
    clock::tick();
}
