//! Store-level semantics of the PostgreSQL backend: migrations applied once by
//! replicas starting together, the semantics every backend keeps
//! ([`lfd_store::conformance`], also run on the embedded store), the
//! migration of a database written by the release of schema version 1, and
//! starting while the database is down.
use std::sync::Arc;
use std::time::Duration;

use lfd_store::postgres::PostgresStore;
use lfd_store::{SkillRecord, SkillStore, StoreError};

pub(super) use lfd_store::conformance::record;

use super::pg::PgHarness;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn postgres_store_semantics() {
    let Some(pg) = PgHarness::start() else { return };
    let url = pg.url();

    // Two replicas starting at once apply the migrations once; a third is a no-op.
    let (a, b) = tokio::join!(PostgresStore::connect(&url), PostgresStore::connect(&url));
    let (a, b) = (a.unwrap(), b.unwrap());
    a.ping().await.unwrap();
    b.ping().await.unwrap();
    let c = PostgresStore::connect(&url).await.unwrap();
    assert_eq!(
        c.schema_version().await.unwrap(),
        PostgresStore::latest_schema_version()
    );
    lfd_store::conformance::run(Arc::new(a), Arc::new(b)).await;
}

/// A database written by the release of schema version 1
/// (`server/store/tests/fixtures/v1.sql`, a plain `pg_dump`) migrates when a
/// replica first uses it, and every revision reads back equal to the record
/// that release stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_store_migrates_a_schema_1_database() {
    let Some(pg) = PgHarness::start() else { return };
    let dump = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../server/store/tests/fixtures/v1.sql"
    ))
    .unwrap();
    pg.write_owned("v1.sql", &dump, 0o644);
    let port = pg.port().to_string();
    let conn = ["-h", "127.0.0.1", "-p", port.as_str(), "-U", "postgres"];
    pg.run("createdb", &[&conn[..], &["lfdv1"]].concat());
    pg.run(
        "psql",
        &[
            &conn[..],
            &["-q", "-v", "ON_ERROR_STOP=1", "-d", "lfdv1", "-f", "v1.sql"],
        ]
        .concat(),
    );
    let url = format!("postgres://postgres@127.0.0.1:{port}/lfdv1");

    // What the old release stored, read with SQL alone.
    let (client, connection) = tokio_postgres::connect(&url, tokio_postgres::NoTls)
        .await
        .unwrap();
    let driver = tokio::spawn(connection);
    let rows = client
        .query(
            "SELECT record::text FROM lfd_skill_revisions ORDER BY id, revision",
            &[],
        )
        .await
        .unwrap();
    let records: Vec<SkillRecord> = rows
        .iter()
        .map(|r| serde_json::from_str(r.get(0)).unwrap())
        .collect();
    let heads: Vec<(String, i64)> = client
        .query(
            "SELECT id, latest_revision FROM lfd_skills ORDER BY id",
            &[],
        )
        .await
        .unwrap()
        .iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect();
    drop(client);
    let _ = driver.await;
    assert_eq!(heads.len(), 4, "{heads:?}");
    assert!(records.len() >= 10 && records.iter().any(|r| r.model.is_some()));

    let store = PostgresStore::connect(&url).await.unwrap();
    assert_eq!(store.schema_version().await.unwrap(), 2);
    for r in &records {
        assert_eq!(
            store.get(&r.id, Some(r.revision)).await.unwrap(),
            *r,
            "revision {} of {}",
            r.revision,
            r.id
        );
    }
    let listed = store.list(100, None).await.unwrap().items;
    let want: Vec<_> = heads
        .iter()
        .map(|(id, rev)| {
            records
                .iter()
                .find(|r| r.id == *id && r.revision == *rev as u64)
                .unwrap()
                .summary()
        })
        .collect();
    assert_eq!(listed, want);
    let stats = store.stats().await.unwrap();
    assert_eq!(stats.revisions, records.len() as u64);
    assert!(stats.blobs < stats.revisions, "{stats:?}");
    // Writes work on the migrated layout, and a deletion releases blobs.
    let sweep = store.get("sweep", None).await.unwrap();
    let mut next = sweep.clone();
    next.description = "after the migration".into();
    let next = store.put(next, Some(&sweep.etag)).await.unwrap();
    assert_eq!(store.stats().await.unwrap().blobs, stats.blobs);
    store.delete("sweep", Some(&next.etag)).await.unwrap();
    let after = store.stats().await.unwrap();
    assert!(after.blobs < stats.blobs && after.skills == 3, "{after:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_store_starts_while_database_is_down_and_recovers() {
    let Some(pg) = PgHarness::start() else { return };
    pg.kill();
    let opts = lfd_store::postgres::PostgresOptions {
        max_attempts: 2,
        initial_backoff: Duration::from_millis(10),
        ..Default::default()
    };
    let store = lfd_store::postgres::PostgresStore::connect_with(&pg.url(), opts)
        .await
        .expect("connect must not fail while the database is down");
    assert!(matches!(
        store.ping().await,
        Err(StoreError::Unavailable(_))
    ));
    assert!(matches!(
        store.create(record("x")).await,
        Err(StoreError::Unavailable(_))
    ));
    pg.restart();
    store.ping().await.unwrap();
    assert_eq!(store.create(record("x")).await.unwrap().revision, 1);
}
