//! The safe state: what a panic, a hard fault and the watchdog's first timeout end in. Motors
//! to zero volts, a `Fault` frame to the rig (flushed by polling, interrupts off: nothing else
//! runs any more), then the core halts; the still-armed watchdog resets the part after its
//! next timeout, and the part comes back unlinked with its outputs off.

use crate::uart;
use core::sync::atomic::{AtomicI32, AtomicU32, Ordering};
use cortex_m_rt::{ExceptionFrame, exception};
use wiprig_protocol::{Fault, FaultCode, Frame, MAX_FRAME_LEN, Message, encode_frame};

/// `Fault.detail` with `FaultCode::Internal`: which path took the firmware down.
pub const DETAIL_PANIC: u32 = 1;
pub const DETAIL_HARD_FAULT: u32 = 2;
pub const DETAIL_WATCHDOG: u32 = 3;

/// The motor command last sent, in mV: what a board would hold in its PWM compare registers.
/// This board drives no motors (the rig applies the reply frames' voltage), but the safe state
/// still clears it first, as the real port must.
pub static MOTOR_MV: AtomicI32 = AtomicI32::new(0);

/// The last rig sequence number the loop decoded; the fault frame carries it, as the
/// session's own faults do.
pub static LAST_RIG_SEQ: AtomicU32 = AtomicU32::new(0);

pub fn safe_state(detail: u32) -> ! {
    cortex_m::interrupt::disable();
    MOTOR_MV.store(0, Ordering::SeqCst);
    let frame = Frame::new(
        LAST_RIG_SEQ.load(Ordering::Relaxed),
        Message::Fault(Fault {
            code: FaultCode::Internal,
            detail,
        }),
    );
    // A leading delimiter ends whatever frame the loop was queueing when it stopped, so the
    // rig's decoder drops that one and reads the fault whole.
    let mut wire = [0u8; MAX_FRAME_LEN + 1];
    let n = encode_frame(&frame, &mut wire[1..]).unwrap_or(0);
    uart::flush_blocking(&wire[..=n]);
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    safe_state(DETAIL_PANIC)
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    safe_state(DETAIL_HARD_FAULT)
}
