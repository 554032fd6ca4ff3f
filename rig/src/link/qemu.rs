//! The MCU firmware (`firmware/mcu/`): the Rust session and controller as a bare-metal
//! Cortex-M3 image, run by QEMU's `lm3s6965evb` board with its UART0 on the rig's PTY.
//!
//! QEMU gets the slave side of the PTY the rig created (`-serial /dev/pts/N`, QEMU's tty
//! backend), the same PTY the other firmware processes get. It does not make its own
//! (`-serial pty`, then the rig reads the path QEMU prints), because QEMU's pty backend only
//! notices that its other side was opened on a one-second timer. Until then it reads nothing
//! and drops what the guest sends, which races the handshake (five tries 200 ms apart). On
//! the rig's PTY, QEMU reads and writes from its first instruction.

use super::{FirmwareCommand, LinkError};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The emulator, from `PATH`.
pub(super) const QEMU: &str = "qemu-system-arm";
/// The image's file name, and where `cargo build --release` puts it in the source tree.
pub(super) const IMAGE: &str = "wiprig-mcu";
pub(super) const IMAGE_DIR: &str = "firmware/mcu/target/thumbv7m-none-eabi/release";

const BUILD_HINT: &str = "build it with `cargo build --release --manifest-path \
     firmware/mcu/Cargo.toml --target thumbv7m-none-eabi` (after `rustup target add \
     thumbv7m-none-eabi`), or point WIPRIG_FIRMWARE_MCU at it";
const INSTALL_HINT: &str = "install QEMU with `apt-get install qemu-system-arm`";

/// How long QEMU may take to open the port.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(20);

/// QEMU running `image`; the link appends `-serial PATH`.
pub(super) fn command(image: PathBuf) -> FirmwareCommand {
    let mut args: Vec<String> = ["-M", "lm3s6965evb", "-nographic", "-monitor", "none"]
        .map(String::from)
        .into();
    args.push("-kernel".into());
    args.push(image.to_string_lossy().into_owned());
    FirmwareCommand {
        program: QEMU.into(),
        args,
    }
}

/// Whether `firmware` is a QEMU machine (it takes its port as `-serial PATH` and announces
/// nothing) rather than a firmware process (`--port PATH`, then a "listening" line).
pub(super) fn is_qemu(firmware: &FirmwareCommand) -> bool {
    firmware
        .program
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("qemu-system-"))
}

/// For a QEMU machine, whether its image is there; true for anything else.
pub(super) fn image_present(firmware: &FirmwareCommand) -> bool {
    !is_qemu(firmware) || kernel(firmware).is_some_and(|image| Path::new(image).is_file())
}

fn kernel(firmware: &FirmwareCommand) -> Option<&str> {
    let at = firmware.args.iter().position(|a| a == "-kernel")?;
    firmware.args.get(at + 1).map(String::as_str)
}

/// Starts QEMU with its UART on `port` and returns once QEMU has the port open, so the rig
/// may close its own copy of the slave side. The guest boots in microseconds from there; the
/// handshake that follows is the readiness check of the firmware itself.
pub(super) fn spawn(firmware: &FirmwareCommand, port: &str) -> Result<Child, LinkError> {
    if let Some(image) = kernel(firmware)
        && !Path::new(image).is_file()
    {
        return Err(LinkError::Open(format!(
            "the MCU image {image} is missing: {BUILD_HINT}"
        )));
    }
    let mut child = Command::new(&firmware.program)
        .args(&firmware.args)
        .args(["-serial", port])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            LinkError::Open(format!(
                "cannot start {}: {e}; {INSTALL_HINT}",
                firmware.program.display()
            ))
        })?;
    // Drained on a thread so QEMU never blocks on a full pipe; the last lines explain an
    // early exit (a bad image, an unknown machine).
    let said = Arc::new(Mutex::new(VecDeque::<String>::new()));
    if let Some(stderr) = child.stderr.take() {
        let said = said.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut said = said.lock().unwrap_or_else(|e| e.into_inner());
                if said.len() == 4 {
                    said.pop_front();
                }
                said.push_back(line);
            }
        });
    }
    let deadline = Instant::now() + STARTUP_TIMEOUT;
    loop {
        if has_open(child.id(), port) {
            return Ok(child);
        }
        let exited = child.try_wait().ok().flatten();
        if exited.is_some() || Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            // Give the stderr thread a moment to collect the last words.
            std::thread::sleep(Duration::from_millis(50));
            let said: Vec<String> = said
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .iter()
                .cloned()
                .collect();
            let what = match exited {
                Some(status) => format!("exited ({status})"),
                None => format!("did not open {port} within {STARTUP_TIMEOUT:?}"),
            };
            return Err(LinkError::Open(format!(
                "{} {what}: {}",
                firmware.program.display(),
                said.join(" / ")
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Whether process `pid` holds `path` open (Linux: its `/proc/PID/fd` links).
fn has_open(pid: u32, path: &str) -> bool {
    let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) else {
        return false;
    };
    fds.flatten()
        .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|target| target == Path::new(path)))
}
