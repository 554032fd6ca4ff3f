//! The test harness shared by the server's integration tests: the real `wiprig serve` binary on
//! an ephemeral port with a temporary SQLite file, spoken to over plain HTTP/1.1.

pub mod backends;
pub mod postgres;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Server {
    pub child: Child,
    pub addr: String,
}

impl Server {
    pub fn start(db: &std::path::Path) -> Server {
        Self::start_with(db, &[])
    }

    /// `wiprig serve --bind 127.0.0.1:0 --db DB ARGS...`, once it says where it listens. The
    /// host's real-time check at start is off (`--host-check-s 0`): its bare timer would take
    /// the real-time core from the tests that run real-time loops meanwhile; the tests of the
    /// check turn it on again with a later `--host-check-s`.
    pub fn start_with(db: &std::path::Path, args: &[&str]) -> Server {
        Self::start_logged(db, args, None).0
    }

    pub fn request(&self, method: &str, path: &str, body: Option<&str>) -> (u16, String) {
        self.request_with(method, path, body, &[])
    }

    /// A request with extra header lines (`"Authorization: Bearer x"`).
    pub fn request_with(
        &self,
        method: &str,
        path: &str,
        body: Option<&str>,
        headers: &[&str],
    ) -> (u16, String) {
        let mut s = TcpStream::connect(&self.addr).unwrap();
        let body = body.unwrap_or("");
        let extra: String = headers.iter().map(|h| format!("{h}\r\n")).collect();
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n{extra}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
        .unwrap();
        let mut raw = String::new();
        s.read_to_string(&mut raw).unwrap();
        let status = raw[9..12].parse().unwrap();
        let body = raw
            .split_once("\r\n\r\n")
            .map(|(_, b)| b.to_string())
            .unwrap_or_default();
        (status, body)
    }

    pub fn json(&self, method: &str, path: &str, body: Option<&str>) -> (u16, serde_json::Value) {
        let (status, body) = self.request(method, path, body);
        (
            status,
            serde_json::from_str(&body).unwrap_or(serde_json::Value::Null),
        )
    }
}

impl Server {
    /// (status, lower-cased headers, body) of a GET.
    pub fn get_raw(&self, path: &str) -> (u16, Vec<(String, String)>, Vec<u8>) {
        let mut s = TcpStream::connect(&self.addr).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut raw = Vec::new();
        s.read_to_end(&mut raw).unwrap();
        let split = raw
            .windows(4)
            .position(|w| w == b"\r\n\r\n")
            .expect("a header block");
        let head = String::from_utf8_lossy(&raw[..split]).to_string();
        let mut body = raw[split + 4..].to_vec();
        let mut lines = head.lines();
        let status = lines.next().unwrap()[9..12].parse().unwrap();
        let headers: Vec<(String, String)> = lines
            .filter_map(|l| l.split_once(':'))
            .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
            .collect();
        if headers
            .iter()
            .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"))
        {
            body = dechunk(&body);
        }
        (status, headers, body)
    }

    /// Reads the Server-Sent Events at `path` until an `end` event or `timeout`: (event, data).
    pub fn sse(&self, path: &str, timeout: Duration) -> Vec<(String, serde_json::Value)> {
        let s = TcpStream::connect(&self.addr).unwrap();
        s.set_read_timeout(Some(timeout)).unwrap();
        let mut w = s.try_clone().unwrap();
        write!(
            w,
            "GET {path} HTTP/1.1\r\nHost: x\r\nAccept: text/event-stream\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let deadline = Instant::now() + timeout;
        let mut events = Vec::new();
        let (mut name, mut data) = (String::new(), String::new());
        for line in BufReader::new(s).lines() {
            let Ok(line) = line else { break };
            // Chunked transfer encoding puts size lines between the event lines.
            if let Some(v) = line.strip_prefix("event: ") {
                name = v.to_string();
            } else if let Some(v) = line.strip_prefix("data: ") {
                data.push_str(v);
            } else if line.is_empty() && !name.is_empty() {
                let v = serde_json::from_str(&data).unwrap_or(serde_json::Value::Null);
                let end = name == "end";
                events.push((std::mem::take(&mut name), v));
                data.clear();
                if end {
                    break;
                }
            }
            if Instant::now() > deadline {
                break;
            }
        }
        events
    }

    /// SIGTERM, then the exit status.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        let pid = self.child.id().to_string();
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .expect("kill -TERM");
        self.child.wait().expect("wait for the server")
    }
}

