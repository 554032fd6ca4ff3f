//! The results dashboard: the static pages of `web-static/`, embedded in the binary so that
//! `wiprig serve` on a fresh clone shows it with no npm step (uPlot is vendored in
//! `web-static/vendor/`). One route per file; any other path is left to the rest of the router,
//! so `/api/...` keeps its JSON 404s and nothing here shadows the API.

use crate::api::AppState;
use axum::Router;
use axum::http::{HeaderName, HeaderValue, header};
use axum::response::IntoResponse;
use axum::routing::get;

/// One embedded file: its URL path, content type and bytes.
pub struct Asset {
    pub path: &'static str,
    pub content_type: &'static str,
    pub body: &'static [u8],
}

macro_rules! asset {
    ($path:literal, $file:literal, $ty:literal) => {
        Asset {
            path: $path,
            content_type: $ty,
            body: include_bytes!(concat!("../../web-static/", $file)),
        }
    };
}

/// Every file the dashboard serves. The views (`views/*.js`) are ES modules that `app.js`
/// imports: a new module needs its line here (`server/tests/suite/web.rs` checks that every file of
/// `web-static/` is served).
pub const ASSETS: &[Asset] = &[
    asset!("/", "index.html", "text/html; charset=utf-8"),
    asset!("/index.html", "index.html", "text/html; charset=utf-8"),
    asset!("/app.js", "app.js", "text/javascript; charset=utf-8"),
    asset!("/plots.js", "plots.js", "text/javascript; charset=utf-8"),
    asset!("/util.js", "util.js", "text/javascript; charset=utf-8"),
    asset!(
        "/search-plots.js",
        "search-plots.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/search.js",
        "views/search.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/campaigns.js",
        "views/campaigns.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/campaign.js",
        "views/campaign.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/run.js",
        "views/run.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/run-plots.js",
        "views/run-plots.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/live.js",
        "views/live.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/compare.js",
        "views/compare.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/timing.js",
        "views/timing.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/rigs.js",
        "views/rigs.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/views/common.js",
        "views/common.js",
        "text/javascript; charset=utf-8"
    ),
    asset!("/app.css", "app.css", "text/css; charset=utf-8"),
    asset!("/favicon.svg", "favicon.svg", "image/svg+xml"),
    asset!(
        "/vendor/uPlot.iife.min.js",
        "vendor/uPlot.iife.min.js",
        "text/javascript; charset=utf-8"
    ),
    asset!(
        "/vendor/uPlot.min.css",
        "vendor/uPlot.min.css",
        "text/css; charset=utf-8"
    ),
];

/// Only this origin's scripts, styles and connections: the dashboard works offline and loads
/// nothing from elsewhere. uPlot sets element styles from script, hence `'unsafe-inline'` for
/// styles only.
const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; \
     img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; \
     frame-ancestors 'none'; form-action 'self'";

fn respond(asset: &'static Asset) -> impl IntoResponse {
    let mut headers = vec![
        (
            header::CONTENT_TYPE,
            HeaderValue::from_static(asset.content_type),
        ),
        // The files change with the binary: revalidate rather than run a stale script.
        (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        (
            HeaderName::from_static("x-content-type-options"),
            HeaderValue::from_static("nosniff"),
        ),
    ];
    if asset.content_type.starts_with("text/html") {
        headers.push((
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CSP),
        ));
    }
    (axum::http::HeaderMap::from_iter(headers), asset.body)
}

/// The dashboard's routes (to be merged into the top-level router, beside the `/api` nest).
pub fn router() -> Router<AppState> {
    ASSETS.iter().fold(Router::new(), |router, asset| {
        router.route(asset.path, get(move || async move { respond(asset) }))
    })
}
