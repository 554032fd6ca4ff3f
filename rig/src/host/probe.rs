//! The host's facts ([`facts`]): small files and syscalls, read without waiting. A fact that
//! cannot be read stays `None` with the reason noted; nothing is inferred from a missing file.

use super::{HostFacts, Rights, RightsHow};
use crate::os::{RT_PRIORITY, loop_cpu};
use std::collections::BTreeMap;

/// `null_reasons` as they are gathered.
struct Notes(BTreeMap<String, String>);

impl Notes {
    fn note(&mut self, field: &str, reason: impl Into<String>) {
        self.0.insert(field.into(), reason.into());
    }

    /// The trimmed contents of `path`, or `None` with why, for `field`.
    fn read(&mut self, field: &str, path: &str, absent_means: &str) -> Option<String> {
        match std::fs::read_to_string(path) {
            Ok(s) => Some(s.trim().to_string()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                self.note(field, format!("{path} is absent{absent_means}"));
                None
            }
            Err(e) => {
                self.note(field, format!("{path}: {e}"));
                None
            }
        }
    }

    /// A sysfs CPU list (`isolated`, `nohz_full`).
    fn cpu_list(&mut self, field: &str, path: &str, absent_means: &str) -> Option<Vec<usize>> {
        let text = self.read(field, path, absent_means)?;
        let cpus = parse_cpu_list(&text);
        if cpus.is_none() {
            self.note(field, format!("{path}: cannot parse {text:?}"));
        }
        cpus
    }
}

/// The host's facts, read now: a few small files and syscalls, and a short-lived thread that
/// tries SCHED_FIFO and the loop's core (both end with it). Well under a millisecond, and safe
/// during a real-time run (it takes nothing a run holds).
pub fn facts() -> HostFacts {
    let mut notes = Notes(BTreeMap::new());
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let loop_cpu = loop_cpu();
    if loop_cpu.is_none() {
        notes.note("loop_cpu", "a single core: the loop is not pinned");
    }
    let (kernel_release, kernel_version) = uname();
    if kernel_release.is_none() {
        notes.note("kernel_release", "uname(2) failed");
        notes.note("kernel_version", "uname(2) failed");
    }
    // The RT patch (and mainline PREEMPT_RT) adds /sys/kernel/realtime; `uname -v` names the
    // preemption model of every kernel, so a version without PREEMPT_RT is a known "no".
    let rt_flag = std::fs::read_to_string("/sys/kernel/realtime").ok();
    let preempt_rt = match (rt_flag.as_deref().map(str::trim), &kernel_version) {
        (Some("1"), _) => Some(true),
        (_, Some(v)) => Some(v.contains("PREEMPT_RT")),
        _ => None,
    };
    if preempt_rt.is_none() {
        notes.note(
            "preempt_rt",
            "neither /sys/kernel/realtime nor uname -v could be read",
        );
    }
    let isolated_cpus = notes.cpu_list("isolated_cpus", "/sys/devices/system/cpu/isolated", "");
    let nohz_full_cpus = notes.cpu_list(
        "nohz_full_cpus",
        "/sys/devices/system/cpu/nohz_full",
        ": the kernel is built without full dynticks",
    );
    let cmdline_rt_params = notes
        .read("cmdline_rt_params", "/proc/cmdline", "")
        .map(|c| rt_params(&c));
    let on_loop_cpu = |list: &Option<Vec<usize>>| Some(list.as_ref()?.contains(&loop_cpu?));
    let loop_cpu_isolated = on_loop_cpu(&isolated_cpus);
    let loop_cpu_nohz_full = on_loop_cpu(&nohz_full_cpus);
    for (field, value, list) in [
        ("loop_cpu_isolated", loop_cpu_isolated, "isolated_cpus"),
        ("loop_cpu_nohz_full", loop_cpu_nohz_full, "nohz_full_cpus"),
    ] {
        if value.is_none() {
            notes.note(field, format!("{list} or loop_cpu is unknown"));
        }
    }
    let cpufreq_governor = notes.read(
        "cpufreq_governor",
        &format!(
            "/sys/devices/system/cpu/cpu{}/cpufreq/scaling_governor",
            loop_cpu.unwrap_or(0)
        ),
        ": no cpufreq driver (usual on a VM, where the host sets the frequency)",
    );
    let cpuidle_driver = notes.read(
        "cpuidle_driver",
        "/sys/devices/system/cpu/cpuidle/current_driver",
        ": the kernel is built without cpuidle",
    );
    let rights = probe_rights(loop_cpu);
    note_rights_nulls(&rights, &mut notes.0);
    HostFacts {
        kernel_release,
        kernel_version,
        preempt_rt,
        cpus,
        loop_cpu,
        isolated_cpus,
        nohz_full_cpus,
        cmdline_rt_params,
        loop_cpu_isolated,
        loop_cpu_nohz_full,
        cpufreq_governor,
        cpuidle_driver,
        rights,
        null_reasons: notes.0,
    }
}

