//! Byte-stream links through tokio-serial: `serial:PATH@BAUD` opens a real device (the TMS320
//! board behind a USB-UART); `pty` creates a pseudo-terminal pair, spawns a firmware process on
//! its device path (or QEMU with the MCU image's UART on it, `super::qemu`) and talks to it
//! exactly as to a board. Both run the same code: that is the point of testing over a PTY.
//!
//! The rig's loops are synchronous (the real-time one on its own OS thread), so each link owns a
//! small current-thread tokio runtime and blocks on it per operation. A pty link told to pace
//! (`Link::pace`) hands its octets to `super::pacing` instead, which gives them a UART's timing.

use super::pacing::Pacer;
use super::{LineNoise, Link, LinkError, SerialDevices};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPort, SerialPortBuilderExt, SerialStream};
use wiprig_protocol::{Decoder, DecoderStats, Frame, MAX_FRAME_LEN, encode_frame};

/// `EIO`: how a PTY reports that its other side is gone.
const EIO: i32 = 5;

/// The shared part: a serial stream, its runtime and the rig-side decoder.
struct StreamLink {
    runtime: tokio::runtime::Runtime,
    port: SerialStream,
    decoder: Decoder,
    pending: VecDeque<Frame>,
    noise: LineNoise,
    /// Set once the link paces: from then on every octet goes through it, never the port.
    pacer: Option<Pacer>,
}

impl StreamLink {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        let mut wire = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(frame, &mut wire)
            .map_err(|e| LinkError::Lost(format!("cannot encode a rig frame: {e}")))?;
        if let Some(pacer) = &self.pacer {
            return pacer.send(&wire[..n]);
        }
        let port = &mut self.port;
        self.runtime
            .block_on(port.write_all(&wire[..n]))
            .map_err(closed_or_io)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        if timeout.is_zero() {
            return self.try_recv();
        }
        let deadline = Instant::now() + timeout;
        if self.pacer.is_some() {
            return self.recv_paced(Some(deadline));
        }
        let mut buf = [0u8; 256];
        loop {
            if let Some(f) = self.pending.pop_front() {
                return Ok(Some(f));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let port = &mut self.port;
            let read = self
                .runtime
                .block_on(async { tokio::time::timeout(left, port.read(&mut buf)).await });
            match read {
                Err(_elapsed) => return Ok(None),
                Ok(Ok(0)) => return Err(LinkError::Lost("the DUT closed the port".into())),
                Ok(Ok(n)) => self.decode(&mut buf[..n]),
                Ok(Err(e)) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Ok(Err(e)) => return Err(closed_or_io(e)),
            }
        }
    }

    fn decode(&mut self, bytes: &mut [u8]) {
        self.noise.apply(bytes);
        let pending = &mut self.pending;
        self.decoder.push(bytes, |f| pending.push_back(f));
    }

