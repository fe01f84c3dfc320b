//! Fleet end-to-end tests (issue 7): a real PostgreSQL started from the
//! system's packages, the PostgreSQL store's semantics, two server replicas on
//! one database (shared skills, no lost update under contention, revisions,
//! rollback, aliases), and a database crash and restart mid-load.
//!
//! Every test prints `skipped: postgres not installed` and passes only when
//! the PostgreSQL server binaries (initdb, pg_ctl) are missing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use lfd_proto::v1 as pb;
use lfd_proto::v1::skill_service_client::SkillServiceClient;
use lfd_store::postgres::PostgresStore;
use lfd_store::{SkillRecord, SkillStore, StoreError, StoredDemonstration};
use tonic::transport::Channel;

// ---------------------------------------------------------------------------
// PgHarness: a throw-away PostgreSQL cluster on a free loopback port.
// ---------------------------------------------------------------------------

/// A PostgreSQL cluster in a temporary directory, run as the `postgres` user
/// when the tests run as root (initdb refuses root). Stopped on drop.
pub struct PgHarness {
    bin: PathBuf,
    dir: tempfile::TempDir,
    port: u16,
    as_postgres: bool,
}

fn pg_bin_dir() -> Option<PathBuf> {
    if let Ok(d) = std::env::var("LFD_PG_BIN") {
        let d = PathBuf::from(d);
        return d.join("initdb").exists().then_some(d);
    }
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let v: u32 = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").exists().then_some((v, bin))
        })
        .collect();
    found.sort();
    found.pop().map(|(_, b)| b)
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

impl PgHarness {
    /// initdb + start, or None (with the skip line printed) when PostgreSQL
    /// is not installed.
    pub fn start() -> Option<Self> {
        let Some(bin) = pg_bin_dir() else {
            println!("skipped: postgres not installed");
            return None;
        };
        let as_postgres = is_root();
        let dir = tempfile::Builder::new()
            .prefix("lfd-pg-")
            .tempdir()
            .unwrap();
        if as_postgres {
            let st = Command::new("chown")
                .args(["postgres:", dir.path().to_str().unwrap()])
                .status()
                .unwrap();
            assert!(
                st.success(),
                "chown of the PostgreSQL test directory failed"
            );
        }
        let h = Self {
            bin,
            dir,
            port: free_port(),
            as_postgres,
        };
        let data = h.data();
        h.run(
            "initdb",
            &[
                "-D",
                data.to_str().unwrap(),
                "-A",
                "trust",
                "-U",
                "postgres",
                "-E",
                "UTF8",
                "--locale=C",
                "--no-sync",
            ],
        );
        h.start_server();
        Some(h)
    }

    fn data(&self) -> PathBuf {
        self.dir.path().join("data")
    }

    fn run(&self, tool: &str, args: &[&str]) -> std::process::Output {
        let exe = self.bin.join(tool);
        let mut cmd = if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&exe);
            c
        } else {
            Command::new(&exe)
        };
        cmd.args(args).current_dir(self.dir.path());
        let out = cmd
            .output()
            .unwrap_or_else(|e| panic!("cannot run {tool}: {e}"));
        if !out.status.success() {
            let log = std::fs::read_to_string(self.dir.path().join("log")).unwrap_or_default();
            panic!(
                "{tool} {args:?} failed: {}\n{}\nserver log:\n{log}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        out
    }

    fn start_server(&self) {
        let opts = format!(
            "-c listen_addresses=127.0.0.1 -p {} -c unix_socket_directories={} -c max_connections=100",
            self.port,
            self.dir.path().display()
        );
        let data = self.data();
        let log = self.dir.path().join("log");
        self.run(
            "pg_ctl",
            &[
                "-D",
                data.to_str().unwrap(),
                "-l",
                log.to_str().unwrap(),
                "-o",
                &opts,
                "-w",
                "-t",
                "60",
                "start",
            ],
        );
    }

    /// Kills the server the hard way (`pg_ctl stop -m immediate`: no
    /// checkpoint, crash recovery on the next start).
    pub fn kill(&self) {
        let data = self.data();
        self.run(
            "pg_ctl",
            &[
                "-D",
                data.to_str().unwrap(),
                "-m",
                "immediate",
                "-w",
                "stop",
            ],
        );
    }

    /// Starts the server again on the same port.
    pub fn restart(&self) {
        self.start_server();
    }

    /// `postgres://postgres@127.0.0.1:PORT/postgres`.
    pub fn url(&self) -> String {
        format!("postgres://postgres@127.0.0.1:{}/postgres", self.port)
    }

    /// Directory of the cluster (data, log).
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }
}

