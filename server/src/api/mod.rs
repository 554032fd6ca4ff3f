//! The REST API under `/api`. One router per resource; shared state through axum `State`.
//! What exists so far: health, model, presets, campaigns (create from a preset or spec, list,
//! get) and runs (record, decimated series, CSV). Cancel/rerun, live SSE, compare, OpenAPI and
//! the dashboard join it in the next issues.

mod auth;
mod campaigns;
mod compare;
mod error;
mod live;
mod model;
pub mod openapi;
mod presets;
mod runs;
pub mod series_cache;

pub use error::ApiError;
pub(crate) use model::model_json;

use crate::config::ServerConfig;
use crate::runner::Runner;
use crate::store::Store;
use axum::extract::DefaultBodyLimit;
use axum::{Json, Router, routing::get};
use serde_json::{Value, json};
use std::sync::Arc;

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub runner: Runner,
    pub config: Arc<ServerConfig>,
    /// Decimated series of finished runs (immutable, so cached as response bytes).
    pub series_cache: Arc<series_cache::SeriesCache>,
}

/// Bytes of decimated-series responses kept (a 2000-point, 6-channel window is ~0.4 MB).
const SERIES_CACHE_BYTES: usize = 64 << 20;

impl AppState {
    /// The state of a server with `config`; its queue runs `config.workers` lockstep runs at once.
    pub fn new(store: Store, config: ServerConfig) -> Self {
        Self {
            runner: Runner::new(store.clone(), config.workers),
            store,
            config: Arc::new(config),
            series_cache: Arc::new(series_cache::SeriesCache::new(SERIES_CACHE_BYTES)),
        }
    }
}

/// The whole application router.
pub fn router(state: AppState) -> Router {
    let body_limit = state.config.limits.max_body_bytes;
    let api = Router::new()
        .route("/health", get(health))
        .merge(model::router())
        .merge(presets::router())
        .merge(campaigns::router())
        .merge(runs::router())
        .merge(live::router())
        .merge(compare::router())
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ));
    Router::new()
        .nest("/api", api)
        .merge(openapi::router())
        .merge(crate::web::router())
        .layer(DefaultBodyLimit::max(body_limit))
        .with_state(state)
}

#[utoipa::path(get, path = "/api/health", tag = "server",
    responses((status = 200, description = "The server is up", body = openapi::Health)))]
pub(crate) async fn health() -> Json<Value> {
    Json(json!({ "status": "ok", "version": env!("CARGO_PKG_VERSION") }))
}

/// Serves the API on `listener` until `shutdown` completes (passed in, mini-redis style, so
/// tests and the binary decide what ends the server).
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown)
        .await
}
