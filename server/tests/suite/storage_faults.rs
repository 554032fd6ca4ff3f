//! Storage faults against the real binary and a real SQLite file: a lock another process holds
//! across a run's end, two campaigns writing at once, a full disk (a real tmpfs, mounted by the
//! test), database files made immutable under a running server, and a database that cannot be
//! opened. What is checked is what a user would see: no run left `running`, nothing stored lost,
//! errors that name storage, and a log that says what happened once.

use crate::common;

use common::{Log, Server, TempDir, create, realtime_spec, stored_samples, wait_running_run};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// `wiprig serve` on `db`, keeping every line it logs.
fn start_logged(db: &Path, args: &[&str]) -> (Server, Log) {
    Server::start_logged(db, args, None)
}

/// Prints the server's log when the test fails (nextest shows a failed test's stderr).
struct DumpOnPanic(Arc<Mutex<Vec<String>>>);

impl Drop for DumpOnPanic {
    fn drop(&mut self) {
        if std::thread::panicking() {
            for line in self.0.lock().unwrap().iter() {
                eprintln!("server: {line}");
            }
        }
    }
}

fn logged(log: &Mutex<Vec<String>>, needle: &str) -> Vec<String> {
    let lines = log.lock().unwrap();
    lines
        .iter()
        .filter(|l| l.contains(needle))
        .cloned()
        .collect()
}

/// A lockstep campaign of `runs` runs of `duration_s` (a Monte Carlo sweep of seeds).
fn lockstep(name: &str, duration_s: f64, runs: u32) -> String {
    format!(
        r#"{{"spec": {{"name": "{name}", "link": "in-process",
            "sweep": {{"monte_carlo": {{"runs": {runs}, "ranges": {{"push_scale": [0.5, 1.5]}}}}}},
            "scenarios": [{{"name": "ls", "duration_s": {duration_s},
              "disturbance": {{"segments": [{{"type": "half_sine", "start_s": 0.5, "duration_s": 0.5, "peak_n": 20.0}}]}}}}]}}}}"#
    )
}

/// Campaign `id` once every run has ended (whatever the campaign's own status).
fn wait_runs_ended(server: &Server, id: i64, timeout: Duration) -> serde_json::Value {
    let deadline = Instant::now() + timeout;
    loop {
        let (status, v) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        assert_eq!(status, 200, "{v}");
        let runs = v["runs"].as_array().cloned().unwrap_or_default();
        let ended = !runs.is_empty()
            && runs
                .iter()
                .all(|r| !matches!(r["status"].as_str(), Some("queued" | "running")));
        if ended && v["campaign"]["status"] != "running" && v["campaign"]["status"] != "queued" {
            return v;
        }
        assert!(Instant::now() < deadline, "runs did not end: {v}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn a_run_whose_end_meets_a_lock_held_by_another_process_is_stored_once_it_is_released() {
    let dir = TempDir::new("locked");
    let db = dir.0.join("wiprig.db");
    let (server, log) = start_logged(&db, &[]);
    let _dump = DumpOnPanic(log.clone());
    let id = create(&server, &realtime_spec("locked", 2.0));
    let run = wait_running_run(&server, id);

    // Another process's connection (this test's) takes the write lock during the run and
    // holds it past the run's end and the server's 5 s busy timeout.
    let rt = runtime();
    let mut conn = rt.block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite:{}", db.display()))
            .await
            .unwrap();
        sqlx::raw_sql("BEGIN EXCLUSIVE")
            .execute(&mut c)
            .await
            .unwrap();
        c
    });
    let locked_at = Instant::now();
    // The run ends ~2 s in; its first attempt to store (its last chunks, then its end) gives
    // up at the 5 s busy timeout.
    let deadline = Instant::now() + Duration::from_secs(20);
    let retrying = || {
        logged(&log, "not stored yet")
            .iter()
            .any(|l| l.contains(&format!("run {run}: ")))
    };
    while !retrying() {
        assert!(
            Instant::now() < deadline,
            "no retry logged: {:?}",
            log.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    // Reads go on while the lock is held, and the run is not claimed to have ended.
    let (status, v) = server.json("GET", &format!("/api/runs/{run}"), None);
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["run"]["status"], "running", "{v}");
    assert!(locked_at.elapsed() > Duration::from_secs(6));

    rt.block_on(async {
        sqlx::raw_sql("COMMIT").execute(&mut conn).await.unwrap();
    });
    let released = Instant::now();
    let v = wait_runs_ended(&server, id, Duration::from_secs(30));
    assert!(
        released.elapsed() < Duration::from_secs(4),
        "stored {:?} after the release",
        released.elapsed()
    );
    assert_eq!(v["runs"][0]["status"], "completed", "{v}");
    assert_eq!(v["campaign"]["status"], "completed", "{v}");
    // With all its data: 2 s at the default 1 kHz.
    assert!(stored_samples(&server, run) >= 1990);
    // The write that met the lock says when it got through, once (its last chunk, or its end).
    let stored_after: Vec<String> = logged(&log, "stored after")
        .into_iter()
        .filter(|l| l.contains(&format!("run {run}: ")))
        .collect();
    assert!(
        (1..=2).contains(&stored_after.len()),
        "{:?}",
        log.lock().unwrap()
    );
}

#[test]
fn two_campaigns_at_once_store_every_chunk_while_they_run() {
    let dir = TempDir::new("two-writers");
    let db = dir.0.join("wiprig.db");
    let (server, log) = start_logged(&db, &["--workers", "2"]);
    let _dump = DumpOnPanic(log.clone());
    // 40 s lockstep runs: five full chunks each, stored while the runs run, from two
    // campaigns whose runs end and start while the other's chunks go in.
    let a = create(&server, &lockstep("a", 40.0, 6));
    let b = create(&server, &lockstep("b", 40.0, 6));
    for id in [a, b] {
        let v = wait_runs_ended(&server, id, Duration::from_secs(300));
        for run in v["runs"].as_array().unwrap() {
            assert_eq!(run["status"], "completed", "{run}");
        }
    }
    let lines = log.lock().unwrap().clone();
    assert!(
        !lines
            .iter()
            .any(|l| l.contains("not stored") || l.contains("locked")),
        "{lines:?}"
    );
}

/// A tmpfs of `size` mounted on a fresh directory, unmounted on drop. `None` (with the reason
/// printed) when this process may not mount.
struct Tmpfs(TempDir);

impl Tmpfs {
    fn mount(name: &str, size: &str) -> Option<Tmpfs> {
        let dir = TempDir::new(name);
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir.0)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            eprintln!("SKIPPED: cannot mount a tmpfs here (needs root; CI runs as root)");
            return None;
        }
        Some(Tmpfs(dir))
    }

    fn path(&self) -> &Path {
        &self.0.0
    }

    /// Writes a file until the filesystem is full; its path.
    fn fill(&self) -> PathBuf {
        let path = self.path().join("filler");
        let mut f = std::fs::File::create(&path).unwrap();
        let block = vec![0xa5u8; 64 << 10];
        while f.write_all(&block).is_ok() {}
        let small = [0u8; 512];
        while f.write_all(&small).is_ok() {}
        while f.write_all(&small[..1]).is_ok() {}
        let _ = f.sync_all();
        path
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.path()).status();
    }
}

