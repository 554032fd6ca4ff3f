//! The REST API under `/api`, one list of routes in [`api_routes`]; shared state through axum
//! `State`: health, model, presets, links, metrics, campaigns (create from a preset or spec, list,
//! get, cancel, rerun), runs (record, decimated series, CSV, live SSE), compare, the OpenAPI
//! document and the dashboard. [`serve`] runs it behind a listener with read timeouts and a
//! connection cap.

mod agent;
mod auth;
mod body;
mod campaigns;
mod compare;
mod error;
mod links;
mod listen;
mod live;
mod metrics;
mod model;
pub mod openapi;
mod presets;
mod rigs;
mod runs;
mod runs_mcap;
mod search;
mod send_deadline;
pub mod series_cache;

pub use error::ApiError;
pub(crate) use model::model_json;

use crate::config::ServerConfig;
use crate::runner::Runner;
use crate::store::Store;
use axum::extract::{DefaultBodyLimit, State};
use axum::{Json, Router};
use serde_json::{Value, json};
use std::sync::Arc;
use tokio::sync::Semaphore;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub runner: Runner,
    pub config: Arc<ServerConfig>,
    /// Decimated series of finished runs (immutable, so cached as response bytes).
    pub series_cache: Arc<series_cache::SeriesCache>,
    /// Slots for the requests that decode a run's chunks (uncached series, CSV): each uses
    /// every core already, so more at once only share the CPU with the rig's loops and each
    /// other; the rest wait their turn.
    pub decode_slots: Arc<Semaphore>,
    /// Slots for `/live` streams ([`crate::config::Limits::live_streams`]).
    pub live_slots: Arc<Semaphore>,
}

/// Chunk-decoding requests served at once.
const DECODE_SLOTS: usize = 2;

/// Bytes of decimated-series responses kept (a 2000-point, 6-channel window is ~0.4 MB).
const SERIES_CACHE_BYTES: usize = 64 << 20;

impl AppState {
    /// Waits for a decode slot (see [`AppState::decode_slots`]); held until dropped.
    pub async fn decode_slot(&self) -> tokio::sync::SemaphorePermit<'_> {
        self.decode_slots
            .acquire()
            .await
            .expect("the decode semaphore is never closed")
    }

    /// The state of a server with `config`; its queue runs `config.workers` lockstep runs at once.
    /// Its serial allowlist is the table its runs open devices by name from, so records and
    /// errors name a device as the request did (`serial:f2808@460800`), never by its path.
    pub fn new(store: Store, config: ServerConfig) -> Self {
        Self {
            runner: Runner::new(store.clone(), config.runner_config()),
            store,
            live_slots: Arc::new(Semaphore::new(config.limits.live_streams())),
            config: Arc::new(config),
            series_cache: Arc::new(series_cache::SeriesCache::new(SERIES_CACHE_BYTES)),
            decode_slots: Arc::new(Semaphore::new(DECODE_SLOTS)),
        }
    }
}

/// Every API route with its OpenAPI operation, both from the handler's `#[utoipa::path]`
/// annotation (its method and its `/api/...` path): a route is documented by being listed here,
/// and nothing is documented that is not served. One `routes!` per path (it gives all its
/// handlers' methods to each of its paths).
pub(crate) fn api_routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .routes(routes!(health))
        .routes(routes!(model::model))
        .routes(routes!(presets::list))
        .routes(routes!(links::list))
        .routes(routes!(metrics::list))
        .routes(routes!(campaigns::list, campaigns::create))
        .routes(routes!(campaigns::get_one))
        .routes(routes!(campaigns::cancel))
        .routes(routes!(campaigns::rerun))
        .routes(routes!(search::report))
        .routes(routes!(search::replay))
        .routes(routes!(runs::get_one))
        .routes(routes!(runs::series))
        .routes(routes!(runs::series_csv))
        .routes(routes!(runs::series_mcap))
        .routes(routes!(live::live))
        .routes(routes!(compare::compare))
        .routes(routes!(rigs::list))
        .routes(routes!(agent::register))
        .routes(routes!(agent::claim))
        .routes(routes!(agent::renew))
        .routes(routes!(agent::chunk))
        .routes(routes!(agent::live))
        .routes(routes!(agent::finish))
}

/// The whole application router.
pub fn router(state: AppState) -> Router {
    let body_limit = state.config.limits.max_body_bytes;
    let (api, _) = api_routes().split_for_parts();
    let api = api
        // The last layer runs first: the token is checked before a body is read.
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            body::read_body,
        ))
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ));
    Router::new()
        .merge(api)
        .merge(openapi::router())
        .merge(crate::web::router())
        .layer(DefaultBodyLimit::max(body_limit))
        .with_state(state)
}

#[utoipa::path(get, path = "/api/health", tag = "server",
    responses((status = 200, description = "The server is up", body = openapi::Health)))]
pub(crate) async fn health(State(state): State<AppState>) -> Json<Value> {
    Json(json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "host": state.runner.host_report(),
        // Whether writes need a bearer token (never the token itself): the dashboard shows its
        // token box only then.
        "auth": {"token_required": state.config.token.is_some()},
    }))
}

/// Serves the API on `listener` until `shutdown` completes (passed in, mini-redis style, so
/// tests and the binary decide what ends the server), with the timeouts and the connection cap
/// of `state.config.limits` (see [`listen`]).
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    listen::serve(listener, state, shutdown).await
}
