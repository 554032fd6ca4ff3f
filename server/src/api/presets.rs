//! `GET /api/presets`: the built-in campaigns.

use crate::rig::presets::{PRESETS, preset_json};
use axum::Json;
use serde_json::{Value, json};

#[utoipa::path(get, path = "/api/presets", tag = "campaigns",
    responses((status = 200, description = "Name, description and full spec of each built-in campaign", body = [Object])))]
pub(super) async fn list() -> Json<Value> {
    let items: Vec<Value> = PRESETS
        .iter()
        .map(|(name, about)| {
            let spec: Value = preset_json(name)
                .and_then(|t| serde_json::from_str(t).ok())
                .unwrap_or(Value::Null);
            json!({"name": name, "description": about, "spec": spec})
        })
        .collect();
    Json(json!(items))
}
