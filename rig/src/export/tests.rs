//! The MCAP export read back with the `mcap` crate's own reader.

use super::mcap::{CHANNEL_UNITS, EVENTS_TOPIC, McapExport, STATE_TOPIC, topic, write_run};
use super::{Event, EventKind, ExportError, RunDocuments, events_from_json, flatten};
use crate::budget::Stall;
use crate::series::CHANNELS;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::io::Cursor;

/// A run of `n` samples at 1 kHz whose values are awkward to print: thirds, tiny and huge
/// magnitudes, negative zero, and one NaN.
fn columns(n: usize) -> Vec<Vec<f64>> {
    (0..CHANNELS.len())
        .map(|c| {
            (0..n)
                .map(|k| match c {
                    0 => k as f64 / 1000.0,
                    _ if c == 5 && k == 7 => f64::NAN,
                    _ if k == 3 => -0.0,
                    _ => (k as f64 + 1.0) / (3.0 * c as f64) * 10f64.powi((k % 9) as i32 - 4),
                })
                .collect()
        })
        .collect()
}

fn docs() -> RunDocuments {
    RunDocuments {
        name: "demo/nominal".into(),
        seed: 42,
        status: "completed".into(),
        verdict: Some("pass".into()),
        spec: json!({"name": "demo", "seed": 42}),
        criteria: json!([
            {"metric": "max_tilt_deg", "op": "<", "limit": 20.0, "value": 3.5, "passed": true},
            {"metric": "max_tilt_deg", "op": ">", "limit": 0.0, "value": 3.5, "passed": false},
        ]),
        firmware: json!({"name": "wiprig-fw", "version": "0.1.0", "protocol_version": 1}),
        timing: json!({"jitter_p99_us": 12.5}),
        metrics: json!({"max_tilt_deg": 3.5, "fell": false}),
        end: json!({"status": "completed"}),
        extra: vec![
            ("budget".into(), json!({"stalls": []})),
            ("host".into(), Value::Null),
        ],
        events: vec![
            Event::dut_report(1.0005, "SensorTimeout (detail 2)"),
            Event::stall(&Stall {
                at_s: 0.5,
                late_ms: 12.0,
                missed: 11,
            }),
        ],
    }
}

fn refs(columns: &[Vec<f64>]) -> Vec<&[f64]> {
    columns.iter().map(Vec::as_slice).collect()
}

fn write(columns: &[Vec<f64>], docs: &RunDocuments) -> Vec<u8> {
    write_run(Cursor::new(Vec::new()), docs, &refs(columns))
        .expect("export")
        .into_inner()
}

/// (topic, log time, publish time, sequence, JSON) of every message, in file order.
fn messages(file: &[u8]) -> Vec<(String, u64, u64, u32, Value)> {
    mcap::MessageStream::new(file)
        .expect("a readable file")
        .map(|m| {
            let m = m.expect("a message");
            assert_eq!(m.channel.message_encoding, "json");
            let v: Value = serde_json::from_slice(&m.data).expect("JSON");
            (
                m.channel.topic.clone(),
                m.log_time,
                m.publish_time,
                m.sequence,
                v,
            )
        })
        .collect()
}

fn same(a: f64, b: &Value) -> bool {
    match b.as_f64() {
        Some(b) => a.to_bits() == b.to_bits(),
        None => b.is_null() && !a.is_finite(),
    }
}

