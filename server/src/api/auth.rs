//! Bearer-token check for requests that change something. With a token in the config every
//! POST/PUT/PATCH/DELETE under `/api` must carry `Authorization: Bearer <token>`; reads stay
//! open (the dashboard and CI read without credentials). The config refuses a non-loopback bind
//! without a token, so off loopback nothing mutates anonymously.

use super::{ApiError, AppState};
use axum::extract::{Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Where the rig agents' routes are: they take `agent_token`, and only it.
pub const AGENT_PREFIX: &str = "/api/agent/";

pub async fn require_token(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    if request.uri().path().starts_with(AGENT_PREFIX) {
        return require_agent_token(&state, request, next).await;
    }
    let mutating = !matches!(
        *request.method(),
        Method::GET | Method::HEAD | Method::OPTIONS
    );
    let Some(token) = state.config.token.as_deref().filter(|_| mutating) else {
        return next.run(request).await;
    };
    let given = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer_token);
    let reason = match given {
        None => {
            "this server needs `Authorization: Bearer <token>` for requests that change something"
        }
        Some(g) if !constant_time_eq(g.as_bytes(), token.as_bytes()) => "the bearer token is wrong",
        Some(_) => return next.run(request).await,
    };
    unauthorized(reason)
}

/// Agents authenticate with `agent_token`, separate from the user token: the user token is
/// refused here like any wrong token, and a server with no `agent_token` takes no agent.
async fn require_agent_token(state: &AppState, request: Request, next: Next) -> Response {
    let given = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer_token);
    let reason = match (state.config.agent_token.as_deref(), given) {
        (None, _) => "this server takes no rig agents: set `agent_token` in its config",
        (Some(_), None) => "a rig agent needs `Authorization: Bearer <agent_token>`",
        (Some(t), Some(g)) if constant_time_eq(g.as_bytes(), t.as_bytes()) => {
            return next.run(request).await;
        }
        (Some(_), Some(_)) => "the agent token is wrong",
    };
    unauthorized(reason)
}

fn unauthorized(reason: &str) -> Response {
    let mut response = ApiError {
        status: StatusCode::UNAUTHORIZED,
        code: "unauthorized",
        message: reason.into(),
        field: Some("authorization".into()),
    }
    .into_response();
    response.headers_mut().insert(
        header::WWW_AUTHENTICATE,
        header::HeaderValue::from_static("Bearer"),
    );
    response
}

/// The token of an `Authorization` value of the Bearer scheme. Auth schemes are
/// case-insensitive (RFC 7235 §2.1: `bearer x` and `BEARER x` are `Bearer x`), and one or more
/// spaces separate the scheme from the token (RFC 6750 §2.1).
fn bearer_token(value: &str) -> Option<&str> {
    let (scheme, token) = value.split_once(' ')?;
    let token = token.trim_start_matches(' ');
    (scheme.eq_ignore_ascii_case("bearer") && !token.is_empty()).then_some(token)
}

/// Compares without stopping at the first difference, so response time says nothing about how
/// much of a guess was right.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_bearer_scheme_is_case_insensitive() {
        for v in ["Bearer tok", "bearer tok", "BEARER tok", "bEaReR   tok"] {
            assert_eq!(super::bearer_token(v), Some("tok"), "{v}");
        }
        for v in ["Basic tok", "Bearertok", "Bearer ", "Bearer", "tok"] {
            assert_eq!(super::bearer_token(v), None, "{v}");
        }
    }

    #[test]
    fn constant_time_eq_is_equality() {
        assert!(super::constant_time_eq(b"secret-token", b"secret-token"));
        assert!(!super::constant_time_eq(b"secret-token", b"secret-tokeN"));
        assert!(!super::constant_time_eq(b"secret", b"secret-token"));
    }
}
