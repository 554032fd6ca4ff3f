//! The serial devices a server may open, by allowlist name. The server's records (specs, run
//! rows, errors) are read without a token, and a device path says more about the lab machine
//! than a reader needs; so the server's specs name a device (`serial:f2808@460800`) and the
//! path is looked up here only when the link opens. The command line registers nothing: there
//! a spec names the path itself.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::RwLock;

static DEVICES: RwLock<Option<HashMap<String, PathBuf>>> = RwLock::new(None);

/// Replaces the table with `devices` (name, path): the server's `[[serial]]` allowlist.
pub fn set_serial_devices(devices: impl IntoIterator<Item = (String, PathBuf)>) {
    let table: HashMap<String, PathBuf> = devices.into_iter().collect();
    *DEVICES.write().unwrap_or_else(|e| e.into_inner()) = Some(table);
}

/// What a link's device string names.
pub(super) enum Device {
    /// No table: a path, as the command line gives it.
    Path,
    /// A name of the server's table, and its path.
    Named(PathBuf),
    /// The server has a table and this is not in it: never opened (in the server only names
    /// resolved against the allowlist reach a link, but a name must not fall back to a path
    /// relative to wherever the server runs).
    Unknown,
}

pub(super) fn serial_device(device: &str) -> Device {
    match DEVICES.read().unwrap_or_else(|e| e.into_inner()).as_ref() {
        None => Device::Path,
        Some(table) => table
            .get(device)
            .map_or(Device::Unknown, |p| Device::Named(p.clone())),
    }
}
