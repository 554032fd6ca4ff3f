//! Opening the store, and the connections every query goes through.
//!
//! **One writer.** Every write goes through one connection, and every write transaction
//! starts with `BEGIN IMMEDIATE`; reads go through a pool of their own. SQLite allows one
//! writer at a time anyway, so several write connections only fight over its lock, and they
//! fought badly: a transaction that began by reading (a chunk append checks the run is still
//! running) and then wrote could not wait for the lock. When another connection had committed
//! since its read, SQLite refused the upgrade at once with "database is locked", whatever the
//! busy timeout, and chunks of a running run went unstored. With one writer, in-process writes
//! queue on the pool instead of on SQLite's lock, and `BEGIN IMMEDIATE` takes the lock before
//! the first read, so the busy timeout covers the only contention left: other processes.
//! WAL lets the readers read while the writer writes.
//!
//! **PostgreSQL** (`postgres://USER@HOST:PORT/DB`) is one pool for reads and writes: the
//! server takes row locks, not a file lock, so writers do not queue behind one another, and
//! several `wiprig serve` processes can share one database. Migrations take PostgreSQL's
//! advisory lock, so replicas that start together apply them once.

use super::StoreError;
use super::reserve::Reserve;
use super::sql::Dialect;
use sqlx::postgres::PgPoolOptions;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{PgPool, SqlitePool};
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How the store connects. The defaults are what the server uses.
#[derive(Debug, Clone)]
pub struct StoreOptions {
    /// One writer connection with `BEGIN IMMEDIATE` (the default), or, when false, the
    /// layout before it: every query on one shared pool, transactions `BEGIN DEFERRED`. The
    /// latter is kept only as the benchmark's same-run baseline for the writer.
    pub single_writer: bool,
    /// Connections of the read pool.
    pub readers: u32,
    /// How long a statement waits for another process's lock before it fails as
    /// [`StoreError::Busy`].
    pub busy_timeout: Duration,
}

impl Default for StoreOptions {
    fn default() -> Self {
        Self {
            single_writer: true,
            readers: 4,
            busy_timeout: Duration::from_secs(5),
        }
    }
}

/// The campaign store. Cheap to clone (pool handles).
#[derive(Debug, Clone)]
pub struct Store {
    pub(super) backend: Backend,
    /// What the database was opened as, for messages that must name it.
    location: Arc<str>,
    /// Set while a background WAL checkpoint runs (at most one at a time).
    checkpointing: Arc<AtomicBool>,
    /// Disk space kept for recording run ends (see [`super::reserve`]; none on PostgreSQL,
    /// whose disk is the database server's).
    pub(super) reserve: Arc<Reserve>,
}

/// The database behind a store.
#[derive(Debug, Clone)]
pub(super) enum Backend {
    Sqlite(SqliteDb),
    Postgres(PostgresDb),
}

/// An SQLite file (or memory): one writer, a read-only pool.
#[derive(Debug, Clone)]
pub(super) struct SqliteDb {
    /// Every write (one connection, unless [`StoreOptions::single_writer`] is off).
    pub(super) writer: SqlitePool,
    /// Every read.
    pub(super) reader: SqlitePool,
    /// Whether write transactions begin `IMMEDIATE` (see the module doc).
    immediate: bool,
    /// The database file (`None` in memory).
    file: Option<Arc<std::path::Path>>,
}

/// A PostgreSQL database: one pool does both.
#[derive(Debug, Clone)]
pub(super) struct PostgresDb {
    pub(super) writer: PgPool,
    pub(super) reader: PgPool,
}

impl SqliteDb {
    /// Begins a write transaction on the writer: `BEGIN IMMEDIATE`, so the lock is taken (or
    /// waited for) before the transaction's first read, never upgraded in the middle.
    pub(super) async fn begin_write(
        &self,
    ) -> Result<sqlx::Transaction<'static, sqlx::Sqlite>, StoreError> {
        Ok(if self.immediate {
            self.writer.begin_with("BEGIN IMMEDIATE").await?
        } else {
            self.writer.begin().await?
        })
    }
}

impl PostgresDb {
    pub(super) async fn begin_write(
        &self,
    ) -> Result<sqlx::Transaction<'static, sqlx::Postgres>, StoreError> {
        Ok(self.writer.begin().await?)
    }
}

/// Connections a PostgreSQL store opens at most: the runner's writes, the API's reads and
/// the live streams' share them.
const POSTGRES_CONNECTIONS: u32 = 10;

