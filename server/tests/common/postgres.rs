//! A throwaway PostgreSQL cluster for one test: `initdb` into a temp dir, `pg_ctl start` on a
//! free loopback port (socket in the same dir), stopped and removed when dropped. Run as root
//! (CI), the server runs as the `postgres` user, as PostgreSQL requires. A machine without
//! PostgreSQL fails the test, naming what to install: these tests are never skipped.

use super::TempDir;
use std::path::PathBuf;
use std::process::Command;

pub struct PgCluster {
    bin: PathBuf,
    data: PathBuf,
    pub port: u16,
    as_postgres: bool,
    _dir: TempDir,
}

/// The directory of PostgreSQL's server programs (Debian: /usr/lib/postgresql/N/bin).
fn bin_dir() -> PathBuf {
    if let Ok(dir) = std::env::var("WIPRIG_PG_BIN") {
        return PathBuf::from(dir);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path().join("bin"))
        .filter(|b| b.join("initdb").exists())
        .collect();
    found.sort();
    if let Some(newest) = found.pop() {
        return newest;
    }
    let on_path = Command::new("pg_config").arg("--bindir").output();
    match on_path {
        Ok(out) if out.status.success() => {
            PathBuf::from(String::from_utf8_lossy(&out.stdout).trim().to_string())
        }
        _ => panic!(
            "PostgreSQL is not installed (no initdb under /usr/lib/postgresql, no pg_config): \
             `apt-get install postgresql`, or set WIPRIG_PG_BIN to its bin directory"
        ),
    }
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() == 0 }
}

impl PgCluster {
    /// A fresh cluster, running, with trust authentication on 127.0.0.1.
    pub fn start(name: &str) -> PgCluster {
        let bin = bin_dir();
        // Short: the server's socket lives in it, and a socket path has at most 107 octets.
        let _ = name;
        let dir = TempDir::new("pg");
        let data = dir.0.join("data");
        let as_postgres = is_root();
        if as_postgres {
            // The cluster and its socket dir belong to the `postgres` user.
            let status = Command::new("chown")
                .args(["-R", "postgres"])
                .arg(&dir.0)
                .status()
                .expect("chown");
            assert!(status.success(), "chown the cluster dir to postgres");
        }
        let port = {
            let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            listener.local_addr().unwrap().port()
        };
        let cluster = PgCluster {
            bin,
            data,
            port,
            as_postgres,
            _dir: dir,
        };
        cluster.run(
            "initdb",
            &[
                "-D",
                cluster.data.to_str().unwrap(),
                "-A",
                "trust",
                "-U",
                "postgres",
                "--no-sync",
            ],
        );
        let options = format!(
            "-p {port} -k {} -c listen_addresses=127.0.0.1 -c fsync=off",
            cluster._dir.0.display()
        );
        cluster.run(
            "pg_ctl",
            &[
                "-D",
                cluster.data.to_str().unwrap(),
                "-o",
                &options,
                "-l",
                cluster._dir.0.join("log").to_str().unwrap(),
                "-w",
                "start",
            ],
        );
        cluster
    }

    /// The URL of the cluster's `postgres` database.
    pub fn url(&self) -> String {
        format!("postgres://postgres@127.0.0.1:{}/postgres", self.port)
    }

    fn run(&self, program: &str, args: &[&str]) {
        let exe = self.bin.join(program);
        let mut command = if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&exe);
            c
        } else {
            Command::new(&exe)
        };
        let out = command.args(args).output().unwrap_or_else(|e| {
            panic!("cannot run {}: {e}", exe.display());
        });
        assert!(
            out.status.success(),
            "{program} {args:?}: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

impl Drop for PgCluster {
    fn drop(&mut self) {
        let exe = self.bin.join("pg_ctl");
        let data = self.data.to_str().unwrap_or_default().to_string();
        let args = ["-D", data.as_str(), "-m", "immediate", "-w", "stop"];
        let _ = if self.as_postgres {
            Command::new("runuser")
                .args(["-u", "postgres", "--"])
                .arg(&exe)
                .args(args)
                .output()
        } else {
            Command::new(&exe).args(args).output()
        };
    }
}
