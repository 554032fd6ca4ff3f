//! Request bodies of mutating requests, read whole before the handler runs: a declared length
//! over `limits.max_body_bytes` is refused before any byte is read (413 at once, where the
//! client used to wait forever for the server to read what it never sent), and the body must
//! arrive within `limits.body_read_timeout_s` of the head (408), a deadline for the whole body
//! so a trickle of bytes cannot stretch it. Every body the API takes is a small JSON document
//! its handler buffers anyway, so reading it here costs nothing more.
//!
//! Reads (GET, HEAD, OPTIONS) pass untouched: their handlers never read a body, and hyper
//! drops an unread one with the connection.

use super::{ApiError, AppState};
use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::time::Duration;
use tokio_stream::StreamExt;

/// Largest body of a rig agent's request: a whole series chunk (12 channels of 8192 f64 is
/// 786 KB) with room.
const AGENT_BODY_BYTES: usize = 4 << 20;

/// What a body read may start with before its first bytes say how much more there is.
const FIRST_ALLOCATION: usize = 64 << 10;

pub(super) async fn read_body(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    if matches!(
        *request.method(),
        Method::GET | Method::HEAD | Method::OPTIONS
    ) {
        return next.run(request).await;
    }
    let limits = &state.config.limits;
    // A rig agent's series chunk is ~0.8 MB (authenticated before any byte is read).
    let limit = if request.uri().path().starts_with(super::auth::AGENT_PREFIX) {
        limits.max_body_bytes.max(AGENT_BODY_BYTES)
    } else {
        limits.max_body_bytes
    };
    // hyper already refused a Content-Length that is not a number (400), so one that does not
    // parse here is two differing values: left to the read below.
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    if let Some(n) = declared
        && n > limit as u64
    {
        return closing(too_large(format!(
            "the body declares {n} bytes; this server takes at most {limit}"
        )));
    }
    let (parts, body) = request.into_parts();
    let timeout = Duration::from_secs_f64(limits.body_read_timeout_s);
    let capacity = declared.map_or(0, |n| n as usize).min(FIRST_ALLOCATION);
    let read = tokio::time::timeout(timeout, collect(body, limit, capacity)).await;
    match read {
        Ok(Ok(bytes)) => {
            next.run(Request::from_parts(parts, Body::from(bytes)))
                .await
        }
        Ok(Err(Refused::TooLarge)) => closing(too_large(format!(
            "the body is over the {limit} bytes this server takes"
        ))),
        Ok(Err(Refused::Broken(e))) => {
            ApiError::bad_request("body", format!("the request body could not be read: {e}"))
                .into_response()
        }
        Err(_) => closing(
            ApiError {
                status: StatusCode::REQUEST_TIMEOUT,
                code: "timeout",
                message: format!(
                    "the request body did not arrive within {} s",
                    limits.body_read_timeout_s
                ),
                field: Some("body".into()),
            }
            .into_response(),
        ),
    }
}

enum Refused {
    TooLarge,
    Broken(axum::Error),
}

/// The whole body, or why not, stopping at the first byte over `limit` (a chunked body declares
/// no length).
async fn collect(body: Body, limit: usize, capacity: usize) -> Result<Vec<u8>, Refused> {
    let mut stream = body.into_data_stream();
    let mut out = Vec::with_capacity(capacity);
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(Refused::Broken)?;
        if out.len() + chunk.len() > limit {
            return Err(Refused::TooLarge);
        }
        out.extend_from_slice(&chunk);
    }
    Ok(out)
}

fn too_large(message: String) -> Response {
    ApiError {
        status: StatusCode::PAYLOAD_TOO_LARGE,
        code: "too_large",
        message,
        field: Some("body".into()),
    }
    .into_response()
}

/// The rest of the body is not read, so the connection cannot carry another request: say so,
/// and the client stops sending.
fn closing(mut response: Response) -> Response {
    response
        .headers_mut()
        .insert(header::CONNECTION, HeaderValue::from_static("close"));
    response
}
