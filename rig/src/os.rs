//! What the operating system gives a real-time loop, asked for and given back in one place:
//! SCHED_FIFO and a core of its own, locked memory, idle CPUs that poll instead of halting
//! (`cpu_latency`), the process's other threads kept off the loop's core (`isolation`). The
//! real-time loop, the host check's bare timer, a firmware process the rig starts and the
//! bench's PTY echo all take it from here, so they are treated alike.

use super::cpu_latency::CpuLatencyRequest;
use super::realtime::spin_window;
use super::result::RealtimeSetup;
use std::time::Duration;

/// The SCHED_FIFO priority of the real-time loop (a local DUT process gets one less).
pub const RT_PRIORITY: libc::c_int = 50;

/// The core the loop is pinned to: the last one (on a 2-core machine the first one keeps the OS,
/// the firmware and the HTTP side); `None` on a single core.
pub fn loop_cpu() -> Option<usize> {
    std::thread::available_parallelism()
        .ok()
        .map(|n| n.get() - 1)
        .filter(|&c| c > 0)
}

/// SCHED_FIFO at `priority` for `pid` (0: the calling thread), pinned to `cpu` when given, where
/// permitted (how the rig treats a firmware process it started); whether SCHED_FIFO was granted.
pub fn fifo_and_pin(pid: libc::pid_t, priority: libc::c_int, cpu: Option<usize>) -> bool {
    // SAFETY: plain syscalls with initialized arguments; cpu_set_t is plain data, zeroed then
    // filled by the libc macros.
    unsafe {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        let fifo = libc::sched_setscheduler(pid, libc::SCHED_FIFO, &param) == 0;
        if let Some(c) = cpu {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            libc::sched_setaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &set);
        }
        fifo
    }
}

/// What [`claim_realtime`] took: the record of it, and the PM QoS request that lasts until
/// [`release_realtime`].
pub struct RealtimeClaim {
    pub setup: RealtimeSetup,
    _cpu_latency: Option<CpuLatencyRequest>,
}

/// Asks the OS for real-time treatment of the calling thread (and for idle CPUs that poll rather
/// than halt, see [`CpuLatencyRequest`]); records what was granted, and the spin window the loop
/// will use at `period`.
pub fn claim_realtime(cpu: Option<usize>, idle_poll: bool, period: Duration) -> RealtimeClaim {
    // SAFETY: plain syscalls on the calling thread with initialized arguments.
    let sched_fifo = unsafe {
        let param = libc::sched_param {
            sched_priority: RT_PRIORITY,
        };
        libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0
    };
    // SAFETY: as above. Timer slack 1 ns: the short sleeps between reply drains wake when asked,
    // not up to the default 50 us later (SCHED_FIFO threads have none anyway; this covers the
    // case where FIFO was refused).
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    // SAFETY: as above; failure (no CAP_IPC_LOCK) leaves memory unlocked and is only reported.
    let memory_locked = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 };
    let pinned = cpu.filter(|&c| {
        // SAFETY: cpu_set_t is plain data, zeroed then filled by the libc macros.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        }
    });
    let cpu_latency = idle_poll.then(|| CpuLatencyRequest::hold(0)).flatten();
    RealtimeClaim {
        setup: RealtimeSetup {
            sched_fifo,
            memory_locked,
            cpu: pinned,
            spin_window_us: spin_window(period).as_micros() as u64,
            dut_sched_fifo: None,
            cpu_latency_us: cpu_latency.as_ref().map(|r| r.limit_us),
            core_isolated: false,
        },
        _cpu_latency: cpu_latency,
    }
}

/// Gives up what [`claim_realtime`] took, so the thread that ran the loop is ordinary again (the
/// PM QoS request ends as `claim` drops).
pub fn release_realtime(claim: RealtimeClaim) {
    let setup = &claim.setup;
    // SAFETY: plain syscalls on the calling thread.
    unsafe {
        if setup.sched_fifo {
            let param = libc::sched_param { sched_priority: 0 };
            libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        }
        if setup.memory_locked {
            libc::munlockall();
        }
    }
}
