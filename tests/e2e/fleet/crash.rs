//! A database crash and restart in the middle of a load of writes and
//! reproductions on two replicas: nothing acknowledged is lost, and both
//! replicas recover without a restart.
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use lfd_proto::v1 as pb;

use super::pg::PgHarness;
use super::*;
use crate::common::{connect, latest, trained_skill};

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn database_crash_mid_load_loses_nothing_and_replicas_recover() {
    let Some(pg) = PgHarness::start() else { return };
    let url = pg.url();
    let (ra, rb) = tokio::join!(replica(&url), replica(&url));
    wait_health(&ra, SERVING, Duration::from_secs(10)).await;
    wait_health(&rb, SERVING, Duration::from_secs(10)).await;
    let (mut a, b) = (connect(&ra.url()).await, connect(&rb.url()).await);
    trained_skill(&mut a, "crash", &scene()).await;
    let reference = positions(
        &a.reproduce(reproduce_req("skills/crash", 0))
            .await
            .unwrap()
            .into_inner(),
    );

    // The readers follow an alias; create it before the load starts.
    let rev = latest(&mut a, "skills/crash").await.revision;
    a.set_skill_alias(pb::SetSkillAliasRequest {
        name: "skills/crash".into(),
        alias: "v1".into(),
        revision: rev,
        etag: String::new(),
    })
    .await
    .unwrap();

    // Load: 4 writers (conditional alias writes) and 2 readers (Reproduce).
    let stop = Arc::new(AtomicBool::new(false));
    let mut writers = vec![];
    for w in 0..4 {
        let mut c = if w % 2 == 0 { a.clone() } else { b.clone() };
        let stop = stop.clone();
        writers.push(tokio::spawn(async move {
            let mut acked: Vec<(String, u64)> = vec![];
            let mut codes: BTreeMap<String, usize> = BTreeMap::new();
            let mut n = 0;
            while !stop.load(Ordering::Relaxed) {
                n += 1;
                let cur = match c
                    .get_skill(pb::GetSkillRequest {
                        name: "skills/crash".into(),
                        revision: 0,
                    })
                    .await
                {
                    Ok(r) => r.into_inner().skill.unwrap(),
                    Err(s) => {
                        *codes.entry(format!("{:?}", s.code())).or_default() += 1;
                        tokio::time::sleep(Duration::from_millis(20)).await;
                        continue;
                    }
                };
                let alias = format!("w{w}-{n}");
                match c
                    .set_skill_alias(pb::SetSkillAliasRequest {
                        name: "skills/crash".into(),
                        alias: alias.clone(),
                        revision: 1,
                        etag: cur.etag,
                    })
                    .await
                {
                    Ok(r) => acked.push((alias, r.into_inner().skill.unwrap().revision)),
                    Err(s) => {
                        *codes.entry(format!("{:?}", s.code())).or_default() += 1;
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                }
            }
            (acked, codes)
        }));
    }
    let mut readers = vec![];
    for r in 0..2 {
        let mut c = if r == 0 { a.clone() } else { b.clone() };
        let stop = stop.clone();
        let reference = reference.clone();
        readers.push(tokio::spawn(async move {
            let (mut ok, mut failed) = (0usize, BTreeMap::<String, usize>::new());
            while !stop.load(Ordering::Relaxed) {
                match c.reproduce(reproduce_req("skills/crash@v1", 0)).await {
                    Ok(resp) => {
                        assert_eq!(positions(&resp.into_inner()), reference);
                        ok += 1;
                    }
                    Err(s) => {
                        *failed.entry(format!("{:?}", s.code())).or_default() += 1;
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                }
            }
            (ok, failed)
        }));
    }

    tokio::time::sleep(Duration::from_millis(800)).await;
    pg.kill();
    wait_health(&ra, NOT_SERVING, Duration::from_secs(10)).await;
    wait_health(&rb, NOT_SERVING, Duration::from_secs(10)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    pg.restart();
    wait_health(&ra, SERVING, Duration::from_secs(20)).await;
    wait_health(&rb, SERVING, Duration::from_secs(20)).await;
    tokio::time::sleep(Duration::from_millis(800)).await;
    stop.store(true, Ordering::Relaxed);

    let mut acked = vec![];
    let mut codes: BTreeMap<String, usize> = BTreeMap::new();
    for t in writers {
        let (w, c) = t.await.unwrap();
        acked.extend(w);
        for (k, v) in c {
            *codes.entry(k).or_default() += v;
        }
    }
    let mut reads_ok = 0;
    for t in readers {
        let (ok, failed) = t.await.unwrap();
        reads_ok += ok;
        for (k, v) in failed {
            *codes.entry(format!("reproduce {k}")).or_default() += v;
        }
    }
    println!(
        "fleet crash: {} writes acknowledged, {reads_ok} reproductions, errors {codes:?}",
        acked.len()
    );
    for code in codes.keys() {
        assert!(
            code.ends_with("Aborted") || code.ends_with("Unavailable"),
            "only ABORTED and UNAVAILABLE are expected around a database crash, saw {codes:?}"
        );
    }
    assert!(!acked.is_empty());

    // Nothing acknowledged is lost: every acknowledged revision exists and
    // every acknowledged alias is in the latest revision, through both replicas.
    let mut c = b.clone();
    let head = latest(&mut c, "skills/crash").await;
    for (alias, rev) in &acked {
        assert!(
            head.aliases.contains_key(alias),
            "acknowledged alias {alias} lost"
        );
        assert!(*rev <= head.revision);
        c.get_skill(pb::GetSkillRequest {
            name: "skills/crash".into(),
            revision: *rev,
        })
        .await
        .unwrap_or_else(|s| panic!("acknowledged revision {rev} lost: {s}"));
    }
    // The servers serve again without a restart.
    let again = a
        .reproduce(reproduce_req("skills/crash", 0))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(positions(&again), reference);
    let _ = pg.dir();
    // Dropping the handles stops the servers without waiting for open
    // connections (a graceful shutdown waits for every client to leave).
    drop((ra, rb));
}