fn integrity_check(db: &Path) -> String {
    runtime().block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite:{}", db.display()))
            .await
            .unwrap();
        let lines: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_all(&mut c)
            .await
            .unwrap();
        lines.join("; ")
    })
}

/// A write refused because the disk is full: 507 naming the disk. SQLite reports most writes
/// on a full disk as full, but a few (growing the WAL index) only as an I/O error, which is a
/// 503 naming storage: both are what a client can act on, never a 500 or a 404.
fn assert_refused_for_storage(status: u16, v: &serde_json::Value) {
    let code = v["error"]["code"].as_str().unwrap_or_default();
    let message = v["error"]["message"].as_str().unwrap_or_default();
    match status {
        507 => assert!(code == "storage_full" && message.contains("disk"), "{v}"),
        503 => assert!(
            code == "storage_unavailable" && message.contains("storage"),
            "{v}"
        ),
        other => panic!("{other}: {v}"),
    }
}

#[test]
fn a_full_disk_refuses_new_work_with_507_and_keeps_what_was_stored() {
    let Some(fs) = Tmpfs::mount("full", "16m") else {
        return;
    };
    let db = fs.path().join("wiprig.db");
    let (mut server, log) = start_logged(&db, &[]);
    let _dump = DumpOnPanic(log.clone());
    let first = create(&server, &lockstep("before", 5.0, 1));
    let before = wait_runs_ended(&server, first, Duration::from_secs(60));
    let run = before["runs"][0]["id"].as_i64().unwrap();
    let stored = stored_samples(&server, run);
    assert!(stored >= 4990);

    let filler = fs.fill();
    // The write-ahead log reuses the space it already has, so the first small writes may
    // still fit; once it must grow, every write is refused, naming storage.
    let mut accepted = 0;
    let refused = loop {
        let (status, v) = server.json("POST", "/api/campaigns", Some(&lockstep("after", 1.0, 1)));
        match status {
            202 => accepted += 1,
            _ => break (status, v),
        }
        assert!(accepted < 1000, "a full disk never refused a campaign");
    };
    assert_refused_for_storage(refused.0, &refused.1);
    let (status, v) = server.json("POST", "/api/campaigns", Some(r#"{"preset": "paper-b"}"#));
    assert_refused_for_storage(status, &v);
    let (status, v) = server.json("POST", &format!("/api/campaigns/{first}/rerun"), None);
    assert_refused_for_storage(status, &v);
    // Nothing half-created stayed behind, and what was stored reads as before.
    let (status, v) = server.json("GET", "/api/campaigns", None);
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["total"], 1 + accepted, "{v}");
    assert_eq!(stored_samples(&server, run), stored);
    let (status, _) = server.request("GET", &format!("/api/runs/{run}/series.csv"), None);
    assert_eq!(status, 200);

    // Room again: the server takes work again without a restart.
    std::fs::remove_file(&filler).unwrap();
    let again = create(&server, &lockstep("again", 1.0, 1));
    wait_runs_ended(&server, again, Duration::from_secs(60));
    assert!(server.terminate().success());
    assert_eq!(integrity_check(&db), "ok");
    assert!(logged(&log, "panicked").is_empty());
}

#[test]
fn a_full_disk_during_a_run_ends_it_as_an_error_naming_the_disk_once() {
    let Some(fs) = Tmpfs::mount("full-run", "16m") else {
        return;
    };
    let db = fs.path().join("wiprig.db");
    let (mut server, log) = start_logged(&db, &[]);
    let _dump = DumpOnPanic(log.clone());
    // 12 s at 1 kHz: one full chunk goes in during the run, at ~8.2 s.
    let id = create(&server, &realtime_spec("filled", 12.0));
    let run = wait_running_run(&server, id);
    std::thread::sleep(Duration::from_secs(1));
    let filler = fs.fill();
    let v = wait_runs_ended(&server, id, Duration::from_secs(60));
    let record = &v["runs"][0];
    assert_eq!(record["status"], "error", "{v}");
    let error = record["error"].as_str().unwrap();
    assert!(
        error.contains("storage full") && error.contains("disk"),
        "{error}"
    );
    assert_eq!(
        logged(&log, &format!("run {run}")).len(),
        1,
        "{:?}",
        log.lock().unwrap()
    );
    std::fs::remove_file(&filler).unwrap();
    assert!(server.terminate().success());
    assert_eq!(integrity_check(&db), "ok");
}

#[test]
fn database_files_made_immutable_under_a_running_server_end_it_with_an_error_not_a_signal() {
    let dir = TempDir::new("immutable");
    let db = dir.0.join("wiprig.db");
    let (mut server, log) = start_logged(&db, &[]);
    let _dump = DumpOnPanic(log.clone());
    let id = create(&server, &lockstep("x", 2.0, 1));
    wait_runs_ended(&server, id, Duration::from_secs(60));
    let files: Vec<PathBuf> = ["", "-wal", "-shm"]
        .iter()
        .map(|ext| PathBuf::from(format!("{}{ext}", db.display())))
        .filter(|p| p.exists())
        .collect();
    let immutable = Command::new("chattr")
        .arg("+i")
        .args(&files)
        .status()
        .is_ok_and(|s| s.success());
    if !immutable {
        eprintln!("SKIPPED: chattr +i is not possible here (needs root and a filesystem with it)");
        return;
    }
    struct Mutable(Vec<PathBuf>);
    impl Drop for Mutable {
        fn drop(&mut self) {
            let _ = Command::new("chattr").arg("-i").args(&self.0).status();
        }
    }
    let _undo = Mutable(files);
    // The server cannot go on without writing the WAL index: a request or the shutdown's
    // checkpoint ends it, always with an error naming the database and status 2, never a
    // death by signal (it was SIGBUS).
    poke(&server.addr, &format!("/api/campaigns/{id}"));
    let exit = if server.child.try_wait().unwrap().is_none() {
        server.terminate()
    } else {
        server.child.wait().unwrap()
    };
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(exit.signal(), None, "killed by a signal: {exit:?}");
    assert_eq!(exit.code(), Some(2), "{exit:?}");
    std::thread::sleep(Duration::from_millis(200));
    let errors = logged(&log, "wiprig: error:");
    assert_eq!(errors.len(), 1, "{:?}", log.lock().unwrap());
    assert!(errors[0].contains("database"), "{errors:?}");
}

/// A GET whose answer may never come (the server may exit while it reads): sent, and whatever
/// comes back is ignored.
fn poke(addr: &str, path: &str) {
    use std::io::Read;
    if let Ok(mut s) = std::net::TcpStream::connect(addr) {
        let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
        let _ = write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
        );
        let _ = s.read_to_end(&mut Vec::new());
    }
}

#[test]
fn an_error_at_open_is_printed_once_and_exits_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(["serve", "--bind", "127.0.0.1:0", "--db"])
        .arg("/nonexistent-wiprig-dir/sub/wiprig.db")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("unable to open").count(), 1, "{err}");
    assert!(
        err.contains("/nonexistent-wiprig-dir/sub/wiprig.db"),
        "{err}"
    );
}
