//! The store's two backends for tests: every store test runs once on a SQLite file and once
//! on a throwaway PostgreSQL cluster (`on_both_backends!`).

use std::path::PathBuf;
use wiprig_server::store::Store;

/// A store's database for one test: a unique SQLite file in its own temp dir (removed with
/// its WAL and SHM on drop), or a throwaway PostgreSQL cluster (stopped on drop).
pub enum TestDb {
    Sqlite {
        _dir: super::TempDir,
        path: PathBuf,
    },
    Postgres {
        cluster: super::postgres::ThrowawayCluster,
        url: String,
    },
}

impl TestDb {
    pub fn sqlite(name: &str) -> Self {
        let dir = super::TempDir::new(&format!("store-{name}"));
        let path = dir.0.join("wiprig.sqlite");
        TestDb::Sqlite { _dir: dir, path }
    }

    pub fn postgres(name: &str) -> Self {
        let cluster = super::postgres::PgCluster::start(name);
        let url = cluster.url();
        TestDb::Postgres { cluster, url }
    }

    /// What `Store::open` takes.
    pub fn path(&self) -> &str {
        match self {
            TestDb::Sqlite { path, .. } => path.to_str().unwrap(),
            TestDb::Postgres { url, .. } => url,
        }
    }

    /// The database file's size (SQLite only).
    pub fn file_size(&self) -> Option<u64> {
        match self {
            TestDb::Sqlite { path, .. } => Some(std::fs::metadata(path).unwrap().len()),
            TestDb::Postgres { cluster, .. } => {
                let _ = cluster.port;
                None
            }
        }
    }
}

/// `sql` (one `?1`/`$1` placeholder bound to `id`, or none) counted on either backend.
pub async fn count(store: &Store, sql: &str, id: Option<i64>) -> i64 {
    match store.sqlite_pool() {
        Some(pool) => {
            let q = sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(sql.to_string()));
            let q = match id {
                Some(id) => q.bind(id),
                None => q,
            };
            q.fetch_one(pool).await.unwrap()
        }
        None => {
            let pool = sqlx::PgPool::connect(store.location()).await.unwrap();
            let sql = sql.replace("?1", "$1");
            let q = sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(sql));
            let q = match id {
                Some(id) => q.bind(id),
                None => q,
            };
            let n = q.fetch_one(&pool).await.unwrap();
            pool.close().await;
            n
        }
    }
}

/// Runs the test `$name(db: TestDb)` once on SQLite and once on PostgreSQL.
#[macro_export]
macro_rules! on_both_backends {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                super::$name(super::TestDb::sqlite(stringify!($name))).await
            }
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                super::$name(super::TestDb::postgres(stringify!($name))).await
            }
        }
    )*};
}
