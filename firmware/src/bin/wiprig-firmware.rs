//! `wiprig-firmware`: the Rust build of the balancing controller, speaking the wiprig protocol
//! on a serial port (a real UART, a USB adapter, or a pseudo-terminal the rig spawned it on).
//! Runs until the port closes; exit 0 then, 2 on an error.

use clap::Parser;
use std::process::ExitCode;
use wiprig_firmware::command::{self, FirmwareArgs};

/// Rust firmware of the wheeled-inverted-pendulum controller on a serial port.
#[derive(Debug, Parser)]
#[command(name = "wiprig-firmware", version, about)]
struct Cli {
    #[command(flatten)]
    args: FirmwareArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match command::run(&cli.args, "wiprig-firmware") {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wiprig-firmware: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
