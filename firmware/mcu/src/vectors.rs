//! The device part of the vector table (cortex-m-rt's `device` feature expects it from the
//! application or a PAC). Only two interrupts are used; every other line goes to cortex-m-rt's
//! default handler, so no entry is ever a reserved zero.

use crate::{uart, watchdog};

type Handler = unsafe extern "C" fn();

unsafe extern "C" {
    fn DefaultHandler();
}

/// Interrupt lines of the LM3S6965 (0 = GPIO port A ... 43 = hibernation module).
const LINES: usize = 44;

#[unsafe(link_section = ".vector_table.interrupts")]
#[unsafe(no_mangle)]
pub static __INTERRUPTS: [Handler; LINES] = {
    let mut v: [Handler; LINES] = [DefaultHandler; LINES];
    v[uart::IRQ as usize] = uart::isr;
    v[watchdog::IRQ as usize] = watchdog::isr;
    v
};
