//! The campaign store against a real SQLite file: a real campaign stored and read back bit for
//! bit, windowed series reads, the size of a 60 s run, reopening, crash recovery, cascades.

use crate::common;
use crate::on_both_backends;

use common::backends::{TestDb, count};

use std::time::Instant;
use wiprig_server::rig::campaign::{CollectedRun, run_all};
use wiprig_server::rig::link::{LinkKind, SerialDevices};
use wiprig_server::rig::lockstep::RigError;
use wiprig_server::rig::metrics::metric_values;
use wiprig_server::rig::plan::{Limits, Plan, PlannedRun};
use wiprig_server::rig::presets::preset;
use wiprig_server::rig::series::CHANNELS;
use wiprig_server::rig::sink::{CHUNK_SAMPLES, SeriesChunk, SeriesCollector};
use wiprig_server::rig::spec::CampaignSpec;
use wiprig_server::runner::record::{chunk_record, run_record};
use wiprig_server::store::{
    CampaignFilter, CampaignId, CampaignStatus, NewCampaign, NewRun, RunId, RunRoute, RunStatus,
    Store, StoreError,
};

/// A planned run and what it gave.
type PlannedResult = (PlannedRun, Result<CollectedRun, RigError>);

fn plan_of(spec: &CampaignSpec) -> Plan {
    Plan::build(spec.clone(), &Limits::default()).unwrap()
}

/// Every run of `spec`, in plan order, with its series.
fn run_campaign(spec: &CampaignSpec) -> Vec<PlannedResult> {
    let plan = plan_of(spec);
    let finished = run_all(
        &plan,
        1,
        &SerialDevices::Paths,
        |_| SeriesCollector::default(),
        |_, _, _, _| {},
    );
    finished
        .into_iter()
        .map(|f| {
            let series = f.sink.series();
            let result = f.result.map(|result| CollectedRun { result, series });
            (plan.runs[f.run].clone(), result)
        })
        .collect()
}

/// Stores a campaign row for `spec`.
async fn create_campaign(
    store: &Store,
    spec: &CampaignSpec,
    preset: Option<&str>,
) -> Result<CampaignId, StoreError> {
    let document = serde_json::to_value(spec).unwrap();
    store
        .create_campaign(&NewCampaign {
            name: &spec.name,
            seed: spec.seed,
            preset,
            spec: &document,
        })
        .await
}

/// Stores a run's end as the runner does: its chunks, then its record.
async fn finish(store: &Store, id: RunId, r: &CollectedRun) -> Result<(), StoreError> {
    let chunks = (0..r.series.len().div_ceil(CHUNK_SAMPLES))
        .map(|index| {
            let first_sample = index * CHUNK_SAMPLES;
            std::sync::Arc::new(chunk_record(SeriesChunk {
                index,
                first_sample,
                columns: r.series.copy_range(first_sample, CHUNK_SAMPLES),
            }))
        })
        .collect();
    // Chunks of a run that is no longer running are ignored, as the store documents.
    store.append_chunks(id, chunks).await?;
    store.finish_run(id, &run_record(&r.result)?).await
}

on_both_backends!(
    a_campaign_round_trips_and_survives_a_reopen,
    a_sixty_second_run_stores_under_three_megabytes,
    recovery_marks_runs_left_running_and_never_touches_finished_ones,
    transitions_errors_and_cascading_delete,
    a_run_larger_than_one_insert_batch_round_trips,
);

/// paper-b in process, each scenario cut to `duration_s`.
fn short_paper_b(duration_s: f64) -> CampaignSpec {
    let mut spec = preset("paper-b").unwrap();
    spec.link = LinkKind::InProcess;
    for s in &mut spec.scenarios {
        s.duration_s = duration_s;
    }
    spec
}