    /// Whatever has arrived, without waiting: one non-blocking `read(2)` per call until the
    /// kernel has nothing more. The real-time loop drains replies this way every period; going
    /// through the runtime instead would wait for its timer wheel, which ticks in milliseconds.
    fn try_recv(&mut self) -> Result<Option<Frame>, LinkError> {
        use std::os::fd::AsRawFd;
        if self.pacer.is_some() {
            return self.recv_paced(None);
        }
        let mut buf = [0u8; 256];
        while self.pending.is_empty() {
            // SAFETY: reading into a stack buffer of the given length from a descriptor we own
            // (opened O_NONBLOCK by serialport).
            let n =
                unsafe { libc::read(self.port.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
            match n {
                0 => return Err(LinkError::Lost("the DUT closed the port".into())),
                n if n > 0 => self.decode(&mut buf[..n as usize]),
                _ => {
                    let e = std::io::Error::last_os_error();
                    match e.kind() {
                        std::io::ErrorKind::WouldBlock => return Ok(None),
                        std::io::ErrorKind::Interrupted => {}
                        _ => return Err(closed_or_io(e)),
                    }
                }
            }
        }
        Ok(self.pending.pop_front())
    }

    /// The paced counterpart of both reads: the octets whose time has come, decoded as if read
    /// from the port; with a deadline, waits for them until then.
    fn recv_paced(&mut self, deadline: Option<Instant>) -> Result<Option<Frame>, LinkError> {
        let mut buf = [0u8; 256];
        loop {
            if let Some(f) = self.pending.pop_front() {
                return Ok(Some(f));
            }
            let Some(pacer) = &self.pacer else {
                return Ok(None);
            };
            let n = pacer.take(&mut buf, deadline)?;
            if n == 0 {
                return Ok(None);
            }
            self.decode(&mut buf[..n]);
        }
    }

    /// Paces the port at `line` from now on (a pacer already at `line` is kept).
    fn pace(&mut self, line: &crate::line::LineSpec) -> Result<(), LinkError> {
        use std::os::fd::AsRawFd;
        if self.pacer.as_ref().is_some_and(|p| p.line() == line) {
            return Ok(());
        }
        // A pacer at another rate stops first: two would read the same port.
        self.pacer = None;
        self.pacer = Some(Pacer::start(self.port.as_raw_fd(), line)?);
        Ok(())
    }
}

pub(super) fn closed_or_io(e: std::io::Error) -> LinkError {
    if e.raw_os_error() == Some(EIO) {
        LinkError::Lost("the DUT side of the port is closed".into())
    } else {
        LinkError::Io(e)
    }
}

fn current_thread_runtime() -> Result<tokio::runtime::Runtime, LinkError> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| LinkError::Open(format!("cannot start the link runtime: {e}")))
}

/// A real serial device.
pub struct SerialLink(StreamLink);

impl SerialLink {
    /// Opens `device`, read as `devices` says: a path, or a name of an allowlist. A named
    /// device's errors name it, not its path (the error goes into records anyone may read);
    /// the path goes to the log.
    pub fn open(device: &str, baud: u32, devices: &SerialDevices) -> Result<Self, LinkError> {
        let runtime = current_thread_runtime()?;
        let named = match devices.resolve(device) {
            super::devices::Device::Path => None,
            super::devices::Device::Named(path) => Some(path),
            super::devices::Device::Unknown => {
                return Err(LinkError::Open(format!(
                    "serial device `{device}` is not in the allowlist"
                )));
            }
        };
        let path = named
            .as_ref()
            .map_or_else(|| device.to_string(), |p| p.to_string_lossy().into_owned());
        let port = {
            let _guard = runtime.enter();
            tokio_serial::new(&path, baud)
                .open_native_async()
                .map_err(|e| match &named {
                    Some(_) => {
                        eprintln!("wiprig: serial device `{device}` ({path}): {e}");
                        LinkError::Open(format!("serial device `{device}`: {e}"))
                    }
                    None => LinkError::Open(format!("{path}: {e}")),
                })?
        };
        Ok(Self(StreamLink {
            runtime,
            port,
            decoder: Decoder::new(),
            pending: VecDeque::new(),
            noise: LineNoise::default(),
            pacer: None,
        }))
    }
}

impl Link for SerialLink {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.0.send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        self.0.recv(timeout)
    }
    fn set_corruption(&mut self, p: f64) {
        self.0.noise.p = p;
    }
    fn decoder_stats(&self) -> DecoderStats {
        *self.0.decoder.stats()
    }
}

/// Set by [`FirmwareCommand::serve_from_self`].
static SELF_FIRMWARE: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
/// Set by [`FirmwareCommand::c_firmware_fallback`].
static C_FIRMWARE_FALLBACK: std::sync::OnceLock<fn() -> Option<PathBuf>> =
    std::sync::OnceLock::new();

/// The firmware program a `pty` link runs: an executable and its arguments; the link appends
/// `--port PATH`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FirmwareCommand {
    pub program: PathBuf,
    pub args: Vec<String>,
}

