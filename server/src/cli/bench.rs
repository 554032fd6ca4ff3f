//! `wiprig bench [--json] [--quick] [--with-peer] [--only NAME,...]`: the performance figures of
//! issue 8 next to their baselines (see `server/src/bench`). Exit 0 when every figure was
//! measured, whatever the targets say (they are reported, met or not); 2 when one could not be.

use crate::bench::{self, Options};
use clap::Args;

#[derive(Debug, Args)]
pub struct BenchArgs {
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

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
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
    super::emit(&text)
}
