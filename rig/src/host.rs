//! What a real-time run can expect on this host: the bare timer (the real-time loop's way of
//! waiting for its deadlines, with its scheduling, and no work and no link) at the rig's rates,
//! the facts of the host that decide its timing (rights, PREEMPT_RT, isolated cores, governor,
//! cpuidle), and the highest rate whose real-time budget the bare timer held.
//!
//! One implementation: `wiprig bench` takes its baseline from `bare_timer` and `steal_ms` here,
//! so the check and the bench's "bare timer" figures are the same measurement. A run adds its
//! work and its link to the bare timer's lateness, so the verdict is an upper bound for a run,
//! never a promise.
//!
//! Every fact that cannot be read is `None` (JSON `null`) with the reason in
//! [`HostFacts::null_reasons`]; nothing is inferred from a missing file.

use super::budget::{DEFAULT_MAX_OVERRUN_RATE, MAX_TILT_MODE_GROWTH, default_max_stall_s};
use super::os::{claim_realtime, loop_cpu, release_realtime};
use super::realtime::spin_window;
use super::result::RealtimeSetup;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use wiprig_plant_emulator::{Linearization, Params};

mod probe;
pub use probe::facts;

/// The rates checked when none is asked for: the rig's real-time rates, 1 to 10 kHz.
pub const CHECK_RATES_HZ: [u32; 4] = [1000, 2000, 5000, 10_000];
/// The longest check per rate (s): longer belongs in a campaign.
pub const MAX_CHECK_SECONDS: f64 = 60.0;
/// The highest rate the rig runs (Hz).
pub const MAX_RATE_HZ: u32 = 10_000;

/// How the rights in [`Rights`] were found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RightsHow {
    /// Taken by the bare timer's threads, as a run takes them ([`check`]).
    Claimed,
    /// Tried without taking anything that lasts ([`facts`]); see [`Rights`].
    Probed,
}

/// The real-time treatment the loop asks for, and whether it gets it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rights {
    pub how: RightsHow,
    /// SCHED_FIFO at the loop's priority was granted (needs CAP_SYS_NICE or `ulimit -r`).
    pub sched_fifo: bool,
    /// `mlockall` worked. Probed: the kernel's rule for it (CAP_IPC_LOCK, or the process fits
    /// the memlock limit), because actually locking is process-wide and would be undone for a
    /// run in progress by the probe's unlocking.
    pub memory_locked: Option<bool>,
    /// `/dev/cpu_dma_latency` could be opened for writing and so held (idle CPUs poll).
    pub cpu_latency_held: bool,
    /// The wake-up latency limit held (us); `None` when it was not held.
    pub cpu_latency_us: Option<u32>,
    /// The core the loop was pinned to; `None` on a single core (the loop is not pinned).
    pub pinned_cpu: Option<usize>,
}

/// The host's real-time facts: cheap to read, no waiting ([`facts`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostFacts {
    /// `uname -r`.
    pub kernel_release: Option<String>,
    /// `uname -v` (names the preemption model: PREEMPT_DYNAMIC, PREEMPT_RT, ...).
    pub kernel_version: Option<String>,
    /// `/sys/kernel/realtime` is 1 or `uname -v` says PREEMPT_RT.
    pub preempt_rt: Option<bool>,
    pub cpus: usize,
    /// The core the real-time loop takes (the last); `None` on a single core.
    pub loop_cpu: Option<usize>,
    /// `/sys/devices/system/cpu/isolated` (isolcpus): empty when none.
    pub isolated_cpus: Option<Vec<usize>>,
    /// `/sys/devices/system/cpu/nohz_full`: empty when none.
    pub nohz_full_cpus: Option<Vec<usize>>,
    /// The real-time parameters on the kernel command line (`isolcpus=`, `nohz_full=`, ...).
    pub cmdline_rt_params: Option<Vec<String>>,
    pub loop_cpu_isolated: Option<bool>,
    pub loop_cpu_nohz_full: Option<bool>,
    /// The cpufreq governor of the loop's core (`performance` is what a loop wants).
    pub cpufreq_governor: Option<String>,
    /// `/sys/devices/system/cpu/cpuidle/current_driver` (`none` when cpuidle has no driver).
    pub cpuidle_driver: Option<String>,
    pub rights: Rights,
    /// Why each `null` field is null, by field name (`rights.memory_locked` for nested ones).
    pub null_reasons: BTreeMap<String, String>,
}

