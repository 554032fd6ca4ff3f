//! `wiprig agent`: runs a rig agent on this host (see the library's `agent` module).

use crate::agent::AgentSetup;
use crate::config::SerialDevice;
use anyhow::Context;
use clap::Args;
use serde::Deserialize;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct AgentArgs {
    /// The server(s) to take runs from: `http://HOST:PORT`, several comma separated (replicas
    /// of one service, tried in turn when one cannot be reached).
    #[arg(long, value_delimiter = ',', required = true)]
    server: Vec<String>,
    /// The server's `agent_token` (not its user token). Without it, `WIPRIG_AGENT_TOKEN` is read
    /// instead, which keeps the token out of the process list.
    #[arg(long)]
    token: Option<String>,
    /// This rig's name, shown with every run it carries out (letters, digits, `_ . -`).
    #[arg(long)]
    name: String,
    /// Tags a campaign can require of its rig (`"requires": [...]`), comma separated.
    #[arg(long, value_delimiter = ',')]
    tags: Vec<String>,
    /// A TOML file with this host's serial allowlist (`[[serial]]` as in the server's config)
    /// and `host_check_s` (seconds per rate of a real-time host check at start, reported to
    /// the server; 0, the default, skips it).
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct AgentConfig {
    serial: Vec<SerialDevice>,
    host_check_s: f64,
}

pub fn run(args: &AgentArgs) -> anyhow::Result<()> {
    let config: AgentConfig = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            toml::from_str(&text).with_context(|| format!("{}", path.display()))?
        }
        None => AgentConfig::default(),
    };
    crate::rig::spec::requires::check_tag(&args.name)
        .map_err(|e| anyhow::anyhow!("--name: {e}"))?;
    crate::rig::spec::requires::validate("--tags", &args.tags)
        .map_err(|e| anyhow::anyhow!("{}: {}", e.field, e.reason))?;
    for s in &args.server {
        if !s.starts_with("http://") {
            anyhow::bail!("--server: `{s}` is not an http:// URL");
        }
    }
    if !(0.0..=10.0).contains(&config.host_check_s) {
        anyhow::bail!("host_check_s: must be in 0..=10 seconds per rate");
    }
    let host = (config.host_check_s > 0.0)
        .then(|| crate::rig::host::check(config.host_check_s, &crate::rig::host::CHECK_RATES_HZ))
        .transpose()
        .context("host check")?
        .map(|report| serde_json::to_value(report).unwrap_or_default());
    let token = match (&args.token, std::env::var("WIPRIG_AGENT_TOKEN")) {
        (Some(t), _) => t.clone(),
        (None, Ok(t)) if !t.is_empty() => t,
        _ => anyhow::bail!("--token: give the server's agent_token, or set WIPRIG_AGENT_TOKEN"),
    };
    let setup = AgentSetup {
        servers: args.server.clone(),
        token,
        name: args.name.clone(),
        tags: args.tags.clone(),
        serial: config.serial,
        host,
    };
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    runtime.block_on(async {
        let shutdown = tokio_util::sync::CancellationToken::new();
        let signal = shutdown.clone();
        tokio::spawn(async move {
            let _ = tokio::signal::ctrl_c().await;
            signal.cancel();
        });
        crate::agent::run(setup, shutdown).await
    })
}
