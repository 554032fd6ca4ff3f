//! The OpenAPI document: served, well-formed (every `$ref` resolves, every path parameter is
//! declared, every operation has responses), and covering every route the routers declare (read
//! from the source, so a new route without documentation fails here).

mod common;

use common::{Server, temp_db};
use serde_json::Value;
use std::collections::BTreeSet;

fn document() -> Value {
    serde_json::to_value(wiprig_server::api::openapi::document()).unwrap()
}

/// `(METHOD, /api/path)` of every `.route(...)` in the API's routers.
fn declared_routes() -> BTreeSet<(String, String)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/src/api");
    let mut out = BTreeSet::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let src = std::fs::read_to_string(&path).unwrap();
        for (i, _) in src.match_indices(".route(\"") {
            let rest = &src[i + 8..];
            let end = rest.find('"').unwrap();
            let route = &rest[..end];
            // The handler expression up to the closing parenthesis of `.route(`.
            let call = &rest[end..rest.find("))").map_or(rest.len(), |k| k + 2)];
            for method in ["get", "post", "put", "patch", "delete"] {
                if call.contains(&format!("{method}(")) {
                    out.insert((method.to_uppercase(), format!("/api{route}")));
                }
            }
        }
    }
    out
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

#[test]
fn every_route_is_documented_and_nothing_else() {
    let doc = document();
    let routes = declared_routes();
    assert!(routes.len() >= 13, "{routes:?}");
    let mut documented = documented_operations(&doc);
    // Served by Swagger UI's router, documented by hand.
    assert!(documented.remove(&("GET".into(), "/api/openapi.json".into())));
    assert_eq!(routes, documented);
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
