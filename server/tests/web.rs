//! The embedded dashboard: `wiprig serve` answers `/` with the page and each asset with its
//! content type, byte for byte the file in `web-static/`, and leaves other paths (above all
//! `/api/...`) to the API, whose 404s stay JSON.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};

struct Server {
    child: Child,
    addr: String,
    db: std::path::PathBuf,
}

impl Server {
    fn start(name: &str) -> Server {
        let db = std::env::temp_dir().join(format!("wiprig-web-{}-{name}.db", std::process::id()));
        let mut child = Command::new(env!("CARGO_BIN_EXE_wiprig"))
            .args(["serve", "--bind", "127.0.0.1:0", "--db"])
            .arg(&db)
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn wiprig serve");
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let addr = loop {
            let line = lines.next().expect("server output").unwrap();
            if let Some(a) = line.split("http://").nth(1) {
                break a.split_whitespace().next().unwrap().to_string();
            }
        };
        std::thread::spawn(move || for _ in lines {});
        Server { child, addr, db }
    }

    /// (status, lower-cased headers, body) of a GET.
    fn get(&self, path: &str) -> (u16, Vec<(String, String)>, Vec<u8>) {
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
}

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

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        for ext in ["", "-wal", "-shm"] {
            let _ = std::fs::remove_file(format!("{}{ext}", self.db.display()));
        }
    }
}

fn header<'a>(headers: &'a [(String, String)], name: &str) -> Option<&'a str> {
    headers
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.as_str())
}

fn web_static(file: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../web-static")
        .join(file);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_dashboard_and_its_assets_are_served_with_their_content_types() {
    let server = Server::start("assets");
    let cases = [
        ("/", "index.html", "text/html"),
        ("/index.html", "index.html", "text/html"),
        ("/app.js", "app.js", "text/javascript"),
        ("/plots.js", "plots.js", "text/javascript"),
        ("/util.js", "util.js", "text/javascript"),
        (
            "/views/campaigns.js",
            "views/campaigns.js",
            "text/javascript",
        ),
        ("/views/campaign.js", "views/campaign.js", "text/javascript"),
        ("/views/run.js", "views/run.js", "text/javascript"),
        (
            "/views/run-plots.js",
            "views/run-plots.js",
            "text/javascript",
        ),
        ("/views/live.js", "views/live.js", "text/javascript"),
        ("/views/compare.js", "views/compare.js", "text/javascript"),
        ("/views/timing.js", "views/timing.js", "text/javascript"),
        ("/views/common.js", "views/common.js", "text/javascript"),
        ("/app.css", "app.css", "text/css"),
        ("/favicon.svg", "favicon.svg", "image/svg+xml"),
        (
            "/vendor/uPlot.iife.min.js",
            "vendor/uPlot.iife.min.js",
            "text/javascript",
        ),
        ("/vendor/uPlot.min.css", "vendor/uPlot.min.css", "text/css"),
    ];
    for (path, file, ty) in cases {
        let (status, headers, body) = server.get(path);
        assert_eq!(status, 200, "{path}");
        let ct = header(&headers, "content-type").unwrap_or("");
        assert!(ct.starts_with(ty), "{path}: content-type {ct}");
        assert_eq!(header(&headers, "x-content-type-options"), Some("nosniff"));
        assert!(
            body == web_static(file),
            "{path} is not web-static/{file} (rebuild)"
        );
    }
    let (_, headers, body) = server.get("/");
    let csp = header(&headers, "content-security-policy").expect("the page has a CSP");
    assert!(csp.contains("default-src 'self'"), "{csp}");
    let html = String::from_utf8(body).unwrap();
    // Everything the page loads is served from here: no CDN.
    for asset in [
        "/vendor/uPlot.iife.min.js",
        "/vendor/uPlot.min.css",
        "/app.js",
        "/app.css",
    ] {
        assert!(html.contains(asset), "index.html loads {asset}");
    }
    assert!(!html.contains("http://") && !html.contains("https://"));
}

/// The page's files under `web-static/` (relative paths): what the page, its modules and its
/// styles are made of, leaving out npm's files and the README.
fn page_files(dir: &std::path::Path, rel: &str, out: &mut Vec<String>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let entry = entry.unwrap();
        let name = entry.file_name().to_string_lossy().to_string();
        let path = if rel.is_empty() {
            name.clone()
        } else {
            format!("{rel}/{name}")
        };
        if entry.file_type().unwrap().is_dir() {
            if name != "node_modules" {
                page_files(&entry.path(), &path, out);
            }
        } else if [".html", ".js", ".css", ".svg"]
            .iter()
            .any(|ext| name.ends_with(ext))
        {
            out.push(path);
        }
    }
}

#[test]
fn every_file_of_the_page_is_embedded() {
    // A module added to web-static/ without its line in web.rs's table would 404 in the
    // browser and break the page: every file is served, byte for byte.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../web-static");
    let mut files = Vec::new();
    page_files(&dir, "", &mut files);
    assert!(files.iter().any(|f| f.starts_with("views/")), "{files:?}");
    let server = Server::start("embedded");
    for file in files {
        let (status, headers, body) = server.get(&format!("/{file}"));
        assert_eq!(
            status, 200,
            "web-static/{file} is not served (add it to web.rs's ASSETS)"
        );
        let ct = header(&headers, "content-type").unwrap_or("");
        let want = match file.rsplit('.').next().unwrap() {
            "html" => "text/html",
            "js" => "text/javascript",
            "css" => "text/css",
            _ => "image/svg+xml",
        };
        assert!(ct.starts_with(want), "/{file}: content-type {ct}");
        assert!(
            body == web_static(&file),
            "/{file} is not web-static/{file} (rebuild)"
        );
    }
}

#[test]
fn other_paths_are_not_shadowed_and_api_404s_stay_json() {
    let server = Server::start("paths");
    let (status, headers, body) = server.get("/api/runs/424242");
    assert_eq!(status, 404);
    assert!(
        header(&headers, "content-type")
            .unwrap_or("")
            .contains("json")
    );
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["error"]["code"], "not_found");
    let (status, _, _) = server.get("/api/health");
    assert_eq!(status, 200);
    for path in ["/api/no-such-route", "/no-such-page", "/vendor/nope.js"] {
        let (status, headers, _) = server.get(path);
        assert_eq!(status, 404, "{path}");
        let ct = header(&headers, "content-type").unwrap_or("");
        assert!(!ct.contains("text/html"), "{path} served the page: {ct}");
    }
}