#[test]
fn every_channel_is_a_topic_with_exact_values_and_sample_times() {
    // More than one 1 MiB chunk.
    let n = 3000;
    let cols = columns(n);
    let file = write(&cols, &docs());
    let summary = mcap::Summary::read(&file)
        .expect("summary")
        .expect("has one");
    let stats = summary.stats.as_ref().expect("statistics");
    assert!(
        summary.chunk_indexes.len() > 1,
        "{} chunks",
        summary.chunk_indexes.len()
    );
    let mut by_topic: BTreeMap<&str, u64> = BTreeMap::new();
    for (id, count) in &stats.channel_message_counts {
        by_topic.insert(summary.channels[id].topic.as_str(), *count);
    }
    for (c, (channel, unit, _)) in CHANNEL_UNITS.iter().enumerate() {
        assert_eq!(*channel, CHANNELS[c]);
        if c == 0 {
            assert!(
                !by_topic.contains_key(topic(channel).as_str()),
                "t is the log time"
            );
            continue;
        }
        let t = topic(channel);
        assert_eq!(by_topic.get(t.as_str()), Some(&(n as u64)), "{t}");
        let ch = summary
            .channels
            .values()
            .find(|ch| ch.topic == t)
            .expect("channel");
        let schema = ch.schema.as_ref().expect("a schema");
        assert_eq!(schema.encoding, "jsonschema");
        let schema: Value = serde_json::from_slice(&schema.data).expect("JSON schema");
        let description = schema["properties"]["value"]["description"]
            .as_str()
            .unwrap();
        assert!(
            description.contains(&format!("in {unit}")),
            "{t}: {description}"
        );
        assert_eq!(ch.metadata["unit"], *unit);
    }
    assert_eq!(by_topic.get(STATE_TOPIC), Some(&(n as u64)));
    assert_eq!(by_topic.get(EVENTS_TOPIC), Some(&2));
    assert_eq!(stats.message_start_time, 0);
    assert_eq!(
        stats.message_end_time,
        ((n - 1) as f64 / 1000.0 * 1e9).round() as u64
    );

    let mut next: BTreeMap<String, usize> = BTreeMap::new();
    let mut events = Vec::new();
    for (topic, log_time, publish_time, sequence, v) in messages(&file) {
        assert_eq!(log_time, publish_time, "{topic}");
        if topic == EVENTS_TOPIC {
            events.push((log_time, v));
            continue;
        }
        let k = *next
            .entry(topic.clone())
            .and_modify(|k| *k += 1)
            .or_insert(0);
        assert_eq!(sequence as usize, k);
        assert_eq!(log_time, (cols[0][k] * 1e9).round() as u64, "{topic}[{k}]");
        if topic == STATE_TOPIC {
            for (c, channel) in CHANNELS.iter().enumerate() {
                assert!(
                    same(cols[c][k], &v[channel]),
                    "{channel}[{k}]: {}",
                    v[channel]
                );
            }
        } else {
            let c = CHANNELS
                .iter()
                .position(|c| super::mcap::topic(c) == topic)
                .unwrap();
            assert!(same(cols[c][k], &v["value"]), "{topic}[{k}]: {v}");
        }
    }
    assert!(next.values().all(|k| *k == n - 1));
    // Sorted by time, each written before the sample at its time.
    assert_eq!(events[0].0, 500_000_000);
    assert_eq!(events[0].1["kind"], "stall");
    assert_eq!(events[0].1["duration_s"], 0.012);
    assert_eq!(events[1].0, 1_000_500_000);
    assert_eq!(
        events[1].1,
        json!({"kind": "dut_report", "t_s": 1.0005, "what": "SensorTimeout (detail 2)"})
    );
}

#[test]
fn documents_are_metadata_and_attachments() {
    let file = write(&columns(10), &docs());
    let summary = mcap::Summary::read(&file).unwrap().unwrap();
    let metadata: BTreeMap<String, BTreeMap<String, String>> = (summary.metadata_indexes.iter())
        .map(|i| {
            let m = mcap::read::metadata(&file, i).unwrap();
            (m.name, m.metadata)
        })
        .collect();
    let names: Vec<&str> = metadata.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "wiprig.criteria",
            "wiprig.end",
            "wiprig.metrics",
            "wiprig.run",
            "wiprig.timing"
        ]
    );
    let run = &metadata["wiprig.run"];
    assert_eq!(run["seed"], "42");
    assert_eq!(run["verdict"], "pass");
    assert_eq!(run["firmware.version"], "0.1.0");
    assert_eq!(metadata["wiprig.metrics"]["max_tilt_deg"], "3.5");
    assert_eq!(
        metadata["wiprig.criteria"]["max_tilt_deg < 20.0"],
        "pass (value 3.5)"
    );
    assert_eq!(
        metadata["wiprig.criteria"]["max_tilt_deg > 0.0"],
        "fail (value 3.5)"
    );
    let attachments: BTreeMap<String, Value> = (summary.attachment_indexes.iter())
        .map(|i| {
            let a = mcap::read::attachment(&file, i).unwrap();
            assert_eq!(a.media_type, "application/json");
            (a.name, serde_json::from_slice(&a.data).unwrap())
        })
        .collect();
    let names: Vec<&str> = attachments.keys().map(String::as_str).collect();
    // `host` is null: left out.
    assert_eq!(
        names,
        [
            "budget.json",
            "criteria.json",
            "end.json",
            "firmware.json",
            "metrics.json",
            "spec.json",
            "timing.json"
        ]
    );
    assert_eq!(attachments["spec.json"], docs().spec);
    assert_eq!(attachments["criteria.json"], docs().criteria);
}

