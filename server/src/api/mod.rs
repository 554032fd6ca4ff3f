//! The REST API under `/api`. One router per resource; shared state through axum `State`.
//! This is the seed of the campaign server: it serves what exists so far (health, the model
//! linearization); campaigns, runs and the dashboard join it in later issues.

mod model;

pub(crate) use model::model_json;

use axum::{Json, Router, routing::get};
use serde_json::{Value, json};

/// The whole application router.
pub fn router() -> Router {
    Router::new().nest(
        "/api",
        Router::new()
            .route("/health", get(health))
            .merge(model::router()),
    )
}

async fn health() -> Json<Value> {
    Json(json!({ "status": "ok", "version": env!("CARGO_PKG_VERSION") }))
}

/// Serves `router()` on `listener` until `shutdown` completes (passed in, mini-redis style, so
/// tests and the binary decide what ends the server).
pub async fn serve(
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router())
        .with_graceful_shutdown(shutdown)
        .await
}
