//! The agent's HTTP client: plain HTTP/1.1 to one of the servers it was given, the agent
//! token on every request, and the next server tried when one cannot be reached (replicas of
//! one service). The agent opens every connection itself, so the rig host needs no inbound
//! port.

use axum::body::Bytes;
use http_body_util::{BodyExt, Full};
use hyper::{Method, Request, StatusCode};
use hyper_util::client::legacy::Client;
use hyper_util::client::legacy::connect::HttpConnector;
use hyper_util::rt::TokioExecutor;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// What a request came back with, or why it did not.
#[derive(Debug)]
pub enum Failure {
    /// No answer (connection refused or lost, timeout): worth retrying, on the next server.
    Unreachable(String),
    /// An answer other than success.
    Status(StatusCode, String),
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Unreachable(e) => write!(f, "unreachable: {e}"),
            Failure::Status(s, body) => write!(f, "{s}: {body}"),
        }
    }
}

pub struct Http {
    client: Client<HttpConnector, Full<Bytes>>,
    servers: Vec<String>,
    current: AtomicUsize,
    token: String,
    /// `X-Wiprig-Agent` and `X-Wiprig-Session`, once registered.
    identity: Mutex<Option<(String, String)>>,
}

impl Http {
    pub fn new(servers: Vec<String>, token: String) -> Self {
        let mut connector = HttpConnector::new();
        connector.set_connect_timeout(Some(Duration::from_secs(5)));
        Self {
            client: Client::builder(TokioExecutor::new()).build(connector),
            servers,
            current: AtomicUsize::new(0),
            token,
            identity: Mutex::new(None),
        }
    }

    pub fn set_identity(&self, name: &str, session: &str) {
        if let Ok(mut id) = self.identity.lock() {
            *id = Some((name.to_string(), session.to_string()));
        }
    }

    /// The server requests go to now.
    pub fn server(&self) -> &str {
        &self.servers[self.current.load(Ordering::Relaxed) % self.servers.len()]
    }

    /// POSTs `body` to `path` within `timeout`; on no answer, the next server is used from
    /// the next request on.
    pub async fn post(
        &self,
        path: &str,
        content_type: &str,
        body: Bytes,
        timeout: Duration,
    ) -> Result<Bytes, Failure> {
        let uri = format!("{}{path}", self.server().trim_end_matches('/'));
        let mut request = Request::builder()
            .method(Method::POST)
            .uri(&uri)
            .header("authorization", format!("Bearer {}", self.token))
            .header("content-type", content_type);
        if let Some((name, session)) = self.identity.lock().ok().and_then(|i| i.clone()) {
            request = request
                .header("x-wiprig-agent", name)
                .header("x-wiprig-session", session);
        }
        let request = request
            .body(Full::new(body))
            .map_err(|e| Failure::Unreachable(format!("{uri}: {e}")))?;
        let answer = tokio::time::timeout(timeout, async {
            let response = self
                .client
                .request(request)
                .await
                .map_err(|e| e.to_string())?;
            let status = response.status();
            let body = response
                .into_body()
                .collect()
                .await
                .map_err(|e| e.to_string())?
                .to_bytes();
            Ok::<_, String>((status, body))
        })
        .await;
        match answer {
            Ok(Ok((status, body))) if status.is_success() => Ok(body),
            Ok(Ok((status, body))) => Err(Failure::Status(
                status,
                String::from_utf8_lossy(&body).into_owned(),
            )),
            Ok(Err(e)) => {
                self.next_server();
                Err(Failure::Unreachable(format!("{uri}: {e}")))
            }
            Err(_) => {
                self.next_server();
                Err(Failure::Unreachable(format!(
                    "{uri}: no answer in {timeout:?}"
                )))
            }
        }
    }

    fn next_server(&self) {
        self.current.fetch_add(1, Ordering::Relaxed);
    }
}
