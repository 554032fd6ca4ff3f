//! The queue in the database, on both backends: claims in order and by route, never the same
//! run twice however many claim at once, leases that lapse into a re-queue (lockstep, capped)
//! or an interruption (real time, its chunks kept), only the holder reporting, and campaigns
//! that settle whoever ends their last run.

use crate::common;
use crate::on_both_backends;

use common::backends::TestDb;
use serde_json::json;
use std::collections::HashSet;
use std::time::Duration;
use wiprig_server::store::{
    CampaignId, CampaignStatus, ChunkRecord, Claimer, NewCampaign, NewRun, RunId, RunRoute,
    RunStatus, Store, StoreError,
};

on_both_backends!(
    claims_follow_campaign_order_tags_devices_and_exclusivity,
    concurrent_claimers_never_take_the_same_run,
    lapsed_leases_requeue_lockstep_runs_up_to_the_cap_and_interrupt_real_time_ones,
    only_the_lease_holder_reports_and_cancel_reaches_every_queued_run,
);

fn route(requires: &[&str], device: Option<&str>, exclusive: bool, lockstep: bool) -> RunRoute {
    RunRoute {
        requires: requires.iter().map(|s| s.to_string()).collect(),
        device: device.map(str::to_string),
        exclusive,
        lockstep,
    }
}

/// A campaign with one run per route, in order.
async fn campaign(store: &Store, routes: &[RunRoute]) -> (CampaignId, Vec<RunId>) {
    let spec = json!({"name": "q"});
    let run_spec = json!({"name": "q", "scenarios": []});
    let runs: Vec<NewRun> = routes
        .iter()
        .enumerate()
        .map(|(i, r)| NewRun {
            campaign_id: 0,
            ordinal: i as u32,
            label: "r",
            sweep_values: &[],
            run_spec: &run_spec,
            seed: 1,
            link: "wire",
            route: r,
        })
        .collect();
    let c = NewCampaign {
        name: "q",
        preset: None,
        seed: 1,
        spec: &spec,
    };
    store.create_campaign_with_runs(&c, &runs).await.unwrap()
}

fn claimer<'a>(owner: &'a str, tags: &'a [String], devices: &'a [String]) -> Claimer<'a> {
    Claimer {
        owner,
        rig: owner,
        tags,
        devices,
        exclusive_ok: true,
        lease_ms: 60_000,
    }
}

async fn claimed_id(store: &Store, c: &Claimer<'_>) -> Option<RunId> {
    store.claim_run(c).await.unwrap().map(|r| r.id)
}

async fn claims_follow_campaign_order_tags_devices_and_exclusivity(db: TestDb) {
    let store = Store::open(db.path()).await.unwrap();
    let (_, ids) = campaign(
        &store,
        &[
            route(&["gpu"], None, false, true),
            route(&[], Some("f2808"), true, false),
            route(&[], None, false, true),
            route(&[], None, true, false),
            route(&[], None, false, true),
        ],
    )
    .await;
    let none: Vec<String> = vec![];
    let gpu = vec!["gpu".to_string(), "x".to_string()];
    let f2808 = vec!["f2808".to_string()];
    // A claimer without the tag or the device skips those runs and takes the first it may.
    let mut busy = claimer("replica:a", &none, &none);
    busy.exclusive_ok = false;
    assert_eq!(claimed_id(&store, &busy).await, Some(ids[2]));
    // Not idle: it waits for the exclusive run rather than overtake it.
    assert_eq!(claimed_id(&store, &busy).await, None);
    assert_eq!(
        claimed_id(&store, &claimer("agent:b:1", &gpu, &none)).await,
        Some(ids[0])
    );
    assert_eq!(
        claimed_id(&store, &claimer("agent:c:1", &none, &f2808)).await,
        Some(ids[1])
    );
    assert_eq!(
        claimed_id(&store, &claimer("replica:a", &none, &none)).await,
        Some(ids[3])
    );
    assert_eq!(
        claimed_id(&store, &claimer("replica:a", &none, &none)).await,
        Some(ids[4])
    );
    assert_eq!(
        claimed_id(&store, &claimer("replica:a", &gpu, &f2808)).await,
        None
    );
    let run = store.get_run(ids[0]).await.unwrap().unwrap();
    assert_eq!(
        (run.status, run.rig.as_deref(), run.attempts),
        (RunStatus::Running, Some("agent:b:1"), 1)
    );
    assert_eq!(run.requires, json!(["gpu"]));
    store.close().await;
}

