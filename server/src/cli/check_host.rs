//! `wiprig check-host [--seconds N] [--rate-hz R] [--json]`: what a real-time run can expect on
//! this host, before anyone books a campaign (see `rig::host` and docs/check-host.md). Exit 0
//! when the check ran, whatever its verdict; 2 on an error.

use crate::rig::host::{self, HostReport, MAX_CHECK_SECONDS, MAX_RATE_HZ};
use clap::Args;

#[derive(Debug, Args)]
#[command(
    after_help = "Exit codes: 0 the check ran (whatever the verdict: a host that holds no rate \
                  is a finding, not an error), 2 an error (bad arguments included). See \
                  docs/check-host.md."
)]
pub struct CheckHostArgs {
    /// Seconds of bare timer per rate (0 < S <= 60); longer sees rarer stalls.
    // Negative numbers are values here, so that the error names the option (not "unexpected
    // argument '-1'").
    #[arg(long, value_name = "S", default_value_t = 5.0, value_parser = parse_seconds,
          allow_negative_numbers = true)]
    seconds: f64,
    /// Check only this rate (Hz, 1 to 10000) instead of 1, 2, 5 and 10 kHz.
    #[arg(long, value_name = "R", allow_negative_numbers = true,
          value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_RATE_HZ)))]
    rate_hz: Option<u32>,
    /// Print the report as one JSON document instead of a table.
    #[arg(long)]
    json: bool,
}

fn parse_seconds(text: &str) -> Result<f64, String> {
    let s: f64 = text
        .parse()
        .map_err(|_| format!("not a number of seconds: {text:?}"))?;
    if s > 0.0 && s <= MAX_CHECK_SECONDS {
        Ok(s)
    } else {
        Err(format!(
            "must be more than 0 and at most {MAX_CHECK_SECONDS}"
        ))
    }
}

pub fn run(args: &CheckHostArgs) -> anyhow::Result<()> {
    let rates = match args.rate_hz {
        Some(r) => vec![r],
        None => host::CHECK_RATES_HZ.to_vec(),
    };
    let report = host::check(args.seconds, &rates)?;
    let text = if args.json {
        serde_json::to_string_pretty(&report)? + "\n"
    } else {
        to_text(&report)
    };
    super::emit(&text)
}

/// `Some(x)` shown, `None` as "unknown (why)".
fn known<T>(value: Option<T>, show: impl Fn(T) -> String, r: &HostReport, field: &str) -> String {
    match value {
        Some(v) => show(v),
        None => match r.facts.null_reasons.get(field) {
            Some(why) => format!("unknown ({why})"),
            None => "unknown".into(),
        },
    }
}

fn yes(b: bool) -> String {
    if b { "yes" } else { "no" }.into()
}

fn cpus(list: Vec<usize>) -> String {
    if list.is_empty() {
        "none".into()
    } else {
        list.iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(",")
    }
}

fn to_text(r: &HostReport) -> String {
    let f = &r.facts;
    let rights = &f.rights;
    let mut out = String::new();
    let mut line = |label: &str, value: String| out.push_str(&format!("{label:<22}{value}\n"));
    let kernel = match (&f.kernel_release, &f.kernel_version) {
        (Some(rel), Some(ver)) => Some(format!("{rel} {ver}")),
        _ => None,
    };
    line("kernel", known(kernel, |k| k, r, "kernel_version"));
    line("PREEMPT_RT", known(f.preempt_rt, yes, r, "preempt_rt"));
    line(
        "loop core",
        known(
            f.loop_cpu,
            |c| format!("cpu {c} of {}", f.cpus),
            r,
            "loop_cpu",
        ),
    );
    line("SCHED_FIFO", yes(rights.sched_fifo));
    line(
        "memory locked",
        known(rights.memory_locked, yes, r, "rights.memory_locked"),
    );
    line(
        "cpu_dma_latency held",
        match rights.cpu_latency_us {
            Some(us) if rights.cpu_latency_held => format!("yes ({us} us)"),
            _ => "no".into(),
        },
    );
    line(
        "pinned to",
        known(
            rights.pinned_cpu,
            |c| format!("cpu {c}"),
            r,
            "rights.pinned_cpu",
        ),
    );
    line(
        "isolated (isolcpus)",
        known(f.isolated_cpus.clone(), cpus, r, "isolated_cpus"),
    );
    line(
        "nohz_full",
        known(f.nohz_full_cpus.clone(), cpus, r, "nohz_full_cpus"),
    );
    line(
        "kernel command line",
        known(
            f.cmdline_rt_params.clone(),
            |p| {
                if p.is_empty() {
                    "no real-time parameters".into()
                } else {
                    p.join(" ")
                }
            },
            r,
            "cmdline_rt_params",
        ),
    );
    line(
        "cpufreq governor",
        known(f.cpufreq_governor.clone(), |g| g, r, "cpufreq_governor"),
    );
    line(
        "cpuidle driver",
        known(f.cpuidle_driver.clone(), |d| d, r, "cpuidle_driver"),
    );
    line(
        &format!("steal, cpu {}", r.steal_cpu),
        match r.steal_ms {
            Some(ms) => format!("{ms:.0} ms over the check"),
            None => "unknown (/proc/stat has no steal for it)".into(),
        },
    );
    let b = &r.budget;
    out.push_str(&format!(
        "\nbare timer, {} s per rate; budget: worst wake <= {:.1} ms, overruns <= {:.2} % \
         ({} plant, unstable pole {:+.3} 1/s)\n",
        r.seconds_per_rate,
        b.max_stall_ms,
        100.0 * b.max_overrun_rate,
        b.plant,
        b.unstable_pole
    ));
    out.push_str(&format!(
        "{:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>8} {:>6}  held\n",
        "rate Hz", "samples", "p50 us", "p99 us", "max us", "overruns", "rate %", "steal"
    ));
    for x in &r.rates {
        let steal = x.steal_ms.map_or("?".into(), |s| format!("{s:.0}ms"));
        out.push_str(&format!(
            "{:>8} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9} {:>8.3} {:>6}  {}\n",
            x.rate_hz,
            x.samples,
            x.late_p50_us,
            x.late_p99_us,
            x.late_max_us,
            x.overruns,
            100.0 * x.overrun_rate,
            steal,
            match &x.breach {
                None => "yes".into(),
                Some(why) => format!("no: {why}"),
            }
        ));
    }
    let v = &r.verdict;
    let rate = v
        .max_rate_hz
        .map_or("no rate held".into(), |hz| format!("up to {hz} Hz"));
    out.push_str(&format!("\nverdict: {rate}\n  {}\n", v.reason));
    if !rights.sched_fifo {
        out.push_str(
            "note: SCHED_FIFO was refused; real-time runs will be preempted by ordinary work \
             (raise `ulimit -r` or grant CAP_SYS_NICE)\n",
        );
    }
    out
}
