//! The REST API under `/api`. One router per resource; shared state through axum `State`.
//! What exists so far: health, model, presets, campaigns (create from a preset or spec, list,
//! get) and runs (record, decimated series, CSV). Cancel/rerun, live SSE, compare, OpenAPI and
//! the dashboard join it in the next issues.

mod campaigns;
mod compare;
mod error;
mod model;
mod presets;
mod runs;

pub use error::ApiError;
pub(crate) use model::model_json;

use crate::store::Store;
use axum::extract::DefaultBodyLimit;
use axum::{Json, Router, routing::get};
use serde_json::{Value, json};

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    /// Campaigns asked to stop: their runners start no further run.
    pub cancels:
        std::sync::Arc<std::sync::Mutex<std::collections::HashSet<crate::store::CampaignId>>>,
}

impl AppState {
    pub fn new(store: Store) -> Self {
        Self {
            store,
            cancels: Default::default(),
        }
    }

    fn cancelled(&self, id: crate::store::CampaignId) -> bool {
        self.cancels
            .lock()
            .map(|c| c.contains(&id))
            .unwrap_or(false)
    }
}

/// Largest request body accepted (a campaign spec with inline profiles fits easily).
const MAX_BODY_BYTES: usize = 1 << 20;

/// The whole application router.
pub fn router(state: AppState) -> Router {
    let api = Router::new()
        .route("/health", get(health))
        .merge(model::router())
        .merge(presets::router())
        .merge(campaigns::router())
        .merge(runs::router())
        .merge(compare::router());
    Router::new()
        .nest("/api", api)
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .with_state(state)
}

async fn health() -> Json<Value> {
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
