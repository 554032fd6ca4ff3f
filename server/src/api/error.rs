//! The one API error type: every failure becomes `{"error": {"code", "message", "field"?}}` with
//! a 4xx status for the client's mistakes and 5xx only for the server's own.

use crate::rig::spec::SpecError;
use crate::store::StoreError;
use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::json;

#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
    pub field: Option<String>,
}

impl ApiError {
    pub fn bad_request(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            status: StatusCode::BAD_REQUEST,
            code: "invalid",
            message: message.into(),
            field: Some(field.into()),
        }
    }

    pub fn not_found(what: &str, id: impl std::fmt::Display) -> Self {
        Self {
            status: StatusCode::NOT_FOUND,
            code: "not_found",
            message: format!("no {what} {id}"),
            field: None,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut body = json!({"code": self.code, "message": self.message});
        if let Some(f) = self.field {
            body["field"] = json!(f);
        }
        (self.status, Json(json!({ "error": body }))).into_response()
    }
}

impl From<SpecError> for ApiError {
    fn from(e: SpecError) -> Self {
        Self::bad_request(e.field, e.reason)
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound { what, id } => Self::not_found(what, id),
            StoreError::Invalid { field, reason } => Self {
                status: StatusCode::CONFLICT,
                code: "conflict",
                message: reason,
                field: Some(field),
            },
            // Storage faults name storage, with the status a client can act on: retry later
            // (503), or an operator must free space (507). Never a 500, never a 404.
            e @ (StoreError::Busy(_) | StoreError::Unwritable(_)) => Self {
                status: StatusCode::SERVICE_UNAVAILABLE,
                code: if matches!(e, StoreError::Busy(_)) {
                    "storage_busy"
                } else {
                    "storage_unavailable"
                },
                message: e.to_string(),
                field: None,
            },
            e @ StoreError::Full(_) => Self {
                status: StatusCode::INSUFFICIENT_STORAGE,
                code: "storage_full",
                message: e.to_string(),
                field: None,
            },
            other => Self {
                status: StatusCode::INTERNAL_SERVER_ERROR,
                code: "store",
                message: other.to_string(),
                field: None,
            },
        }
    }
}
