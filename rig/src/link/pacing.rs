//! The pty link at a UART's pace, for real-time runs with a `line` (see `crate::line`).
//!
//! A PTY moves a frame in a few microseconds; a real UART at 446429 baud takes 0.63 ms for a
//! 28-octet frame each way, so the round trip the real-time loop sees over a bare PTY is tens of
//! times shorter than the one the robot's controller would live with. [`Pacer`] puts that time
//! back, in wall-clock time, between the rig and the firmware process:
//!
//! - rig -> DUT: a TX thread lets each octet out no earlier than a UART would have finished
//!   shifting it, and frames queue behind each other on a busy line. What matters most is the
//!   delimiter: the firmware acts on the 0x00 that ends a frame and on nothing before it, so
//!   that octet alone is timed closely (a sleep to just before its time, then a spin); the
//!   others only have to be no early.
//! - DUT -> rig: an RX thread stamps the firmware's octets as they come and holds each one back
//!   until the DUT's line would have carried it. The firmware on the host answers within tens
//!   of microseconds where the DSP takes its control step, so a reply may start no earlier than
//!   the sensor frame's delivery plus `dut_compute_us`: a floor, not an added delay, so that a
//!   firmware slower than the modelled DSP still shows its own, real, lateness.
//!
//! The link's reader then takes only octets whose time has come, and decodes them as it would
//! have read them from the port.

use super::LinkError;
use crate::line::LineSpec;
use std::collections::VecDeque;
use std::io::ErrorKind;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use wiprig_protocol::MAX_FRAME_LEN;

/// How long before a delimiter's time the TX thread stops sleeping and spins: about the
/// oversleep of a SCHED_FIFO sleep with no timer slack (a few to ~20 us here), so the
/// delimiter goes out within a few microseconds of its time (10, 20 and 40 us gave the same
/// round trips to a microsecond). Short, because the thread shares
/// the first core with the RX thread and the firmware process at the same SCHED_FIFO
/// priority: at 5 kHz a 150 us spin per frame left them too little of it, the firmware's
/// writes timed out and it quit.
const SPIN: Duration = Duration::from_micros(20);
/// The longest sleep between writes of a frame's earlier octets: they need not go out one by
/// one (nothing acts on them), only never early, so they go in a few batches per frame.
const TX_SLICE: Duration = Duration::from_micros(200);
/// How long the RX thread blocks in `poll` before it looks whether the link is being dropped.
const POLL_MS: libc::c_int = 20;
/// How long a write that would block waits before it tries again.
const WRITE_RETRY: Duration = Duration::from_micros(5);
/// Rig frames waiting for the line. A loop within its line budget never has more than one or
/// two; beyond this the line cannot carry the rate, and further frames are dropped (and
/// counted) rather than queued without bound.
const TX_QUEUE: usize = 64;
/// DUT octets received and not yet taken by the rig: 0.37 s of a saturated line at 446429
/// baud. Beyond this the oldest are dropped (and counted): memory stays bounded if the rig
/// stops reading, and the decoder sees the gap as a damaged frame.
const RX_QUEUE: usize = 16 * 1024;
/// Delivery instants kept for the compute floor: a reply looks up the newest one before it.
const DELIVERED_KEPT: usize = 16;

/// Why the port is gone, kept as plain data so every later call can report it again.
#[derive(Debug, Clone, Copy)]
enum Gone {
    Eof,
    Os(i32),
}

impl Gone {
    fn of(e: &std::io::Error) -> Self {
        Gone::Os(e.raw_os_error().unwrap_or(libc::EIO))
    }

    /// The same words the unpaced path uses for the same failure.
    fn error(self) -> LinkError {
        match self {
            Gone::Eof => LinkError::Lost("the DUT closed the port".into()),
            Gone::Os(code) => super::pty::closed_or_io(std::io::Error::from_raw_os_error(code)),
        }
    }
}

/// A rig frame as handed over: a fixed buffer, so sending allocates nothing on the real-time
/// loop's thread.
struct TxFrame {
    handed: Instant,
    len: usize,
    octets: [u8; MAX_FRAME_LEN],
}

#[derive(Default)]
struct TxQueue {
    frames: VecDeque<TxFrame>,
    dropped: u64,
}

#[derive(Default)]
struct RxQueue {
    /// DUT octets with the instant each may be taken; the instants never decrease.
    octets: VecDeque<(Instant, u8)>,
    dropped: u64,
    /// Set by whichever thread first finds the port gone.
    gone: Option<Gone>,
}

#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    tx: Mutex<TxQueue>,
    tx_ready: Condvar,
    rx: Mutex<RxQueue>,
    rx_ready: Condvar,
    /// When the TX thread delivered the last few frames' delimiters, oldest first.
    delivered: Mutex<VecDeque<Instant>>,
}