/// SQLite's own checkpoint threshold, in WAL pages: a safety net only. SQLite checkpoints inside
/// the COMMIT that crosses it, and its default (1000 pages, 4 MB) made every third stored 60 s
/// run pay ~17 ms for copying the WAL back into the database on its run-end path. The store
/// checkpoints in the background after each finished run instead (see
/// [`Store::checkpoint_in_background`]); this only bites if that falls behind.
const WAL_AUTOCHECKPOINT_PAGES: u32 = 16_384;

/// How long a write waits for the writer connection before it fails as busy. Writes are short
/// (a whole run's end is ~10 ms), so only a lock held by another process keeps the writer this
/// long, and the runner retries what fails.
const WRITER_ACQUIRE_TIMEOUT: Duration = Duration::from_secs(30);

impl Store {
    /// Opens (creating it if missing) and migrates the store at `url_or_path`: a
    /// `postgres://` URL, a `sqlite:` URL or a file path. SQLite: WAL journal, 5 s busy
    /// timeout, foreign keys on.
    pub async fn open(url_or_path: &str) -> Result<Store, StoreError> {
        Self::open_with(url_or_path, StoreOptions::default()).await
    }

    /// [`open`](Self::open) with `options`.
    pub async fn open_with(url_or_path: &str, options: StoreOptions) -> Result<Store, StoreError> {
        let (backend, file) = if is_postgres(url_or_path) {
            let pool = PgPoolOptions::new()
                .max_connections(POSTGRES_CONNECTIONS.max(options.readers + 1))
                .acquire_timeout(WRITER_ACQUIRE_TIMEOUT)
                .connect(url_or_path)
                .await?;
            sqlx::migrate!("../migrations/postgres").run(&pool).await?;
            let db = PostgresDb {
                writer: pool.clone(),
                reader: pool,
            };
            (Backend::Postgres(db), None)
        } else {
            let (db, file) = open_sqlite(url_or_path, &options).await?;
            (Backend::Sqlite(db), file)
        };
        let reserve = Arc::new(Reserve::open(file.as_deref()));
        Ok(Store {
            backend,
            reserve,
            location: url_or_path.into(),
            checkpointing: Default::default(),
        })
    }

    /// Which SQL the store's database speaks.
    pub fn dialect(&self) -> Dialect {
        match self.backend {
            Backend::Sqlite(_) => Dialect::Sqlite,
            Backend::Postgres(_) => Dialect::Postgres,
        }
    }

    /// What the store was opened as (a path or a URL), for messages that name the database.
    pub fn location(&self) -> &str {
        &self.location
    }

    /// Runs `write`; when the disk is full and the reserve is still held, spends it and runs
    /// `write` once more. Only for the short writes that record how something ended.
    pub(super) async fn using_reserve<T, F, Fut>(&self, write: F) -> Result<T, StoreError>
    where
        F: Fn() -> Fut,
        Fut: std::future::Future<Output = Result<T, StoreError>>,
    {
        match write().await {
            Err(StoreError::Full(_)) if self.reserve.spend() => write().await,
            other => other,
        }
    }

    /// Before new work is accepted or started: the reserve is in place again and the disk has
    /// room beyond it, or Full. The room is looked at every time (one `statvfs`): a write that
    /// happens to fit in space another write just freed is no sign the disk has room for a
    /// campaign.
    pub(super) fn require_reserve(&self) -> Result<(), StoreError> {
        if self.reserve.is_spent() {
            self.reserve.restore()?;
        }
        self.reserve.require_room()
    }

    /// Copies the WAL back into the database file on a task of its own (a PASSIVE checkpoint:
    /// it never waits for readers or writers, and skips the frames a reader still needs), so
    /// that no request or run end waits for it. One at a time; a call while one runs is a no-op.
    pub(super) fn checkpoint_in_background(&self) {
        /// Clears the flag however the task ends, also when its runtime drops it unpolled (a
        /// flag left set would stop all later checkpoints, and make `wait_for_checkpoint` hang).
        struct Running(Arc<AtomicBool>);
        impl Drop for Running {
            fn drop(&mut self) {
                self.0.store(false, Ordering::Release);
            }
        }
        // PostgreSQL has no WAL of ours to copy back.
        let Backend::Sqlite(db) = &self.backend else {
            return;
        };
        if self.checkpointing.swap(true, Ordering::AcqRel) {
            return;
        }
        // On the writer: a checkpoint writes the database file, which the read-only readers
        // may not.
        let (pool, running) = (db.writer.clone(), Running(self.checkpointing.clone()));
        tokio::spawn(async move {
            let _running = running;
            // A failed checkpoint loses nothing (the frames stay in the WAL, and the next one
            // or SQLite's own threshold copies them): only logged, and not at all once the
            // store is being closed (closing checkpoints anyway).
            if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
                .execute(&pool)
                .await
                && !pool.is_closed()
            {
                eprintln!("wiprig: background WAL checkpoint failed: {e}");
            }
        });
    }

