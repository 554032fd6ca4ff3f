//! The serial devices a link may open. A server's records (specs, run rows, errors) are read
//! without a token, and a device path says more about the lab machine than a reader needs; so
//! a server's specs name a device of its allowlist (`serial:f2808@460800`) and the path is
//! looked up only when the link opens. The command line has no allowlist: there a spec names
//! the path itself. Whoever runs a run passes its table in (the server from its config, a rig
//! agent from its own); nothing is process-wide.

use std::collections::HashMap;
use std::path::PathBuf;

/// How a serial link's device string is read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum SerialDevices {
    /// As a path (the command line).
    #[default]
    Paths,
    /// As a name of this allowlist (name -> path); anything else is refused.
    Allowlist(HashMap<String, PathBuf>),
}

/// What a link's device string names.
pub(super) enum Device {
    Path,
    /// A name of the allowlist, and its path.
    Named(PathBuf),
    /// Not in the allowlist: never opened (a name must not fall back to a path relative to
    /// wherever the server runs).
    Unknown,
}

impl SerialDevices {
    /// An allowlist of (name, path).
    pub fn allowlist(devices: impl IntoIterator<Item = (String, PathBuf)>) -> Self {
        Self::Allowlist(devices.into_iter().collect())
    }

    pub(super) fn resolve(&self, device: &str) -> Device {
        match self {
            SerialDevices::Paths => Device::Path,
            SerialDevices::Allowlist(table) => table
                .get(device)
                .map_or(Device::Unknown, |p| Device::Named(p.clone())),
        }
    }
}