/// A poisoned lock only means a pacer thread panicked mid-update; the queues stay usable, and
/// the link must keep answering (with an error if need be) rather than panic in turn.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Shared {
    fn lose(&self, gone: Gone) {
        let mut rx = lock(&self.rx);
        rx.gone.get_or_insert(gone);
        drop(rx);
        self.rx_ready.notify_all();
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
}

/// The line's timing, as the threads use it.
#[derive(Debug, Clone, Copy)]
struct Timing {
    octet: Duration,
    compute: Duration,
}

impl Timing {
    fn of(line: &LineSpec) -> Self {
        Self {
            octet: Duration::from_secs_f64(line.octet_s()),
            compute: Duration::from_secs_f64(line.dut_compute_s()),
        }
    }

    fn octets(&self, k: usize) -> Duration {
        self.octet
            .saturating_mul(u32::try_from(k).unwrap_or(u32::MAX))
    }
}

/// Paces a PTY master: owns a TX and an RX thread, each on its own duplicate of the port's
/// descriptor, both stopped and joined on drop.
pub(super) struct Pacer {
    line: LineSpec,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

fn dup(fd: RawFd) -> Result<OwnedFd, LinkError> {
    // SAFETY: dup has no memory arguments; a bad descriptor only makes it fail.
    let copy = unsafe { libc::dup(fd) };
    if copy < 0 {
        return Err(LinkError::Open(format!(
            "cannot duplicate the port for pacing: {}",
            std::io::Error::last_os_error()
        )));
    }
    // SAFETY: `copy` is a descriptor dup just opened, owned by nobody else.
    Ok(unsafe { OwnedFd::from_raw_fd(copy) })
}

/// What a pacer thread asks of the OS: SCHED_FIFO below the rig's loop (like a firmware process
/// the rig starts), off the loop's core, and no timer slack, so its sleeps end when asked.
/// Refusals leave it an ordinary thread.
///
/// Off the loop's core: the thread is started from the loop's own thread, pinned to that core,
/// and inherits the pin (`os::loop_cpu` on it sees one CPU, so it cannot be asked). It takes
/// the process's main thread's CPUs instead, which during the run are every core but the loop's
/// (`isolation`). Left on the loop's core, a SCHED_FIFO pacer waiting out a full port starved
/// the loop's thread once that had dropped its own priority at the run's end.
fn raise_thread() {
    let _ = crate::os::fifo_and_pin(0, crate::os::RT_PRIORITY - 1, None);
    // SAFETY: getpid, and sched_{get,set}affinity on a cpu_set_t the kernel fills; prctl on the
    // calling thread with a plain integer argument.
    unsafe {
        let mut main: libc::cpu_set_t = std::mem::zeroed();
        let size = std::mem::size_of::<libc::cpu_set_t>();
        if libc::sched_getaffinity(libc::getpid(), size, &mut main) == 0 {
            libc::sched_setaffinity(0, size, &main);
        }
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

impl Pacer {
    /// Starts pacing the PTY master `fd` (which stays the caller's) at `line`.
    pub(super) fn start(fd: RawFd, line: &LineSpec) -> Result<Self, LinkError> {
        let timing = Timing::of(line);
        let mut pacer = Self {
            line: *line,
            shared: Arc::default(),
            threads: Vec::with_capacity(2),
        };
        // On an error below, dropping `pacer` stops and joins what was started.
        let (tx_fd, shared) = (dup(fd)?, Arc::clone(&pacer.shared));
        pacer.threads.push(spawn("wiprig-pace-tx", move || {
            tx_loop(&tx_fd, &shared, timing)
        })?);
        let (rx_fd, shared) = (dup(fd)?, Arc::clone(&pacer.shared));
        pacer.threads.push(spawn("wiprig-pace-rx", move || {
            rx_loop(&rx_fd, &shared, timing)
        })?);
        Ok(pacer)
    }

    /// The line this pacer emulates.
    pub(super) fn line(&self) -> &LineSpec {
        &self.line
    }

    /// Hands one encoded frame (delimiter included) to the line; it goes out when the line is
    /// free. Fails once the port is gone.
    pub(super) fn send(&self, wire: &[u8]) -> Result<(), LinkError> {
        let handed = Instant::now();
        if let Some(gone) = lock(&self.shared.rx).gone {
            return Err(gone.error());
        }
        let mut frame = TxFrame {
            handed,
            len: wire.len(),
            octets: [0; MAX_FRAME_LEN],
        };
        frame
            .octets
            .get_mut(..wire.len())
            .ok_or_else(|| LinkError::Lost("a rig frame is longer than any frame".into()))?
            .copy_from_slice(wire);
        let mut tx = lock(&self.shared.tx);
        if tx.frames.len() >= TX_QUEUE {
            tx.dropped += 1;
            if tx.dropped == 1 {
                eprintln!(
                    "wiprig: the paced line to the DUT is {TX_QUEUE} frames behind; dropping frames"
                );
            }
            return Ok(());
        }
        tx.frames.push_back(frame);
        drop(tx);
        self.shared.tx_ready.notify_one();
        Ok(())
    }

    /// Moves into `buf` the DUT octets whose time has come. With a `deadline`, waits for the
    /// first of them until then; without, returns at once. `Ok(0)`: none yet. Once the port is
    /// gone, its error comes after every octet the DUT sent before it went.
    pub(super) fn take(
        &self,
        buf: &mut [u8],
        deadline: Option<Instant>,
    ) -> Result<usize, LinkError> {
        let mut rx = lock(&self.shared.rx);
        loop {
            let now = Instant::now();
            let mut n = 0;
            while n < buf.len()
                && let Some(&(at, octet)) = rx.octets.front()
                && at <= now
            {
                buf[n] = octet;
                n += 1;
                rx.octets.pop_front();
            }
            if n > 0 {
                return Ok(n);
            }
            if rx.octets.is_empty()
                && let Some(gone) = rx.gone
            {
                return Err(gone.error());
            }
            let Some(deadline) = deadline.filter(|&d| d > now) else {
                return Ok(0);
            };
            let until = rx
                .octets
                .front()
                .map_or(deadline, |&(at, _)| at.min(deadline));
            rx = self
                .shared
                .rx_ready
                .wait_timeout(rx, until.saturating_duration_since(now))
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }

    /// When the last few frames' delimiters were delivered, oldest first.
    #[cfg(test)]
    fn delivered(&self) -> Vec<Instant> {
        lock(&self.shared.delivered).iter().copied().collect()
    }
}

impl Drop for Pacer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        // Taking the lock orders the flag before the TX thread's next wait: it either sees the
        // flag or is already waiting when notified.
        drop(lock(&self.shared.tx));
        self.shared.tx_ready.notify_all();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
        let (tx, rx) = (lock(&self.shared.tx).dropped, lock(&self.shared.rx).dropped);
        if tx > 0 || rx > 0 {
            eprintln!("wiprig: the paced line dropped {tx} rig frames and {rx} DUT octets");
        }
    }
}

fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> Result<JoinHandle<()>, LinkError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(|| {
            raise_thread();
            f();
        })
        .map_err(|e| LinkError::Open(format!("cannot start the {name} thread: {e}")))
}

/// Writes all of `bytes`, waiting out a full buffer; gives up quietly when the pacer stops.
fn write_all(fd: &OwnedFd, mut bytes: &[u8], stop: &AtomicBool) -> Result<(), Gone> {
    while !bytes.is_empty() {
        // SAFETY: writing from a live slice of the given length to a descriptor we own.
        let n = unsafe { libc::write(fd.as_raw_fd(), bytes.as_ptr().cast(), bytes.len()) };
        if n >= 0 {
            bytes = bytes.get(n.unsigned_abs()..).unwrap_or_default();
            continue;
        }
        let e = std::io::Error::last_os_error();
        match e.kind() {
            ErrorKind::WouldBlock if stop.load(Ordering::Acquire) => return Ok(()),
            ErrorKind::WouldBlock => std::thread::sleep(WRITE_RETRY),
            ErrorKind::Interrupted => {}
            _ => return Err(Gone::of(&e)),
        }
    }
    Ok(())
}

/// Rig -> DUT: each frame starts when it is handed over or when the line is free, whichever
/// is later, and its octet i is on the line `(i + 1)` octet-times after that.
fn tx_loop(fd: &OwnedFd, shared: &Shared, line: Timing) {
    let mut line_free = Instant::now();
    loop {
        let frame = {
            let mut tx = lock(&shared.tx);
            loop {
                if shared.stopping() {
                    return;
                }
                if let Some(frame) = tx.frames.pop_front() {
                    break frame;
                }
                tx = shared
                    .tx_ready
                    .wait(tx)
                    .unwrap_or_else(PoisonError::into_inner);
            }
        };
        let octets = &frame.octets[..frame.len];
        let start = frame.handed.max(line_free);
        let last_at = start + line.octets(octets.len());
        line_free = last_at;
        if let Err(gone) = send_paced(fd, shared, line, octets, start, last_at) {
            shared.lose(gone);
            return;
        }
    }
}

/// One frame's octets, each no earlier than its time, the last one at its time.
fn send_paced(
    fd: &OwnedFd,
    shared: &Shared,
    line: Timing,
    octets: &[u8],
    start: Instant,
    last_at: Instant,
) -> Result<(), Gone> {
    let Some(before_last) = octets.len().checked_sub(1) else {
        return Ok(());
    };
    let mut written = 0;
    loop {
        if shared.stopping() {
            return Ok(());
        }
        let now = Instant::now();
        if now + SPIN >= last_at {
            break;
        }
        let done = now.saturating_duration_since(start).as_nanos() / line.octet.as_nanos().max(1);
        let due = usize::try_from(done).unwrap_or(usize::MAX).min(before_last);
        if due > written {
            write_all(fd, &octets[written..due], &shared.stop)?;
            written = due;
        }
        std::thread::sleep(last_at.saturating_duration_since(now + SPIN).min(TX_SLICE));
    }
    // Yielding, not spinning: a SCHED_FIFO thread that spins keeps the RX thread and the
    // firmware (same priority, same core) off the CPU; a yield lets them run and comes back at
    // once when they have nothing to do.
    while Instant::now() < last_at {
        std::thread::yield_now();
    }
    // Stamped before the write, so that the RX thread, which may see the reply before this
    // thread runs again, always finds this frame's delivery when it sets the reply's floor.
    let delivered = Instant::now();
    {
        let mut log = lock(&shared.delivered);
        if log.len() >= DELIVERED_KEPT {
            log.pop_front();
        }
        log.push_back(delivered);
    }
    write_all(fd, &octets[written..], &shared.stop)
}

/// Where the DUT's direction of the line stands.
struct RxLine {
    timing: Timing,
    /// When the DUT's line is free again (the last queued octet's time).
    free: Instant,
    /// The next octet begins a reply (after a delimiter, or the very first).
    frame_start: bool,
}

impl RxLine {
    /// Queues octets that arrived at `stamp`. A reply starts when it arrived, when the DUT's
    /// compute on the last delivered frame is done, or when the line is free, whichever is
    /// last; an octet the firmware wrote later than the line could have sent it waits for it.
    /// The pacer does not parse frames, so "the last delivered frame" is the newest delivered
    /// before the reply came: a firmware slower than a whole period gets the next frame's floor.
    fn arrived(&mut self, octets: &[u8], stamp: Instant, shared: &Shared) {
        let floor = lock(&shared.delivered)
            .iter()
            .rev()
            .find(|&&d| d <= stamp)
            .map(|&d| d + self.timing.compute);
        let mut rx = lock(&shared.rx);
        for &octet in octets {
            let mut begin = self.free.max(stamp);
            if self.frame_start
                && let Some(floor) = floor
            {
                begin = begin.max(floor);
            }
            self.free = begin + self.timing.octet;
            if rx.octets.len() >= RX_QUEUE {
                rx.octets.pop_front();
                rx.dropped += 1;
                if rx.dropped == 1 {
                    eprintln!("wiprig: the rig is not reading the paced line; dropping octets");
                }
            }
            rx.octets.push_back((self.free, octet));
            self.frame_start = octet == 0;
        }
        drop(rx);
        shared.rx_ready.notify_all();
    }
}

/// DUT -> rig: reads what the firmware writes, as it comes, until the port is gone or the
/// pacer stops.
fn rx_loop(fd: &OwnedFd, shared: &Shared, timing: Timing) {
    let mut line = RxLine {
        timing,
        free: Instant::now(),
        frame_start: true,
    };
    let mut buf = [0u8; 512];
    while !shared.stopping() {
        let mut pfd = libc::pollfd {
            fd: fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one initialized pollfd, and the count says one.
        let rc = unsafe { libc::poll(&mut pfd, 1, POLL_MS) };
        if rc == 0 {
            continue;
        }
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == ErrorKind::Interrupted {
                continue;
            }
            shared.lose(Gone::of(&e));
            return;
        }
        // SAFETY: reading into a stack buffer of the given length from a descriptor we own.
        let n = unsafe { libc::read(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        let stamp = Instant::now();
        if n > 0 {
            line.arrived(
                buf.get(..n.unsigned_abs()).unwrap_or_default(),
                stamp,
                shared,
            );
            continue;
        }
        if n == 0 {
            shared.lose(Gone::Eof);
            return;
        }
        let e = std::io::Error::last_os_error();
        match e.kind() {
            // Readable by poll's word, but nothing to read: a hang-up without EIO would spin
            // here, so give the CPU back meanwhile.
            ErrorKind::WouldBlock => {
                if pfd.revents & (libc::POLLHUP | libc::POLLERR) != 0 {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            ErrorKind::Interrupted => {}
            _ => {
                shared.lose(Gone::of(&e));
                return;
            }
        }
    }
}

#[cfg(test)]
pub(super) mod tests;
