//! The LM3S6965 hardware watchdog (QEMU models it: `luminary-watchdog`). The first timeout
//! raises its interrupt, which takes the firmware to its safe state ([`crate::fault`]); if
//! nothing feeds it after that either (a halted core, interrupts off), the second timeout
//! resets the part, which comes back unlinked with its outputs off. The main loop feeds it on
//! every pass; it wakes at least every SysTick millisecond, so only a hung loop lets it expire.

use crate::board::{RCGC0, Reg, SYSCLK_HZ};
use cortex_m::peripheral::NVIC;

const WDT: usize = 0x4000_0000;
const LOAD: Reg = Reg(WDT);
const CTL: Reg = Reg(WDT + 0x008);
const ICR: Reg = Reg(WDT + 0x00C);
const LOCK: Reg = Reg(WDT + 0xC00);
const UNLOCK_KEY: u32 = 0x1ACC_E551;

/// The watchdog's interrupt number.
pub const IRQ: u16 = 18;

/// A hung loop is caught within this long. A pass of the loop takes microseconds, so a board
/// would use a few milliseconds; under QEMU the guest's clock is the host's, and a QEMU process
/// the host kernel leaves unscheduled for a while (two busy cores are enough) comes back to find
/// every timer expired at once, the watchdog's included: 50 ms tripped it in a lockstep run.
/// A second is far beyond any such stall seen (on two cores shared by four QEMUs and their rigs)
/// and still ends a hung loop long before the rig's link-loss detection does.
pub const TIMEOUT_MS: u32 = 1000;

#[derive(Clone, Copy)]
struct Irq;

// SAFETY: 18 is the watchdog's interrupt on this part.
unsafe impl cortex_m::interrupt::InterruptNumber for Irq {
    fn number(self) -> u16 {
        IRQ
    }
}

/// Starts the watchdog with interrupt and reset enabled, and locks its registers so a stray
/// write cannot stop it.
pub fn start() {
    RCGC0.modify(|v| v | (1 << 3));
    LOAD.write(TIMEOUT_MS * (SYSCLK_HZ / 1000));
    CTL.write(0b11); // INTEN (starts the counter), RESEN
    LOCK.write(0); // any value but the key locks
    // SAFETY: its handler only enters the fault path.
    unsafe { NVIC::unmask(Irq) };
}

/// Reloads the counter (clearing the interrupt reloads it).
pub fn feed() {
    LOCK.write(UNLOCK_KEY);
    ICR.write(1);
    LOCK.write(0);
}

/// The watchdog's first timeout: the main loop has not run for [`TIMEOUT_MS`].
pub extern "C" fn isr() {
    crate::fault::safe_state(crate::fault::DETAIL_WATCHDOG)
}
