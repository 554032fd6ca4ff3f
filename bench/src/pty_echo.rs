//! The floor under the real-time round trip: the same PTY path with nothing behind it.
//!
//! A pseudo-terminal pair; on the slave side a thread that echoes every octet back (`poll(2)`
//! then `read(2)`, as the firmware's serial loop reads, SCHED_FIFO one below the loop and pinned
//! to the first core, as the rig starts the firmware process); on the master side a thread with
//! the loop's own scheduling (SCHED_FIFO, pinned to the last core, idle CPUs polling) that sends
//! one frame-sized write per period and waits until all of it is back (spinning on non-blocking
//! reads for half a period, as the loop does, then in poll(2)), however long that takes: the
//! figure is the whole distribution, not the part that was on time. No codec, no controller, no
//! rig bookkeeping: what it measures is the kernel's PTY path (each direction is handed to a
//! kernel worker that flushes it to the reader) and the machine's wake-ups, which no code in
//! the rig can go below.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Octets per echo: one sensor frame on the wire (header, payload, CRC, COBS, delimiter).
const FRAME_OCTETS: usize = wiprig_protocol::MsgType::SensorFrame.wire_len();

/// What the echo measured.
pub struct EchoTimes {
    /// Round trips (us), sorted, every one of them: a slow echo is waited for (up to
    /// [`GIVE_UP`]), and the periods it overran are skipped, not measured.
    pub rtt_us: Vec<f64>,
    /// Echoes not back within [`GIVE_UP`] (none expected; a stalled machine).
    pub lost: u64,
}

/// How long the master side waits for one echo.
const GIVE_UP: Duration = Duration::from_millis(50);

/// Opens a raw PTY pair: (master, slave), the master non-blocking.
fn open_pty() -> std::io::Result<(OwnedFd, OwnedFd)> {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two descriptors into the given ints; the name, termios and
    // winsize pointers may be null.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both descriptors were just opened and are owned by nobody else.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    // SAFETY: termios is plain data filled by tcgetattr before use; the descriptors are open.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(slave.as_raw_fd(), &mut t) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        // Raw: no echo by the line discipline, no line buffering, no CR/LF translation, 8 bit.
        libc::cfmakeraw(&mut t);
        if libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let flags = libc::fcntl(master.as_raw_fd(), libc::F_GETFL);
        if libc::fcntl(master.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok((master, slave))
}

/// The slave side: echoes until `stop`, waking at least every millisecond to look at it.
fn echo(slave: OwnedFd, stop: Arc<AtomicBool>) {
    wiprig_rig::os::fifo_and_pin(0, wiprig_rig::os::RT_PRIORITY - 1, Some(0));
    let fd = slave.as_raw_fd();
    let mut buf = [0u8; 256];
    while !stop.load(Ordering::Relaxed) {
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd for a descriptor we own.
        if unsafe { libc::poll(&mut pfd, 1, 1) } <= 0 {
            continue;
        }
        // SAFETY: reading into a stack buffer of its length from our descriptor.
        let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
        if n <= 0 {
            continue;
        }
        let mut sent = 0;
        while sent < n as usize {
            // SAFETY: writing the octets just read, from our buffer, to our descriptor.
            let w = unsafe { libc::write(fd, buf[sent..].as_ptr().cast(), n as usize - sent) };
            if w <= 0 {
                return;
            }
            sent += w as usize;
        }
    }
}

/// Echo round trips at `rate_hz` for `duration`, one frame-sized write per period.
pub fn measure(rate_hz: u32, duration: Duration) -> std::io::Result<EchoTimes> {
    let (master, slave) = open_pty()?;
    let stop = Arc::new(AtomicBool::new(false));
    let echoer = {
        let stop = stop.clone();
        std::thread::spawn(move || echo(slave, stop))
    };
    let period = Duration::from_secs_f64(1.0 / f64::from(rate_hz));
    let cpu = wiprig_rig::os::loop_cpu();
    let times = std::thread::spawn(move || {
        let claim = wiprig_rig::os::claim_realtime(cpu, true, period);
        let times = ping(master.as_raw_fd(), period, duration);
        wiprig_rig::os::release_realtime(claim);
        drop(master);
        times
    })
    .join()
    .map_err(|_| std::io::Error::other("the echo timer thread panicked"));
    stop.store(true, Ordering::Relaxed);
    let _ = echoer.join();
    times
}

/// The master side: a write per period, then non-blocking reads until the whole frame is back.
/// `duration` worth of periods, minus those a slow echo overran.
fn ping(fd: libc::c_int, period: Duration, duration: Duration) -> EchoTimes {
    let frame = [0x55u8; FRAME_OCTETS];
    let spin = wiprig_rig::realtime::spin_window(period);
    let mut rtt_us = Vec::with_capacity((duration.as_secs_f64() / period.as_secs_f64()) as usize);
    let mut lost = 0u64;
    let mut buf = [0u8; 256];
    let start = Instant::now();
    let mut deadline = start + period;
    while deadline < start + duration {
        super::realtime::sleep_then_spin(deadline, spin);
        let sent_at = Instant::now();
        // SAFETY (here and below): our descriptor, and buffers of the lengths given.
        if unsafe { libc::write(fd, frame.as_ptr().cast(), frame.len()) } != frame.len() as isize {
            lost += 1;
        } else {
            let mut got = 0usize;
            // Spin for half a period, as the loop does, then block in poll(2): a SCHED_FIFO
            // thread spinning longer keeps the kernel worker that carries the echo off this
            // core.
            let spin_until = sent_at + period / 2;
            while got < FRAME_OCTETS && sent_at.elapsed() < GIVE_UP {
                let r = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
                if r > 0 {
                    got += r as usize;
                } else if Instant::now() < spin_until {
                    std::hint::spin_loop();
                } else {
                    let mut pfd = libc::pollfd {
                        fd,
                        events: libc::POLLIN,
                        revents: 0,
                    };
                    unsafe { libc::poll(&mut pfd, 1, 1) };
                }
            }
            if got >= FRAME_OCTETS {
                rtt_us.push(sent_at.elapsed().as_secs_f64() * 1e6);
            } else {
                lost += 1;
                // Whatever comes of it later must not count towards the next echo.
                std::thread::sleep(GIVE_UP);
                while unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) } > 0 {}
            }
        }
        // The next period that has not begun yet.
        deadline += period;
        let now = Instant::now();
        while deadline <= now {
            deadline += period;
        }
    }
    rtt_us.sort_by(f64::total_cmp);
    EchoTimes { rtt_us, lost }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The echo comes back whole over a real PTY pair; every period is measured, or skipped
    /// because a slow echo overran it. (Run beside other real-time tests, an echo may stall past
    /// the give-up time; most come back.)
    #[test]
    fn echoes_come_back_over_a_real_pty() {
        let t = measure(1000, Duration::from_millis(200)).unwrap();
        assert!(
            t.rtt_us.len() >= 100,
            "{} echoes, {} lost",
            t.rtt_us.len(),
            t.lost
        );
        assert!(t.rtt_us.len() as u64 + t.lost <= 200);
        assert!(
            t.rtt_us
                .iter()
                .all(|&r| r > 0.0 && r < GIVE_UP.as_secs_f64() * 1e6)
        );
        assert!(t.rtt_us.windows(2).all(|w| w[0] <= w[1]), "sorted");
    }
}