impl FirmwareCommand {
    /// A firmware build by its spec name (`rust`, `c` or `mcu`, see `spec::FIRMWARES`).
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "rust" => Some(Self::rust_firmware()),
            "c" => Some(Self::c_firmware()),
            "mcu" => Some(Self::mcu_firmware()),
            _ => None,
        }
    }

    /// The bare-metal Cortex-M3 image of the Rust firmware (`firmware/mcu/`) under
    /// `qemu-system-arm` (from `PATH`): the image is `$WIPRIG_FIRMWARE_MCU`, else `wiprig-mcu`
    /// next to the running executable, else `firmware/mcu/target/thumbv7m-none-eabi/release/`
    /// of the source tree the executable was built in (where `cargo build --release` in
    /// firmware/mcu puts it). A missing image is reported when the link starts.
    pub fn mcu_firmware() -> Self {
        let image = Self::find(
            "WIPRIG_FIRMWARE_MCU",
            super::qemu::IMAGE,
            &[super::qemu::IMAGE_DIR],
        );
        super::qemu::command(image.program)
    }

    /// The Rust firmware: `$WIPRIG_FIRMWARE`; else this very executable, when it declared it
    /// is the firmware too ([`FirmwareCommand::serve_from_self`]: the `wiprig` binary, whose
    /// `wiprig firmware` is the same code and version as its rig); else `wiprig-firmware` next
    /// to the running executable (or one directory up, where cargo puts binaries relative to
    /// test executables), else from `PATH`.
    pub fn rust_firmware() -> Self {
        if std::env::var_os("WIPRIG_FIRMWARE").is_none()
            && let Some(args) = SELF_FIRMWARE.get()
            && let Ok(program) = std::env::current_exe()
        {
            return Self {
                program,
                args: args.clone(),
            };
        }
        Self::find("WIPRIG_FIRMWARE", "wiprig-firmware", &[])
    }

    /// Declares that the running executable is also the Rust firmware, started with `args`
    /// (then `--port PATH`): from then on the pty link starts it for the `rust` firmware, so a
    /// single installed binary runs every preset. Process-wide, set once at start.
    pub fn serve_from_self(args: &[&str]) {
        let _ = SELF_FIRMWARE.set(args.iter().map(|a| a.to_string()).collect());
    }

    /// Whether this firmware could be started here: its program is a file (or on `PATH`),
    /// and, for the MCU, its image is built too (QEMU alone runs nothing). What a rig agent
    /// advertises.
    pub fn can_start(&self) -> bool {
        let found = self.program.is_file()
            || (self.program.components().count() == 1
                && std::env::var_os("PATH").is_some_and(|paths| {
                    std::env::split_paths(&paths).any(|p| p.join(&self.program).is_file())
                }));
        found && super::qemu::image_present(self)
    }

    /// What to do when `program` cannot be started: the command that builds it.
    fn build_hint(program: &std::path::Path) -> &'static str {
        match program.file_name().and_then(|n| n.to_str()) {
            Some("wiprig-fw-c") => {
                "; build the C firmware with `make -C firmware/c` (it goes to firmware/c/build/), \
                 or point WIPRIG_FIRMWARE_C at it"
            }
            Some("wiprig-firmware") => {
                "; build it with `cargo build --release --bin wiprig-firmware`, run the rig from \
                 the `wiprig` binary (which is the firmware too), or point WIPRIG_FIRMWARE at it"
            }
            _ => "",
        }
    }

    /// The fixed-point C firmware: `$WIPRIG_FIRMWARE_C`, else `wiprig-fw-c` next to the running
    /// executable, else `firmware/c/build/wiprig-fw-c` of the source tree the executable was
    /// built in (`make -C firmware/c` puts it there), else the one the binary carries (see
    /// [`FirmwareCommand::c_firmware_fallback`]), else from `PATH`.
    pub fn c_firmware() -> Self {
        let found = Self::find("WIPRIG_FIRMWARE_C", "wiprig-fw-c", &["firmware/c/build"]);
        if found.program.is_absolute() {
            return found;
        }
        match C_FIRMWARE_FALLBACK.get().and_then(|carried| carried()) {
            Some(program) => Self {
                program,
                args: vec![],
            },
            None => found,
        }
    }

    /// Where to get the C firmware when none is found where [`FirmwareCommand::c_firmware`]
    /// looks first: the `wiprig` binary carries the one its build compiled and writes it out
    /// on demand. Process-wide, set once at start.
    pub fn c_firmware_fallback(carried: fn() -> Option<PathBuf>) {
        let _ = C_FIRMWARE_FALLBACK.set(carried);
    }

    fn find(var: &str, name: &str, in_tree: &[&str]) -> Self {
        if let Some(p) = std::env::var_os(var) {
            return Self {
                program: p.into(),
                args: vec![],
            };
        }
        let found = std::env::current_exe().ok().and_then(|exe| {
            let dir = exe.parent()?.to_path_buf();
            let mut candidates = vec![dir.join(name)];
            // target/{debug,release}[/deps]/exe: the tree is two or three levels up.
            for up in dir.ancestors().skip(1).take(3) {
                candidates.push(up.join(name));
                for sub in in_tree {
                    candidates.push(up.join(sub).join(name));
                }
            }
            candidates.into_iter().find(|p| p.is_file())
        });
        Self {
            program: found.unwrap_or_else(|| name.into()),
            args: vec![],
        }
    }
}

