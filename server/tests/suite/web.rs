//! The embedded dashboard: `wiprig serve` answers `/` with the page and each asset with its
//! content type, byte for byte the file in `web-static/`, and leaves other paths (above all
//! `/api/...`) to the API, whose 404s stay JSON.

use crate::common;

use common::{Server, temp_db};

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
    let server = Server::start(&temp_db("web-assets"));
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
        let (status, headers, body) = server.get_raw(path);
        assert_eq!(status, 200, "{path}");
        let ct = header(&headers, "content-type").unwrap_or("");
        assert!(ct.starts_with(ty), "{path}: content-type {ct}");
        assert_eq!(header(&headers, "x-content-type-options"), Some("nosniff"));
        assert!(
            body == web_static(file),
            "{path} is not web-static/{file} (rebuild)"
        );
    }
    let (_, headers, body) = server.get_raw("/");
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
    let server = Server::start(&temp_db("web-embedded"));
    for file in files {
        let (status, headers, body) = server.get_raw(&format!("/{file}"));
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
    let server = Server::start(&temp_db("web-paths"));
    let (status, headers, body) = server.get_raw("/api/runs/424242");
    assert_eq!(status, 404);
    assert!(
        header(&headers, "content-type")
            .unwrap_or("")
            .contains("json")
    );
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["error"]["code"], "not_found");
    let (status, _, _) = server.get_raw("/api/health");
    assert_eq!(status, 200);
    for path in ["/api/no-such-route", "/no-such-page", "/vendor/nope.js"] {
        let (status, headers, _) = server.get_raw(path);
        assert_eq!(status, 404, "{path}");
        let ct = header(&headers, "content-type").unwrap_or("");
        assert!(!ct.contains("text/html"), "{path} served the page: {ct}");
    }
}
