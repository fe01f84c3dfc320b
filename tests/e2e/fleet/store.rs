//! Store-level semantics of the PostgreSQL backend: migrations, CAS, exact
//! floats, immutable revisions, pagination, delete, contention; starting while
//! the database is down.
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use lfd_store::postgres::PostgresStore;
use lfd_store::{SkillRecord, SkillStore, StoreError, StoredDemonstration};

use super::pg::PgHarness;

/// A new, empty 2-D skill record.
pub(super) fn record(id: &str) -> SkillRecord {
    SkillRecord {
        id: id.to_string(),
        revision: 0,
        etag: String::new(),
        create_time_ms: 0,
        update_time_ms: 0,
        description: "test".into(),
        dimension: 2,
        robot: None,
        demonstrations: vec![],
        model: None,
        train_seconds: 0.0,
        aliases: BTreeMap::new(),
    }
}

fn awkward_demo() -> StoredDemonstration {
    // Floats that a lossy encoding would change.
    let rows: Vec<Vec<f64>> = (0..12)
        .map(|i| {
            let t = i as f64 * 0.1;
            vec![
                t,
                (0.1 + 0.2) * t + 1e-300,
                1.0 / 3.0 + t * std::f64::consts::PI,
            ]
        })
        .collect();
    StoredDemonstration {
        demo: lfd_learn::Demonstration::from_rows("d0", &rows).unwrap(),
        joint_space: false,
    }
}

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

    // create / get / AlreadyExists / NotFound
    let r1 = a.create(record("alpha")).await.unwrap();
    assert_eq!(r1.revision, 1);
    assert!(!r1.etag.is_empty());
    assert!(matches!(
        b.create(record("alpha")).await,
        Err(StoreError::AlreadyExists(_))
    ));
    assert_eq!(b.get("alpha", None).await.unwrap(), r1);
    assert_eq!(b.get("alpha", Some(1)).await.unwrap(), r1);
    assert!(matches!(
        b.get("nope", None).await,
        Err(StoreError::NotFound(_))
    ));
    assert!(matches!(
        b.get("alpha", Some(9)).await,
        Err(StoreError::NotFound(_))
    ));

    // put: new revision, exact floats, immutable old revisions, CAS
    let mut next = r1.clone();
    next.demonstrations.push(awkward_demo());
    next.aliases.insert("production".into(), 1);
    let r2 = b.put(next.clone(), Some(&r1.etag)).await.unwrap();
    assert_eq!(r2.revision, 2);
    assert_ne!(r2.etag, r1.etag);
    assert_eq!(r2.create_time_ms, r1.create_time_ms);
    let back = a.get("alpha", Some(2)).await.unwrap();
    assert_eq!(back, r2);
    assert_eq!(
        back.demonstrations[0],
        awkward_demo(),
        "floats must round-trip exactly"
    );
    assert_eq!(
        a.get("alpha", Some(1)).await.unwrap(),
        r1,
        "revision 1 is immutable"
    );
    let head = a.head("alpha").await.unwrap();
    assert_eq!((head.revision, head.etag.as_str()), (2, r2.etag.as_str()));
    assert_eq!(head.aliases.get("production"), Some(&1));
    // stale base revision (someone wrote in between)
    assert!(matches!(
        a.put(next.clone(), None).await,
        Err(StoreError::Aborted { .. })
    ));
    // stale etag
    let mut n3 = r2.clone();
    n3.description = "three".into();
    assert!(matches!(
        a.put(n3.clone(), Some(&r1.etag)).await,
        Err(StoreError::Aborted { .. })
    ));
    assert!(matches!(
        a.put(record("ghost"), None).await,
        Err(StoreError::NotFound(_))
    ));
    let r3 = a.put(n3, Some(&r2.etag)).await.unwrap();
    assert_eq!(r3.revision, 3);

    // revisions: newest first, paginated
    let p1 = b.revisions("alpha", 2, None).await.unwrap();
    assert_eq!(
        p1.items.iter().map(|r| r.revision).collect::<Vec<_>>(),
        vec![3, 2]
    );
    let p2 = b
        .revisions("alpha", 2, p1.next_page_token.as_deref())
        .await
        .unwrap();
    assert_eq!(
        p2.items.iter().map(|r| r.revision).collect::<Vec<_>>(),
        vec![1]
    );
    assert_eq!(p2.next_page_token, None);
    assert!(matches!(
        b.revisions("alpha", 2, Some("garbage")).await,
        Err(StoreError::InvalidArgument(_))
    ));
    assert!(matches!(
        b.revisions("nope", 2, None).await,
        Err(StoreError::NotFound(_))
    ));

    // list: id order, paginated, latest revisions
    for id in ["zeta", "beta", "b-1", "a.x"] {
        a.create(record(id)).await.unwrap();
    }
    let mut seen = vec![];
    let mut token: Option<String> = None;
    loop {
        let page = b.list(2, token.as_deref()).await.unwrap();
        assert!(page.items.len() <= 2);
        seen.extend(page.items.iter().map(|r| (r.id.clone(), r.revision)));
        token = page.next_page_token;
        if token.is_none() {
            break;
        }
    }
    let ids: Vec<&str> = seen.iter().map(|(i, _)| i.as_str()).collect();
    assert_eq!(ids, vec!["a.x", "alpha", "b-1", "beta", "zeta"]);
    assert_eq!(seen[1].1, 3);
    assert!(matches!(
        b.list(2, Some("s zz")).await,
        Err(StoreError::InvalidArgument(_))
    ));

    // delete: CAS, then gone; re-create starts again at revision 1
    assert!(matches!(
        a.delete("alpha", Some(&r1.etag)).await,
        Err(StoreError::Aborted { .. })
    ));
    a.delete("alpha", Some(&r3.etag)).await.unwrap();
    assert!(matches!(
        b.get("alpha", None).await,
        Err(StoreError::NotFound(_))
    ));
    assert!(matches!(
        b.get("alpha", Some(2)).await,
        Err(StoreError::NotFound(_))
    ));
    assert!(matches!(
        b.delete("alpha", None).await,
        Err(StoreError::NotFound(_))
    ));
    let again = b.create(record("alpha")).await.unwrap();
    assert_eq!(again.revision, 1);
    assert_ne!(again.etag, r1.etag);

    // 16 concurrent writers across two store instances on one base: one wins.
    let base = a.create(record("contended")).await.unwrap();
    let stores: Vec<Arc<PostgresStore>> = vec![Arc::new(a), Arc::new(b)];
    let mut tasks = vec![];
    for i in 0..16 {
        let s = stores[i % 2].clone();
        let mut n = base.clone();
        n.description = format!("writer {i}");
        tasks.push(tokio::spawn(async move { s.put(n, None).await }));
    }
    let mut ok = 0;
    for t in tasks {
        match t.await.unwrap() {
            Ok(r) => {
                ok += 1;
                assert_eq!(r.revision, 2);
            }
            Err(StoreError::Aborted { .. }) => {}
            Err(e) => panic!("unexpected error under contention: {e}"),
        }
    }
    assert_eq!(ok, 1, "exactly one writer on the same base revision wins");
    let revs = stores[0].revisions("contended", 100, None).await.unwrap();
    assert_eq!(revs.items.len(), 2);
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
