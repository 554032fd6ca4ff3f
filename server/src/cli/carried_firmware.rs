//! The fixed-point C firmware this binary carries. The server's build compiles it (build.rs)
//! and the binary embeds the executable, so an installed `wiprig` (`cargo install`, a copied
//! binary) runs `"firmware": "c"` and the `firmware-compare` preset with no source tree and no
//! build directory left: cargo deletes the directory an install was built in.
//!
//! The rig starts a firmware as a process, so the bytes must be a file. They are written, once
//! per build of the firmware, into the user's cache directory (`$XDG_CACHE_HOME/wiprig`, else
//! `~/.cache/wiprig`), under a name carrying their hash. A file there with other bytes
//! (another build's, or damaged) is never run: it is written again. The rig uses this copy
//! only when no C firmware is found where it looks first (`WIPRIG_FIRMWARE_C`, next to the
//! binary, the source tree's `firmware/c/build/`).

use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

#[cfg(wiprig_fw_c_built)]
const IMAGE: Option<&[u8]> = Some(include_bytes!(env!("WIPRIG_BUILT_FW_C")));
// No C compiler at build time: nothing is carried, and the rig says how to build it.
#[cfg(not(wiprig_fw_c_built))]
const IMAGE: Option<&[u8]> = None;

/// Offers the carried firmware to the rig, when this build has one.
pub(super) fn offer() {
    if IMAGE.is_some() {
        crate::rig::link::FirmwareCommand::c_firmware_fallback(carried);
    }
}

/// The carried firmware as an executable file. Checked at every run that needs it, not once
/// per process: a server lives long, and its cache may be cleaned or damaged meanwhile (a
/// check reads 200 KB, nothing beside starting a firmware process).
fn carried() -> Option<PathBuf> {
    let image = IMAGE?;
    let dir = cache_dir()?;
    match write_once(&dir, image) {
        Ok(path) => Some(path),
        Err(e) => {
            // The run's error then says how to build the firmware; this says why the carried
            // one could not stand in.
            eprintln!(
                "wiprig: the C firmware this binary carries could not be written to {}: {e}",
                dir.display()
            );
            None
        }
    }
}

/// `$XDG_CACHE_HOME/wiprig`, else `$HOME/.cache/wiprig`: the user's own, never a shared
/// temporary directory (whoever can write there could replace what the rig executes).
fn cache_dir() -> Option<PathBuf> {
    let nonempty = |v: &str| {
        std::env::var_os(v)
            .filter(|s| !s.is_empty())
            .map(PathBuf::from)
    };
    let base = nonempty("XDG_CACHE_HOME")
        .filter(|p| p.is_absolute())
        .or_else(|| nonempty("HOME").map(|h| h.join(".cache")))?;
    Some(base.join("wiprig"))
}

/// Writes `image` as `dir/wiprig-fw-c-HASH` unless that file already holds exactly those
/// bytes. The bytes go to a staging file of this call's own first and are renamed into place,
/// so two writers at once (two processes, or two runs of one server starting together) never
/// share a staging file, and no one runs a half-written file: the last rename wins, with the
/// same bytes.
fn write_once(dir: &Path, image: &[u8]) -> std::io::Result<PathBuf> {
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)?;
    let path = dir.join(format!("wiprig-fw-c-{:016x}", fnv1a(image)));
    let intact = std::fs::read(&path).is_ok_and(|held| held == image)
        && std::fs::metadata(&path).is_ok_and(|m| m.permissions().mode() & 0o100 != 0);
    if intact {
        return Ok(path);
    }
    static WRITES: AtomicU64 = AtomicU64::new(0);
    let staging = dir.join(format!(
        ".wiprig-fw-c.{}.{}",
        std::process::id(),
        WRITES.fetch_add(1, Ordering::Relaxed)
    ));
    let written = (|| {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o700)
            .open(&staging)?;
        f.write_all(image)?;
        f.sync_all()?;
        // (the mode given at open is masked by the umask; the owner must be able to run it)
        std::fs::set_permissions(&staging, std::fs::Permissions::from_mode(0o700))?;
        std::fs::rename(&staging, &path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&staging);
    }
    written.map(|()| path)
}

/// FNV-1a, 64 bits: names a build of the firmware (a name, not a check: the bytes are
/// compared in full before a file is reused).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("wiprig-carried-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn the_image_is_written_once_executable_and_rewritten_when_it_differs() {
        let dir = scratch("once");
        let image = b"#!/bin/sh\necho carried\n";
        let path = write_once(&dir.join("wiprig"), image).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), image);
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o700, 0o700, "{mode:o}");
        let dir_mode = std::fs::metadata(dir.join("wiprig"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(
            dir_mode & 0o077,
            0,
            "the cache directory is the user's own: {dir_mode:o}"
        );
        let out = std::process::Command::new(&path).output().unwrap();
        assert_eq!(String::from_utf8_lossy(&out.stdout), "carried\n");

        // Intact: reused, not rewritten.
        let before = std::fs::metadata(&path).unwrap().modified().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert_eq!(write_once(&dir.join("wiprig"), image).unwrap(), path);
        assert_eq!(
            std::fs::metadata(&path).unwrap().modified().unwrap(),
            before
        );

        // Damaged (same name, other bytes): written again.
        std::fs::write(&path, b"#!/bin/sh\necho tampered\n").unwrap();
        assert_eq!(write_once(&dir.join("wiprig"), image).unwrap(), path);
        assert_eq!(std::fs::read(&path).unwrap(), image);

        // Another build's bytes get another name; no staging file is left behind.
        let other = write_once(&dir.join("wiprig"), b"other").unwrap();
        assert_ne!(other, path);
        let names: Vec<_> = std::fs::read_dir(dir.join("wiprig"))
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert!(
            names.iter().all(|n| n.starts_with("wiprig-fw-c-")),
            "{names:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn writers_at_once_each_get_the_whole_file() {
        // Two runs of one server (or two processes) may want the firmware at the same moment.
        let dir = scratch("racing").join("wiprig");
        let image: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
        let paths: Vec<PathBuf> = std::thread::scope(|s| {
            let writers: Vec<_> = (0..8)
                .map(|_| s.spawn(|| write_once(&dir, &image)))
                .collect();
            writers
                .into_iter()
                .map(|w| w.join().unwrap().unwrap())
                .collect()
        });
        assert!(paths.windows(2).all(|w| w[0] == w[1]), "{paths:?}");
        assert_eq!(std::fs::read(&paths[0]).unwrap(), image);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names.len(), 1, "no staging file left: {names:?}");
        let _ = std::fs::remove_dir_all(dir.parent().unwrap());
    }

    #[test]
    fn a_cache_directory_that_cannot_be_made_is_an_error_not_a_panic() {
        let dir = scratch("blocked");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("wiprig"), b"a file where the directory would go").unwrap();
        assert!(write_once(&dir.join("wiprig"), b"image").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_name_is_fnv1a_of_the_bytes() {
        // The published FNV-1a 64 test vectors.
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
