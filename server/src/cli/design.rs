//! `wiprig design`: the controller gains for a parameter set, as JSON or as a C header for the
//! fixed-point TMS320 build.

use anyhow::Context;
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use wiprig_firmware::controller::ObserverChoice;
use wiprig_firmware::design::{DesignSpec, c_header, design};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Emit {
    Json,
    CHeader,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct DesignArgs {
    /// Print JSON (the default unless --emit says otherwise).
    #[arg(long)]
    json: bool,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    emit: Emit,
    /// Parameter file (JSON or TOML); reference set by default.
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// LQR state weights on phi, phi', theta, theta'.
    #[arg(
        long,
        value_name = "Q_PHI,Q_PHIDOT,Q_THETA,Q_THETADOT",
        value_parser = wiprig_firmware::command::four_numbers
    )]
    q: Option<[f64; 4]>,
    /// LQR input weight.
    #[arg(long, value_name = "R")]
    r: Option<f64>,
    /// Firmware sample rate for the discrete design (Hz).
    #[arg(long, value_name = "HZ")]
    rate_hz: Option<f64>,
    /// Disturbance-observer pole magnitude (1/s): the error decays as exp(-P t).
    #[arg(long, value_name = "P")]
    observer_pole: Option<f64>,
    /// Disturbance-observer gain choice.
    #[arg(long, value_name = "CHOICE", value_parser = ["moment", "min-norm", "wheel-row"])]
    observer_gain: Option<String>,
}

pub fn run(args: &DesignArgs) -> anyhow::Result<()> {
    let params = super::load_params(args.params.as_deref())?;
    let mut spec = DesignSpec::default();
    if let Some(q) = args.q {
        spec.q = q;
    }
    if let Some(r) = args.r {
        spec.r = r;
    }
    if let Some(rate) = args.rate_hz {
        spec.rate_hz = rate;
    }
    if let Some(p) = args.observer_pole {
        spec.observer_pole = p;
    }
    if let Some(choice) = &args.observer_gain {
        spec.observer_gain = choice
            .parse::<ObserverChoice>()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let design = design(&params, &spec).context("design refused")?;
    match args.emit {
        Emit::Json => super::emit(&(design.to_json() + "\n"))?,
        Emit::CHeader => super::emit(&c_header(&design))?,
    }
    Ok(())
}
