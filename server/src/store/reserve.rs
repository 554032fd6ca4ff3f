//! Space kept back on the database's disk for recording how runs ended.
//!
//! On a full disk SQLite refuses every write that needs the write-ahead log to grow, also the
//! few bytes that say "this run ended: the disk is full". Without them the run would stay
//! `running` in the database for as long as the disk stays full: a record that lies. So the
//! store keeps a file of [`RESERVE_BYTES`] next to the database (`<db>-reserve`, real blocks,
//! not sparse). When a run's end cannot be stored for lack of space, the file is deleted and
//! the end stored in the space it held. While the reserve is spent, nothing new is accepted
//! (new campaigns are refused as storage full), so the space goes to run ends only. The
//! reserve is made again before the next campaign is accepted, once the disk has the room.

use super::StoreError;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Mutex;

/// Enough for the run-end records of every run in progress (a few pages each) with a wide
/// margin, and small next to any disk a database lives on.
pub const RESERVE_BYTES: usize = 2 << 20;

#[derive(Debug)]
pub(super) struct Reserve {
    /// `None` for an in-memory database.
    path: Option<PathBuf>,
    /// Whether the file is in place (false once spent, or when it could not be made).
    held: Mutex<bool>,
}

impl Reserve {
    /// The reserve of the database file `db` (none in memory), made now if the disk has room.
    pub(super) fn open(db: Option<&std::path::Path>) -> Reserve {
        let path = db.map(|db| {
            let mut p = db.as_os_str().to_owned();
            p.push("-reserve");
            PathBuf::from(p)
        });
        let reserve = Reserve {
            path,
            held: Mutex::new(false),
        };
        if let Err(e) = reserve.restore() {
            eprintln!("wiprig: no space kept for run ends: {e}");
        }
        reserve
    }

    /// Full when the disk holding the database has less free than the reserve's size (beyond
    /// the reserve itself): new work would fill it.
    pub(super) fn require_room(&self) -> Result<(), StoreError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        match free_bytes(path) {
            Some(free) if free < RESERVE_BYTES as u64 => Err(StoreError::Full(format!(
                "{} KiB free on the disk holding the database; new work waits for room",
                free >> 10
            ))),
            _ => Ok(()),
        }
    }

    /// Whether the reserve is spent (only ever for a file database).
    pub(super) fn is_spent(&self) -> bool {
        self.path.is_some() && !*self.held.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Makes the file again if it is not in place: Full when the disk has no room for it (the
    /// partial file is removed).
    pub(super) fn restore(&self) -> Result<(), StoreError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let mut held = self.held.lock().unwrap_or_else(|e| e.into_inner());
        if *held {
            return Ok(());
        }
        // Room for the reserve alone is not room again: the work it would let in needs space
        // too, and a reserve rewritten into the last free bytes is released again by the next
        // run end, letting in a campaign that cannot be stored.
        // A reserve file left by an earlier start is rewritten in place: its bytes count as free.
        let existing = std::fs::metadata(path).map_or(0, |m| m.len());
        if let Some(free) = free_bytes(path).map(|f| f + existing)
            && free < 2 * RESERVE_BYTES as u64
        {
            return Err(StoreError::Full(format!(
                "{} KiB free, less than twice the {} MiB kept for recording run ends",
                free >> 10,
                RESERVE_BYTES >> 20
            )));
        }
        let written = std::fs::File::create(path).and_then(|mut f| {
            f.write_all(&vec![0u8; RESERVE_BYTES])?;
            f.sync_all()
        });
        match written {
            Ok(()) => {
                *held = true;
                Ok(())
            }
            Err(e) => {
                let _ = std::fs::remove_file(path);
                let reason = format!(
                    "the {} MiB kept for recording run ends does not fit ({e})",
                    RESERVE_BYTES >> 20
                );
                Err(if e.raw_os_error() == Some(libc::ENOSPC) {
                    StoreError::Full(reason)
                } else {
                    StoreError::Unwritable(reason)
                })
            }
        }
    }

    /// Deletes the file, so a run's end fits; whether there was one to delete.
    pub(super) fn spend(&self) -> bool {
        let Some(path) = &self.path else {
            return false;
        };
        let mut held = self.held.lock().unwrap_or_else(|e| e.into_inner());
        if !*held {
            return false;
        }
        *held = false;
        match std::fs::remove_file(path) {
            Ok(()) => {
                eprintln!(
                    "wiprig: storage full: released the {} MiB kept for run ends; new campaigns \
                     are refused until the disk has room again",
                    RESERVE_BYTES >> 20
                );
                true
            }
            Err(_) => false,
        }
    }
}

/// Bytes an unprivileged writer may still use on the filesystem holding `path`, if known.
fn free_bytes(path: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let dir = path.parent()?;
    let dir = if dir.as_os_str().is_empty() {
        std::path::Path::new(".")
    } else {
        dir
    };
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `stat` a valid out-pointer.
    if unsafe { libc::statvfs(c.as_ptr(), &mut stat) } != 0 {
        return None;
    }
    Some(stat.f_bavail as u64 * stat.f_frsize as u64)
}