/// Stores a whole campaign the way the server will: plan, run, finish. Returns the run ids in
/// plan order.
async fn store_campaign(
    store: &Store,
    spec: &CampaignSpec,
    results: &[PlannedResult],
) -> (CampaignId, Vec<RunId>) {
    let cid = create_campaign(store, spec, Some("paper-b")).await.unwrap();
    store
        .set_campaign_status(cid, CampaignStatus::Running, None)
        .await
        .unwrap();
    let mut ids = Vec::new();
    for (ordinal, (plan, result)) in results.iter().enumerate() {
        let single = plan.spec().clone();
        let link = String::from(single.link.clone());
        let id = store
            .create_run(NewRun {
                route: RunRoute::any_lockstep(),
                campaign_id: cid,
                ordinal: ordinal as u32,
                label: &plan.label,
                sweep_values: &plan.values,
                run_spec: &serde_json::to_value(&single).unwrap(),
                seed: single.seed,
                link: &link,
            })
            .await
            .unwrap();
        store.mark_run_running(id).await.unwrap();
        finish(store, id, result.as_ref().unwrap()).await.unwrap();
        ids.push(id);
    }
    store
        .set_campaign_status(cid, CampaignStatus::Completed, None)
        .await
        .unwrap();
    (cid, ids)
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Everything stored for `id` equals `result`.
async fn assert_run_matches(store: &Store, id: RunId, result: &CollectedRun) {
    let row = store.get_run(id).await.unwrap().unwrap();
    assert_eq!(row.status, RunStatus::Completed);
    assert_eq!(row.passed, Some(result.passed));
    assert_eq!(row.seed, result.seed);
    assert_eq!(row.link, result.link);
    let fw = row.firmware.as_ref().unwrap();
    assert_eq!(fw.name, result.firmware.name);
    assert_eq!(fw.version, result.firmware.version);
    assert_eq!(fw.capabilities, result.firmware.capabilities);
    assert_eq!(fw.protocol_version, result.firmware.protocol_version);
    assert_eq!(
        row.metrics.unwrap(),
        serde_json::to_value(&result.metrics).unwrap()
    );
    assert_eq!(
        row.timing.unwrap(),
        serde_json::to_value(&result.timing).unwrap()
    );
    assert_eq!(row.end.unwrap(), serde_json::to_value(&result.end).unwrap());
    assert!(row.started_at.is_some() && row.finished_at.is_some());

    let metrics = store.run_metrics(id).await.unwrap();
    let expect: std::collections::BTreeMap<String, f64> =
        metric_values(&result.metrics, &result.timing)
            .into_iter()
            .map(|(n, v)| (n.to_string(), v))
            .collect();
    assert!(expect.contains_key("max_tilt_rad") && expect.contains_key("frames_lost"));
    assert_eq!(metrics, expect);
    assert_eq!(
        serde_json::to_value(store.run_verdicts(id).await.unwrap()).unwrap(),
        serde_json::to_value(&result.criteria).unwrap()
    );

    let series = store.read_series(id, &[], None, None).await.unwrap();
    assert_eq!(series.len(), CHANNELS.len());
    for c in CHANNELS {
        assert_eq!(
            bits(&series[c]),
            bits(result.series.channel(c).unwrap()),
            "channel {c}"
        );
    }
}

async fn a_campaign_round_trips_and_survives_a_reopen(db: TestDb) {
    // 9 s at 1 kHz: two chunks of 8192 samples per channel, so windows cross a chunk edge.
    let spec = short_paper_b(9.0);
    let results = run_campaign(&spec);
    assert_eq!(results.len(), 2);

    let store = Store::open(db.path()).await.unwrap();
    let (cid, ids) = store_campaign(&store, &spec, &results).await;
    for (id, (_, r)) in ids.iter().zip(&results) {
        assert_run_matches(&store, *id, r.as_ref().unwrap()).await;
    }

    // Windowed reads: exactly the samples with t in [from, to), across a chunk boundary.
    let r = results[1].1.as_ref().unwrap();
    let t = r.series.channel("t").unwrap();
    for (from, to) in [
        (1.0, 2.0),
        (8.0, 8.5),
        (0.0, 0.0005),
        (8.9995, 100.0),
        (-5.0, 0.0),
    ] {
        let got = store
            .read_series(ids[1], &["theta", "fd_hat"], Some(from), Some(to))
            .await
            .unwrap();
        assert_eq!(got.len(), 2, "only the channels asked for");
        for c in ["theta", "fd_hat"] {
            let col = r.series.channel(c).unwrap();
            let expect: Vec<f64> = t
                .iter()
                .zip(col)
                .filter(|(t, _)| **t >= from && **t < to)
                .map(|(_, v)| *v)
                .collect();
            assert_eq!(bits(&got[c]), bits(&expect), "{c} in [{from}, {to})");
        }
    }
    let open_ended = store
        .read_series(ids[1], &["t"], Some(8.0), None)
        .await
        .unwrap();
    assert_eq!(
        open_ended["t"].len(),
        t.iter().filter(|x| **x >= 8.0).count()
    );

    // The campaign and its progress; listing with filters and paging.
    let c = store.get_campaign(cid).await.unwrap().unwrap();
    assert_eq!(c.status, CampaignStatus::Completed);
    assert_eq!((c.runs_total, c.runs_finished), (2, 2));
    assert_eq!(
        c.runs_passed as usize,
        results
            .iter()
            .filter(|r| r.1.as_ref().unwrap().passed)
            .count()
    );
    assert_eq!(c.runs_failed + c.runs_passed, 2);
    assert_eq!(c.runs_errored, 0);
    assert_eq!(c.firmware, ["wiprig-rs 0.1.0"]);
    assert_eq!(c.preset.as_deref(), Some("paper-b"));
    assert_eq!(c.spec, serde_json::to_value(&spec).unwrap());
    assert!(c.started_at.is_some() && c.finished_at.is_some());
    let second = create_campaign(&store, &spec, None).await.unwrap();
    let all = store
        .list_campaigns(&CampaignFilter::default(), 1, 10)
        .await
        .unwrap();
    assert_eq!(all.total, 2);
    assert_eq!(all.items[0].id, second, "newest first");
    let page2 = store
        .list_campaigns(&CampaignFilter::default(), 2, 1)
        .await
        .unwrap();
    assert_eq!(
        (page2.total, page2.items.len(), page2.items[0].id),
        (2, 1, cid)
    );
    let by_status = CampaignFilter {
        status: Some(CampaignStatus::Queued),
        ..Default::default()
    };
    let queued = store.list_campaigns(&by_status, 1, 10).await.unwrap();
    assert_eq!((queued.total, queued.items[0].id), (1, second));
    let by_preset = CampaignFilter {
        preset: Some("paper-b".into()),
        ..Default::default()
    };
    assert_eq!(
        store.list_campaigns(&by_preset, 1, 10).await.unwrap().total,
        1
    );
    let fw = &results[0].1.as_ref().unwrap().firmware;
    for firmware in [
        fw.name.clone(),
        fw.version.clone(),
        format!("{} {}", fw.name, fw.version),
    ] {
        let f = CampaignFilter {
            firmware: Some(firmware.clone()),
            ..Default::default()
        };
        let page = store.list_campaigns(&f, 1, 10).await.unwrap();
        assert_eq!(page.total, 1, "firmware {firmware:?}");
        assert_eq!(page.items[0].id, cid);
    }
    assert!(matches!(
        store
            .list_campaigns(&CampaignFilter::default(), 0, 10)
            .await,
        Err(StoreError::Invalid { .. })
    ));
    let runs = store.list_runs(cid).await.unwrap();
    assert_eq!(runs.iter().map(|r| r.id).collect::<Vec<_>>(), ids);
    assert_eq!(runs[1].label, "hfmc-on");
    assert_eq!(
        runs[1].run_spec,
        serde_json::to_value(plan_of(&spec).runs[1].spec().clone()).unwrap()
    );
    store.integrity_check().await.unwrap();
    store.close().await;
    drop(store);

    // Reopen the same file: everything is there.
    let store = Store::open(db.path()).await.unwrap();
    assert_eq!(store.recover_interrupted().await.unwrap(), 0);
    for (id, (_, r)) in ids.iter().zip(&results) {
        assert_run_matches(&store, *id, r.as_ref().unwrap()).await;
    }
    assert_eq!(
        store.get_campaign(cid).await.unwrap().unwrap().status,
        CampaignStatus::Completed
    );
    store.integrity_check().await.unwrap();
    store.close().await;
}

async fn a_sixty_second_run_stores_under_three_megabytes(db: TestDb) {
    let full = preset("paper-b").unwrap();
    let mut spec = full.clone();
    spec.link = LinkKind::InProcess;
    spec.scenarios = vec![full.scenarios[1].clone()];
    assert_eq!(spec.scenarios[0].duration_s, 60.0);
    let results = run_campaign(&spec);
    let r = results[0].1.as_ref().unwrap();
    let samples = r.series.len();
    assert!(samples >= 60_000, "{samples} samples");

    let store = Store::open(db.path()).await.unwrap();
    let started = Instant::now();
    let (_, ids) = store_campaign(&store, &spec, &results).await;
    let store_time = started.elapsed();
    let started = Instant::now();
    let series = store.read_series(ids[0], &[], None, None).await.unwrap();
    let read_time = started.elapsed();
    let started = Instant::now();
    let window = store
        .read_series(ids[0], &["theta"], Some(30.0), Some(31.0))
        .await
        .unwrap();
    let window_time = started.elapsed();
    assert_eq!(window["theta"].len(), 1000);
    for c in CHANNELS {
        assert_eq!(bits(&series[c]), bits(r.series.channel(c).unwrap()), "{c}");
    }
    let blob = store.series_bytes(ids[0]).await.unwrap();
    let raw = (samples * CHANNELS.len() * 8) as u64;
    store.close().await;
    let file = db.file_size().unwrap_or(0);
    println!(
        "60 s run: {samples} samples x {} channels; raw {raw} B, BLOBs {blob} B ({:.2}x), \
         file {file} B; store {store_time:?}, read all {read_time:?}, read 1 s of theta {window_time:?}",
        CHANNELS.len(),
        raw as f64 / blob as f64
    );
    assert!(blob < 3_000_000, "{blob} B of series");
    assert!(file < 3_000_000, "{file} B file");
}

async fn recovery_marks_runs_left_running_and_never_touches_finished_ones(db: TestDb) {
    let spec = short_paper_b(1.0);
    let results = run_campaign(&spec);
    let store = Store::open(db.path()).await.unwrap();
    let (done_campaign, done_ids) = store_campaign(&store, &spec, &results).await;

    // A campaign that crashed mid-run: run 0 finished, run 1 running, run 2 queued.
    let cid = create_campaign(&store, &spec, Some("paper-b"))
        .await
        .unwrap();
    store
        .set_campaign_status(cid, CampaignStatus::Running, None)
        .await
        .unwrap();
    let single = plan_of(&spec).runs[0].spec().clone();
    let mut ids = Vec::new();
    for ordinal in 0..3 {
        ids.push(
            store
                .create_run(NewRun {
                    route: RunRoute::any_lockstep(),
                    campaign_id: cid,
                    ordinal,
                    label: "hfmc-off",
                    sweep_values: &[],
                    run_spec: &serde_json::to_value(&single).unwrap(),
                    seed: single.seed,
                    link: "in-process",
                })
                .await
                .unwrap(),
        );
    }
    let first = results[0].1.as_ref().unwrap();
    store.mark_run_running(ids[0]).await.unwrap();
    finish(&store, ids[0], first).await.unwrap();
    store.mark_run_running(ids[1]).await.unwrap();
    drop(store); // no close: as a crash would leave it

    let store = Store::open(db.path()).await.unwrap();
    assert_eq!(store.recover_interrupted().await.unwrap(), 1);
    assert_eq!(store.recover_interrupted().await.unwrap(), 0, "idempotent");
    let runs = store.list_runs(cid).await.unwrap();
    let statuses: Vec<RunStatus> = runs.iter().map(|r| r.status).collect();
    // The run that was running with no lease to lapse is interrupted; the queued one stays in
    // the queue, which any worker resumes.
    assert_eq!(
        statuses,
        [
            RunStatus::Completed,
            RunStatus::Interrupted,
            RunStatus::Queued
        ]
    );
    assert_eq!(runs[1].error.as_deref(), Some("interrupted"));
    assert!(runs[1].finished_at.is_some());
    assert_run_matches(&store, ids[0], first).await;
    let c = store.get_campaign(cid).await.unwrap().unwrap();
    assert_eq!(
        c.status,
        CampaignStatus::Running,
        "it still has a queued run"
    );
    // The other campaign, completed before the crash, is untouched.
    assert_eq!(
        store
            .get_campaign(done_campaign)
            .await
            .unwrap()
            .unwrap()
            .status,
        CampaignStatus::Completed
    );
    for (id, (_, r)) in done_ids.iter().zip(&results) {
        assert_run_matches(&store, *id, r.as_ref().unwrap()).await;
    }
    store.integrity_check().await.unwrap();
    store.close().await;
}

async fn transitions_errors_and_cascading_delete(db: TestDb) {
    let spec = short_paper_b(0.5);
    let results = run_campaign(&spec);
    let store = Store::open(db.path()).await.unwrap();
    let (cid, ids) = store_campaign(&store, &spec, &results).await;
    let r = results[0].1.as_ref().unwrap();

    // A finished run is never rewritten; a finished campaign never changes.
    let invalid = |e: Result<(), StoreError>| matches!(e, Err(StoreError::Invalid { .. }));
    assert!(invalid(finish(&store, ids[0], r).await));
    assert!(invalid(store.mark_run_running(ids[0]).await));
    assert!(invalid(store.fail_run(ids[0], "late").await));
    assert!(invalid(
        store
            .set_campaign_status(cid, CampaignStatus::Running, None)
            .await
    ));
    assert_run_matches(&store, ids[0], r).await;

    // Unknown ids and bad arguments.
    let not_found = |e: &StoreError| matches!(e, StoreError::NotFound { .. });
    assert!(store.get_run(9999).await.unwrap().is_none());
    assert!(store.get_campaign(9999).await.unwrap().is_none());
    assert!(not_found(&store.mark_run_running(9999).await.unwrap_err()));
    assert!(not_found(&finish(&store, 9999, r).await.unwrap_err()));
    assert!(not_found(&store.list_runs(9999).await.unwrap_err()));
    assert!(not_found(
        &store
            .read_series(9999, &["t"], None, None)
            .await
            .unwrap_err()
    ));
    assert!(not_found(
        &store
            .set_campaign_status(9999, CampaignStatus::Failed, None)
            .await
            .unwrap_err()
    ));
    assert!(matches!(
        store.read_series(ids[0], &["nope"], None, None).await,
        Err(StoreError::Invalid { .. })
    ));
    assert!(matches!(
        store
            .read_series(ids[0], &["t"], Some(f64::NAN), None)
            .await,
        Err(StoreError::Invalid { .. })
    ));
    let empty = store
        .read_series(ids[0], &["t"], Some(5.0), Some(1.0))
        .await
        .unwrap();
    assert!(empty["t"].is_empty());
    let document = serde_json::to_value(&spec).unwrap();
    let new_run = |campaign_id, ordinal| NewRun {
        route: RunRoute::any_lockstep(),
        campaign_id,
        ordinal,
        label: "x",
        sweep_values: &[],
        run_spec: &document,
        seed: 1,
        link: "in-process",
    };
    assert!(not_found(
        &store.create_run(new_run(9999, 0)).await.unwrap_err()
    ));
    let open = create_campaign(&store, &spec, None).await.unwrap();
    store.create_run(new_run(open, 0)).await.unwrap();
    assert!(matches!(
        store.create_run(new_run(open, 0)).await,
        Err(StoreError::Invalid { .. })
    ));

    // A run that could not be carried out: error, no verdict, no data.
    let failed = store.create_run(new_run(open, 1)).await.unwrap();
    store.fail_run(failed, "no DUT").await.unwrap();
    let row = store.get_run(failed).await.unwrap().unwrap();
    assert_eq!(row.status, RunStatus::Error);
    assert_eq!((row.passed, row.error.as_deref()), (None, Some("no DUT")));
    assert!(store.read_series(failed, &["t"], None, None).await.unwrap()["t"].is_empty());
    assert!(
        store
            .read_series(failed, &[], None, None)
            .await
            .unwrap()
            .is_empty()
    );

    // Deleting a campaign removes its runs and everything under them.
    let count = |table: &'static str| {
        let store = store.clone();
        async move { count(&store, &format!("SELECT count(*) FROM {table}"), None).await }
    };
    assert!(count("series_chunks").await > 0);
    store.delete_campaign(cid).await.unwrap();
    assert!(store.get_campaign(cid).await.unwrap().is_none());
    for id in &ids {
        assert!(store.get_run(*id).await.unwrap().is_none());
    }
    for table in ["series_chunks", "run_metrics", "verdicts"] {
        assert_eq!(count(table).await, 0, "{table}");
    }
    assert_eq!(count("runs").await, 2, "the other campaign's runs stay");
    assert!(not_found(&store.delete_campaign(cid).await.unwrap_err()));
    store.integrity_check().await.unwrap();
    store.close().await;
}

