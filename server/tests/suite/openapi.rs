//! The OpenAPI document: served, well-formed (every `$ref` resolves, every path parameter is
//! declared, every operation has responses), and the routes' own: every documented operation is
//! served (and behind the API's layers), and no route reaches the API except through the list
//! that documents it (`api::api_routes`).

use crate::common;

use common::{Server, temp_config, temp_db};
use serde_json::Value;
use std::collections::BTreeSet;

fn document() -> Value {
    serde_json::to_value(wiprig_server::api::openapi::document()).unwrap()
}

fn documented_operations(doc: &Value) -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in item.as_object().unwrap().keys() {
            out.insert((method.to_uppercase(), path.clone()));
        }
    }
    out
}

/// A route added the plain axum way (`.route(...)`) would be served undocumented: the API's
/// modules add routes only through `routes!` in `api_routes`.
#[test]
fn no_api_route_bypasses_the_documented_list() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/src/api");
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let src = std::fs::read_to_string(&path).unwrap();
        assert!(
            !src.contains(".route(\"") && !src.contains(".nest("),
            "{}: routes go through `routes!` in api_routes",
            path.display()
        );
    }
}

/// Every documented operation is served: with a token configured, a mutating request reaches
/// the token check (401), which runs only for a matched route; a read answers anything but the
/// router's bodiless 404 or a 405.
#[test]
fn every_documented_operation_is_served() {
    let doc = document();
    let operations = documented_operations(&doc);
    assert!(operations.len() >= 15, "{operations:?}");
    for op in [("GET", "/api/metrics"), ("POST", "/api/campaigns")] {
        assert!(operations.contains(&(op.0.into(), op.1.into())), "{op:?}");
    }
    let cfg = temp_config("openapi-token", "token = \"s3cret-token\"\n");
    let server = Server::start_with(
        &temp_db("openapi-served"),
        &["--config", cfg.to_str().unwrap()],
    );
    for (method, path) in &operations {
        let url = path.replace("{id}", "999999");
        let (status, body) = server.request(method, &url, None);
        let at = format!("{method} {path}: {status} {body}");
        if method == "GET" {
            assert!(status != 405 && !(status == 404 && body.is_empty()), "{at}");
        } else {
            assert_eq!(status, 401, "{at}");
        }
    }
    let (status, body) = server.request("GET", "/api/no-such-route", None);
    assert_eq!(
        (status, body.as_str()),
        (404, ""),
        "the probe tells an unrouted path"
    );
}

/// Every `$ref` in `v` names something under `components`.
fn check_refs(doc: &Value, v: &Value, at: &str) {
    match v {
        Value::Object(map) => {
            if let Some(Value::String(r)) = map.get("$ref") {
                let pointer = r
                    .strip_prefix('#')
                    .unwrap_or_else(|| panic!("{at}: external ref {r}"));
                assert!(doc.pointer(pointer).is_some(), "{at}: dangling {r}");
            }
            for (k, child) in map {
                check_refs(doc, child, &format!("{at}/{k}"));
            }
        }
        Value::Array(items) => {
            for (i, child) in items.iter().enumerate() {
                check_refs(doc, child, &format!("{at}/{i}"));
            }
        }
        _ => {}
    }
}

#[test]
fn the_document_is_well_formed() {
    let doc = document();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    assert_eq!(doc["info"]["title"], "wiprig");
    check_refs(&doc, &doc, "");
    for (path, item) in doc["paths"].as_object().unwrap() {
        let templated: BTreeSet<&str> = path
            .split('/')
            .filter_map(|s| s.strip_prefix('{').and_then(|s| s.strip_suffix('}')))
            .collect();
        for (method, op) in item.as_object().unwrap() {
            let at = format!("{method} {path}");
            let responses = op["responses"].as_object().unwrap();
            assert!(!responses.is_empty(), "{at}: no responses");
            assert!(
                responses.keys().any(|k| k.starts_with('2')),
                "{at}: no success response"
            );
            let declared: BTreeSet<&str> = op["parameters"]
                .as_array()
                .map(|ps| {
                    ps.iter()
                        .filter(|p| p["in"] == "path")
                        .map(|p| p["name"].as_str().unwrap())
                        .collect()
                })
                .unwrap_or_default();
            assert_eq!(templated, declared, "{at}: path parameters");
            if method == "post" {
                assert!(
                    op["security"].is_array(),
                    "{at}: a mutating operation names its bearer security"
                );
            }
        }
    }
    assert_eq!(
        doc["components"]["securitySchemes"]["bearer"]["scheme"],
        "bearer"
    );
}

#[test]
fn the_server_serves_the_document_and_swagger_ui_offline() {
    let db = temp_db("openapi");
    let server = Server::start(&db);
    let (status, served) = server.json("GET", "/api/openapi.json", None);
    assert_eq!(status, 200);
    assert_eq!(served, document());
    let (status, html) = server.request("GET", "/api/docs/", None);
    assert_eq!(status, 200, "{html}");
    assert!(html.contains("swagger-ui"), "{html}");
    // The UI's script comes from the binary, not a CDN.
    assert!(!html.contains("https://"), "{html}");
    let (status, js) = server.request("GET", "/api/docs/swagger-ui-bundle.js", None);
    assert_eq!(status, 200);
    assert!(js.len() > 100_000);
}
