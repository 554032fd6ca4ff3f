//! The store's error type, classified by what the caller can do about it.
//!
//! SQLite reports every storage fault as a result code. The ones that pass (another process
//! holds the lock; the disk is full, until someone frees space) are kept apart from the ones
//! that are the caller's mistake and from the ones that are bugs, because the answers differ:
//! the runner retries a run's end while the database is busy or full instead of dropping it,
//! and the API answers 503 or 507 naming storage instead of a 500 (or, worse, a 404 for a row
//! whose INSERT never committed).

/// Store failures, by what an API layer answers: [`NotFound`](Self::NotFound) 404,
/// [`Invalid`](Self::Invalid) 400/409 (bad argument or a transition the row's state forbids),
/// [`Busy`](Self::Busy) and [`Unwritable`](Self::Unwritable) 503, [`Full`](Self::Full) 507,
/// the rest 500.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{what} {id} not found")]
    NotFound { what: &'static str, id: i64 },
    #[error("{field}: {reason}")]
    Invalid { field: String, reason: String },
    /// Another connection or process held the database's lock past the busy timeout (or every
    /// connection of the pool stayed in use). Transient: the same write may succeed later.
    #[error("storage busy: the database is locked by another connection or process ({0})")]
    Busy(String),
    /// The filesystem holding the database (or its write-ahead log) has no space left. The
    /// failed transaction was rolled back; what was committed before stays readable.
    #[error("storage full: the disk holding the database has no space left ({0})")]
    Full(String),
    /// The database cannot be written: an I/O error, a read-only file or filesystem, a
    /// permission. Reads may still work.
    #[error("storage unavailable: the database cannot be opened or written ({0})")]
    Unwritable(String),
    // Neither wraps its cause as a `source`: the message already holds it, and a source would
    // print it again in every `{:#}` chain (an error at open read three times).
    #[error("database: {0}")]
    Db(sqlx::Error),
    #[error("migrations: {0}")]
    Migrate(sqlx::migrate::MigrateError),
    /// Stored data that does not decode (a bug or a damaged file).
    #[error("corrupt store: {0}")]
    Corrupt(String),
}

impl StoreError {
    /// A fault of the storage that may pass by itself (or once an operator acts) and after
    /// which the same write may succeed: retry it, keeping what it would store.
    pub fn is_transient(&self) -> bool {
        matches!(self, Self::Busy(_) | Self::Full(_) | Self::Unwritable(_))
    }
}

/// SQLite's primary result codes the store tells apart (the low byte of an extended code).
mod code {
    pub const PERM: i64 = 3;
    pub const BUSY: i64 = 5;
    pub const LOCKED: i64 = 6;
    pub const READONLY: i64 = 8;
    pub const IOERR: i64 = 10;
    pub const FULL: i64 = 13;
    pub const CANTOPEN: i64 = 14;
}

/// `ENOSPC` and `EDQUOT` reach SQLite as `SQLITE_FULL` from most writes, but as an I/O error
/// from some (an `fsync`, a WAL-index grow): the OS error in the message tells.
fn mentions_no_space(message: &str) -> bool {
    let m = message.to_ascii_lowercase();
    m.contains("no space") || m.contains("disk is full") || m.contains("quota")
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        match &e {
            sqlx::Error::Database(db)
                if db
                    .try_downcast_ref::<sqlx::postgres::PgDatabaseError>()
                    .is_some() =>
            {
                postgres_fault(db.code().as_deref().unwrap_or(""), db.message())
                    .unwrap_or(Self::Db(e))
            }
            sqlx::Error::Database(db) => {
                let extended = db.code().and_then(|c| c.parse::<i64>().ok());
                let message = db.message().to_string();
                match extended.map(|c| c & 0xff) {
                    Some(code::FULL) => Self::Full(message),
                    Some(code::IOERR) if mentions_no_space(&message) => Self::Full(message),
                    Some(code::BUSY | code::LOCKED) => Self::Busy(message),
                    Some(code::IOERR | code::READONLY | code::CANTOPEN | code::PERM) => {
                        Self::Unwritable(message)
                    }
                    _ => Self::Db(e),
                }
            }
            sqlx::Error::PoolTimedOut => {
                Self::Busy("no database connection became free in time".into())
            }
            sqlx::Error::Io(io) if io.raw_os_error() == Some(libc::ENOSPC) => {
                Self::Full(io.to_string())
            }
            sqlx::Error::Io(io) => Self::Unwritable(io.to_string()),
            _ => Self::Db(e),
        }
    }
}

/// A PostgreSQL error (by SQLSTATE) that is a fault of the storage rather than of the query:
/// `None` for the others.
fn postgres_fault(sqlstate: &str, message: &str) -> Option<StoreError> {
    let message = format!("{message} (SQLSTATE {sqlstate})");
    Some(match sqlstate {
        // disk_full
        "53100" => StoreError::Full(message),
        // serialization_failure, deadlock_detected, lock_not_available, out_of_memory,
        // too_many_connections (the server's own limit)
        "40001" | "40P01" | "55P03" | "53200" | "53300" => StoreError::Busy(message),
        // read_only_sql_transaction (a standby), admin_shutdown, crash_shutdown,
        // cannot_connect_now, insufficient_privilege
        "25006" | "57P01" | "57P02" | "57P03" | "42501" => StoreError::Unwritable(message),
        // connection_exception and its subclasses
        s if s.starts_with("08") => StoreError::Unwritable(message),
        _ => return None,
    })
}

impl From<sqlx::migrate::MigrateError> for StoreError {
    fn from(e: sqlx::migrate::MigrateError) -> Self {
        match e {
            // A migration that failed on a storage fault is that fault (a full disk at the
            // first start is not a bug in a migration).
            sqlx::migrate::MigrateError::Execute(inner) => match StoreError::from(inner) {
                StoreError::Db(inner) => Self::Migrate(sqlx::migrate::MigrateError::Execute(inner)),
                fault => fault,
            },
            sqlx::migrate::MigrateError::ExecuteMigration(inner, version) => {
                match StoreError::from(inner) {
                    StoreError::Db(inner) => Self::Migrate(
                        sqlx::migrate::MigrateError::ExecuteMigration(inner, version),
                    ),
                    fault => fault,
                }
            }
            other => Self::Migrate(other),
        }
    }
}

impl From<serde_json::Error> for StoreError {
    fn from(e: serde_json::Error) -> Self {
        StoreError::Corrupt(format!("json: {e}"))
    }
}

pub(super) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> StoreError {
    StoreError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn io_errors_are_told_apart_by_what_they_mean() {
        let full = std::io::Error::from_raw_os_error(libc::ENOSPC);
        assert!(matches!(
            StoreError::from(sqlx::Error::Io(full)),
            StoreError::Full(_)
        ));
        let denied = std::io::Error::from_raw_os_error(libc::EACCES);
        assert!(matches!(
            StoreError::from(sqlx::Error::Io(denied)),
            StoreError::Unwritable(_)
        ));
        assert!(matches!(
            StoreError::from(sqlx::Error::PoolTimedOut),
            StoreError::Busy(_)
        ));
        assert!(StoreError::Busy(String::new()).is_transient());
        assert!(!invalid("x", "y").is_transient());
        assert!(mentions_no_space("disk I/O error: No space left on device"));
    }
}