async fn concurrent_claimers_never_take_the_same_run(db: TestDb) {
    let store = Store::open(db.path()).await.unwrap();
    let routes = vec![RunRoute::any_lockstep().clone(); 40];
    let (cid, ids) = campaign(&store, &routes).await;
    let mut tasks = Vec::new();
    for w in 0..6 {
        let store = store.clone();
        tasks.push(tokio::spawn(async move {
            let owner = format!("agent:w{w}:1");
            let mut got = Vec::new();
            loop {
                match store.claim_run(&claimer(&owner, &[], &[])).await {
                    Ok(Some(run)) => {
                        got.push(run.id);
                        // Let the other claimers in between (one runtime thread).
                        tokio::task::yield_now().await;
                    }
                    Ok(None) => return got,
                    // SQLite's single writer may be busy past its timeout under six claimers:
                    // that is a refusal to retry, never a double claim.
                    Err(StoreError::Busy(_)) => tokio::time::sleep(Duration::from_millis(5)).await,
                    Err(e) => panic!("{e}"),
                }
            }
        }));
    }
    let mut all = Vec::new();
    let mut workers_with_runs = 0;
    for t in tasks {
        let got = t.await.unwrap();
        workers_with_runs += usize::from(!got.is_empty());
        all.extend(got);
    }
    let unique: HashSet<_> = all.iter().collect();
    assert_eq!(all.len(), 40, "every run claimed once");
    assert_eq!(unique.len(), 40, "no run claimed twice");
    assert_eq!(unique, ids.iter().collect());
    // How the claims spread over the claimers is the scheduler's business; one of them may
    // well have been fastest at every turn.
    assert!(workers_with_runs >= 1);
    assert_eq!(
        store.get_campaign(cid).await.unwrap().unwrap().status,
        CampaignStatus::Running
    );
    store.close().await;
}

fn chunk() -> ChunkRecord {
    static CHANNELS: [&str; 2] = ["t", "theta"];
    ChunkRecord {
        index: 0,
        first_sample: 0,
        channels: &CHANNELS,
        columns: vec![vec![0.0, 0.001, 0.002], vec![0.1, 0.2, 0.3]],
    }
}

async fn lapse(store: &Store, max_attempts: u32) -> wiprig_server::store::Expired {
    tokio::time::sleep(Duration::from_millis(30)).await;
    store.expire_leases(max_attempts).await.unwrap()
}

