//! The firmware as a command (`wiprig-firmware`, and `wiprig firmware`: the same options and
//! code): the Rust build of the balancing controller speaking the wiprig protocol on a serial
//! port (a real UART, a USB adapter, or a pseudo-terminal the rig spawned it on).

use crate::controller::{HfmcConfig, ObserverChoice};
use crate::design::DesignSpec;
use crate::reference::{self, BuildOptions};
use anyhow::Context;
use std::path::PathBuf;
use wiprig_plant_emulator::Params;

/// The firmware's options: the port, and the controller design it starts with (the rig may
/// change the HFMC settings with Configure).
#[derive(Debug, Clone, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct FirmwareArgs {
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
    #[arg(long, value_name = "Q1,Q2,Q3,Q4", value_parser = four_numbers)]
    q: Option<[f64; 4]>,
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

/// `a,b,c,d`: four finite numbers, comma separated (the LQR state weights), as one value, so
/// that `--q 1000,100,1,1` works and the help shows the name once.
pub fn four_numbers(s: &str) -> Result<[f64; 4], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [a, b, c, d] = parts[..] else {
        return Err(format!(
            "needs 4 comma-separated numbers, got {}",
            parts.len()
        ));
    };
    let mut out = [0.0; 4];
    for (slot, text) in out.iter_mut().zip([a, b, c, d]) {
        *slot = text
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{text}` is not a finite number"))?;
    }
    Ok(out)
}

fn parse_choice(s: &str) -> Result<ObserverChoice, String> {
    s.parse()
        .map_err(|e: crate::design::DesignError| e.to_string())
}

fn build_options(args: &FirmwareArgs) -> BuildOptions {
    let mut design = DesignSpec::default();
    if let Some(q) = args.q {
        design.q = q;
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

/// Runs the firmware on `args.port` until the port closes (or Ctrl-C). `name` is how its log
/// lines are prefixed (`wiprig-firmware`, or `wiprig firmware`).
pub fn run(args: &FirmwareArgs, name: &str) -> anyhow::Result<()> {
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
    eprintln!("{name}: listening on {path} at {} baud", args.baud);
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
    let summary = crate::serial::run(&mut port, &mut session, &stop)
        .with_context(|| format!("serial I/O on {path}"))?;
    eprintln!(
        "{name}: {:?}; {} frames in, {} out, {} decode errors",
        summary.end,
        summary.frames_in,
        summary.frames_out,
        summary.decoder.errors()
    );
    Ok(())
}
