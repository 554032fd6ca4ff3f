//! `wiprig bench ...`: the benchmarks are their own binary, `wiprig-bench` (crate `bench/`),
//! built next to this one; this subcommand runs it with the same arguments, as cargo runs its
//! `cargo-*` subcommands, so the server carries none of the benchmark code.

use anyhow::Context;
use clap::Args;

#[derive(Debug, Args)]
#[command(disable_help_flag = true)]
pub struct BenchArgs {
    /// Everything `wiprig-bench` takes (`wiprig bench --help` shows it).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
}

/// Runs `wiprig-bench` from this binary's directory and returns its exit code.
pub fn run(args: &BenchArgs) -> anyhow::Result<std::process::ExitCode> {
    let me = std::env::current_exe().context("cannot find this binary's path")?;
    let bench = me.with_file_name(format!("wiprig-bench{}", std::env::consts::EXE_SUFFIX));
    if !bench.exists() {
        anyhow::bail!(
            "{} is missing: build it with `cargo build --release -p wiprig-bench` (or `cargo build --release`)",
            bench.display()
        );
    }
    let status = std::process::Command::new(&bench)
        .args(&args.args)
        .status()
        .with_context(|| format!("cannot run {}", bench.display()))?;
    Ok(std::process::ExitCode::from(
        status.code().map_or(2, |c| c.clamp(0, 255) as u8),
    ))
}