/// Notes why the rights' `None` fields are `None` (they change when `check` replaces the
/// probed rights by the claimed ones).
pub(super) fn note_rights_nulls(rights: &Rights, why: &mut BTreeMap<String, String>) {
    why.retain(|k, _| !k.starts_with("rights."));
    let mut note = |field: &str, reason: &str| why.insert(field.into(), reason.into());
    if rights.memory_locked.is_none() {
        note(
            "rights.memory_locked",
            "/proc/self/status or the memlock limit cannot be read, or the process is in a user \
             namespace (where its CAP_IPC_LOCK may not be the one the kernel checks)",
        );
    }
    if rights.cpu_latency_us.is_none() {
        note(
            "rights.cpu_latency_us",
            "/dev/cpu_dma_latency was not held (absent, or not writable: it needs root)",
        );
    }
    if rights.pinned_cpu.is_none() {
        note(
            "rights.pinned_cpu",
            "not pinned (a single core, or sched_setaffinity refused)",
        );
    }
}

/// Tries the rights `claim_realtime` takes without keeping any: SCHED_FIFO and the pinning on
/// a thread that then ends, `/dev/cpu_dma_latency` opened and closed (an open request with no
/// value written asks for nothing), and mlockall by the kernel's rule ([`mlockall_allowed`]).
fn probe_rights(cpu: Option<usize>) -> Rights {
    let tried = std::thread::Builder::new()
        .name("wiprig-probe".into())
        .spawn(move || {
            // SAFETY: plain syscalls on this short-lived thread with initialized arguments;
            // cpu_set_t is plain data, zeroed then filled by the libc macros.
            unsafe {
                let param = libc::sched_param {
                    sched_priority: RT_PRIORITY,
                };
                let fifo = libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0;
                // Ordinary again before moving to the loop's core: during a run, a SCHED_FIFO
                // thread there would queue behind the loop at its priority; an ordinary one
                // only runs while the loop sleeps.
                let other = libc::sched_param { sched_priority: 0 };
                libc::sched_setscheduler(0, libc::SCHED_OTHER, &other);
                let pinned = cpu.filter(|&c| {
                    let mut set: libc::cpu_set_t = std::mem::zeroed();
                    libc::CPU_SET(c, &mut set);
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
                });
                (fifo, pinned)
            }
        })
        .ok()
        .and_then(|t| t.join().ok());
    let (sched_fifo, pinned_cpu) = tried.unwrap_or((false, None));
    let cpu_latency_held = std::fs::File::options()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_ok();
    Rights {
        how: RightsHow::Probed,
        sched_fifo,
        memory_locked: mlockall_allowed(),
        cpu_latency_held,
        // What claim_realtime asks for.
        cpu_latency_us: cpu_latency_held.then_some(0),
        pinned_cpu,
    }
}

