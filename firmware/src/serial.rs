//! The firmware on a serial port: bytes in, frames through the session, bytes out. Used by the
//! `wiprig-firmware` binary on a real UART or a pseudo-terminal, and by tests on a PTY pair;
//! generic over the byte stream so any duplex transport works.

use crate::session::{GainSchedule, Session};
use std::time::{Duration, Instant};
use wiprig_protocol::{Decoder, DecoderStats, Frame, MAX_FRAME_LEN, encode_frame};

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndReason {
    /// The peer closed the port (EOF, or EIO on a PTY whose other side is gone).
    PortClosed,
    /// The stop flag was raised (e.g. Ctrl-C).
    Shutdown,
}

/// What a serial session did, for the exit message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SerialSummary {
    pub end: EndReason,
    pub frames_in: u64,
    pub frames_out: u64,
    pub decoder: DecoderStats,
}

/// Housekeeping period (watchdog and heartbeat resolution).
const POLL_PERIOD: Duration = Duration::from_millis(1);

/// `EIO` on Linux: how a PTY reports that its other side was closed.
const EIO: i32 = 5;

/// Runs `session` on `port` until the port closes or `stop` is set (checked at least every
/// poll period). Blocking reads on a port whose reads time out after [`POLL_PERIOD`]
/// (`serialport`'s `TTYPort`: a `poll(2)` then a `read(2)`), so a frame is answered as soon as
/// the kernel hands it over, not when an async runtime's timer wheel and reactor next turn (on a
/// PTY that cost the round trip up to a millisecond).
pub fn run<P, G>(
    port: &mut P,
    session: &mut Session<G>,
    stop: &std::sync::atomic::AtomicBool,
) -> std::io::Result<SerialSummary>
where
    P: std::io::Read + std::io::Write,
    G: GainSchedule,
{
    use std::io::ErrorKind;
    use std::sync::atomic::Ordering;
    let epoch = Instant::now();
    let now_us = || epoch.elapsed().as_micros() as u64;
    let mut decoder: Decoder = Decoder::new();
    let mut rx = [0u8; 512];
    let mut tx: Vec<u8> = Vec::with_capacity(4 * MAX_FRAME_LEN);
    let (mut frames_in, mut frames_out) = (0u64, 0u64);
    let mut next_poll = Instant::now() + POLL_PERIOD;
    let mut queue = |tx: &mut Vec<u8>, frame: Frame| {
        let mut wire = [0u8; MAX_FRAME_LEN];
        if let Ok(n) = encode_frame(&frame, &mut wire) {
            tx.extend_from_slice(&wire[..n]);
            frames_out += 1;
        }
    };
    let end = loop {
        if stop.load(Ordering::Relaxed) {
            break EndReason::Shutdown;
        }
        match port.read(&mut rx) {
            Ok(0) => break EndReason::PortClosed,
            Ok(n) => {
                let now = now_us();
                decoder.push(&rx[..n], |frame| {
                    frames_in += 1;
                    session.on_frame(&frame, now, &mut |reply| queue(&mut tx, reply));
                });
            }
            Err(e) if closed(&e) => break EndReason::PortClosed,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::Interrupted | ErrorKind::WouldBlock
                ) => {}
            Err(e) => return Err(e),
        }
        if !tx.is_empty() {
            match port.write_all(&tx) {
                Ok(()) => {}
                Err(e) if closed(&e) => break EndReason::PortClosed,
                Err(e) => return Err(e),
            }
            tx.clear();
        }
        // Housekeeping (watchdog, heartbeat) at the poll period, however busy the port is.
        let now = Instant::now();
        if now >= next_poll {
            next_poll = now + POLL_PERIOD;
            session.poll(now_us(), &mut |reply| queue(&mut tx, reply));
            if !tx.is_empty() {
                match port.write_all(&tx) {
                    Ok(()) => {}
                    Err(e) if closed(&e) => break EndReason::PortClosed,
                    Err(e) => return Err(e),
                }
                tx.clear();
            }
        }
    };
    Ok(SerialSummary {
        end,
        frames_in,
        frames_out,
        decoder: *decoder.stats(),
    })
}

/// How a port reports that its other side is gone: EIO on a PTY master closed, a broken pipe.
fn closed(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(EIO) || e.kind() == std::io::ErrorKind::BrokenPipe
}