#[test]
fn streaming_writes_the_same_messages_in_windows() {
    let cols = columns(2500);
    let whole = write(&cols, &docs());
    let mut out = Vec::new();
    let mut export = McapExport::streaming(&mut out, &docs()).unwrap();
    for (from, to) in [(0, 1), (1, 1200), (1200, 1200), (1200, 2500)] {
        let window: Vec<&[f64]> = cols.iter().map(|c| &c[from..to]).collect();
        export.write_columns(&window).unwrap();
    }
    assert_eq!(export.samples(), 2500);
    export.finish().unwrap();
    let bits = |file: &[u8]| {
        messages(file)
            .into_iter()
            .map(|(topic, t, _, s, v)| (topic, t, s, v.to_string()))
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&out), bits(&whole));
    let summary = mcap::Summary::read(&out).unwrap().unwrap();
    assert_eq!(summary.attachment_indexes.len(), 7);
}

#[test]
fn a_run_without_samples_is_a_valid_file_with_every_topic() {
    let mut d = docs();
    d.events.clear();
    let file = write(&columns(0), &d);
    assert!(messages(&file).is_empty());
    let summary = mcap::Summary::read(&file).unwrap().unwrap();
    assert_eq!(summary.channels.len(), CHANNELS.len() - 1 + 2);
}

#[test]
fn bad_input_is_refused_by_name() {
    let mut cols = columns(5);
    cols[0][3] = -1.0;
    let err = write_run(Cursor::new(Vec::new()), &docs(), &refs(&cols))
        .err()
        .unwrap();
    assert!(
        matches!(&err, ExportError::Time { field, .. } if field == "t[3]"),
        "{err}"
    );
    cols[0][3] = f64::NAN;
    let err = write_run(Cursor::new(Vec::new()), &docs(), &refs(&cols))
        .err()
        .unwrap();
    assert_eq!(
        err.to_string(),
        "t[3]: NaN is not a rig time (seconds, finite, >= 0)"
    );
    let err = write_run(Cursor::new(Vec::new()), &docs(), &refs(&cols[..3]))
        .err()
        .unwrap();
    assert!(matches!(err, ExportError::Columns { got: 3, want: 12 }));
    let mut d = docs();
    d.events.push(Event::dut_report(f64::INFINITY, "x"));
    let err = McapExport::new(Cursor::new(Vec::new()), &d).err().unwrap();
    assert!(err.to_string().starts_with("events[2].t_s: inf"), "{err}");
}

#[test]
fn events_from_stored_documents() {
    let budget =
        json!({"stalls": [{"at_s": 2.0, "late_ms": 30.5, "missed": 30}], "stalls_total": 1});
    let reports = json!([
        [3.25, "Watchdog (detail 0)"],
        [0.125, "SensorTimeout (detail 1)"]
    ]);
    let events = events_from_json(Some(&budget), Some(&reports)).unwrap();
    let got: Vec<_> = events
        .iter()
        .map(|e| (e.kind, e.t_s, e.duration_s))
        .collect();
    assert_eq!(
        got,
        [
            (EventKind::DutReport, 0.125, None),
            (EventKind::Stall, 2.0, Some(0.0305)),
            (EventKind::DutReport, 3.25, None)
        ]
    );
    assert!(
        events_from_json(Some(&Value::Null), None)
            .unwrap()
            .is_empty()
    );
    let err = events_from_json(None, Some(&json!([[1.0, "ok"], [2.0]]))).unwrap_err();
    assert_eq!(
        err.to_string(),
        "dut_reports[1]: not a [t_s, \"what\"] pair"
    );
    let err = events_from_json(Some(&json!({"stalls": [{"at_s": 1.0}]})), None).unwrap_err();
    assert!(err.to_string().starts_with("budget.stalls[0]: "), "{err}");
}

#[test]
fn flatten_names_every_leaf_and_is_bounded() {
    let v = json!({"a": {"b": 1, "c": [true, "x"]}, "d": null});
    let got = flatten(&v, 10);
    let want = [
        ("a.b", "1"),
        ("a.c.0", "true"),
        ("a.c.1", "x"),
        ("d", "null"),
    ];
    assert_eq!(got, want.map(|(k, v)| (k.to_string(), v.to_string())));
    assert_eq!(flatten(&v, 2).len(), 2);
    assert_eq!(
        flatten(&json!(7), 2),
        [("value".to_string(), "7".to_string())]
    );
}