    /// Waits until no background checkpoint runs (benchmarks time run ends from a settled WAL;
    /// tests check the database file after one).
    pub async fn wait_for_checkpoint(&self) {
        while self.checkpointing.load(Ordering::Acquire) {
            tokio::time::sleep(Duration::from_micros(200)).await;
        }
    }

    /// The SQLite writer's pool, for checks and for queries this module does not offer (it
    /// reads and writes); `None` on PostgreSQL.
    pub fn sqlite_pool(&self) -> Option<&SqlitePool> {
        match &self.backend {
            Backend::Sqlite(db) => Some(&db.writer),
            Backend::Postgres(_) => None,
        }
    }

    /// The PostgreSQL writer pool, if this store is on PostgreSQL (its LISTEN/NOTIFY carries
    /// live rows between replicas).
    pub fn postgres_pool(&self) -> Option<&sqlx::PgPool> {
        match &self.backend {
            Backend::Postgres(db) => Some(&db.writer),
            Backend::Sqlite(_) => None,
        }
    }

    /// Closes every connection (the last one checkpoints the WAL); the store is unusable
    /// afterwards.
    pub async fn close(&self) {
        match &self.backend {
            Backend::Sqlite(db) => {
                db.reader.close().await;
                db.writer.close().await;
            }
            Backend::Postgres(db) => db.writer.close().await,
        }
    }

    /// Whether the database's files can still be written, checked before [`close`]: closing
    /// the last connection checkpoints, which writes the database file and the WAL index, and
    /// the WAL index is memory-mapped. When a file was made immutable under a running server,
    /// the kernel answers that write to the mapping with SIGBUS, which kills the process
    /// instead of failing a call. A file that cannot be opened for writing is reported here
    /// instead (naming it), and the caller must then exit without closing: every committed
    /// transaction is in the WAL, which the next open replays.
    ///
    /// [`close`]: Self::close
    pub fn check_writable(&self) -> Result<(), StoreError> {
        let Backend::Sqlite(SqliteDb {
            file: Some(file), ..
        }) = &self.backend
        else {
            return Ok(());
        };
        for suffix in ["", "-wal", "-shm"] {
            let mut path = file.as_os_str().to_owned();
            path.push(suffix);
            let path = std::path::PathBuf::from(path);
            match std::fs::OpenOptions::new().write(true).open(&path) {
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    return Err(StoreError::Unwritable(format!("{}: {e}", path.display())));
                }
            }
        }
        Ok(())
    }
}

/// Whether `url` names a PostgreSQL database.
pub fn is_postgres(url: &str) -> bool {
    url.starts_with("postgres://") || url.starts_with("postgresql://")
}

/// Opens the SQLite store at `url_or_path` (see [`Store::open`]) and its file's path.
async fn open_sqlite(
    url_or_path: &str,
    options: &StoreOptions,
) -> Result<(SqliteDb, Option<Arc<std::path::Path>>), StoreError> {
    let connect = if url_or_path.starts_with("sqlite:") {
        SqliteConnectOptions::from_str(url_or_path)?
    } else {
        SqliteConnectOptions::new().filename(url_or_path)
    };
    let in_memory = url_or_path.contains(":memory:") || url_or_path.contains("mode=memory");
    let file: Option<Arc<std::path::Path>> =
        (!in_memory).then(|| Arc::from(connect.get_filename()));
    let connect = connect
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(options.busy_timeout)
        .foreign_keys(true)
        .pragma("wal_autocheckpoint", WAL_AUTOCHECKPOINT_PAGES.to_string());
    // An in-memory database lives in one connection, which then reads and writes.
    let shared = in_memory || !options.single_writer;
    let writer = SqlitePoolOptions::new()
        .max_connections(if shared && !in_memory {
            options.readers.max(1)
        } else {
            1
        })
        .acquire_timeout(WRITER_ACQUIRE_TIMEOUT)
        .connect_with(connect.clone())
        .await?;
    sqlx::migrate!("../migrations/sqlite").run(&writer).await?;
    let reader = if shared {
        writer.clone()
    } else {
        // Opened after the writer made the file and its WAL, so a reader never creates
        // either; read-only, so a query in the wrong pool fails instead of bypassing the
        // writer.
        SqlitePoolOptions::new()
            .max_connections(options.readers.max(1))
            .connect_with(connect.create_if_missing(false).read_only(true))
            .await?
    };
    let db = SqliteDb {
        writer,
        reader,
        immediate: options.single_writer && !in_memory,
        file: file.clone(),
    };
    Ok((db, file))
}
