//! The server's configuration: `wiprig serve --config wiprig.toml`, flags overriding the file.
//!
//! ```toml
//! bind = "0.0.0.0:8080"       # off loopback a token is required
//! db = "wiprig.db"
//! token = "change-me"         # bearer token for every mutating request
//! workers = 2                 # lockstep runs at once (real-time/serial runs are exclusive)
//! host_check_s = 0.25         # seconds per rate of the host's real-time check at start (0: off)
//!
//! [limits]
//! max_runs_per_campaign = 1000
//! max_duration_s = 600.0
//! max_rate_hz = 10000
//! max_body_bytes = 1048576    # a declared Content-Length above it is a 413 before any byte
//! header_read_timeout_s = 10.0 # a request head (or the next one on a kept-alive connection)
//!                              # must arrive within this, or the connection is closed
//! body_read_timeout_s = 30.0   # a request body must arrive whole within this, or 408
//! send_timeout_s = 60.0        # a response the client stops reading for this long is dropped
//! max_connections = 4096       # open connections at once; lowered to fit the descriptor limit
//! max_live_streams = 1024      # `/live` viewers at once (at most half the connections);
//!                              # more get 503
//!
//! [[serial]]                  # the only devices a request may name (`serial:f2808@460800`);
//!                             # records and errors show the name, only the log the path
//! name = "f2808"
//! path = "/dev/ttyUSB0"
//! max_baud = 3000000
//!
//! agent_token = "other-secret" # bearer token of `wiprig agent`s (never the user token)
//!
//! [fleet]
//! lease_s = 10.0              # a claimed run's lease; a rig that dies is noticed this late
//! max_attempts = 3            # a lockstep run is handed out at most this often
//! poll_s = 20.0               # an agent's request for work is held open this long
//! offline_after_s = 60.0      # an agent silent this long is shown offline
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
    /// Longest wait for a request's head, from the connection's start or the end of the
    /// previous response: a client that opens a connection and sends nothing (or half a head)
    /// holds a descriptor only this long.
    pub header_read_timeout_s: f64,
    /// Longest wait for a whole request body, from the end of its head: a client that declares
    /// a length and sends it slowly (or never) gets 408 then. A deadline for the whole body, not
    /// per read, so a trickle of bytes cannot stretch it.
    pub body_read_timeout_s: f64,
    /// Longest a response may stall because the client stops reading it (a full socket buffer
    /// that does not drain): the connection is dropped, so unread responses cannot pin
    /// connections and their buffers.
    pub send_timeout_s: f64,
    /// Connections served at once. Lowered at start to what the process's descriptor limit
    /// allows after a reserve for the database, PTYs and serial links. At the cap the
    /// connection idle the longest (no request in progress) is closed to admit a new one; when
    /// every connection has a request in progress, new ones wait in the kernel's backlog.
    pub max_connections: usize,
    /// `/api/runs/{id}/live` streams at once (each holds a connection for a whole run); more
    /// are answered 503, so viewers cannot take every connection. At most half of
    /// `max_connections` either way ([`Limits::live_streams`]).
    pub max_live_streams: usize,
}

impl Limits {
    /// What the planner holds a campaign to on this server.
    pub fn plan_limits(&self) -> crate::rig::plan::Limits {
        crate::rig::plan::Limits {
            max_runs: self.max_runs_per_campaign,
            max_duration_s: self.max_duration_s,
            max_rate_hz: self.max_rate_hz,
            owner: "this server's",
        }
    }

    /// The live streams served at once: `max_live_streams`, but never more than half the
    /// connections, which must leave room for everything else.
    pub fn live_streams(&self) -> usize {
        self.max_live_streams
            .min(self.max_connections.div_ceil(2))
            .max(1)
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_runs_per_campaign: 1000,
            max_duration_s: 600.0,
            max_rate_hz: 10_000,
            max_body_bytes: 1 << 20,
            header_read_timeout_s: 10.0,
            body_read_timeout_s: 30.0,
            send_timeout_s: 60.0,
            max_connections: 4096,
            max_live_streams: 1024,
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
    /// Seconds per rate (1, 2, 5, 10 kHz) of the host's real-time check at start
    /// (`wiprig check-host`'s bare timer), shown in `/api/health` and on the timing page; 0
    /// skips it. No run starts while it runs.
    pub host_check_s: f64,
    pub limits: Limits,
    pub serial: Vec<SerialDevice>,
    /// Bearer token of the rig agents (`wiprig agent --token`), separate from `token`: an
    /// agent can report on runs, a user can submit them, and neither can do the other's part.
    pub agent_token: Option<String>,
    pub fleet: Fleet,
}

/// How the queue hands out runs (`[fleet]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Fleet {
    /// Seconds a claimed run's lease lasts; its holder renews it every third of that. A rig
    /// that dies is noticed this long after.
    pub lease_s: f64,
    /// Times a lockstep run is handed out before a lapsed lease gives it up (`error`).
    pub max_attempts: u32,
    /// Longest an agent's request for work is held open when there is none.
    pub poll_s: f64,
    /// An agent not heard from for this long is shown offline.
    pub offline_after_s: f64,
}