/// A firmware process on a pseudo-terminal.
pub struct PtyLink {
    stream: StreamLink,
    child: Child,
}

/// posix_openpt does not set close-on-exec; without it the firmware inherits the master side
/// and never sees the rig hang up.
fn close_on_exec(port: &SerialStream) -> Result<(), LinkError> {
    use std::os::fd::AsRawFd;
    // SAFETY: fcntl on a descriptor this process owns; no memory is passed.
    let rc = unsafe { libc::fcntl(port.as_raw_fd(), libc::F_SETFD, libc::FD_CLOEXEC) };
    if rc == 0 {
        Ok(())
    } else {
        Err(LinkError::Open("fcntl(FD_CLOEXEC) failed".into()))
    }
}

impl PtyLink {
    /// How long the firmware may take to open its port and say so.
    const STARTUP_TIMEOUT: Duration = Duration::from_secs(20);

    pub fn spawn(firmware: &FirmwareCommand) -> Result<Self, LinkError> {
        let runtime = current_thread_runtime()?;
        let (master, slave) = {
            let _guard = runtime.enter();
            SerialStream::pair()
                .map_err(|e| LinkError::Open(format!("cannot create a PTY pair: {e}")))?
        };
        close_on_exec(&master)?;
        close_on_exec(&slave)?;
        let path = slave
            .name()
            .ok_or_else(|| LinkError::Open("the PTY has no device path".into()))?;
        let child = if super::qemu::is_qemu(firmware) {
            super::qemu::spawn(firmware, &path)?
        } else {
            Self::spawn_process(firmware, &path)?
        };
        drop(slave);
        Ok(Self {
            stream: StreamLink {
                runtime,
                port: master,
                decoder: Decoder::new(),
                pending: VecDeque::new(),
                noise: LineNoise::default(),
                pacer: None,
            },
            child,
        })
    }

    /// The process id of the DUT this link started (the firmware process, or QEMU).
    pub fn dut_pid(&self) -> u32 {
        self.child.id()
    }

    /// Starts a firmware process on `path` and waits until it says it has the port open.
    fn spawn_process(firmware: &FirmwareCommand, path: &str) -> Result<Child, LinkError> {
        let mut child = Command::new(&firmware.program)
            .args(&firmware.args)
            .args(["--port", path])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                LinkError::Open(format!(
                    "cannot start firmware {}: {e}{}",
                    firmware.program.display(),
                    FirmwareCommand::build_hint(&firmware.program),
                ))
            })?;
        // Wait for the firmware to report its port open (its first stderr line), on a thread so
        // a silent firmware cannot hang the rig.
        let stderr = child.stderr.take().expect("stderr was piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stderr).lines();
            let first = lines.next().and_then(Result::ok);
            let _ = tx.send(first);
            // Keep draining so the firmware never blocks on a full stderr pipe.
            for _ in lines {}
        });
        match rx.recv_timeout(Self::STARTUP_TIMEOUT) {
            Ok(Some(line)) if line.contains("listening") => {}
            other => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(LinkError::Open(format!(
                    "firmware {} did not start: {other:?}",
                    firmware.program.display()
                )));
            }
        }
        Ok(child)
    }
}

