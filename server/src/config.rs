//! The server's configuration: `wiprig serve --config wiprig.toml`, flags overriding the file.
//!
//! ```toml
//! bind = "0.0.0.0:8080"       # off loopback a token is required
//! db = "wiprig.db"
//! token = "change-me"         # bearer token for every mutating request
//! workers = 2                 # lockstep runs at once (real-time/serial runs are exclusive)
//!
//! [limits]
//! max_runs_per_campaign = 1000
//! max_duration_s = 600.0
//! max_rate_hz = 10000
//! max_body_bytes = 1048576
//!
//! [[serial]]                  # the only devices a request may name
//! name = "f2808"
//! path = "/dev/ttyUSB0"
//! max_baud = 3000000
//! ```

use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// Why a configuration was refused, naming the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{field}: {reason}")]
    Invalid { field: String, reason: String },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// What the server enforces on each request.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Most runs one campaign may plan (a sweep multiplies scenarios).
    pub max_runs_per_campaign: usize,
    /// Longest scenario accepted, in seconds of rig time.
    pub max_duration_s: f64,
    /// Highest loop rate accepted.
    pub max_rate_hz: u32,
    /// Largest request body.
    pub max_body_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_runs_per_campaign: 1000,
            max_duration_s: 600.0,
            max_rate_hz: 10_000,
            max_body_bytes: 1 << 20,
        }
    }
}

/// A serial device a request may use, by `name` or by `path`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialDevice {
    pub name: String,
    pub path: PathBuf,
    /// Highest baud rate a request may ask of it.
    #[serde(default)]
    pub max_baud: Option<u32>,
}

/// The whole configuration, after defaults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    pub bind: SocketAddr,
    pub db: String,
    pub token: Option<String>,
    pub workers: usize,
    pub limits: Limits,
    pub serial: Vec<SerialDevice>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            db: "wiprig.db".into(),
            token: None,
            workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
            limits: Limits::default(),
            serial: Vec::new(),
        }
    }
}

impl ServerConfig {
    /// Reads and checks a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse {
                path: path.to_path_buf(),
                message,
            },
            other => other,
        })
    }

    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: PathBuf::new(),
            message: e.to_string(),
        })?;
        config.check()?;
        Ok(config)
    }

    /// Refuses what would make the server unsafe or useless, naming the key.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.token.as_deref().is_some_and(|t| t.trim().len() < 8) {
            return Err(invalid("token", "must be at least 8 characters"));
        }
        if !self.bind.ip().is_loopback() && self.token.is_none() {
            return Err(invalid(
                "bind",
                format!(
                    "{} is reachable off this machine: set `token` so mutating requests need it (or bind 127.0.0.1)",
                    self.bind
                ),
            ));
        }
        if !(1..=64).contains(&self.workers) {
            return Err(invalid("workers", "must be in 1..=64"));
        }
        let l = &self.limits;
        if l.max_runs_per_campaign == 0 {
            return Err(invalid(
                "limits.max_runs_per_campaign",
                "must be at least 1",
            ));
        }
        if !(l.max_duration_s.is_finite() && l.max_duration_s > 0.0) {
            return Err(invalid(
                "limits.max_duration_s",
                "must be a positive number",
            ));
        }
        if !(1..=20_000).contains(&l.max_rate_hz) {
            return Err(invalid("limits.max_rate_hz", "must be in 1..=20000"));
        }
        if l.max_body_bytes < 1024 {
            return Err(invalid("limits.max_body_bytes", "must be at least 1024"));
        }
        for (i, d) in self.serial.iter().enumerate() {
            let field = format!("serial[{i}]");
            if d.name.is_empty() || d.name.contains(['/', '@', ':']) {
                return Err(invalid(
                    format!("{field}.name"),
                    "must be non-empty without '/', '@' or ':'",
                ));
            }
            if !d.path.is_absolute() {
                return Err(invalid(format!("{field}.path"), "must be an absolute path"));
            }
            if self.serial[..i].iter().any(|o| o.name == d.name) {
                return Err(invalid(
                    format!("{field}.name"),
                    format!("`{}` is listed twice", d.name),
                ));
            }
        }
        Ok(())
    }

    /// The allowlisted device a request names (by name or exact path) at `baud`, or why not.
    pub fn serial_device(&self, named: &str, baud: u32) -> Result<&SerialDevice, String> {
        let Some(device) = self
            .serial
            .iter()
            .find(|d| d.name == named || d.path == Path::new(named))
        else {
            let known: Vec<&str> = self.serial.iter().map(|d| d.name.as_str()).collect();
            return Err(if known.is_empty() {
                "serial links need a device allowlist in the server's config; none is configured"
                    .into()
            } else {
                format!(
                    "serial device `{named}` is not in the server's allowlist (allowed: {})",
                    known.join(", ")
                )
            });
        };
        if let Some(max) = device.max_baud
            && baud > max
        {
            return Err(format!(
                "{baud} baud is above the {max} allowed for `{}`",
                device.name
            ));
        }
        Ok(device)
    }

    /// Whether requests that change something must carry the token.
    pub fn requires_token(&self) -> bool {
        self.token.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_bind_loopback_without_token() {
        let c = ServerConfig::from_toml("").unwrap();
        assert!(c.bind.ip().is_loopback());
        assert!(!c.requires_token());
    }

    #[test]
    fn refuses_open_bind_without_token_and_unknown_keys() {
        let e = ServerConfig::from_toml("bind = \"0.0.0.0:8080\"").unwrap_err();
        assert!(e.to_string().starts_with("bind:"), "{e}");
        let ok = ServerConfig::from_toml("bind = \"0.0.0.0:8080\"\ntoken = \"0123456789\"");
        assert!(ok.is_ok());
        let e = ServerConfig::from_toml("wokers = 2").unwrap_err();
        assert!(e.to_string().contains("wokers"), "{e}");
        let e = ServerConfig::from_toml("[limits]\nmax_rate_hz = 0").unwrap_err();
        assert!(e.to_string().starts_with("limits.max_rate_hz"), "{e}");
    }

    #[test]
    fn serial_allowlist_by_name_or_path_only() {
        let c = ServerConfig::from_toml(
            "[[serial]]\nname = \"f2808\"\npath = \"/dev/ttyUSB0\"\nmax_baud = 921600",
        )
        .unwrap();
        assert_eq!(c.serial_device("f2808", 460_800).unwrap().name, "f2808");
        assert_eq!(
            c.serial_device("/dev/ttyUSB0", 460_800).unwrap().name,
            "f2808"
        );
        assert!(c.serial_device("/dev/ttyUSB0/../ttyS0", 460_800).is_err());
        assert!(c.serial_device("/etc/passwd", 460_800).is_err());
        assert!(
            c.serial_device("f2808", 3_000_000)
                .unwrap_err()
                .contains("921600")
        );
        let e =
            ServerConfig::from_toml("[[serial]]\nname = \"x\"\npath = \"dev/tty\"").unwrap_err();
        assert!(e.to_string().starts_with("serial[0].path"), "{e}");
    }
}