/// The stall and overrun budget of the rig's real-time runs, for the reference plant
/// (`rig::budget`): what "held" means in the verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostBudget {
    /// The parameter set the unstable pole is from.
    pub plant: String,
    /// Its unstable open-loop pole (1/s).
    pub unstable_pole: f64,
    /// The tilt-mode growth one stall may cause (0.07: a factor 1.07).
    pub max_tilt_mode_growth: f64,
    /// A rate holds when its worst lateness is at most this.
    pub max_stall_ms: f64,
    /// ... and at most this share of its periods overran.
    pub max_overrun_rate: f64,
}

/// The bare timer at one rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RateFigures {
    pub rate_hz: u32,
    pub period_us: f64,
    /// How long it ran (samples / rate).
    pub seconds: f64,
    pub samples: u64,
    /// How late the timer woke after each deadline.
    pub late_p50_us: f64,
    pub late_p99_us: f64,
    pub late_max_us: f64,
    /// Wakes at least one whole period late.
    pub overruns: u64,
    pub overrun_rate: f64,
    /// Hypervisor steal on the loop's core while this rate ran (10 ms ticks).
    pub steal_ms: Option<f64>,
    /// Whether this rate's figures are within the budget ([`breach`]).
    pub held: bool,
    /// How they broke it, when they did.
    pub breach: Option<String>,
}

/// The highest rate the host held, by the rule of [`verdict`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// `None` when no rate held.
    pub max_rate_hz: Option<u32>,
    pub reason: String,
}

/// The whole check ([`check`]): facts, budget, per-rate figures and the verdict they give.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostReport {
    /// The facts; `rights` as the timer's threads got them (all rates: a right counts as
    /// granted when every rate's claim got it).
    pub facts: HostFacts,
    /// How long each rate was asked to run (s).
    pub seconds_per_rate: f64,
    /// The core whose steal is reported.
    pub steal_cpu: usize,
    /// Hypervisor steal on that core over the whole check (ms, 10 ms ticks).
    pub steal_ms: Option<f64>,
    pub budget: HostBudget,
    /// By rate, lowest first.
    pub rates: Vec<RateFigures>,
    pub verdict: Verdict,
}

/// Why a check could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckError {
    #[error("seconds per rate must be in (0, {MAX_CHECK_SECONDS}], got {0}")]
    Seconds(f64),
    #[error("a rate must be in 1..={MAX_RATE_HZ} Hz, got {0}")]
    Rate(u32),
    #[error("no rate to check")]
    NoRates,
    #[error("the open-loop poles of the reference plant did not converge")]
    Model,
}

/// The budget for the reference plant: its largest open-loop pole through
/// [`default_max_stall_s`], and [`DEFAULT_MAX_OVERRUN_RATE`].
pub fn reference_budget() -> Option<HostBudget> {
    let poles = Linearization::analytic(&Params::reference()).open_loop_poles()?;
    let lambda = poles.iter().map(|p| p.re).fold(f64::NEG_INFINITY, f64::max);
    lambda.is_finite().then(|| HostBudget {
        plant: "reference".into(),
        unstable_pole: lambda,
        max_tilt_mode_growth: MAX_TILT_MODE_GROWTH,
        max_stall_ms: default_max_stall_s(lambda) * 1e3,
        max_overrun_rate: DEFAULT_MAX_OVERRUN_RATE,
    })
}

/// Runs the bare timer for `seconds` at each of `rates` (Hz; at least one period each) and
/// judges the figures against [`reference_budget`]. Blocks for about `seconds * rates.len()`
/// (call it off an async runtime). It takes SCHED_FIFO, locked memory and the loop's core as a
/// run does, so it must not overlap a real-time run: it would compete for that core, and its
/// release unlocks the process's memory.
pub fn check(seconds: f64, rates: &[u32]) -> Result<HostReport, CheckError> {
    if !(seconds > 0.0 && seconds <= MAX_CHECK_SECONDS) {
        return Err(CheckError::Seconds(seconds));
    }
    if let Some(&bad) = rates.iter().find(|&&r| r == 0 || r > MAX_RATE_HZ) {
        return Err(CheckError::Rate(bad));
    }
    let mut rates = rates.to_vec();
    rates.sort_unstable();
    rates.dedup();
    if rates.is_empty() {
        return Err(CheckError::NoRates);
    }
    let budget = reference_budget().ok_or(CheckError::Model)?;
    let mut facts = facts();
    let steal_cpu = loop_cpu().unwrap_or(0);
    let steal_start = steal_ms(steal_cpu);
    let mut figures = Vec::new();
    let mut setups = Vec::new();
    for &rate_hz in &rates {
        let period = 1.0 / f64::from(rate_hz);
        let before = steal_ms(steal_cpu);
        let run = bare_timer(rate_hz, Duration::from_secs_f64(seconds.max(period)));
        let steal = steal_ms(steal_cpu).zip(before).map(|(b, a)| b - a);
        let mut f = rate_figures(rate_hz, &run.late_us, steal);
        f.breach = breach(&f, &budget);
        f.held = f.breach.is_none();
        figures.push(f);
        setups.push(run.setup);
    }
    let steal = steal_ms(steal_cpu).zip(steal_start).map(|(b, a)| b - a);
    facts.rights = claimed_rights(&setups);
    probe::note_rights_nulls(&facts.rights, &mut facts.null_reasons);
    let verdict = verdict(&figures, &budget);
    Ok(HostReport {
        facts,
        seconds_per_rate: seconds,
        steal_cpu,
        steal_ms: steal,
        budget,
        rates: figures,
        verdict,
    })
}