/// Undoes chunked transfer encoding.
fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let eol = b.windows(2).position(|w| w == b"\r\n").unwrap();
        let n = usize::from_str_radix(std::str::from_utf8(&b[..eol]).unwrap().trim(), 16).unwrap();
        if n == 0 {
            return out;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + n]);
        b = &b[eol + 4 + n..];
    }
}

/// A config file in the temp dir with `text`; its path.
pub fn temp_config(name: &str, text: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("wiprig-cfg-{}-{name}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    path
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A fresh directory in the temp dir, unique per process, call and time; removed with all it
/// holds (a SQLite file's WAL and SHM too) on drop.
pub struct TempDir(pub std::path::PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let dir =
            std::env::temp_dir().join(format!("wiprig-test-{name}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn temp_db(name: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("wiprig-api-{}-{name}.db", std::process::id()));
    for ext in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{ext}", path.display()));
    }
    path
}

pub fn wait_done(server: &Server, id: i64) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (status, v) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        assert_eq!(status, 200, "{v}");
        if v["campaign"]["status"] == "completed" || v["campaign"]["status"] == "failed" {
            return v;
        }
        assert!(Instant::now() < deadline, "campaign did not finish: {v}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

impl Server {
    /// The server process's peak resident set so far (`VmHWM` in `/proc/<pid>/status`), bytes.
    pub fn peak_rss_bytes(&self) -> u64 {
        let path = format!("/proc/{}/status", self.child.id());
        let status = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let line = status
            .lines()
            .find(|l| l.starts_with("VmHWM:"))
            .unwrap_or_else(|| panic!("no VmHWM in {path}"));
        let kib: u64 = line
            .split_whitespace()
            .nth(1)
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("bad line `{line}` in {path}"));
        kib * 1024
    }
}

/// The server's stderr lines, as [`Server::start_logged`] collects them.
pub type Log = std::sync::Arc<std::sync::Mutex<Vec<String>>>;

impl Server {
    /// [`Server::start_with`], keeping what the server logs; with `nofile`, the server starts
    /// with that (soft, hard) `RLIMIT_NOFILE`.
    pub fn start_logged(
        db: &std::path::Path,
        args: &[&str],
        nofile: Option<(u64, u64)>,
    ) -> (Server, Log) {
        let mut command = Command::new(env!("CARGO_BIN_EXE_wiprig"));
        command
            .args([
                "serve",
                "--bind",
                "127.0.0.1:0",
                "--host-check-s",
                "0",
                "--db",
            ])
            .arg(db)
            .args(args)
            .stderr(Stdio::piped());
        if let Some((soft, hard)) = nofile {
            use std::os::unix::process::CommandExt;
            #[allow(clippy::unnecessary_cast)]
            let (soft, hard) = (soft as libc::rlim_t, hard as libc::rlim_t);
            // SAFETY: between fork and exec only setrlimit runs, which is async-signal-safe.
            unsafe {
                command.pre_exec(move || {
                    let limit = libc::rlimit {
                        rlim_cur: soft,
                        rlim_max: hard,
                    };
                    if libc::setrlimit(libc::RLIMIT_NOFILE, &limit) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        let mut child = command.spawn().expect("spawn wiprig serve");
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let log = Log::default();
        let addr = loop {
            let line = lines.next().expect("server output").unwrap();
            log.lock().unwrap().push(line.clone());
            if let Some(a) = line.split("http://").nth(1) {
                break a.split_whitespace().next().unwrap().to_string();
            }
        };
        let sink = log.clone();
        std::thread::spawn(move || {
            for line in lines.map_while(Result::ok) {
                sink.lock().unwrap().push(line);
            }
        });
        (Server { child, addr }, log)
    }
}

/// Raises this process's soft `RLIMIT_NOFILE` to its hard limit; the (soft, hard) now in force.
pub fn raise_own_nofile() -> (u64, u64) {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit/setrlimit only read and write the struct passed.
    unsafe {
        assert_eq!(libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit), 0);
        if limit.rlim_cur < limit.rlim_max {
            let raised = libc::rlimit {
                rlim_cur: limit.rlim_max,
                rlim_max: limit.rlim_max,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &raised) == 0 {
                limit.rlim_cur = limit.rlim_max;
            }
        }
    }
    // `rlim_t` is `u64` on Linux but not on every target.
    #[allow(clippy::unnecessary_cast)]
    let pair = (limit.rlim_cur as u64, limit.rlim_max as u64);
    pair
}

/// The first run of campaign `id` once it is running.
pub fn wait_running_run(server: &Server, id: i64) -> i64 {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (_, v) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        if let Some(run) = v["runs"]
            .as_array()
            .and_then(|r| r.iter().find(|r| r["status"] == "running"))
        {
            return run["id"].as_i64().unwrap();
        }
        assert!(Instant::now() < deadline, "no run started: {v}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Run `run`'s record (`GET /api/runs/{run}`) once it is no longer running, within `timeout`.
pub fn wait_run_stopped(server: &Server, run: i64, timeout: Duration) -> serde_json::Value {
    let deadline = Instant::now() + timeout;
    loop {
        let (_, v) = server.json("GET", &format!("/api/runs/{run}"), None);
        if v["run"]["status"] != "running" {
            return v;
        }
        assert!(Instant::now() < deadline, "run {run} still running: {v}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A real-time campaign of one `duration_s` run on the in-process link (the loop, its clock and
/// the queue are what is under test here, not the link).
pub fn realtime_spec(name: &str, duration_s: f64) -> String {
    format!(
        r#"{{"spec": {{"name": "{name}", "link": "in-process", "timing": {{"mode": "realtime"}},
            "scenarios": [{{"name": "rt", "duration_s": {duration_s},
              "disturbance": {{"segments": [{{"type": "half_sine", "start_s": 0.5, "duration_s": 0.5, "peak_n": 20.0}}]}}}}]}}}}"#
    )
}

pub fn create(server: &Server, body: &str) -> i64 {
    let (status, v) = server.json("POST", "/api/campaigns", Some(body));
    assert_eq!(status, 202, "{v}");
    v["id"].as_i64().unwrap()
}

/// Samples stored so far for run `run`.
pub fn stored_samples(server: &Server, run: i64) -> u64 {
    let (status, v) = server.json(
        "GET",
        &format!("/api/runs/{run}/series?channels=t&max_points=10"),
        None,
    );
    assert_eq!(status, 200, "{v}");
    v["samples"].as_u64().unwrap()
}

/// What a campaign's runs gave, run by run: label, status, verdict, metrics, criteria, and the
/// full-rate series as CSV (every channel, shortest round-trip text: bit for bit), as its
/// table rows (the response is chunked) and a digest of them.
pub fn outcome(server: &Server, done: &serde_json::Value) -> Vec<serde_json::Value> {
    (done["runs"].as_array().unwrap().iter())
        .map(|r| {
            let id = r["id"].as_i64().unwrap();
            let (status, run) = server.json("GET", &format!("/api/runs/{id}"), None);
            assert_eq!(status, 200, "{run}");
            let (status, csv) = server.request("GET", &format!("/api/runs/{id}/series.csv"), None);
            assert_eq!(status, 200);
            let rows: Vec<&str> = csv
                .lines()
                .filter(|l| l.matches(',').count() == 11)
                .collect();
            let digest = rows.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, row| {
                row.bytes()
                    .fold(h, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
            });
            serde_json::json!({
                "label": run["run"]["label"],
                "status": run["run"]["status"],
                "verdict": run["run"]["verdict"],
                "metrics": run["run"]["metrics"],
                "criteria": run["criteria"],
                "csv_rows": rows.len(),
                "csv_digest": digest,
            })
        })
        .collect()
}

/// `wiprig search SPEC --workers 2 --json REPORT` on the campaign `text` (written to `spec`),
/// two runs at once; asserts that it ran and that its summary names the method.
pub fn wiprig_search(text: &str, spec: &std::path::Path, report: &std::path::Path) {
    std::fs::write(spec, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_wiprig"))
        .args(["search", spec.to_str().unwrap(), "--workers", "2", "--json"])
        .arg(report)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // The summary names the method as the spec spells it.
    let spec: serde_json::Value = serde_json::from_str(text).unwrap();
    let method = spec["search"]["method"]
        .as_str()
        .expect("a search names its method");
    assert!(err.contains(&format!("search ({method}): ")), "{err}");
}

/// The largest |a[i] - b[i]| of two series.
pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}
