//! `wiprig serve --db postgres://...` against a real PostgreSQL server this test starts and
//! stops: a campaign stored and served as from SQLite (the same results, run for run, and the
//! same series), a restart that finds it again, and a kill -9 mid-campaign recovered on the
//! next start.

use crate::common;

use common::postgres::PgCluster;
use common::{Server, create, outcome, temp_db, wait_done};
use std::path::Path;
use std::time::{Duration, Instant};

/// A short seeded Monte Carlo of paper-b's push, lockstep in process.
const SWEEP: &str = r#"{"spec": {"name": "pg", "link": "in-process", "seed": 4,
    "scenarios": [{"name": "push", "duration_s": 3,
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 0.5, "duration_s": 1, "peak_n": 40}]},
      "criteria": [{"metric": "tilt_bound_held", "op": "==", "limit": 1}]}],
    "sweep": {"monte_carlo": {"runs": 4, "seed": 9, "ranges": {"push_scale": [0.5, 1.5]}}}}}"#;

#[test]
fn a_campaign_on_postgres_gives_what_sqlite_gives_and_survives_a_restart() {
    let pg = PgCluster::start("serve");
    let url = pg.url();
    let on_pg = Server::start(Path::new(&url));
    let id = create(&on_pg, SWEEP);
    let done = wait_done(&on_pg, id);
    assert_eq!(done["campaign"]["status"], "completed", "{done}");
    let from_pg = outcome(&on_pg, &done);

    let db = temp_db("pg-baseline");
    let on_sqlite = Server::start(&db);
    let baseline_id = create(&on_sqlite, SWEEP);
    let baseline = outcome(&on_sqlite, &wait_done(&on_sqlite, baseline_id));
    assert_eq!(from_pg.len(), 4);
    assert_eq!(
        from_pg, baseline,
        "PostgreSQL and SQLite stored different runs"
    );
    assert!(from_pg.iter().all(|r| r["csv_rows"] == 3001), "{from_pg:?}");

    // The list, a filter and compare read the same rows.
    let (status, list) = on_pg.json("GET", "/api/campaigns?status=completed", None);
    assert_eq!((status, list["total"].as_u64()), (200, Some(1)), "{list}");
    let runs: Vec<i64> = (done["runs"].as_array().unwrap().iter())
        .map(|r| r["id"].as_i64().unwrap())
        .collect();
    let (status, cmp) = on_pg.json(
        "GET",
        &format!("/api/compare?a=run:{}&b=run:{}", runs[0], runs[1]),
        None,
    );
    assert_eq!(status, 200, "{cmp}");

    // Another server on the same database finds it all again.
    drop(on_pg);
    let again = Server::start(Path::new(&url));
    let (status, v) = again.json("GET", &format!("/api/campaigns/{id}"), None);
    assert_eq!(status, 200, "{v}");
    assert_eq!(outcome(&again, &v), baseline);
}

#[test]
fn a_server_killed_mid_campaign_on_postgres_is_recovered_on_the_next_start() {
    let pg = PgCluster::start("crash");
    let url = pg.url();
    let mut server = Server::start_with(Path::new(&url), &["--config", &short_lease()]);
    let spec = r#"{"spec": {"name": "crash", "link": "in-process",
        "scenarios": [{"name": "stand", "duration_s": 20.0}],
        "sweep": {"cartesian": {"seed": [1,2,3,4,5,6,7,8,9,10,11,12]}}}}"#;
    let id = create(&server, spec);
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, v) = server.json("GET", &format!("/api/campaigns/{id}"), None);
        let runs = v["runs"].as_array().cloned().unwrap_or_default();
        let done = runs.iter().filter(|r| r["status"] == "completed").count();
        let running = runs.iter().filter(|r| r["status"] == "running").count();
        if done >= 1 && running >= 1 {
            break;
        }
        assert!(Instant::now() < deadline, "no mid-campaign moment: {v}");
        std::thread::sleep(Duration::from_millis(20));
    }
    server.child.kill().unwrap(); // SIGKILL: no shutdown path runs
    server.child.wait().unwrap();
    drop(server);

    // On PostgreSQL a restarted replica cannot tell its old self's leases from another
    // replica's: they lapse after the lease (1 s here), and the lockstep runs go again.
    let server = Server::start_with(Path::new(&url), &["--config", &short_lease()]);
    let after = common::wait_done(&server, id);
    assert_eq!(after["campaign"]["status"], "completed", "{after}");
    let runs = after["runs"].as_array().unwrap();
    assert!(runs.iter().all(|r| r["status"] == "completed"), "{runs:?}");
    assert!(runs.iter().any(|r| r["attempts"] == 2), "{runs:?}");
    // A finished run kept its whole series.
    let finished = runs.iter().find(|r| r["status"] == "completed").unwrap();
    assert_eq!(
        common::stored_samples(&server, finished["id"].as_i64().unwrap()),
        20_000
    );
}

/// A config with a 1 s lease, so a dead replica's runs are taken up quickly.
fn short_lease() -> String {
    common::temp_config("pg-lease", "[fleet]\nlease_s = 1.0\n")
        .to_string_lossy()
        .into_owned()
}
