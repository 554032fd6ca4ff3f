//! UART0 (a PL011 with Stellaris ID registers), interrupt driven: the RX interrupt empties the
//! hardware FIFO into a ring the main loop drains; the main loop queues octets in a TX ring
//! and the TX interrupt refills the hardware FIFO from it. The loop never polls a status flag
//! (only the fault path does, with interrupts off).

use crate::board::{RCGC1, RCGC2, Reg, SYSCLK_HZ};
use crate::ring::Ring;
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::NVIC;

const UART0: usize = 0x4000_C000;
const DR: Reg = Reg(UART0);
const FR: Reg = Reg(UART0 + 0x018);
const IBRD: Reg = Reg(UART0 + 0x024);
const FBRD: Reg = Reg(UART0 + 0x028);
const LCRH: Reg = Reg(UART0 + 0x02C);
const CTL: Reg = Reg(UART0 + 0x030);
const IFLS: Reg = Reg(UART0 + 0x034);
const IM: Reg = Reg(UART0 + 0x038);
const MIS: Reg = Reg(UART0 + 0x040);
const ICR: Reg = Reg(UART0 + 0x044);

const FR_RXFE: u32 = 1 << 4;
const FR_TXFF: u32 = 1 << 5;
const FR_BUSY: u32 = 1 << 3;
const INT_RX: u32 = 1 << 4;
const INT_TX: u32 = 1 << 5;
const INT_RT: u32 = 1 << 6;
/// DR bits 8..11: framing, parity, break, overrun errors of the octet read with them.
const DR_ERRORS: u32 = 0xF00;

const GPIOA: usize = 0x4000_4000;
const GPIOA_AFSEL: Reg = Reg(GPIOA + 0x420);
const GPIOA_DEN: Reg = Reg(GPIOA + 0x51C);

/// UART0's interrupt number (the vector table's entry 16 + 5).
pub const IRQ: u16 = 5;

/// The rig's default serial rate; QEMU does not pace octets, a board would.
pub const BAUD: u32 = 460_800;

/// 512 octets are a dozen sensor frames: the loop drains the ring every wake-up, far more
/// often than that fills at any rate the rig runs.
static RX: Ring<512> = Ring::new();
/// Room for several replies queued back to back (a fault, a heartbeat and an actuator frame).
static TX: Ring<1024> = Ring::new();

/// Octets lost because the RX ring was full, and octets the UART flagged (framing, parity,
/// break, overrun): the decoder sees both as CRC or COBS errors and resynchronises.
pub static RX_DROPPED: AtomicU32 = AtomicU32::new(0);
pub static RX_LINE_ERRORS: AtomicU32 = AtomicU32::new(0);

#[derive(Clone, Copy)]
struct Irq;

// SAFETY: 5 is UART0's interrupt on this part.
unsafe impl cortex_m::interrupt::InterruptNumber for Irq {
    fn number(self) -> u16 {
        IRQ
    }
}

/// Powers and configures UART0 at [`BAUD`], 8N1 with FIFOs, and unmasks its interrupt.
pub fn init() {
    RCGC1.modify(|v| v | 1); // UART0
    RCGC2.modify(|v| v | 1); // GPIOA: PA0/PA1 are U0Rx/U0Tx
    GPIOA_AFSEL.modify(|v| v | 0b11);
    GPIOA_DEN.modify(|v| v | 0b11);
    CTL.write(0);
    // Divisor SYSCLK / (16 baud) in 16.6 fixed point, rounded.
    let div64 = (u64::from(SYSCLK_HZ) * 4 + u64::from(BAUD) / 2) / u64::from(BAUD);
    IBRD.write((div64 >> 6) as u32);
    FBRD.write((div64 & 0x3F) as u32);
    LCRH.write((0b11 << 5) | (1 << 4)); // 8 bits, FIFOs on
    // RX interrupt at 1/2 full (RXIFLSEL = 2), TX at 1/8 full (TXIFLSEL = 0); the receive
    // timeout (RT) hands over a short frame's tail that stays below the RX level.
    const RX_HALF: u32 = 0b010 << 3;
    const TX_EIGHTH: u32 = 0b000;
    IFLS.write(RX_HALF | TX_EIGHTH);
    ICR.write(0x7FF);
    IM.write(INT_RX | INT_RT);
    CTL.write(1 | (1 << 8) | (1 << 9)); // UARTEN, TXE, RXE
    // SAFETY: the handler only touches the rings and UART0, which this module owns.
    unsafe { NVIC::unmask(Irq) };
}

/// Moves up to `out.len()` received octets out of the RX ring.
pub fn read(out: &mut [u8]) -> usize {
    let mut n = 0;
    while n < out.len() {
        match RX.pop() {
            Some(b) => {
                out[n] = b;
                n += 1;
            }
            None => break,
        }
    }
    n
}

pub fn rx_is_empty() -> bool {
    RX.is_empty()
}

/// Queues `bytes` for sending. Waits (asleep) while the TX ring lacks room, which only a line
/// slower than the loop's replies can cause: the TX interrupt drains it meanwhile.
pub fn write_all(bytes: &[u8]) {
    for &b in bytes {
        while !TX.push(b) {
            kick();
            cortex_m::interrupt::free(|_| {
                if TX.free() == 0 {
                    cortex_m::asm::wfi();
                }
            });
        }
    }
    kick();
}

/// Starts (or keeps) the transmitter: unmasks the TX interrupt and pends the UART interrupt
/// so the handler fills the hardware FIFO now. A PL011 raises TX only on crossing its FIFO
/// level, so an idle transmitter needs this first push.
fn kick() {
    cortex_m::interrupt::free(|_| IM.modify(|v| v | INT_TX));
    NVIC::pend(Irq);
}

/// The UART0 interrupt: RX FIFO into the RX ring, TX ring into the TX FIFO.
pub extern "C" fn isr() {
    let mis = MIS.read();
    ICR.write(mis & (INT_RX | INT_RT | INT_TX));
    while FR.read() & FR_RXFE == 0 {
        let d = DR.read();
        if d & DR_ERRORS != 0 {
            RX_LINE_ERRORS.fetch_add(1, Ordering::Relaxed);
        }
        if !RX.push(d as u8) {
            RX_DROPPED.fetch_add(1, Ordering::Relaxed);
        }
    }
    while FR.read() & FR_TXFF == 0 {
        match TX.pop() {
            Some(b) => DR.write(u32::from(b)),
            None => {
                // Nothing left: no TX interrupts until the next `kick`.
                IM.modify(|v| v & !INT_TX);
                break;
            }
        }
    }
}

/// For the fault path, with interrupts off: sends what the TX ring holds, then `bytes`, by
/// polling the FIFO, and waits until the last octet has left.
pub fn flush_blocking(bytes: &[u8]) {
    let put = |b: u8| {
        while FR.read() & FR_TXFF != 0 {}
        DR.write(u32::from(b));
    };
    while let Some(b) = TX.pop() {
        put(b);
    }
    for &b in bytes {
        put(b);
    }
    while FR.read() & FR_BUSY != 0 {}
}
