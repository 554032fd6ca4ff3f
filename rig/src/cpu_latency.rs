//! A PM QoS request that keeps idle CPUs from halting while a real-time run lasts.
//!
//! Why: when a CPU has nothing to run it halts, and on a VM a halted vCPU is handed back to the
//! host; waking it again (a timer, or the PTY worker that carries a frame) then costs a trip
//! through the host's scheduler. On this 2-core microVM that made the 1 kHz round trip's p99
//! ~3x its 10 kHz value (at 10 kHz the CPUs never idle long enough to be descheduled). Writing 0
//! to `/dev/cpu_dma_latency` and holding the file open asks cpuidle for exit latency 0, so idle
//! CPUs poll instead (the guest's `haltpoll` driver here, a C-state limit on bare metal). This is
//! what `cyclictest` does by default. The request ends when the file is closed, so it lasts
//! exactly as long as the guard; it costs power, not correctness, and needs root (or write access
//! to the device): without it the run goes on and records that it did not get it.

use std::fs::File;
use std::io::Write;

const DEVICE: &str = "/dev/cpu_dma_latency";

/// Holds the request; dropping it closes the file and so withdraws it.
#[derive(Debug)]
pub(crate) struct CpuLatencyRequest {
    _file: File,
    pub(crate) limit_us: u32,
}

impl CpuLatencyRequest {
    /// Asks for `limit_us` of CPU wake-up latency; `None` where the device is missing or refused.
    pub(crate) fn hold(limit_us: u32) -> Option<Self> {
        let mut file = File::options().write(true).open(DEVICE).ok()?;
        // The device takes a native-endian s32 (a text value also works, the binary form is the
        // documented one).
        let value = i32::try_from(limit_us).ok()?;
        file.write_all(&value.to_ne_bytes()).ok()?;
        Some(Self {
            _file: file,
            limit_us,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where the device can be written (root on Linux), the request takes and reads back as the
    /// kernel's current limit while held.
    #[test]
    fn holds_the_limit_while_open() {
        let Some(request) = CpuLatencyRequest::hold(0) else {
            eprintln!("{DEVICE} not writable here; nothing to check");
            return;
        };
        assert_eq!(request.limit_us, 0);
        // Reading the device gives the aggregate limit in effect (native-endian s32).
        let mut current = [0u8; 4];
        let read = std::io::Read::read(&mut File::open(DEVICE).unwrap(), &mut current).unwrap();
        assert_eq!(read, 4);
        assert_eq!(i32::from_ne_bytes(current), 0);
    }
}