impl Link for PtyLink {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.stream.send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        self.stream.recv(timeout)
    }
    fn set_corruption(&mut self, p: f64) {
        self.stream.noise.p = p;
    }
    fn decoder_stats(&self) -> DecoderStats {
        *self.stream.decoder.stats()
    }
    /// SCHED_FIFO one step below the rig's loop, so the firmware wakes on its sensor frame ahead
    /// of the HTTP side and the kernel's own threads instead of waiting for a time slice (on the
    /// real board the DSP answers from an interrupt). It blocks between frames, so it cannot
    /// starve the CPU it shares. Both firmware builds run their loop on the main thread, the
    /// one the pid names. (QEMU runs its guest on a thread of its own, which this leaves
    /// alone: the MCU build is for lockstep runs, where its clock is the host's anyway.)
    fn raise_dut_priority(&mut self, cpu: Option<usize>) -> Option<bool> {
        let pid = libc::pid_t::try_from(self.child.id()).ok()?;
        let priority = super::super::os::RT_PRIORITY - 1;
        Some(super::super::os::fifo_and_pin(pid, priority, cpu))
    }
    /// A PTY has no line rate of its own, so the link makes one (`super::pacing`). Refused
    /// only if its threads cannot start; the run then says the link does not pace.
    fn pace(&mut self, line: &crate::line::LineSpec) -> bool {
        match self.stream.pace(line) {
            Ok(()) => true,
            Err(e) => {
                eprintln!("wiprig: cannot pace the pty link: {e}");
                false
            }
        }
    }
}

impl Drop for PtyLink {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::super::pacing::tests::{Bench, ONE_AT_A_TIME};
    use super::*;
    use wiprig_protocol::{Message, RigHeartbeat};

    #[test]
    fn a_firmware_can_start_only_when_its_program_and_image_are_there() {
        let on_path = FirmwareCommand {
            program: "sh".into(),
            args: vec![],
        };
        assert!(on_path.can_start());
        let missing = FirmwareCommand {
            program: "/nonexistent/wiprig-fw-c".into(),
            args: vec![],
        };
        assert!(!missing.can_start());
        // QEMU installed is not enough: the image must be built.
        let dir = std::env::temp_dir().join(format!("wiprig-can-start-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (fake_qemu, image) = (dir.join("qemu-system-arm"), dir.join("wiprig-mcu"));
        std::fs::write(&fake_qemu, "").unwrap();
        let with = |image: &std::path::Path| FirmwareCommand {
            program: fake_qemu.clone(),
            ..super::super::qemu::command(image.to_path_buf())
        };
        assert!(!with(&image).can_start(), "no image yet");
        std::fs::write(&image, "").unwrap();
        assert!(with(&image).can_start());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn pacing_carries_frames_through_the_stream_link() {
        let _one = ONE_AT_A_TIME
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut bench = Bench::new();
        let mut link = StreamLink {
            port: bench.master.take().expect("master"),
            runtime: bench.runtime.take().expect("runtime"),
            decoder: Decoder::new(),
            pending: VecDeque::new(),
            noise: LineNoise::default(),
            pacer: None,
        };
        let line = crate::line::LineSpec {
            baud: 115_200,
            dut_compute_us: 500.0,
        };
        link.pace(&line).expect("pace");
        let frame = Frame::new(9, Message::RigHeartbeat(RigHeartbeat { uptime_ms: 77 }));
        let octets = crate::line::wire_octets(&frame);
        let floor = Duration::from_secs_f64(2.0 * line.serialization_s(octets) + 500e-6);
        let sent = Instant::now();
        link.send(&frame).expect("send");
        // Not before its time, however eagerly polled.
        while sent.elapsed() < floor.saturating_sub(Duration::from_micros(50)) {
            assert_eq!(link.try_recv().expect("try_recv"), None);
        }
        let echoed = link.recv(Duration::from_secs(1)).expect("recv");
        assert!(sent.elapsed() >= floor, "{:?} < {floor:?}", sent.elapsed());
        assert_eq!(echoed, Some(frame));
    }
}
