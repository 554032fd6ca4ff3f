//! Command-line interface. Parsing is clap's; each subcommand lives in its own module and
//! returns `anyhow::Result` (the binary's edge), mapped here to the exit codes in
//! [`EXIT_CODES`].

mod agent;
mod bench;
mod carried_firmware;
mod check_host;
mod design;
mod gate;
mod mcap_out;
mod model;
mod progress;
mod run;
mod run_report;
mod search;
mod serve;
mod sigbus;
mod simulate;

use clap::{Parser, Subcommand};
use std::path::Path;
use std::process::ExitCode;
use wiprig_plant_emulator::Params;

/// The exit codes every subcommand keeps to, shown under `--help`.
pub const EXIT_CODES: &str = "Exit codes:
  0  success (`run`: every run passed)
  1  `run`: a run failed (a criterion, or the link to the DUT); `gate`: a metric regressed
  2  error: bad input, a run that could not be carried out, I/O
  3  `run`: no run failed, but in at least one the rig broke its own timing budget
     (a real-time run whose loop stalled): the DUT was not judged there";

/// Hardware-in-the-loop test rig for a wheeled inverted pendulum balancing controller.
#[derive(Debug, Parser)]
#[command(name = "wiprig", version, about, after_help = EXIT_CODES)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the linearization at the upright equilibrium (A, B, W, open-loop poles) as JSON.
    Model(model::ModelArgs),
    /// Simulate the open-loop plant (truth trajectory) for model validation.
    Simulate(simulate::SimulateArgs),
    /// Design the controller (LQR, discrete LQR, observer) and print gains as JSON (with the
    /// loop's delay margin) or a C header.
    Design(design::DesignArgs),
    /// Run a campaign file or a preset on the rig and judge it (exit 0 pass, 1 fail, 2 error,
    /// 3 invalid: the rig broke its timing budget).
    Run(run::RunArgs),
    /// Gate a candidate report against a baseline (both `wiprig run --json`): per scenario and
    /// metric, a regression beyond the metric's tolerance and the noise (bootstrap CI) fails it
    /// (exit 0 none regressed, 1 one did, 2 bad input).
    Gate(gate::GateArgs),
    /// Search a campaign's `search` section: the push that breaks the controller, its smallest
    /// form and the envelope it survives (exit 0 when the search ran, whatever it found; 2 error).
    Search(search::SearchArgs),
    /// List the built-in presets, or print one's spec (`presets show NAME`) as a starting point
    /// for a campaign file of your own.
    Presets(PresetsArgs),
    /// Run the HTTP API server.
    Serve(serve::ServeArgs),
    /// Run a rig agent on this host: take runs from a server, carry them out on this host's
    /// links, devices and firmware, and report them back (outbound HTTP only).
    Agent(agent::AgentArgs),
    /// Measure the performance figures next to their baselines (targets reported, not enforced):
    /// runs the `wiprig-bench` binary built next to this one.
    Bench(bench::BenchArgs),
    /// Be the Rust firmware on a serial port (what the pty link starts: the same code as the
    /// `wiprig-firmware` binary); runs until the port closes.
    Firmware(wiprig_firmware::command::FirmwareArgs),
    /// Measure the timing this host gives a real-time loop and the highest rate within the rig's
    /// budget (exit 0 when the check ran, whatever the verdict; 2 error).
    CheckHost(check_host::CheckHostArgs),
}

#[derive(Debug, clap::Args)]
struct PresetsArgs {
    #[command(subcommand)]
    show: Option<PresetsCommand>,
}

#[derive(Debug, Subcommand)]
enum PresetsCommand {
    /// Print a preset's full campaign spec as JSON (`wiprig presets show paper-b > mine.json`).
    Show {
        /// The preset's name (`wiprig presets` lists them).
        name: String,
    },
}

/// Runs the CLI and returns the process exit code.
pub fn main() -> ExitCode {
    // This binary is the Rust firmware too (`wiprig firmware`): the pty link starts it, so an
    // installed `wiprig` alone runs every preset.
    crate::rig::link::FirmwareCommand::serve_from_self(&["firmware"]);
    // And it carries the C firmware its build compiled (build.rs), when a C compiler was there.
    carried_firmware::offer();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // clap prints help/version to stdout with exit 0, usage errors with exit 2.
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let result = match cli.command {
        Command::Run(args) => {
            return match run::run(&args) {
                Ok(run::Outcome::AllPassed) => ExitCode::SUCCESS,
                Ok(run::Outcome::SomeFailed) => ExitCode::from(1),
                Ok(run::Outcome::SomeInvalid) => ExitCode::from(3),
                Err(e) => {
                    eprintln!("wiprig: error: {e:#}");
                    ExitCode::from(2)
                }
            };
        }
        Command::Presets(args) => match args.show {
            None => list_presets(),
            Some(PresetsCommand::Show { name }) => show_preset(&name),
        },
        Command::Firmware(args) => wiprig_firmware::command::run(&args, "wiprig firmware"),
        Command::Gate(args) => return gate::main(&args),
        Command::Search(args) => search::run(&args),
        Command::Model(args) => model::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Serve(args) => serve::run(&args),
        Command::Agent(args) => agent::run(&args),
        Command::Design(args) => design::run(&args),
        Command::Bench(args) => {
            return bench::run(&args).unwrap_or_else(|e| {
                eprintln!("wiprig: error: {e:#}");
                ExitCode::from(2)
            });
        }
        Command::CheckHost(args) => check_host::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wiprig: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn list_presets() -> anyhow::Result<()> {
    let presets = crate::rig::presets::PRESETS;
    let width = presets.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
    let mut out = String::new();
    for (name, about) in presets {
        out.push_str(&format!("{name:<width$}  {about}\n"));
    }
    emit(&out)
}

fn show_preset(name: &str) -> anyhow::Result<()> {
    let Some(text) = crate::rig::presets::preset_json(name) else {
        let known: Vec<_> = crate::rig::presets::PRESETS
            .iter()
            .map(|(n, _)| *n)
            .collect();
        anyhow::bail!("no preset `{name}` (known: {})", known.join(", "));
    };
    let value: serde_json::Value = serde_json::from_str(text)?;
    emit(&(serde_json::to_string_pretty(&value)? + "\n"))
}

/// Writes `text` to the file `path`, or to stdout when `path` is `-`.
fn write_output(path: &Path, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    if path.as_os_str() == "-" {
        emit(text)
    } else {
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
    }
}

/// `s` as XML text or an attribute's value.
fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes command output to stdout. A closed pipe (`wiprig model | head`) ends the output
/// quietly, as in any Unix filter, instead of panicking the way `println!` does.
fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// Loads `--params FILE` (JSON or TOML by extension), or the reference set.
fn load_params(path: Option<&Path>) -> anyhow::Result<Params> {
    let Some(path) = path else {
        return Ok(Params::reference());
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read parameter file {}: {e}", path.display()))?;
    Params::from_file_contents(&path.to_string_lossy(), &text)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}