async fn lapsed_leases_requeue_lockstep_runs_up_to_the_cap_and_interrupt_real_time_ones(
    db: TestDb,
) {
    let store = Store::open(db.path()).await.unwrap();
    let (cid, ids) = campaign(
        &store,
        &[
            RunRoute::any_lockstep().clone(),
            route(&[], None, true, false),
        ],
    )
    .await;
    let short = |owner| Claimer {
        lease_ms: 1,
        ..claimer(owner, &[], &[])
    };
    // The lockstep run: claimed, a chunk stored, the holder dies; twice re-queued, then given
    // up at the cap of 3.
    for attempt in 1..=3u32 {
        let run = store.claim_run(&short("agent:a:1")).await.unwrap().unwrap();
        assert_eq!((run.id, run.attempts), (ids[0], attempt));
        assert!(!run.exclusive);
        if attempt > 1 {
            // The earlier holder's partial series went when it was claimed again.
            assert_eq!(store.series_bytes(ids[0]).await.unwrap(), 0);
        }
        store
            .append_chunks(ids[0], vec![std::sync::Arc::new(chunk())])
            .await
            .unwrap();
        let expired = lapse(&store, 3).await;
        if attempt < 3 {
            assert_eq!(expired.requeued, vec![ids[0]]);
            let row = store.get_run(ids[0]).await.unwrap().unwrap();
            assert_eq!(row.status, RunStatus::Queued);
            assert!(row.error.unwrap().contains("queued again"));
        } else {
            assert_eq!(expired.given_up, vec![ids[0]]);
        }
    }
    let row = store.get_run(ids[0]).await.unwrap().unwrap();
    assert_eq!((row.status, row.attempts), (RunStatus::Error, 3));
    assert!(row.error.unwrap().contains("given up after 3 attempts"));

    // The real-time run: interrupted at once, its chunk kept; the campaign then settles.
    let run = store.claim_run(&short("agent:b:1")).await.unwrap().unwrap();
    assert_eq!(run.id, ids[1]);
    store
        .append_chunks(ids[1], vec![std::sync::Arc::new(chunk())])
        .await
        .unwrap();
    assert_eq!(lapse(&store, 3).await.interrupted, vec![ids[1]]);
    let row = store.get_run(ids[1]).await.unwrap().unwrap();
    assert_eq!(row.status, RunStatus::Interrupted);
    assert!(
        store.series_bytes(ids[1]).await.unwrap() > 0,
        "its data so far is kept"
    );
    let series = store
        .read_series(ids[1], &["theta"], None, None)
        .await
        .unwrap();
    assert_eq!(series["theta"], vec![0.1, 0.2, 0.3]);
    assert_eq!(
        store.get_campaign(cid).await.unwrap().unwrap().status,
        CampaignStatus::Completed
    );

    // A renewed lease does not lapse.
    let (_, more) = campaign(&store, &[RunRoute::any_lockstep().clone()]).await;
    let run = store.claim_run(&short("agent:c:1")).await.unwrap().unwrap();
    assert_eq!(run.id, more[0]);
    let held = store
        .renew_lease(more[0], "agent:c:1", 60_000)
        .await
        .unwrap();
    assert!(held.held && !held.cancelled, "{held:?}");
    let other = store
        .renew_lease(more[0], "agent:z:1", 60_000)
        .await
        .unwrap();
    assert!(!other.held, "{other:?}");
    assert_eq!(lapse(&store, 3).await, Default::default());
    store.close().await;
}

async fn only_the_lease_holder_reports_and_cancel_reaches_every_queued_run(db: TestDb) {
    let store = Store::open(db.path()).await.unwrap();
    let routes = vec![RunRoute::any_lockstep().clone(); 4];
    let (cid, ids) = campaign(&store, &routes).await;
    let run = store
        .claim_run(&claimer("agent:a:1", &[], &[]))
        .await
        .unwrap()
        .unwrap();
    assert!(store.holds_lease(run.id, "agent:a:1").await.unwrap());
    assert!(!store.holds_lease(run.id, "agent:a:2").await.unwrap());
    let refused = store
        .fail_run_as(run.id, Some("agent:a:2"), "not mine")
        .await;
    assert!(
        matches!(refused, Err(StoreError::Invalid { .. })),
        "{refused:?}"
    );
    // Cancel: the queued runs are cancelled for every claimer; the holder of the running one
    // learns of it at its next renewal.
    assert_eq!(store.cancel_campaign(cid).await.unwrap(), 3);
    let renewal = store
        .renew_lease(run.id, "agent:a:1", 60_000)
        .await
        .unwrap();
    assert!(renewal.held && renewal.cancelled, "{renewal:?}");
    assert_eq!(
        claimed_id(&store, &claimer("agent:b:1", &[], &[])).await,
        None
    );
    assert_eq!(
        store.get_campaign(cid).await.unwrap().unwrap().status,
        CampaignStatus::Running
    );
    store
        .fail_run_as(run.id, Some("agent:a:1"), "mine")
        .await
        .unwrap();
    assert_eq!(
        store.get_campaign(cid).await.unwrap().unwrap().status,
        CampaignStatus::Cancelled
    );
    let statuses: Vec<_> = store
        .list_runs(cid)
        .await
        .unwrap()
        .iter()
        .map(|r| r.status)
        .collect();
    assert_eq!(
        statuses,
        [
            RunStatus::Error,
            RunStatus::Cancelled,
            RunStatus::Cancelled,
            RunStatus::Cancelled
        ]
    );
    let _ = ids;
    store.close().await;
}
