//! `wiprig model`: the linearization a control engineer checks first.

use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ModelArgs {
    /// Print JSON (the only format; the flag is accepted for symmetry with other commands).
    #[arg(long)]
    json: bool,
    /// Parameter file (JSON or TOML, keys are the paper's symbols); reference set by default.
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
}

pub fn run(args: &ModelArgs) -> anyhow::Result<()> {
    let _ = args.json;
    let params = super::load_params(args.params.as_deref())?;
    let out = crate::api::model_json(&params)
        .ok_or_else(|| anyhow::anyhow!("eigenvalue iteration of A did not converge"))?;
    super::emit(&(serde_json::to_string_pretty(&out)? + "\n"))?;
    Ok(())
}