impl Drop for PgHarness {
    fn drop(&mut self) {
        let data = self.data();
        let exe = self.bin.join("pg_ctl");
        let mut cmd = if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&exe);
            c
        } else {
            Command::new(&exe)
        };
        let _ = cmd
            .args([
                "-D",
                data.to_str().unwrap(),
                "-m",
                "immediate",
                "-w",
                "stop",
            ])
            .output();
    }
}

// ---------------------------------------------------------------------------
// Store-level semantics of the PostgreSQL backend.
// ---------------------------------------------------------------------------

fn record(id: &str) -> SkillRecord {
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

// ---------------------------------------------------------------------------
// Two server replicas on one database.
// ---------------------------------------------------------------------------

async fn replica(url: &str) -> lfd_service::ServerHandle {
    let store = lfd_service::open_store(url).await.unwrap();
    let config = lfd_service::ServerConfig {
        health_interval: Duration::from_millis(100),
        ..lfd_service::ServerConfig::ephemeral()
    };
    lfd_service::spawn(config, store).await.unwrap()
}

async fn client(h: &lfd_service::ServerHandle) -> SkillServiceClient<Channel> {
    let ch = tonic::transport::Endpoint::from_shared(h.url())
        .unwrap()
        .connect()
        .await
        .unwrap();
    SkillServiceClient::new(ch).max_decoding_message_size(64 << 20)
}

async fn health(h: &lfd_service::ServerHandle) -> Option<i32> {
    use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
    let ch = tonic::transport::Endpoint::from_shared(h.url())
        .ok()?
        .connect()
        .await
        .ok()?;
    HealthClient::new(ch)
        .check(HealthCheckRequest {
            service: String::new(),
        })
        .await
        .ok()
        .map(|r| r.into_inner().status)
}

const SERVING: i32 = tonic_health::pb::health_check_response::ServingStatus::Serving as i32;
const NOT_SERVING: i32 = tonic_health::pb::health_check_response::ServingStatus::NotServing as i32;

async fn wait_health(h: &lfd_service::ServerHandle, want: i32, within: Duration) {
    let t0 = Instant::now();
    loop {
        if health(h).await == Some(want) {
            return;
        }
        assert!(
            t0.elapsed() < within,
            "health did not become {want} within {within:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn demo_requests(skill: &str) -> Vec<pb::UploadDemonstrationsRequest> {
    (0..4)
        .map(|k| {
            let samples = (0..60)
                .map(|i| {
                    let s = i as f64 / 59.0;
                    pb::Sample {
                        t: s * 2.0,
                        values: vec![
                            0.3 * s,
                            0.05 * (std::f64::consts::PI * s).sin() + 0.002 * k as f64,
                        ],
                    }
                })
                .collect();
            pb::UploadDemonstrationsRequest {
                skill: if k == 0 {
                    skill.to_string()
                } else {
                    String::new()
                },
                etag: String::new(),
                replace: false,
                chunk: Some(pb::DemonstrationChunk {
                    demonstration_id: format!("demo-{k}"),
                    space: pb::SampleSpace::Task as i32,
                    joint_names: vec![],
                    samples,
                }),
            }
        })
        .collect()
}

/// Creates, uploads and trains `skills/{id}` through `c`; returns the trained skill.
async fn train_skill(c: &mut SkillServiceClient<Channel>, id: &str) -> pb::Skill {
    c.create_skill(pb::CreateSkillRequest {
        skill_id: id.to_string(),
        skill: Some(pb::Skill {
            dimension: 2,
            ..Default::default()
        }),
    })
    .await
    .unwrap();
    let name = format!("skills/{id}");
    eprintln!("fleet: created {id}");
    c.upload_demonstrations(tokio_stream::iter(demo_requests(&name)))
        .await
        .unwrap();
    eprintln!("fleet: uploaded {id}");
    let mut stream = c
        .train_skill(pb::TrainSkillRequest {
            name: name.clone(),
            etag: String::new(),
            config: Some(pb::TrainingConfig {
                components: Some(pb::training_config::Components::FixedComponents(3)),
                seed: 7,
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner();
    let mut last = None;
    while let Some(ev) = stream.message().await.unwrap() {
        if let Some(pb::train_skill_response::Event::Skill(s)) = ev.event {
            // The skill is the last message (the stream may stay open a moment).
            last = Some(s);
            break;
        }
    }
    last.expect("training ends with the trained skill")
}

fn reproduce_req(name: &str, revision: u64) -> pb::ReproduceRequest {
    pb::ReproduceRequest {
        name: name.to_string(),
        revision,
        steps: 60,
        obstacles: vec![pb::Obstacle {
            id: "o1".into(),
            shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
                center: vec![0.15, 0.05],
                radius: 0.01,
            })),
        }],
        ..Default::default()
    }
}

fn positions(r: &pb::ReproduceResponse) -> Vec<Vec<f64>> {
    r.trajectory.iter().map(|w| w.position.clone()).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_replicas_share_skills_revisions_and_aliases() {
    let Some(pg) = PgHarness::start() else { return };
    let url = pg.url();
    let (ra, rb) = tokio::join!(replica(&url), replica(&url));
    wait_health(&ra, SERVING, Duration::from_secs(10)).await;
    wait_health(&rb, SERVING, Duration::from_secs(10)).await;
    let (mut a, mut b) = (client(&ra).await, client(&rb).await);
    eprintln!("fleet: replicas serving");

    // Trained through A, reproduced identically through A and B.
    let trained = train_skill(&mut a, "reach").await;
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
    assert_eq!(
        b.get_skill(pb::GetSkillRequest {
            name: "skills/reach".into(),
            revision: 0
        })
        .await
        .unwrap()
        .into_inner()
        .skill
        .unwrap()
        .model,
        trained.model
    );

    // Retrain through B with another K: a new revision; pinning the old one
    // still reproduces the old answer.
    let old_rev = trained.revision;
    eprintln!("fleet: reproduced on both");
    let mut stream = b
        .train_skill(pb::TrainSkillRequest {
            name: "skills/reach".into(),
            etag: String::new(),
            config: Some(pb::TrainingConfig {
                components: Some(pb::training_config::Components::FixedComponents(5)),
                seed: 7,
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner();
    while let Some(ev) = stream.message().await.unwrap() {
        if matches!(ev.event, Some(pb::train_skill_response::Event::Skill(_))) {
            break;
        }
    }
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
    let latest = a
        .reproduce(reproduce_req("skills/reach", 0))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(latest.revision, rolled.revision);
    assert_eq!(positions(&latest), positions(&via_a));

    eprintln!("fleet: rolled back");
    // 16 concurrent writers across both replicas, 3 attempts each, every
    // attempt conditional on the etag it read: each lands as a new revision or
    // is refused with ABORTED, and no acknowledged write is lost.
    let contended = a
        .create_skill(pb::CreateSkillRequest {
            skill_id: "contended".into(),
            skill: Some(pb::Skill {
                dimension: 2,
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner()
        .skill
        .unwrap();
    assert_eq!(contended.revision, 1);
    let mut tasks = vec![];
    for w in 0..16 {
        let mut c = if w % 2 == 0 { a.clone() } else { b.clone() };
        tasks.push(tokio::spawn(async move {
            let mut won = vec![];
            let mut aborted = 0;
            for attempt in 0..3 {
                let cur = crate::common::latest(&mut c, "skills/contended").await;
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
    let head = crate::common::latest(&mut b, "skills/contended").await;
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

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn database_crash_mid_load_loses_nothing_and_replicas_recover() {
    let Some(pg) = PgHarness::start() else { return };
    let url = pg.url();
    let (ra, rb) = tokio::join!(replica(&url), replica(&url));
    wait_health(&ra, SERVING, Duration::from_secs(10)).await;
    wait_health(&rb, SERVING, Duration::from_secs(10)).await;
    let (mut a, b) = (client(&ra).await, client(&rb).await);
    train_skill(&mut a, "crash").await;
    let reference = positions(
        &a.reproduce(reproduce_req("skills/crash", 0))
            .await
            .unwrap()
            .into_inner(),
    );

    // The readers follow an alias; create it before the load starts.
    let rev = crate::common::latest(&mut a, "skills/crash").await.revision;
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
    let head = crate::common::latest(&mut c, "skills/crash").await;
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

// ---------------------------------------------------------------------------
// Authentication: every RPC, over real gRPC.
// ---------------------------------------------------------------------------

type AuthClient = SkillServiceClient<
    tonic::service::interceptor::InterceptedService<
        Channel,
        Box<dyn FnMut(tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> + Send>,
    >,
>;

async fn auth_client(url: &str, token: Option<&str>) -> AuthClient {
    let ch = tonic::transport::Endpoint::from_shared(url.to_string())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let header = token.map(|t| {
        format!("Bearer {t}")
            .parse::<tonic::metadata::MetadataValue<_>>()
            .unwrap()
    });
    let f: Box<dyn FnMut(tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> + Send> =
        Box::new(move |mut r: tonic::Request<()>| {
            if let Some(h) = &header {
                r.metadata_mut().insert("authorization", h.clone());
            }
            Ok(r)
        });
    SkillServiceClient::with_interceptor(ch, f)
}

fn code<T>(r: Result<T, tonic::Status>) -> tonic::Code {
    r.map(|_| tonic::Code::Ok).unwrap_or_else(|s| s.code())
}

/// Calls every RPC of `lfd.v1.SkillService` once; returns (method, scope needed, code).
async fn call_every_rpc(c: &mut AuthClient) -> Vec<(&'static str, &'static str, tonic::Code)> {
    let n = || "skills/auth-x".to_string();
    vec![
        (
            "GetSkill",
            "read",
            code(
                c.get_skill(pb::GetSkillRequest {
                    name: n(),
                    revision: 0,
                })
                .await,
            ),
        ),
        (
            "ListSkills",
            "read",
            code(c.list_skills(pb::ListSkillsRequest::default()).await),
        ),
        (
            "Reproduce",
            "read",
            code(c.reproduce(reproduce_req(&n(), 0)).await),
        ),
        (
            "ListSkillRevisions",
            "read",
            code(
                c.list_skill_revisions(pb::ListSkillRevisionsRequest {
                    name: n(),
                    ..Default::default()
                })
                .await,
            ),
        ),
        (
            "CreateSkill",
            "write",
            code(
                c.create_skill(pb::CreateSkillRequest {
                    skill_id: "auth-y".into(),
                    skill: Some(pb::Skill {
                        dimension: 2,
                        ..Default::default()
                    }),
                })
                .await,
            ),
        ),
        (
            "UploadDemonstrations",
            "write",
            code(
                c.upload_demonstrations(tokio_stream::iter(demo_requests(&n())))
                    .await,
            ),
        ),
        (
            "TrainSkill",
            "write",
            code(
                c.train_skill(pb::TrainSkillRequest {
                    name: n(),
                    ..Default::default()
                })
                .await,
            ),
        ),
        (
            "RollbackSkill",
            "write",
            code(
                c.rollback_skill(pb::RollbackSkillRequest {
                    name: n(),
                    revision: 1,
                    etag: String::new(),
                })
                .await,
            ),
        ),
        (
            "DeleteSkill",
            "admin",
            code(
                c.delete_skill(pb::DeleteSkillRequest {
                    name: "skills/auth-gone".into(),
                    etag: String::new(),
                })
                .await,
            ),
        ),
        (
            "SetSkillAlias",
            "admin",
            code(
                c.set_skill_alias(pb::SetSkillAliasRequest {
                    name: n(),
                    alias: "production".into(),
                    revision: 1,
                    etag: String::new(),
                })
                .await,
            ),
        ),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auth_scopes_are_enforced_on_every_rpc() {
    let dir = tempfile::tempdir().unwrap();
    let store = lfd_service::open_store(dir.path().join("s.redb").to_str().unwrap())
        .await
        .unwrap();
    let tokens = format!(
        "reader:read:sha256:{}\nwriter:write:wtok\nroot:admin:atok\n",
        lfd_service::auth::token_sha256_hex("rtok")
    );
    let auth = lfd_service::auth::AuthConfig::parse(&tokens, "test", false).unwrap();
    let config = lfd_service::ServerConfig {
        auth: Some(Arc::new(auth)),
        ..lfd_service::ServerConfig::ephemeral()
    };
    let h = lfd_service::spawn(config, store).await.unwrap();
    let url = h.url();
    // Set up a skill (admin) so that allowed calls reach the handlers.
    let mut root = auth_client(&url, Some("atok")).await;
    root.create_skill(pb::CreateSkillRequest {
        skill_id: "auth-x".into(),
        skill: Some(pb::Skill {
            dimension: 2,
            ..Default::default()
        }),
    })
    .await
    .unwrap();
    let rank = |s: &str| {
        ["read", "write", "admin"]
            .iter()
            .position(|x| *x == s)
            .unwrap()
    };
    for (token, have) in [
        (None, ""),
        (Some("bogus"), ""),
        (Some("rtok"), "read"),
        (Some("wtok"), "write"),
        (Some("atok"), "admin"),
    ] {
        let mut c = auth_client(&url, token).await;
        let results = call_every_rpc(&mut c).await;
        assert_eq!(results.len(), 10);
        for (method, need, got) in results {
            let expected_refusal = if have.is_empty() {
                Some(tonic::Code::Unauthenticated)
            } else if rank(have) < rank(need) {
                Some(tonic::Code::PermissionDenied)
            } else {
                None
            };
            match expected_refusal {
                Some(want) => assert_eq!(got, want, "{method} with token {token:?}"),
                None => assert!(
                    got != tonic::Code::Unauthenticated && got != tonic::Code::PermissionDenied,
                    "{method} with token {token:?} must be allowed, got {got:?}"
                ),
            }
        }
    }
    // Health and reflection stay open.
    assert_eq!(health(&h).await, Some(SERVING));
    drop(h);
}

// ---------------------------------------------------------------------------
// Bench (ignored): Reproduce throughput, one replica vs two on one database.
// `cargo test -p lfd-e2e --release fleet::bench -- --ignored --nocapture`
// ---------------------------------------------------------------------------

async fn reproduce_load(
    clients: Vec<SkillServiceClient<Channel>>,
    dur: Duration,
) -> (usize, f64, f64, f64) {
    let t0 = Instant::now();
    let mut tasks = vec![];
    for mut c in clients {
        tasks.push(tokio::spawn(async move {
            let mut lat = vec![];
            while t0.elapsed() < dur {
                let s = Instant::now();
                c.reproduce(reproduce_req("skills/bench", 0)).await.unwrap();
                lat.push(s.elapsed().as_secs_f64());
            }
            lat
        }));
    }
    let mut lat = vec![];
    for t in tasks {
        lat.extend(t.await.unwrap());
    }
    let wall = t0.elapsed().as_secs_f64();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| lat[((lat.len() as f64 - 1.0) * p).round() as usize];
    (lat.len(), lat.len() as f64 / wall, q(0.5), q(0.99))
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "benchmark; run with --ignored --nocapture"]
async fn bench_reproduce_one_vs_two_replicas() {
    let Some(pg) = PgHarness::start() else { return };
    let url = pg.url();
    let (ra, rb) = tokio::join!(replica(&url), replica(&url));
    let mut a = client(&ra).await;
    train_skill(&mut a, "bench").await;
    let n = 8;
    let dur = Duration::from_secs(3);
    // warm both caches
    client(&rb)
        .await
        .reproduce(reproduce_req("skills/bench", 0))
        .await
        .unwrap();
    let mut one = vec![];
    for _ in 0..n {
        one.push(client(&ra).await);
    }
    let r1 = reproduce_load(one, dur).await;
    let mut two = vec![];
    for i in 0..n {
        two.push(if i % 2 == 0 {
            client(&ra).await
        } else {
            client(&rb).await
        });
    }
    let r2 = reproduce_load(two, dur).await;
    println!(
        "bench one replica : {} calls, {:.0}/s, p50 {:.2} ms, p99 {:.2} ms",
        r1.0,
        r1.1,
        r1.2 * 1e3,
        r1.3 * 1e3
    );
    println!(
        "bench two replicas: {} calls, {:.0}/s, p50 {:.2} ms, p99 {:.2} ms",
        r2.0,
        r2.1,
        r2.2 * 1e3,
        r2.3 * 1e3
    );
    drop((ra, rb));
}

// ---------------------------------------------------------------------------
// TLS and mutual TLS, with certificates made at test time.
// ---------------------------------------------------------------------------

struct TestPki {
    ca: String,
    server: (String, String),
    client: (String, String),
}

fn test_pki() -> TestPki {
    use rcgen::{
        BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose,
        IsCa, KeyPair,
    };
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(DnType::CommonName, "lfd test CA");
    let ca = CertifiedIssuer::self_signed(ca_params, KeyPair::generate().unwrap()).unwrap();
    let leaf = |names: Vec<String>, eku: ExtendedKeyUsagePurpose| {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(names).unwrap();
        p.extended_key_usages = vec![eku];
        let cert = p.signed_by(&key, &ca).unwrap();
        (cert.pem(), key.serialize_pem())
    };
    TestPki {
        server: leaf(
            vec!["localhost".into(), "127.0.0.1".into()],
            ExtendedKeyUsagePurpose::ServerAuth,
        ),
        client: leaf(vec!["robot-1".into()], ExtendedKeyUsagePurpose::ClientAuth),
        ca: ca.pem(),
    }
}

async fn tls_list(
    addr: std::net::SocketAddr,
    ca: &str,
    identity: Option<&(String, String)>,
) -> Result<(), String> {
    use tonic::transport::{Certificate, ClientTlsConfig, Identity};
    let mut tls = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(ca))
        .domain_name("localhost");
    if let Some((c, k)) = identity {
        tls = tls.identity(Identity::from_pem(c, k));
    }
    let ch = tonic::transport::Endpoint::from_shared(format!("https://{addr}"))
        .unwrap()
        .tls_config(tls)
        .map_err(|e| e.to_string())?
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .map_err(|e| format!("connect: {e:?}"))?;
    SkillServiceClient::new(ch)
        .list_skills(pb::ListSkillsRequest::default())
        .await
        .map(|_| ())
        .map_err(|s| format!("rpc: {s:?}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_serves_and_mtls_rejects_clients_without_a_certificate() {
    let dir = tempfile::tempdir().unwrap();
    let pki = test_pki();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let files = lfd_service::tls::TlsFiles {
        cert: write("server.pem", &pki.server.0),
        key: write("server.key", &pki.server.1),
        client_ca: None,
    };
    let open = |n: &str| {
        let p = dir.path().join(n);
        async move { lfd_service::open_store(p.to_str().unwrap()).await.unwrap() }
    };
    // TLS only.
    let tls_only = lfd_service::spawn(
        lfd_service::ServerConfig {
            tls: Some(files.clone()),
            ..lfd_service::ServerConfig::ephemeral()
        },
        open("a.redb").await,
    )
    .await
    .unwrap();
    tls_list(tls_only.addr(), &pki.ca, None).await.unwrap();
    // A plaintext client cannot talk to a TLS server.
    let plain = async {
        let ch = tonic::transport::Endpoint::from_shared(tls_only.url())
            .unwrap()
            .connect()
            .await
            .map_err(|e| e.to_string())?;
        SkillServiceClient::new(ch)
            .list_skills(pb::ListSkillsRequest::default())
            .await
            .map_err(|e| e.to_string())
    };
    assert!(
        tokio::time::timeout(Duration::from_secs(10), plain)
            .await
            .map(|r| r.is_err())
            .unwrap_or(true)
    );

    // Mutual TLS: a client certificate from the CA is required.
    let mtls = lfd_service::spawn(
        lfd_service::ServerConfig {
            tls: Some(lfd_service::tls::TlsFiles {
                client_ca: Some(write("ca.pem", &pki.ca)),
                ..files
            }),
            ..lfd_service::ServerConfig::ephemeral()
        },
        open("b.redb").await,
    )
    .await
    .unwrap();
    let refused = tls_list(mtls.addr(), &pki.ca, None).await;
    assert!(
        refused.is_err(),
        "mTLS server accepted a client without a certificate"
    );
    tls_list(mtls.addr(), &pki.ca, Some(&pki.client))
        .await
        .unwrap();
    drop((tls_only, mtls));
}
