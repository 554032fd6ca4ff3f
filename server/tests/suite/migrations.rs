//! A database written before the latest migrations opens, keeps every row, and reads back bit for
//! bit: the series chunks of migration 0002's era survive 0003's table rebuild, and the store then
//! writes the new encodings next to them.

use crate::common;

use common::TempDir;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use std::io::Write;
use std::path::PathBuf;
use std::str::FromStr;
use wiprig_server::store::Store;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn le(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn deflate(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// XOR with the previous value, byte planes (the layout of migration 0001's
/// `f64le+xor+shuffle+deflate`, written here independently of the server's codec).
fn xor_planes(values: &[f64]) -> Vec<u8> {
    let n = values.len();
    let mut out = vec![0u8; n * 8];
    let mut prev = 0u64;
    for (k, v) in values.iter().enumerate() {
        let x = (v.to_bits() ^ prev).to_le_bytes();
        prev = v.to_bits();
        for j in 0..8 {
            out[j * n + k] = x[j];
        }
    }
    out
}

#[tokio::test]
async fn a_database_from_migration_0002_opens_and_reads_back_bit_for_bit() {
    let dir = TempDir::new("upgrade");
    // The migrations as they stood before 0003, applied by sqlx as an older server did.
    let old = dir.0.join("migrations");
    std::fs::create_dir_all(&old).unwrap();
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../migrations/sqlite");
    for name in ["0001_initial.sql", "0002_series_zrle.sql"] {
        std::fs::copy(repo.join(name), old.join(name)).unwrap();
    }
    let db = dir.0.join("old.sqlite");
    let url = format!("sqlite://{}", db.display());
    let options = SqliteConnectOptions::from_str(&url)
        .unwrap()
        .create_if_missing(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .unwrap();
    sqlx::migrate::Migrator::new(old.as_path())
        .await
        .unwrap()
        .run(&pool)
        .await
        .unwrap();

    // One finished run with its series in the old encodings.
    let t: Vec<f64> = (0..5000).map(|k| f64::from(k) * 1e-3).collect();
    let theta: Vec<f64> = t.iter().map(|t| 0.1 * (3.0 * t).sin() + 1e-7 * t).collect();
    let fd_hat: Vec<f64> = (0..5000).map(|k| f64::from(k % 97 - 40) / 1e3).collect();
    sqlx::query(
        "INSERT INTO campaigns (id, name, spec, seed, status, created_at) \
         VALUES (1, 'old', '{}', 7, 'completed', '2026-12-01T00:00:00Z')",
    )
    .execute(&pool)
    .await
    .unwrap();
    sqlx::query(
        "INSERT INTO runs (id, campaign_id, ordinal, label, status, verdict, run_spec, seed, link) \
         VALUES (1, 1, 0, 'push', 'completed', 'pass', '{}', 7, 'wire')",
    )
    .execute(&pool)
    .await
    .unwrap();
    let rows: [(&str, &str, Vec<u8>); 3] = [
        ("t", "f64le", le(&t)),
        (
            "theta",
            "f64le+xor+shuffle+deflate",
            deflate(&xor_planes(&theta)),
        ),
        ("fd_hat", "f64le+deflate", deflate(&le(&fd_hat))),
    ];
    for (channel, encoding, data) in &rows {
        sqlx::query(
            "INSERT INTO series_chunks (run_id, channel, chunk_index, first_sample, n_samples, \
               t_first, t_last, encoding, data) VALUES (1, ?1, 0, 0, 5000, 0.0, 4.999, ?2, ?3)",
        )
        .bind(channel)
        .bind(encoding)
        .bind(data)
        .execute(&pool)
        .await
        .unwrap();
    }
    pool.close().await;

    // Today's server opens it (0003 rebuilds series_chunks) and reads everything back.
    let store = Store::open(db.to_str().unwrap()).await.unwrap();
    let series = store
        .read_series(1, &["t", "theta", "fd_hat"], None, None)
        .await
        .unwrap();
    assert_eq!(bits(&series["t"]), bits(&t));
    assert_eq!(bits(&series["theta"]), bits(&theta));
    assert_eq!(bits(&series["fd_hat"]), bits(&fd_hat));
    let window = store
        .read_series(1, &["theta"], Some(1.0), Some(2.0))
        .await
        .unwrap();
    assert_eq!(bits(&window["theta"]), bits(&theta[1000..2000]));
    let run = store.get_run(1).await.unwrap().expect("the run survives");
    assert_eq!(run.status.as_str(), "completed");
    assert_eq!(store.series_bytes(1).await.unwrap(), {
        rows.iter().map(|r| r.2.len() as u64).sum::<u64>()
    });
    store.close().await;
}