/// The figures of one rate from its sorted lateness samples (us).
pub fn rate_figures(rate_hz: u32, sorted_late_us: &[f64], steal_ms: Option<f64>) -> RateFigures {
    let period_us = 1e6 / f64::from(rate_hz);
    let samples = sorted_late_us.len() as u64;
    let overruns = sorted_late_us.iter().filter(|&&l| l >= period_us).count() as u64;
    RateFigures {
        rate_hz,
        period_us,
        seconds: samples as f64 / f64::from(rate_hz),
        samples,
        late_p50_us: quantile(sorted_late_us, 0.5),
        late_p99_us: quantile(sorted_late_us, 0.99),
        late_max_us: sorted_late_us.last().copied().unwrap_or(f64::NAN),
        overruns,
        overrun_rate: overruns as f64 / samples.max(1) as f64,
        steal_ms,
        held: false,
        breach: None,
    }
}

/// Nearest-rank quantile of sorted samples (the bench's definition); NaN when empty.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// How one rate's figures break `budget` (`None`: held). The same rule as a run's
/// `BudgetWatch`: a wake later than the stall budget, or more overruns than the rate allows.
/// A rate with no samples proves nothing and does not hold.
pub fn breach(f: &RateFigures, budget: &HostBudget) -> Option<String> {
    if f.samples == 0 {
        return Some("no samples".into());
    }
    let mut why = Vec::new();
    // A NaN lateness is not a held budget.
    if f.late_max_us.is_nan() || f.late_max_us > budget.max_stall_ms * 1e3 {
        why.push(format!(
            "the timer woke {:.1} ms late (budget {:.1} ms)",
            f.late_max_us / 1e3,
            budget.max_stall_ms
        ));
    }
    if f.overruns as f64 > budget.max_overrun_rate * f.samples as f64 {
        why.push(format!(
            "{} of {} periods overran ({:.2} %, budget {:.2} %)",
            f.overruns,
            f.samples,
            100.0 * f.overrun_rate,
            100.0 * budget.max_overrun_rate
        ));
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// The highest rate that held the budget AND every lower rate checked held it too; `None` when
/// the lowest did not. A lower rate's failure caps the verdict because a stall is the host's,
/// not the rate's: one that hit the 1 kHz check can hit a 10 kHz run the same way, and a higher
/// rate that passed only missed it by luck of a few seconds' sample. Recomputed from the
/// figures (their `held` fields are not trusted).
pub fn verdict(rates: &[RateFigures], budget: &HostBudget) -> Verdict {
    let mut sorted: Vec<&RateFigures> = rates.iter().collect();
    sorted.sort_by_key(|f| f.rate_hz);
    let Some(lowest) = sorted.first() else {
        return Verdict {
            max_rate_hz: None,
            reason: "no rate was checked".into(),
        };
    };
    let mut held = None;
    for f in &sorted {
        if let Some(why) = breach(f, budget) {
            let reason = match held {
                None => format!("no rate held the budget: at {} Hz {why}", f.rate_hz),
                Some(r) => format!(
                    "held from {} Hz up to {r} Hz; at {} Hz {why}",
                    lowest.rate_hz, f.rate_hz
                ),
            };
            return Verdict {
                max_rate_hz: held,
                reason,
            };
        }
        held = Some(f.rate_hz);
    }
    Verdict {
        max_rate_hz: held,
        reason: format!(
            "every rate checked held the budget ({} to {} Hz)",
            lowest.rate_hz,
            held.unwrap_or_default()
        ),
    }
}

/// The bare timer's sorted lateness samples and the scheduling its thread got.
pub struct TimerRun {
    /// How late each wake was after its deadline (us), sorted.
    pub late_us: Vec<f64>,
    pub setup: RealtimeSetup,
}

/// A loop that only waits for its deadlines: sleep until the spin window before (200 us, a
/// quarter period at high rates), then spin, as the real-time loop does, on a thread with the
/// same scheduling (SCHED_FIFO, memory locked, pinned to the last core, idle CPUs polling,
/// where permitted).
pub fn bare_timer(rate_hz: u32, duration: Duration) -> TimerRun {
    let cpu = loop_cpu();
    let period = Duration::from_secs_f64(1.0 / f64::from(rate_hz));
    std::thread::spawn(move || {
        let claim = claim_realtime(cpu, true, period);
        let setup = claim.setup;
        let late_us = bare_timer_loop(rate_hz, duration);
        release_realtime(claim);
        TimerRun { late_us, setup }
    })
    .join()
    .expect("the bare timer thread panicked")
}

/// Sleeps until `spin` before `deadline` in one sleep, then spins to it: how the bare timer and
/// the bench's PTY echo meet their deadlines.
pub fn sleep_then_spin(deadline: Instant, spin: Duration) {
    let now = Instant::now();
    if now + spin < deadline {
        std::thread::sleep(deadline - spin - now);
    }
    while Instant::now() < deadline {
        std::hint::spin_loop();
    }
}

fn bare_timer_loop(rate_hz: u32, duration: Duration) -> Vec<f64> {
    let period = Duration::from_secs_f64(1.0 / f64::from(rate_hz));
    let spin = spin_window(period);
    let n = (duration.as_secs_f64() * f64::from(rate_hz)) as u32;
    let epoch = Instant::now() + period;
    let mut out = Vec::with_capacity(n as usize);
    for k in 0..n {
        let deadline = epoch + period * k;
        sleep_then_spin(deadline, spin);
        out.push(Instant::now().duration_since(deadline).as_secs_f64() * 1e6);
    }
    out.sort_by(f64::total_cmp);
    out
}

/// Time the hypervisor has taken from `cpu` since boot ("steal", /proc/stat), in ms; `None` off
/// Linux or where the kernel does not account it. USER_HZ ticks: 10 ms resolution.
pub fn steal_ms(cpu: usize) -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let name = format!("cpu{cpu}");
    let line = stat
        .lines()
        .find(|l| l.split_whitespace().next() == Some(name.as_str()))?;
    // cpuN user nice system idle iowait irq softirq steal ...
    let ticks: f64 = line.split_whitespace().nth(8)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| ticks * 1e3 / hz as f64)
}