/// More chunk rows and more verdicts than one multi-row INSERT takes (128 rows each) still
/// round-trip exactly; and after the background checkpoint the database file itself, not only
/// the WAL, holds the series.
async fn a_run_larger_than_one_insert_batch_round_trips(db: TestDb) {
    use wiprig_server::rig::series::{Row, Series};
    let spec = short_paper_b(0.5);
    let mut results = run_campaign(&spec);
    results.truncate(1);
    let r = results[0].1.as_mut().unwrap();
    // 11 full chunks and a partial one per channel: 12 x 12 = 144 chunk rows.
    let n = 11 * CHUNK_SAMPLES + 5;
    let short = r.series.columns().to_vec();
    let mut long = Series::with_capacity(n);
    for k in 0..n {
        let mut row = Row(std::array::from_fn(|c| short[c][k % short[c].len()]));
        row.0[0] = k as f64 * 1e-3; // t, rising
        long.push(&row);
    }
    r.series = long;
    let first = r.criteria[0].clone();
    r.result.criteria = (0..200)
        .map(|i| {
            let mut v = first.clone();
            v.message = format!("copy {i}");
            v
        })
        .collect();

    let store = Store::open(db.path()).await.unwrap();
    let (_, ids) = store_campaign(&store, &spec, &results).await;
    assert_run_matches(&store, ids[0], results[0].1.as_ref().unwrap()).await;
    let stored = count(
        &store,
        "SELECT count(*) FROM series_chunks WHERE run_id = ?1",
        Some(ids[0]),
    )
    .await;
    assert_eq!(stored, 12 * 12);

    // On SQLite, after the background checkpoint the database file itself, not only the WAL,
    // holds the series.
    store.wait_for_checkpoint().await;
    let bytes = store.series_bytes(ids[0]).await.unwrap();
    if let Some(file) = db.file_size() {
        assert!(
            file > bytes,
            "database file {file} B, series {bytes} B: not checkpointed"
        );
    }
    store.close().await;
}

/// A checkpoint task that its runtime drops before it ran (a tool's short-lived runtime) does
/// not leave the store believing one is still running.
#[test]
fn a_checkpoint_dropped_with_its_runtime_does_not_stick() {
    let db = TestDb::sqlite("dropped-checkpoint");
    let spec = short_paper_b(0.2);
    let mut results = run_campaign(&spec);
    results.truncate(1);
    let first = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let store = first.block_on(async {
        let store = Store::open(db.path()).await.unwrap();
        store_campaign(&store, &spec, &results).await;
        store
    });
    drop(first);
    let second = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    second.block_on(async {
        tokio::time::timeout(
            std::time::Duration::from_secs(5),
            store.wait_for_checkpoint(),
        )
        .await
        .expect("no checkpoint can be running: its runtime is gone");
    });
}
