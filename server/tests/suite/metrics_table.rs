//! `GET /api/metrics` against the real server binary: the rig's metrics table as the dashboard
//! and scripts read it, and the headline columns a campaign's run rows carry.

use crate::common;

use common::{Server, temp_db, wait_done};

/// `GET /api/metrics` is the rig's metrics table, row for row: every name a criterion may use,
/// with its unit, better direction, group and headline column; a campaign's run rows carry the
/// headline ones.
#[test]
fn the_metrics_route_lists_every_metric_of_the_table() {
    use wiprig_server::rig::criteria::metric_names;
    use wiprig_server::rig::metrics::METRICS;
    let db = temp_db("metrics-table");
    let server = Server::start(&db);
    let (status, list) = server.json("GET", "/api/metrics", None);
    assert_eq!(status, 200, "{list}");
    let list = list.as_array().unwrap();
    let names: Vec<&str> = list.iter().map(|m| m["name"].as_str().unwrap()).collect();
    let table: Vec<&str> = METRICS.iter().map(|d| d.name).collect();
    assert_eq!(names, table);
    assert_eq!(names, metric_names().collect::<Vec<_>>());
    for (m, d) in list.iter().zip(METRICS) {
        assert_eq!(m["unit"], d.unit, "{m}");
        assert_eq!(m["better"], d.better.as_str(), "{m}");
        assert_eq!(m["group"], d.group().as_str(), "{m}");
        assert_eq!(m["headline"], d.headline.is_some(), "{m}");
        assert_eq!(m["title"].as_str(), d.headline.map(|h| h.title), "{m}");
        assert!(!m["description"].as_str().unwrap().is_empty(), "{m}");
    }
    let headline: Vec<&str> = list
        .iter()
        .filter(|m| m["headline"] == true)
        .map(|m| m["name"].as_str().unwrap())
        .collect();
    assert_eq!(headline.len(), 3, "{headline:?}");
    assert!(headline.contains(&"max_tilt_deg"));

    // The campaign rows' summary has exactly the headline metrics.
    let (status, created) = server.json(
        "POST",
        "/api/campaigns",
        Some(r#"{"preset": "paper-b", "link": "in-process"}"#),
    );
    assert_eq!(status, 202, "{created}");
    let done = wait_done(&server, created["id"].as_i64().unwrap());
    for run in done["runs"].as_array().unwrap() {
        let summary = run["summary"].as_object().unwrap();
        let mut keys: Vec<&str> = summary.keys().map(String::as_str).collect();
        let mut want = headline.clone();
        keys.sort();
        want.sort();
        assert_eq!(keys, want, "{run}");
        assert!(summary.values().all(|v| v.is_f64()), "{run}");
    }
}
