//! An embedded store written by the release of schema version 1
//! (`fixtures/v1.redb`, see `fixtures/README.md`) opens, migrates to the
//! current layout, and loses nothing: every revision reads back equal to the
//! record the old release stored, heads and aliases included.
use std::collections::BTreeMap;

use lfd_store::embedded::EmbeddedStore;
use lfd_store::{SCHEMA_VERSION, SkillHead, SkillRecord, SkillStore};
use redb::{ReadableDatabase, ReadableTable, TableDefinition};

const META: TableDefinition<&str, u64> = TableDefinition::new("meta");
const V1_HEADS: TableDefinition<&str, &[u8]> = TableDefinition::new("heads");
const V1_REVISIONS: TableDefinition<(&str, u64), &[u8]> = TableDefinition::new("revisions");

/// The fixture's records and heads, read with redb alone (not the store).
fn read_v1(path: &std::path::Path) -> (Vec<SkillRecord>, BTreeMap<String, SkillHead>) {
    let db = redb::Database::open(path).unwrap();
    let tx = db.begin_read().unwrap();
    let meta = tx.open_table(META).unwrap();
    let version = meta.get("schema_version").unwrap().map(|v| v.value());
    assert_eq!(version, Some(1), "the fixture is schema 1");
    let records = tx
        .open_table(V1_REVISIONS)
        .unwrap()
        .iter()
        .unwrap()
        .map(|e| serde_json::from_slice(e.unwrap().1.value()).unwrap())
        .collect();
    let heads = tx
        .open_table(V1_HEADS)
        .unwrap()
        .iter()
        .unwrap()
        .map(|e| {
            let (k, v) = e.unwrap();
            (
                k.value().to_string(),
                serde_json::from_slice(v.value()).unwrap(),
            )
        })
        .collect();
    (records, heads)
}

#[tokio::test]
async fn a_schema_1_store_migrates_without_loss() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("skills.redb");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/v1.redb"),
        &path,
    )
    .unwrap();
    let (records, heads) = read_v1(&path);
    assert_eq!(heads.len(), 4, "the fixture's skills: {:?}", heads.keys());
    assert!(records.len() >= 10, "{} revisions", records.len());
    assert!(records.iter().any(|r| r.model.is_some()));
    assert!(records.iter().any(|r| r.robot.is_some()));
    assert!(
        records
            .iter()
            .any(|r| r.demonstrations.iter().any(|d| d.joint_space))
    );

    let store = EmbeddedStore::open(&path).unwrap();
    for r in &records {
        assert_eq!(
            store.get(&r.id, Some(r.revision)).await.unwrap(),
            *r,
            "revision {} of {}",
            r.revision,
            r.id
        );
    }
    for (id, head) in &heads {
        assert_eq!(store.head(id).await.unwrap(), *head);
        let latest = store.get(id, None).await.unwrap();
        assert_eq!(latest.revision, head.revision);
    }
    let listed = store.list(100, None).await.unwrap().items;
    let want: Vec<_> = heads
        .values()
        .map(|h| {
            let r = records
                .iter()
                .find(|r| r.id == h.id && r.revision == h.revision)
                .unwrap();
            r.summary()
        })
        .collect();
    assert_eq!(listed, want);
    let stats = store.stats().await.unwrap();
    assert_eq!(stats.revisions, records.len() as u64);
    assert!(
        stats.blobs < stats.revisions,
        "revisions share blobs: {stats:?}"
    );

    // Reopening is a no-op; the file is now the current schema.
    drop(store);
    let store = EmbeddedStore::open(&path).unwrap();
    let again = store.stats().await.unwrap();
    assert_eq!(
        (again.revisions, again.blobs, again.blob_bytes),
        (stats.revisions, stats.blobs, stats.blob_bytes)
    );
    let sweep = store.get("sweep", None).await.unwrap();
    store.delete("sweep", Some(&sweep.etag)).await.unwrap();
    let after = store.stats().await.unwrap();
    assert_eq!(after.skills, 3);
    assert!(after.blobs < stats.blobs && after.blob_bytes < stats.blob_bytes);
    for r in records.iter().filter(|r| r.id != "sweep") {
        assert_eq!(store.get(&r.id, Some(r.revision)).await.unwrap(), *r);
    }
    drop(store);
    let db = redb::Database::open(&path).unwrap();
    let tx = db.begin_read().unwrap();
    let meta = tx.open_table(META).unwrap();
    let version = meta.get("schema_version").unwrap().map(|v| v.value());
    assert_eq!(version, Some(SCHEMA_VERSION as u64));
}
