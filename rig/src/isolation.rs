//! Keeps the rest of the process off the real-time loop's core while a real-time run lasts.
//!
//! Why: SCHED_FIFO lets the loop preempt the HTTP workers and the blocking pool whenever they
//! share its core, but not the kernel work they cause there: the softirqs that carry their
//! loopback and network traffic run on the CPU that sent it, ahead of any thread, real-time or
//! not. Under 200 back-to-back dashboard readers that work, on the loop's core, was what took
//! the run's overruns from the idle machine's rate to several times it. So for the run every
//! other thread of the process is moved to the other cores (threads they start meanwhile
//! inherit that), and put back afterwards. Only this process's threads: other processes and
//! interrupts are the host's business (`isolcpus`, IRQ affinity), which the rig cannot assume.

use std::collections::HashMap;

/// Affinity masks as they were before the run, per thread id; put back on drop.
pub(crate) struct CoreIsolation {
    saved: HashMap<libc::pid_t, libc::cpu_set_t>,
    allowed: libc::cpu_set_t,
}

/// The ids of this process's threads (`/proc/self/task`), or none off Linux.
fn threads() -> Vec<libc::pid_t> {
    std::fs::read_dir("/proc/self/task")
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

fn affinity(tid: libc::pid_t) -> Option<libc::cpu_set_t> {
    // SAFETY: cpu_set_t is plain data, filled by the kernel.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        (libc::sched_getaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0)
            .then_some(set)
    }
}

fn set_affinity(tid: libc::pid_t, set: &libc::cpu_set_t) -> bool {
    // SAFETY: as above; a thread that exited meanwhile only makes the call fail.
    unsafe { libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), set) == 0 }
}

impl CoreIsolation {
    /// Moves every thread of the process that may run on `cpu` to its other allowed CPUs.
    /// `None` when nothing could be moved (a thread allowed only `cpu`, one core, no
    /// permission): the run then goes on unisolated and records that.
    pub(crate) fn keep_off(cpu: usize) -> Option<Self> {
        // SAFETY: gettid has no preconditions.
        let me = unsafe { libc::gettid() };
        let mut allowed = affinity(me)?;
        // SAFETY: CPU_* only touch the given set.
        unsafe {
            if !libc::CPU_ISSET(cpu, &allowed) || libc::CPU_COUNT(&allowed) < 2 {
                return None;
            }
            libc::CPU_CLR(cpu, &mut allowed);
        }
        let mut saved = HashMap::new();
        for tid in threads() {
            let Some(before) = affinity(tid) else {
                continue;
            };
            if set_affinity(tid, &allowed) {
                saved.insert(tid, before);
            }
        }
        (!saved.is_empty()).then_some(Self { saved, allowed })
    }

    /// Whether `tid` was moved (tests).
    #[cfg(test)]
    fn moved(&self, tid: libc::pid_t) -> bool {
        self.saved.contains_key(&tid)
    }
}

impl Drop for CoreIsolation {
    fn drop(&mut self) {
        // Threads started during the run inherited the reduced mask: they get the mask of the
        // thread that ends the isolation, as it was before (the process's usual one).
        // SAFETY: gettid has no preconditions.
        let me = unsafe { libc::gettid() };
        let usual = self.saved.get(&me).copied();
        for tid in threads() {
            let Some(now) = affinity(tid) else {
                continue;
            };
            // SAFETY: CPU_EQUAL only reads the two sets.
            let still_moved = unsafe { libc::CPU_EQUAL(&now, &self.allowed) };
            if let Some(before) = self.saved.get(&tid) {
                if still_moved {
                    set_affinity(tid, before);
                }
            } else if let (true, Some(usual)) = (still_moved, usual.as_ref()) {
                set_affinity(tid, usual);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every thread leaves the core while isolated, new threads inherit that, and all of them
    /// get their mask back afterwards.
    #[test]
    fn threads_leave_the_core_and_come_back() {
        let Some(all) = affinity(0) else { return };
        // SAFETY: CPU_COUNT only reads the set.
        if unsafe { libc::CPU_COUNT(&all) } < 2 {
            eprintln!("one CPU here: nothing to isolate");
            return;
        }
        let cpu = (0..libc::CPU_SETSIZE as usize)
            // SAFETY: as above.
            .rfind(|&c| unsafe { libc::CPU_ISSET(c, &all) })
            .unwrap();
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let (tid_tx, tid_rx) = std::sync::mpsc::channel();
        let old = std::thread::spawn(move || {
            // SAFETY: gettid has no preconditions.
            tid_tx.send(unsafe { libc::gettid() }).unwrap();
            rx.recv().ok();
        });
        let old_tid = tid_rx.recv().unwrap();
        let on_cpu = |tid| {
            // SAFETY: as above.
            unsafe { libc::CPU_ISSET(cpu, &affinity(tid).unwrap()) }
        };
        {
            let iso = CoreIsolation::keep_off(cpu).expect("isolation on 2+ CPUs");
            assert!(iso.moved(old_tid));
            assert!(!on_cpu(old_tid) && !on_cpu(0));
            let born_during = std::thread::spawn(|| affinity(0).unwrap()).join().unwrap();
            // SAFETY: as above.
            assert!(!unsafe { libc::CPU_ISSET(cpu, &born_during) });
        }
        assert!(on_cpu(old_tid) && on_cpu(0));
        tx.send(()).unwrap();
        old.join().unwrap();
    }
}
