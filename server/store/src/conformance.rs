//! The semantics every [`SkillStore`] backend keeps, as one executable check.
//!
//! [`run`] drives two handles on the same store (two replicas of a shared
//! database, or two clones of an embedded one) through creation, reads,
//! compare-and-swap writes, listings, content-addressed sharing of blobs,
//! deletion and contention, and panics with the first broken rule. Each
//! backend's tests call it on a fresh, empty store; it is written once so
//! that the backends cannot drift apart.
use std::collections::BTreeMap;
use std::sync::Arc;

use lfd_learn::{ComponentChoice, Demonstration, TrainConfig};

use crate::{SkillRecord, SkillStore, StoreError, StoreStats, StoredDemonstration};

/// A new, empty 2-D skill record.
pub fn record(id: &str) -> SkillRecord {
    SkillRecord {
        id: id.to_string(),
        revision: 0,
        etag: String::new(),
        create_time_ms: 0,
        update_time_ms: 0,
        description: "conformance".into(),
        dimension: 2,
        robot: None,
        demonstrations: vec![],
        model: None,
        train_seconds: 0.0,
        aliases: BTreeMap::new(),
    }
}

/// A demonstration whose floats a lossy encoding would change.
pub fn awkward_demo(id: &str, shift: f64) -> StoredDemonstration {
    let rows: Vec<Vec<f64>> = (0..12)
        .map(|i| {
            let t = i as f64 * 0.1;
            vec![
                t,
                (0.1 + 0.2) * t + 1e-300 + shift,
                1.0 / 3.0 + t * std::f64::consts::PI,
            ]
        })
        .collect();
    match Demonstration::from_rows(id, &rows) {
        Ok(demo) => StoredDemonstration {
            demo,
            joint_space: false,
        },
        Err(e) => panic!("conformance demonstration: {e}"),
    }
}

fn must<T>(r: Result<T, StoreError>, what: &str) -> T {
    match r {
        Ok(v) => v,
        Err(e) => panic!("{what}: {e}"),
    }
}

fn is<T: std::fmt::Debug>(r: Result<T, StoreError>, want: fn(&StoreError) -> bool, what: &str) {
    match r {
        Err(e) if want(&e) => {}
        other => panic!("{what}: got {other:?}"),
    }
}

fn not_found(e: &StoreError) -> bool {
    matches!(e, StoreError::NotFound(_))
}
fn aborted(e: &StoreError) -> bool {
    matches!(e, StoreError::Aborted { .. })
}
fn exists(e: &StoreError) -> bool {
    matches!(e, StoreError::AlreadyExists(_))
}
fn bad_argument(e: &StoreError) -> bool {
    matches!(e, StoreError::InvalidArgument(_))
}

/// Runs every check on `a` and `b`, two handles on one fresh, empty store.
pub async fn run<S: SkillStore>(a: Arc<S>, b: Arc<S>) {
    must(a.ping().await, "ping");
    revisions_and_compare_and_swap(&*a, &*b).await;
    listings(&*a, &*b).await;
    blobs_are_shared_and_released(&*a, &*b).await;
    contention(a, b).await;
}