impl Default for Fleet {
    fn default() -> Self {
        Self {
            lease_s: 10.0,
            max_attempts: 3,
            poll_s: 20.0,
            offline_after_s: 60.0,
        }
    }
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            db: "wiprig.db".into(),
            token: None,
            workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
            host_check_s: 0.25,
            limits: Limits::default(),
            serial: Vec::new(),
            agent_token: None,
            fleet: Fleet::default(),
        }
    }
}

impl ServerConfig {
    /// The serial devices a run may open: the allowlist, by name.
    pub fn serial_devices(&self) -> crate::rig::link::SerialDevices {
        crate::rig::link::SerialDevices::allowlist(
            self.serial.iter().map(|d| (d.name.clone(), d.path.clone())),
        )
    }

    /// How this server takes part in the queue.
    pub fn runner_config(&self) -> crate::runner::RunnerConfig {
        crate::runner::RunnerConfig {
            workers: self.workers,
            devices: self.serial_devices(),
            device_names: self.serial.iter().map(|d| d.name.clone()).collect(),
            lease: std::time::Duration::from_secs_f64(self.fleet.lease_s),
            max_attempts: self.fleet.max_attempts,
        }
    }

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
        if self.workers > 64 {
            return Err(invalid(
                "workers",
                "must be in 0..=64 (0: a coordinator that runs nothing itself)",
            ));
        }
        if self
            .agent_token
            .as_deref()
            .is_some_and(|t| t.trim().len() < 8)
        {
            return Err(invalid("agent_token", "must be at least 8 characters"));
        }
        if self.agent_token.is_some() && self.agent_token == self.token {
            return Err(invalid(
                "agent_token",
                "must differ from `token`: agents must not hold the users' token",
            ));
        }
        let f = &self.fleet;
        if !(0.3..=3600.0).contains(&f.lease_s) {
            return Err(invalid("fleet.lease_s", "must be in 0.3..=3600 seconds"));
        }
        if !(1..=100).contains(&f.max_attempts) {
            return Err(invalid("fleet.max_attempts", "must be in 1..=100"));
        }
        if !(0.1..=300.0).contains(&f.poll_s) {
            return Err(invalid("fleet.poll_s", "must be in 0.1..=300 seconds"));
        }
        if !(f.offline_after_s.is_finite() && f.offline_after_s > 0.0) {
            return Err(invalid(
                "fleet.offline_after_s",
                "must be a positive number",
            ));
        }
        if !(0.0..=10.0).contains(&self.host_check_s) {
            return Err(invalid(
                "host_check_s",
                "must be in 0..=10 seconds per rate",
            ));
        }
        let l = &self.limits;
        // A spec never plans more than the rig's own bound, so a larger limit would promise
        // what no campaign can get.
        if !(1..=crate::rig::plan::MAX_RUNS).contains(&l.max_runs_per_campaign) {
            return Err(invalid(
                "limits.max_runs_per_campaign",
                format!("must be in 1..={}", crate::rig::plan::MAX_RUNS),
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
        for (field, v) in [
            ("limits.header_read_timeout_s", l.header_read_timeout_s),
            ("limits.body_read_timeout_s", l.body_read_timeout_s),
            ("limits.send_timeout_s", l.send_timeout_s),
        ] {
            // Below 10 ms a loaded machine would time out honest clients; above an hour a
            // timeout no longer protects anything.
            if !(0.01..=3600.0).contains(&v) {
                return Err(invalid(field, "must be in 0.01..=3600 seconds"));
            }
        }
        if !(1..=1_000_000).contains(&l.max_connections) {
            return Err(invalid("limits.max_connections", "must be in 1..=1000000"));
        }
        if !(1..=1_000_000).contains(&l.max_live_streams) {
            return Err(invalid("limits.max_live_streams", "must be in 1..=1000000"));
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
    fn timeouts_and_connection_caps_are_checked() {
        let c = ServerConfig::from_toml(
            "[limits]\nheader_read_timeout_s = 2.5\nbody_read_timeout_s = 1\nmax_connections = 64",
        )
        .unwrap();
        assert_eq!(c.limits.header_read_timeout_s, 2.5);
        assert_eq!(c.limits.max_connections, 64);
        // Viewers leave half the connections to everything else.
        assert_eq!(c.limits.live_streams(), 32);
        assert_eq!(Limits::default().live_streams(), 1024);
        for (text, field) in [
            ("header_read_timeout_s = 0", "limits.header_read_timeout_s"),
            ("body_read_timeout_s = -1", "limits.body_read_timeout_s"),
            ("send_timeout_s = nan", "limits.send_timeout_s"),
            ("max_connections = 0", "limits.max_connections"),
            ("max_live_streams = 0", "limits.max_live_streams"),
        ] {
            let e = ServerConfig::from_toml(&format!("[limits]\n{text}")).unwrap_err();
            assert!(e.to_string().starts_with(field), "{text}: {e}");
        }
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
