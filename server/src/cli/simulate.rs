//! `wiprig simulate`: the open-loop truth trajectory, for checking the model against logged
//! robot data.

use crate::simulate::{Request, VoltageSource, simulate};
use anyhow::{Context, bail};
use clap::Args;
use std::path::{Path, PathBuf};
use wiprig_plant_emulator::Plant;
use wiprig_plant_emulator::PlantConfig;
use wiprig_plant_emulator::disturbance::DisturbanceScript;

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
#[command(group(clap::ArgGroup::new("format").required(true).args(["json", "csv"])))]
pub struct SimulateArgs {
    /// Print JSON (columns as arrays).
    #[arg(long, conflicts_with = "csv")]
    json: bool,
    /// Print CSV (one sample per line, header first).
    #[arg(long)]
    csv: bool,
    /// Parameter file (JSON or TOML); reference set by default.
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// Initial state `phi,phi_dot,theta,theta_dot` (rad, rad/s).
    #[arg(
        long,
        value_name = "PHI,PHI_DOT,THETA,THETA_DOT",
        allow_hyphen_values = true
    )]
    x0: Option<String>,
    /// Constant motor voltage (V), saturated at +-V_max.
    #[arg(
        long,
        value_name = "V",
        allow_hyphen_values = true,
        conflicts_with = "voltage_csv"
    )]
    voltage: Option<f64>,
    /// Voltage profile CSV `t_s,voltage_v` (held between samples).
    #[arg(long, value_name = "FILE")]
    voltage_csv: Option<PathBuf>,
    /// Disturbance script (JSON); CSV profiles it names are resolved relative to it.
    #[arg(long, value_name = "FILE.json")]
    disturbance: Option<PathBuf>,
    /// Simulated time (s).
    #[arg(long, value_name = "S")]
    duration: f64,
    /// Output sample period and integration step (s).
    #[arg(long, value_name = "S", default_value_t = 1e-3)]
    dt: f64,
    /// RK4 substeps per output sample.
    #[arg(long, default_value_t = 1)]
    substeps: u32,
    /// Pitch at which the robot has fallen (deg).
    #[arg(long, value_name = "DEG")]
    fall_angle_deg: Option<f64>,
    /// Armature inductance per motor (H); omitted: quasi-static currents as in the paper.
    #[arg(long, value_name = "H")]
    inductance: Option<f64>,
}

fn parse_x0(text: &str) -> anyhow::Result<[f64; 4]> {
    let values: Vec<&str> = text.split(',').map(str::trim).collect();
    if values.len() != 4 {
        bail!(
            "--x0: expected 4 comma-separated values phi,phi_dot,theta,theta_dot, got {}",
            values.len()
        );
    }
    let mut x = [0.0; 4];
    for (slot, (name, v)) in x
        .iter_mut()
        .zip(["phi", "phi_dot", "theta", "theta_dot"].iter().zip(values))
    {
        *slot = v
            .parse()
            .map_err(|_| anyhow::anyhow!("--x0: {name} `{v}` is not a number"))?;
    }
    Ok(x)
}

fn read(path: &Path, what: &str) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let params = super::load_params(args.params.as_deref())?;
    let mut config = PlantConfig::new(params);
    if args.substeps == 0 {
        bail!("--substeps must be at least 1");
    }
    config.substeps = args.substeps;
    if let Some(deg) = args.fall_angle_deg {
        if !(deg.is_finite() && deg > 0.0 && deg <= 90.0) {
            bail!("--fall-angle-deg must be in (0, 90], got {deg}");
        }
        config.fall_angle_rad = deg.to_radians();
    }
    if let Some(l) = args.inductance {
        if !(l.is_finite() && l > 0.0) {
            bail!("--inductance must be > 0 H, got {l}");
        }
        config.armature_inductance_h = Some(l);
    }
    let voltage = match (&args.voltage, &args.voltage_csv) {
        (Some(v), _) => VoltageSource::Constant(*v),
        (None, Some(path)) => VoltageSource::from_csv(&read(path, "voltage CSV")?)
            .with_context(|| path.display().to_string())?,
        (None, None) => VoltageSource::Constant(0.0),
    };
    let script = match &args.disturbance {
        None => None,
        Some(path) => {
            let base = path.parent().unwrap_or(Path::new("."));
            let text = read(path, "disturbance script")?;
            let script = DisturbanceScript::from_json(&text, |name: &str| {
                std::fs::read_to_string(base.join(name))
                    .map_err(|e| format!("cannot read {name}: {e}"))
            })
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            Some(script)
        }
    };
    let x0 = match &args.x0 {
        Some(text) => parse_x0(text)?,
        None => [0.0; 4],
    };
    let req = Request {
        x0,
        voltage,
        duration_s: args.duration,
        dt_s: args.dt,
    };
    let plant = Plant::new(config);
    let d = params.d;
    let trajectory = simulate(&plant, &req, |t| match &script {
        Some(s) => s.push_at(t, d),
        None => Default::default(),
    })?;
    if args.csv {
        super::emit(&trajectory.to_csv())?;
    } else {
        super::emit(&(serde_json::to_string(&trajectory)? + "\n"))?;
    }
    Ok(())
}
