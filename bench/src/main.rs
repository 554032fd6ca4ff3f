//! `wiprig-bench [--json] [--quick] [--with-peer] [--only NAME,...]` (also `wiprig bench ...`):
//! the performance figures next to their baselines. Exit 0 when every figure was measured,
//! whatever the targets say (they are reported, met or not); 2 when one could not be.

use clap::Parser;
use std::process::ExitCode;
use wiprig_bench::{self as bench, Options};

/// Measure wiprig's performance figures, each next to its baseline in the same run (targets
/// are reported, not enforced).
#[derive(Debug, Parser)]
#[command(
    name = "wiprig-bench",
    version,
    after_help = "Exit status: 0 every figure was measured (met or not), 2 one could not be."
)]
struct BenchArgs {
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Short real-time runs and fewer repetitions (a smoke test, seconds not minutes).
    #[arg(long)]
    quick: bool,
    /// Also run the Python peer (creates bench/peer/.venv from PyPI when missing).
    #[arg(long)]
    with_peer: bool,
    /// Only these sections: lockstep, peer, realtime, store, api, sweep.
    #[arg(long, value_delimiter = ',', value_name = "NAME,...")]
    only: Vec<String>,
}

fn main() -> ExitCode {
    let args = BenchArgs::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wiprig-bench: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let opts = Options {
        quick: args.quick,
        with_peer: args.with_peer,
        only: args.only.clone(),
        verbose: true,
    };
    let report = bench::run(&opts)?;
    let text = if args.json {
        let mut s = serde_json::to_string_pretty(&report)?;
        s.push('\n');
        s
    } else {
        report.to_text()
    };
    // A closed pipe (`wiprig-bench | head`) ends the output quietly.
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}