/// Whether `mlockall(MCL_CURRENT | MCL_FUTURE)` would succeed now, by the kernel's rule
/// (mm/mlock.c): CAP_IPC_LOCK, or a non-zero memlock limit the process's size fits in. Trying
/// it is no probe: locking is process-wide, and unlocking after would undo a run's lock.
fn mlockall_allowed() -> Option<bool> {
    // In a user namespace the capability shown is the namespace's, not the one the kernel
    // checks for mlockall; the rule cannot be applied from here.
    let uid_map = std::fs::read_to_string("/proc/self/uid_map").ok()?;
    if uid_map.split_whitespace().collect::<Vec<_>>() != ["0", "0", "4294967295"] {
        return None;
    }
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .map(str::trim)
    };
    // linux/capability.h; the libc crate does not define the capability numbers.
    const CAP_IPC_LOCK: u32 = 14;
    let cap_eff = u64::from_str_radix(field("CapEff:")?, 16).ok()?;
    if cap_eff & (1 << CAP_IPC_LOCK) != 0 {
        return Some(true);
    }
    let vm_kb: u64 = field("VmSize:")?
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct it is given.
    if unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) } != 0 {
        return None;
    }
    let cur = limit.rlim_cur;
    Some(cur != 0 && (cur == libc::RLIM_INFINITY || vm_kb.saturating_mul(1024) <= cur))
}

/// `uname -r` and `uname -v`.
fn uname() -> (Option<String>, Option<String>) {
    // SAFETY: utsname is plain data; uname fills it with NUL-terminated strings on success.
    unsafe {
        let mut u: libc::utsname = std::mem::zeroed();
        if libc::uname(&mut u) != 0 {
            return (None, None);
        }
        let s = |f: &[libc::c_char]| {
            std::ffi::CStr::from_ptr(f.as_ptr())
                .to_string_lossy()
                .into_owned()
        };
        (Some(s(&u.release)), Some(s(&u.version)))
    }
}

/// Parses a kernel CPU list ("0-3,6"); "" and "(null)" (a nohz_full mask never set) are empty.
fn parse_cpu_list(text: &str) -> Option<Vec<usize>> {
    let text = text.trim();
    if text.is_empty() || text == "(null)" {
        return Some(Vec::new());
    }
    let mut cpus = Vec::new();
    for part in text.split(',') {
        match part.split_once('-') {
            Some((a, b)) => cpus.extend(a.trim().parse::<usize>().ok()?..=b.trim().parse().ok()?),
            None => cpus.push(part.trim().parse().ok()?),
        }
    }
    Some(cpus)
}

/// The parameters on a kernel command line that bear on a real-time loop.
fn rt_params(cmdline: &str) -> Vec<String> {
    const KEYS: [&str; 10] = [
        "isolcpus",
        "nohz_full",
        "rcu_nocbs",
        "irqaffinity",
        "preempt",
        "idle",
        "intel_idle.max_cstate",
        "processor.max_cstate",
        "threadirqs",
        "cpufreq.default_governor",
    ];
    cmdline
        .split_whitespace()
        // Past "--" the words are init's, not the kernel's.
        .take_while(|w| *w != "--")
        .filter(|w| KEYS.contains(&w.split('=').next().unwrap_or(w)))
        .map(str::to_string)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_and_cmdline_parameters_parse() {
        assert_eq!(parse_cpu_list(""), Some(vec![]));
        assert_eq!(parse_cpu_list("(null)\n"), Some(vec![]));
        assert_eq!(parse_cpu_list("1-3,6"), Some(vec![1, 2, 3, 6]));
        assert_eq!(parse_cpu_list("x"), None);
        let cmd = "quiet isolcpus=1 nohz_full=1 idle=poll root=/dev/sda -- isolcpus=9";
        assert_eq!(rt_params(cmd), ["isolcpus=1", "nohz_full=1", "idle=poll"]);
    }

    #[test]
    fn every_null_fact_has_its_reason_and_the_facts_round_trip() {
        let f = facts();
        let v = serde_json::to_value(&f).unwrap();
        let mut nulls: Vec<String> = v
            .as_object()
            .unwrap()
            .iter()
            .filter(|(_, x)| x.is_null())
            .map(|(k, _)| k.clone())
            .collect();
        for (k, x) in v["rights"].as_object().unwrap() {
            if x.is_null() {
                nulls.push(format!("rights.{k}"));
            }
        }
        for k in &nulls {
            assert!(
                f.null_reasons.contains_key(k),
                "{k} is null without a reason"
            );
        }
        // And no reason for a field that is known.
        assert_eq!(f.null_reasons.len(), nulls.len(), "{:?}", f.null_reasons);
        assert_eq!(f.rights.how, RightsHow::Probed);
        let back: HostFacts = serde_json::from_value(v).unwrap();
        assert_eq!(back, f);
    }
}