/// The rights every rate's claim got (the weakest of them, so a right is only reported granted
/// when the whole check had it).
fn claimed_rights(setups: &[RealtimeSetup]) -> Rights {
    let all = |f: fn(&RealtimeSetup) -> bool| !setups.is_empty() && setups.iter().all(f);
    let same = |f: fn(&RealtimeSetup) -> Option<u32>| {
        let first = setups.first().and_then(f);
        setups
            .iter()
            .all(|s| f(s) == first)
            .then_some(first)
            .flatten()
    };
    let cpu_latency_us = same(|s| s.cpu_latency_us);
    let first_cpu = setups.first().and_then(|s| s.cpu);
    Rights {
        how: RightsHow::Claimed,
        sched_fifo: all(|s| s.sched_fifo),
        memory_locked: Some(all(|s| s.memory_locked)),
        cpu_latency_held: all(|s| s.cpu_latency_us.is_some()) && cpu_latency_us.is_some(),
        cpu_latency_us,
        pinned_cpu: setups
            .iter()
            .all(|s| s.cpu == first_cpu)
            .then_some(first_cpu)
            .flatten(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn budget() -> HostBudget {
        reference_budget().unwrap()
    }

    /// Figures at `rate_hz` with `samples` wakes, the worst `max_us` late, `overruns` of them a
    /// period or more late.
    fn fig(rate_hz: u32, samples: usize, max_us: f64, overruns: usize) -> RateFigures {
        let period_us = 1e6 / f64::from(rate_hz);
        let mut late = vec![5.0; samples];
        for l in late.iter_mut().rev().take(overruns) {
            *l = period_us;
        }
        *late.last_mut().unwrap() = max_us.max(late[samples - 1]);
        rate_figures(rate_hz, &late, None)
    }

    #[test]
    fn the_budget_is_the_reference_plants() {
        let b = budget();
        assert!(
            (b.unstable_pole - 3.318).abs() < 1e-3,
            "{}",
            b.unstable_pole
        );
        assert!((b.max_stall_ms - 20.39).abs() < 0.1, "{}", b.max_stall_ms);
        assert_eq!(b.max_overrun_rate, 0.01);
    }

    #[test]
    fn figures_count_wakes_a_whole_period_late_as_overruns() {
        let f = rate_figures(1000, &[1.0, 2.0, 999.9, 1000.0, 3000.0], Some(0.0));
        assert_eq!((f.samples, f.overruns), (5, 2));
        assert_eq!((f.late_p50_us, f.late_max_us), (999.9, 3000.0));
        assert!((f.overrun_rate - 0.4).abs() < 1e-12);
        assert!((f.seconds - 0.005).abs() < 1e-12);
    }

    #[test]
    fn a_stall_over_budget_does_not_hold() {
        let b = budget();
        assert_eq!(breach(&fig(1000, 10_000, 20_000.0, 0), &b), None);
        let why = breach(&fig(1000, 10_000, 25_000.0, 0), &b).unwrap();
        assert_eq!(why, "the timer woke 25.0 ms late (budget 20.4 ms)");
        let v = verdict(&[fig(1000, 10_000, 25_000.0, 0)], &b);
        assert_eq!(v.max_rate_hz, None);
        assert!(
            v.reason.contains("no rate held") && v.reason.contains("25.0 ms"),
            "{}",
            v.reason
        );
    }

    #[test]
    fn overruns_over_the_rate_do_not_hold() {
        let b = budget();
        // 1 % exactly holds, as in a run's budget watch; one more does not.
        assert_eq!(breach(&fig(1000, 1000, 1500.0, 10), &b), None);
        let why = breach(&fig(1000, 1000, 1500.0, 11), &b).unwrap();
        assert!(why.contains("11 of 1000 periods overran (1.10 %"), "{why}");
        // Both broken: both named.
        let why = breach(&fig(1000, 1000, 30_000.0, 50), &b).unwrap();
        assert!(
            why.contains("ms late") && why.contains("50 of 1000"),
            "{why}"
        );
    }

    #[test]
    fn the_verdict_is_the_highest_rate_held_with_every_lower_one() {
        let b = budget();
        let ok = |r| fig(r, 1000, 50.0, 0);
        let all = [ok(1000), ok(2000), ok(5000), ok(10_000)];
        assert_eq!(verdict(&all, &b).max_rate_hz, Some(10_000));
        // 5 kHz overran: capped at 2 kHz, and the reason names 5 kHz's figure.
        let capped = [ok(10_000), fig(5000, 1000, 400.0, 30), ok(1000), ok(2000)];
        let v = verdict(&capped, &b);
        assert_eq!(v.max_rate_hz, Some(2000));
        assert!(v.reason.contains("at 5000 Hz 30 of 1000"), "{}", v.reason);
        // A lower rate that failed caps the verdict even when higher ones passed.
        let low_failed = [fig(1000, 1000, 40_000.0, 0), ok(2000), ok(5000), ok(10_000)];
        assert_eq!(verdict(&low_failed, &b).max_rate_hz, None);
        assert_eq!(verdict(&[], &b).max_rate_hz, None);
    }

    #[test]
    fn a_rate_without_samples_or_with_nan_does_not_hold() {
        let b = budget();
        assert!(breach(&rate_figures(1000, &[], None), &b).is_some());
        assert!(breach(&rate_figures(1000, &[f64::NAN], None), &b).is_some());
    }

    #[test]
    fn a_short_check_reports_every_rate_and_its_verdict_follows() {
        let r = check(0.05, &[2000, 1000]).unwrap();
        assert_eq!(
            r.rates.iter().map(|f| f.rate_hz).collect::<Vec<_>>(),
            [1000, 2000]
        );
        assert_eq!(r.rates[0].samples, 50);
        assert_eq!(r.verdict, verdict(&r.rates, &r.budget));
        assert_eq!(r.facts.rights.how, RightsHow::Claimed);
        // The bare timer's samples are sorted for the bench's quantiles.
        let run = bare_timer(1000, Duration::from_millis(20));
        assert!(run.late_us.windows(2).all(|w| w[0] <= w[1]));
    }
}
