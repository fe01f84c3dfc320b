//! Two server replicas on one database: shared skills, identical answers,
//! pinned revisions, aliases, rollback, and no lost update under contention.
use std::collections::BTreeSet;
use std::time::Duration;

use lfd_proto::v1 as pb;

use super::pg::PgHarness;
use super::*;
use crate::common::{connect, create, latest, train, trained_skill};

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_replicas_share_skills_revisions_and_aliases() {
    let Some(pg) = PgHarness::start() else { return };
    let url = pg.url();
    let (ra, rb) = tokio::join!(replica(&url), replica(&url));
    wait_health(&ra, SERVING, Duration::from_secs(10)).await;
    wait_health(&rb, SERVING, Duration::from_secs(10)).await;
    let (mut a, mut b) = (connect(&ra.url()).await, connect(&rb.url()).await);
    eprintln!("fleet: replicas serving");

    // Trained through A, reproduced identically through A and B.
    let trained = trained_skill(&mut a, "reach", &scene()).await;
    eprintln!("fleet: trained");
    assert!(trained.model.is_some());
    let via_a = a
        .reproduce(reproduce_req("skills/reach", 0))
        .await
        .unwrap()
        .into_inner();
    let via_b = b
        .reproduce(reproduce_req("skills/reach", 0))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(via_a.revision, trained.revision);
    assert_eq!(
        positions(&via_a),
        positions(&via_b),
        "replicas must agree bit for bit"
    );
    assert_eq!(latest(&mut b, "skills/reach").await.model, trained.model);

    // Retrain through B with another K: a new revision; pinning the old one
    // still reproduces the old answer.
    let old_rev = trained.revision;
    eprintln!("fleet: reproduced on both");
    train(&mut b, "skills/reach", 5).await.unwrap();
    let revs = a
        .list_skill_revisions(pb::ListSkillRevisionsRequest {
            name: "skills/reach".into(),
            page_size: 0,
            page_token: String::new(),
        })
        .await
        .unwrap()
        .into_inner()
        .revisions;
    let numbers: Vec<u64> = revs.iter().map(|r| r.revision).collect();
    let newest = numbers[0];
    assert!(newest > old_rev);
    assert_eq!(
        numbers,
        (1..=newest).rev().collect::<Vec<_>>(),
        "newest first, none missing"
    );
    let pinned = b
        .reproduce(reproduce_req("skills/reach", old_rev))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(pinned.revision, old_rev);
    assert_eq!(positions(&pinned), positions(&via_a));

    eprintln!("fleet: retrained");
    // Alias `production` at the old revision, followed through the other replica.
    a.set_skill_alias(pb::SetSkillAliasRequest {
        name: "skills/reach".into(),
        alias: "production".into(),
        revision: old_rev,
        etag: String::new(),
    })
    .await
    .unwrap();
    let prod = b
        .reproduce(reproduce_req("skills/reach@production", 0))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(prod.revision, old_rev);
    assert_eq!(positions(&prod), positions(&via_a));

    // Roll back through B to the old revision: a new latest with the old content.
    let rolled = b
        .rollback_skill(pb::RollbackSkillRequest {
            name: "skills/reach".into(),
            revision: old_rev,
            etag: String::new(),
        })
        .await
        .unwrap()
        .into_inner()
        .skill
        .unwrap();
    assert!(rolled.revision > newest);
    assert_eq!(rolled.model, trained.model);
    assert_eq!(rolled.aliases.get("production"), Some(&old_rev));
    let at_latest = a
        .reproduce(reproduce_req("skills/reach", 0))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(at_latest.revision, rolled.revision);
    assert_eq!(positions(&at_latest), positions(&via_a));

    eprintln!("fleet: rolled back");
    // 16 concurrent writers across both replicas, 3 attempts each, every
    // attempt conditional on the etag it read: each lands as a new revision or
    // is refused with ABORTED, and no acknowledged write is lost.
    let contended = create(&mut a, "contended", 2).await;
    assert_eq!(contended.revision, 1);
    let mut tasks = vec![];
    for w in 0..16 {
        let mut c = if w % 2 == 0 { a.clone() } else { b.clone() };
        tasks.push(tokio::spawn(async move {
            let mut won = vec![];
            let mut aborted = 0;
            for attempt in 0..3 {
                let cur = latest(&mut c, "skills/contended").await;
                let alias = format!("w{w}-{attempt}");
                match c
                    .set_skill_alias(pb::SetSkillAliasRequest {
                        name: "skills/contended".into(),
                        alias: alias.clone(),
                        revision: 1,
                        etag: cur.etag,
                    })
                    .await
                {
                    Ok(r) => won.push((alias, r.into_inner().skill.unwrap().revision)),
                    Err(s) if s.code() == tonic::Code::Aborted => aborted += 1,
                    Err(s) => panic!("unexpected status under contention: {s:?}"),
                }
            }
            (won, aborted)
        }));
    }
    let mut won: Vec<(String, u64)> = vec![];
    let mut aborted = 0;
    for t in tasks {
        let (w, a) = t.await.unwrap();
        won.extend(w);
        aborted += a;
    }
    assert_eq!(won.len() + aborted, 48);
    assert!(!won.is_empty());
    let revs: BTreeSet<u64> = won.iter().map(|(_, r)| *r).collect();
    assert_eq!(
        revs.len(),
        won.len(),
        "two acknowledged writes share a revision"
    );
    let all = a
        .list_skill_revisions(pb::ListSkillRevisionsRequest {
            name: "skills/contended".into(),
            page_size: 1000,
            page_token: String::new(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        all.revisions.len(),
        won.len() + 1,
        "revisions == successful writes + 1"
    );
    let head = latest(&mut b, "skills/contended").await;
    let aliases: BTreeSet<&String> = head.aliases.keys().collect();
    let expected: BTreeSet<&String> = won.iter().map(|(a, _)| a).collect();
    assert_eq!(
        aliases, expected,
        "every acknowledged write is visible in the latest revision"
    );
    println!(
        "fleet: 16 writers x 3 attempts: {} landed, {aborted} ABORTED, {} revisions",
        won.len(),
        all.revisions.len()
    );
    // Dropping the handles stops the servers without waiting for open
    // connections (a graceful shutdown waits for every client to leave).
    drop((ra, rb));
}