async fn revisions_and_compare_and_swap<S: SkillStore>(a: &S, b: &S) {
    let r1 = must(a.create(record("alpha")).await, "create");
    assert_eq!(r1.revision, 1);
    assert!(!r1.etag.is_empty());
    is(b.create(record("alpha")).await, exists, "second create");
    assert_eq!(must(b.get("alpha", None).await, "get"), r1);
    assert_eq!(must(b.get("alpha", Some(1)).await, "get 1"), r1);
    is(b.get("nope", None).await, not_found, "unknown skill");
    is(b.get("alpha", Some(9)).await, not_found, "unknown revision");

    let mut next = r1.clone();
    next.demonstrations.push(awkward_demo("d0", 0.0));
    next.aliases.insert("production".into(), 1);
    let r2 = must(b.put(next.clone(), Some(&r1.etag)).await, "put");
    assert_eq!(r2.revision, 2);
    assert_ne!(r2.etag, r1.etag);
    assert_eq!(r2.create_time_ms, r1.create_time_ms);
    let back = must(a.get("alpha", Some(2)).await, "get 2");
    assert_eq!(back, r2);
    assert_eq!(
        back.demonstrations[0],
        awkward_demo("d0", 0.0),
        "floats must round-trip exactly"
    );
    assert_eq!(
        must(a.get("alpha", Some(1)).await, "get 1"),
        r1,
        "revision 1 is immutable"
    );
    let head = must(a.head("alpha").await, "head");
    assert_eq!((head.revision, head.etag.as_str()), (2, r2.etag.as_str()));
    assert_eq!(head.aliases.get("production"), Some(&1));
    is(
        a.put(next.clone(), None).await,
        aborted,
        "stale base revision",
    );
    let mut n3 = r2.clone();
    n3.description = "three".into();
    is(
        a.put(n3.clone(), Some(&r1.etag)).await,
        aborted,
        "stale etag",
    );
    is(a.put(record("ghost"), None).await, not_found, "put unknown");
    let r3 = must(a.put(n3, Some(&r2.etag)).await, "put 3");
    assert_eq!(r3.revision, 3);

    let p1 = must(b.revisions("alpha", 2, None).await, "revisions");
    assert_eq!(p1.items, vec![r3.summary(), r2.summary()]);
    let p2 = must(
        b.revisions("alpha", 2, p1.next_page_token.as_deref()).await,
        "revisions page 2",
    );
    assert_eq!((p2.items, p2.next_page_token), (vec![r1.summary()], None));
    is(
        b.revisions("alpha", 2, Some("garbage")).await,
        bad_argument,
        "bad token",
    );
    is(
        b.revisions("nope", 2, None).await,
        not_found,
        "revisions of unknown",
    );

    is(
        a.delete("alpha", Some(&r1.etag)).await,
        aborted,
        "delete stale",
    );
    must(a.delete("alpha", Some(&r3.etag)).await, "delete");
    is(b.get("alpha", None).await, not_found, "deleted skill");
    is(b.get("alpha", Some(2)).await, not_found, "deleted revision");
    is(b.head("alpha").await, not_found, "deleted head");
    is(b.delete("alpha", None).await, not_found, "second delete");
    let again = must(b.create(record("alpha")).await, "re-create");
    assert_eq!(again.revision, 1);
    assert_ne!(again.etag, r1.etag);
    must(b.delete("alpha", None).await, "delete re-created");
}

async fn listings<S: SkillStore>(a: &S, b: &S) {
    let mut latest = BTreeMap::new();
    for id in ["zeta", "beta", "b-1", "a.x"] {
        latest.insert(id, must(a.create(record(id)).await, "create"));
    }
    let mut beta = latest["beta"].clone();
    beta.demonstrations = vec![awkward_demo("x", 0.5), awkward_demo("y", 0.25)];
    beta.description = "two demonstrations".into();
    latest.insert("beta", must(b.put(beta, None).await, "put beta"));
    let mut seen = vec![];
    let mut token: Option<String> = None;
    loop {
        let page = must(b.list(2, token.as_deref()).await, "list");
        assert!(page.items.len() <= 2);
        seen.extend(page.items);
        token = page.next_page_token;
        if token.is_none() {
            break;
        }
    }
    let want: Vec<_> = latest.values().map(|r| r.summary()).collect();
    assert_eq!(seen, want, "listing: id order, latest summaries");
    assert_eq!((seen[2].demonstrations, seen[2].samples), (2, 24));
    is(
        b.list(2, Some("s zz")).await,
        bad_argument,
        "bad list token",
    );
    for id in latest.keys() {
        must(a.delete(id, None).await, "delete");
    }
    assert!(must(b.list(10, None).await, "empty list").items.is_empty());
}

