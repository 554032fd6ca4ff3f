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
        Emit::Json => {
            let mut json: serde_json::Value = serde_json::from_str(&design.to_json())?;
            json["delay_margin"] = delay_margin(&design)?;
            super::emit(&(serde_json::to_string_pretty(&json)? + "\n"))?
        }
        Emit::CHeader => super::emit(&c_header(&design))?,
    }
    Ok(())
}

/// The loop's delay margin with the discrete gain on the state the firmware's sensing filters
/// estimate (how many periods late the command may take effect and the loop still settle),
/// its check by simulation half a period either side, and the full-state loop's margin beside
/// it (what the gain alone would tolerate).
fn delay_margin(design: &wiprig_firmware::design::Design) -> anyhow::Result<serde_json::Value> {
    use wiprig_firmware::design::delay::{self, LoopFilters};
    let t = design.discrete.t;
    let filters = LoopFilters::of(&wiprig_firmware::reference::BuildOptions::default().sensing);
    let m = delay::delay_margin(&design.model, t, &design.k_d, Some(&filters), 200.0)?;
    let mut out = serde_json::to_value(m)?;
    if let Some(p) = m.periods {
        // 20 s of the continuous model, the command applied late: the response's growth from
        // the run's second tenth to its last (below 1 settles, above diverges).
        let periods = (20.0 / t) as usize;
        let check = |tau: f64| {
            let growth =
                delay::simulate(&design.model, t, &design.k_d, Some(&filters), tau, periods);
            serde_json::json!({"delay_periods": tau, "growth": growth, "settles": growth < 1.0})
        };
        out["check"] = serde_json::json!({
            "inside": check((p - 0.5).max(0.0)),
            "outside": check(p + 0.5),
        });
    }
    let full = delay::delay_margin(&design.model, t, &design.k_d, None, 200.0)?;
    out["full_state"] = serde_json::json!({"periods": full.periods, "seconds": full.seconds});
    Ok(out)
}
