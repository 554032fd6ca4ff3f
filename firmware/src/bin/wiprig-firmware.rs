//! `wiprig-firmware`: the Rust build of the balancing controller, speaking the wiprig protocol
//! on a serial port (a real UART, a USB adapter, or a pseudo-terminal the rig spawned it on).
//! Runs until the port closes; exit 0 then, 2 on an error.

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use wiprig_firmware::controller::{HfmcConfig, ObserverChoice};
use wiprig_firmware::design::DesignSpec;
use wiprig_firmware::reference::{self, BuildOptions};
use wiprig_plant_emulator::Params;

/// Rust firmware of the wheeled-inverted-pendulum controller on a serial port.
#[derive(Debug, Parser)]
#[command(name = "wiprig-firmware", version, about)]
struct Args {
    /// Serial device (e.g. /dev/ttyUSB0, or the PTY the rig created).
    #[arg(long, value_name = "PATH")]
    port: PathBuf,
    /// Baud rate (ignored by pseudo-terminals).
    #[arg(long, default_value_t = 460_800)]
    baud: u32,
    /// Parameters the controller is designed for (JSON or TOML); reference set by default.
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// LQR state weights q_phi,q_phidot,q_theta,q_thetadot.
    #[arg(long, value_name = "Q1,Q2,Q3,Q4", value_delimiter = ',', num_args = 4)]
    q: Option<Vec<f64>>,
    /// LQR input weight.
    #[arg(long)]
    r: Option<f64>,
    /// Disturbance-observer pole (1/s, positive).
    #[arg(long)]
    observer_pole: Option<f64>,
    /// Disturbance-observer gain choice.
    #[arg(long, value_parser = parse_choice)]
    observer_gain: Option<ObserverChoice>,
    /// Start with human-friendly motion control off (the rig may switch it with Configure).
    #[arg(long)]
    no_hfmc: bool,
    /// HFMC gain H (rad per N s, negative).
    #[arg(long, allow_hyphen_values = true)]
    h: Option<f64>,
    /// Complementary-filter time constant (s).
    #[arg(long)]
    complementary_tau: Option<f64>,
}

fn parse_choice(s: &str) -> Result<ObserverChoice, String> {
    s.parse()
        .map_err(|e: wiprig_firmware::design::DesignError| e.to_string())
}

fn build_options(args: &Args) -> BuildOptions {
    let mut design = DesignSpec::default();
    if let Some(q) = &args.q {
        design.q = [q[0], q[1], q[2], q[3]];
    }
    if let Some(r) = args.r {
        design.r = r;
    }
    if let Some(p) = args.observer_pole {
        design.observer_pole = p;
    }
    if let Some(c) = args.observer_gain {
        design.observer_gain = c;
    }
    let mut hfmc = HfmcConfig {
        enabled: !args.no_hfmc,
        ..HfmcConfig::default()
    };
    if let Some(h) = args.h {
        hfmc.h = h;
    }
    let mut opts = BuildOptions {
        design,
        hfmc,
        ..BuildOptions::default()
    };
    if let Some(tau) = args.complementary_tau {
        opts.sensing.complementary_tau_s = tau;
    }
    opts
}

fn run(args: &Args) -> anyhow::Result<()> {
    let params = match &args.params {
        None => Params::reference(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            Params::from_file_contents(&path.to_string_lossy(), &text)
                .with_context(|| path.display().to_string())?
        }
    };
    let opts = build_options(args);
    if !(opts.hfmc.h.is_finite() && opts.hfmc.h <= 0.0) {
        anyhow::bail!(
            "--h must be <= 0 (F_d is positive toward -x), got {}",
            opts.hfmc.h
        );
    }
    if !(opts.sensing.complementary_tau_s.is_finite() && opts.sensing.complementary_tau_s > 0.0) {
        anyhow::bail!("--complementary-tau must be > 0 s");
    }
    let mut session = reference::session(&params, &opts).context("controller design failed")?;
    let path = args.port.to_string_lossy().into_owned();
    // Blocking reads that time out at the housekeeping period: the loop wakes when the
    // kernel has octets, not when an async runtime's timer wheel next ticks (that cost the
    // round trip up to a millisecond on a PTY).
    let mut port = tokio_serial::new(&path, args.baud)
        .timeout(std::time::Duration::from_millis(1))
        .open_native()
        .with_context(|| format!("cannot open serial port {path}"))?;
    eprintln!("wiprig-firmware: listening on {path} at {} baud", args.baud);
    // Ctrl-C ends the loop cleanly (the summary is printed), as before.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("ctrl-c".into())
            .spawn(move || {
                let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                else {
                    return;
                };
                rt.block_on(async {
                    if tokio::signal::ctrl_c().await.is_ok() {
                        stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    }
                });
            })
            .context("cannot start the signal thread")?;
    }
    let summary = wiprig_firmware::serial::run(&mut port, &mut session, &stop)
        .with_context(|| format!("serial I/O on {path}"))?;
    eprintln!(
        "wiprig-firmware: {:?}; {} frames in, {} out, {} decode errors",
        summary.end,
        summary.frames_in,
        summary.frames_out,
        summary.decoder.errors()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wiprig-firmware: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