async fn blobs_are_shared_and_released<S: SkillStore>(a: &S, b: &S) {
    let empty = must(a.stats().await, "stats");
    let mut rec = record("shared");
    rec.demonstrations = (0..3)
        .map(|i| awkward_demo(&format!("d{i}"), i as f64))
        .collect();
    let r1 = must(a.create(rec).await, "create");
    let one = must(a.stats().await, "stats");
    // One demonstration set, no model.
    assert_eq!(one.skills, empty.skills + 1);
    assert_eq!(one.blobs, empty.blobs + 1);
    let raw: u64 = r1
        .demonstrations
        .iter()
        .map(|d| 8 * (d.demo.len() * (1 + d.demo.dim())) as u64)
        .sum();
    let set_bytes = one.blob_bytes - empty.blob_bytes;
    assert!(
        set_bytes >= raw && set_bytes < raw + 256,
        "a demonstration set costs its raw size plus a small header: {set_bytes} for {raw}"
    );

    // A training, then edits that keep demonstrations and model: no new blob
    // but the model's.
    let samples: Vec<_> = r1.demonstrations.iter().map(|d| d.demo.clone()).collect();
    let config = TrainConfig {
        components: ComponentChoice::Fixed(2),
        ..TrainConfig::default()
    };
    let model = match lfd_learn::train(&samples, &config, &mut |_| {}) {
        Ok(m) => m,
        Err(e) => panic!("training the conformance skill: {e}"),
    };
    let mut next = r1.clone();
    next.model = Some(model);
    let mut latest = must(b.put(next, None).await, "put trained");
    for i in 0..5 {
        let mut n = latest.clone();
        n.description = format!("edit {i}");
        n.aliases.insert("production".into(), latest.revision);
        latest = must(a.put(n, None).await, "put edit");
    }
    let many = must(b.stats().await, "stats");
    assert_eq!(many.revisions, one.revisions + 6);
    assert_eq!(many.blobs, one.blobs + 1, "revisions share their blobs");
    assert_eq!(
        must(b.get("shared", Some(2)).await, "get 2").model,
        latest.model
    );

    // A second skill with the same demonstrations shares their blob too.
    let mut twin = record("twin");
    twin.demonstrations = r1.demonstrations.clone();
    must(b.create(twin).await, "create twin");
    assert_eq!(must(a.stats().await, "stats").blobs, many.blobs);

    // Deleting releases references: the shared set stays while the twin
    // holds it, and everything goes with the last reference.
    must(a.delete("shared", None).await, "delete shared");
    let after = must(b.stats().await, "stats");
    assert_eq!(after.blobs, empty.blobs + 1, "the model blob is gone");
    assert_eq!(
        must(b.get("twin", None).await, "twin").demonstrations,
        r1.demonstrations
    );
    must(b.delete("twin", None).await, "delete twin");
    let end = must(a.stats().await, "stats");
    let counts = |s: &StoreStats| (s.skills, s.revisions, s.blobs, s.blob_bytes);
    assert_eq!(
        counts(&end),
        counts(&empty),
        "nothing unreferenced is left behind"
    );
}

/// 16 concurrent writers across both handles on one base revision: one wins.
async fn contention<S: SkillStore>(a: Arc<S>, b: Arc<S>) {
    let base = must(a.create(record("contended")).await, "create");
    let stores = [a, b];
    let mut tasks = vec![];
    for i in 0..16 {
        let s = stores[i % 2].clone();
        let mut n = base.clone();
        n.description = format!("writer {i}");
        n.demonstrations = vec![awkward_demo("w", i as f64)];
        tasks.push(tokio::spawn(async move { s.put(n, None).await }));
    }
    let mut ok = 0;
    for t in tasks {
        match t.await {
            Ok(Ok(r)) => {
                ok += 1;
                assert_eq!(r.revision, 2);
            }
            Ok(Err(StoreError::Aborted { .. })) => {}
            Ok(Err(e)) => panic!("unexpected error under contention: {e}"),
            Err(e) => panic!("writer task: {e}"),
        }
    }
    assert_eq!(ok, 1, "exactly one writer on the same base revision wins");
    let revs = must(
        stores[0].revisions("contended", 100, None).await,
        "revisions",
    );
    assert_eq!(revs.items.len(), 2);
    must(stores[1].delete("contended", None).await, "delete");
    let stats = must(stores[0].stats().await, "stats");
    assert_eq!(
        (stats.skills, stats.blobs),
        (0, 0),
        "losing writers leave no blob"
    );
}
