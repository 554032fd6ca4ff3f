//! The time base: SysTick on the core clock, interrupting every millisecond. `now_us` combines
//! the millisecond count with the counter inside the current millisecond, so the session's
//! watchdog and heartbeats see microseconds, as the host build's `Instant` gives them.

use crate::board::SYSCLK_HZ;
use core::cell::Cell;
use cortex_m::interrupt::Mutex;
use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;

const TICKS_PER_US: u32 = SYSCLK_HZ / 1_000_000;
const RELOAD: u32 = 1000 * TICKS_PER_US - 1;

/// Milliseconds since `start`. u64 so it never wraps (a u32 would after 49 days); updated
/// under a critical section because Cortex-M3 has no 64-bit atomics.
static MS: Mutex<Cell<u64>> = Mutex::new(Cell::new(0));

/// Starts SysTick: 1 kHz interrupt from the core clock.
pub fn start(syst: &mut SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
}

fn ms() -> u64 {
    cortex_m::interrupt::free(|cs| MS.borrow(cs).get())
}

/// Microseconds since `start`. Reads the millisecond count on both sides of the counter and
/// retries when the tick interrupt ran in between, so a wrap is never counted twice or missed.
pub fn now_us() -> u64 {
    loop {
        let a = ms();
        let left = SYST::get_current();
        if ms() == a {
            return a * 1000 + u64::from((RELOAD - left) / TICKS_PER_US);
        }
    }
}

/// The SysTick exception: one more millisecond.
pub fn tick() {
    cortex_m::interrupt::free(|cs| {
        let ms = MS.borrow(cs);
        ms.set(ms.get() + 1);
    });
}
