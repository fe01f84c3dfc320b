//! End-to-end tests of the gRPC service over real loopback connections: the
//! whole flow, bad inputs (right code, nothing stored changed), etags, limits,
//! pagination, concurrency, health and reflection in-process; restart
//! persistence, `kill -9` and SIGTERM against the real `lfd-server` binary.
use std::time::Duration;

use lfd_proto::v1 as pb;
use tonic::Code;

use crate::common::*;

fn rows(d: &[Vec<f64>]) -> Vec<Vec<f64>> {
    d.to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn whole_flow_create_upload_train_reproduce_revisions() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");

    let s = create(&mut c, "sweep", 2).await;
    assert_eq!((s.name.as_str(), s.revision), ("skills/sweep", 1));
    assert_eq!(s.state, pb::SkillState::Empty as i32);

    let up = upload(&mut c, "skills/sweep", &s.etag, &sc.demos)
        .await
        .unwrap();
    let total: usize = sc.demos.iter().map(Vec::len).sum();
    assert_eq!(up.samples_received as usize, total);
    assert_eq!(up.demonstrations_received as usize, sc.demos.len());
    let s2 = up.skill.unwrap();
    assert_eq!(
        (s2.revision, s2.state),
        (2, pb::SkillState::Untrained as i32)
    );
    assert_eq!(s2.demonstrations.len(), sc.demos.len());

    // Untrained: reproduce is a precondition failure.
    let e = c
        .reproduce(reproduce_request("sweep", &sc))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");

    let (progress, trained) = train(&mut c, "sweep", sc.components).await.unwrap();
    assert!(progress > 0, "training streamed no progress");
    assert_eq!(
        (trained.revision, trained.state),
        (3, pb::SkillState::Trained as i32)
    );
    let m = trained.model.clone().unwrap();
    assert_eq!(m.components.len(), sc.components as usize);
    let wsum: f64 = m.components.iter().map(|c| c.weight).sum();
    assert!((wsum - 1.0).abs() < 1e-6, "weights sum to {wsum}");
    for comp in &m.components {
        assert_eq!(comp.mean.len(), 3);
        assert_eq!(comp.covariance.len(), 9);
        // Row-major and symmetric.
        assert!((comp.covariance[1] - comp.covariance[3]).abs() < 1e-12);
    }
    assert_eq!(
        trained.training_report.as_ref().unwrap().components,
        sc.components
    );

    // GetSkill returns the same parameters.
    let got = latest(&mut c, "sweep").await;
    assert_eq!(got.model, trained.model);
    assert_eq!(got.etag, trained.etag);

    let r = c
        .reproduce(reproduce_request("skills/sweep", &sc))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.trajectory.len(), sc.steps as usize);
    assert_eq!(r.reference.len(), sc.steps as usize);
    assert_eq!(r.revision, 3);
    let v = r.verification.unwrap();
    assert!(v.min_clearance.is_finite());
    assert_eq!(v.clearances.len(), sc.obstacles.len());
    assert!(r.timing.unwrap().reproduce_s >= 0.0);

    // Alias and rollback: `production` at revision 3, then re-upload (rev 5
    // untrained after the alias's rev 4), the alias still reproduces.
    let a = c
        .set_skill_alias(pb::SetSkillAliasRequest {
            name: "skills/sweep".into(),
            alias: "production".into(),
            revision: 3,
            etag: trained.etag.clone(),
        })
        .await
        .unwrap()
        .into_inner()
        .skill
        .unwrap();
    assert_eq!(
        (a.revision, a.aliases.get("production").copied()),
        (4, Some(3))
    );
    upload(
        &mut c,
        "sweep",
        "",
        &sc.demos[..1].iter().map(|d| rows(d)).collect::<Vec<_>>(),
    )
    .await
    .map(|_| ())
    .expect_err("same demonstration ids again must be refused");
    let mut msgs = upload_messages("sweep", &a.etag, &sc.demos[..1], 500);
    msgs[0].replace = true;
    let rep = c
        .upload_demonstrations(futures::stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(rep.skill.as_ref().unwrap().revision, 5);
    assert_eq!(
        rep.skill.as_ref().unwrap().state,
        pb::SkillState::Untrained as i32
    );
    let e = c
        .reproduce(reproduce_request("sweep", &sc))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    let via_alias = c
        .reproduce(reproduce_request("skills/sweep@production", &sc))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(via_alias.revision, 3);
    assert_eq!(
        via_alias.trajectory, r.trajectory,
        "same revision, same answer"
    );
    let old = latest(&mut c, "sweep@production").await;
    assert_eq!(old.revision, 3);

    let revs = c
        .list_skill_revisions(pb::ListSkillRevisionsRequest {
            name: "sweep".into(),
            page_size: 2,
            page_token: String::new(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        revs.revisions
            .iter()
            .map(|s| s.revision)
            .collect::<Vec<_>>(),
        vec![5, 4]
    );
    assert!(!revs.next_page_token.is_empty());

    let rb = c
        .rollback_skill(pb::RollbackSkillRequest {
            name: "sweep".into(),
            revision: 3,
            etag: String::new(),
        })
        .await
        .unwrap()
        .into_inner()
        .skill
        .unwrap();
    assert_eq!((rb.revision, rb.state), (6, pb::SkillState::Trained as i32));
    assert_eq!(rb.aliases.get("production"), Some(&3));
    let r6 = c
        .reproduce(reproduce_request("sweep", &sc))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((r6.revision, &r6.trajectory), (6, &r.trajectory));

    c.delete_skill(pb::DeleteSkillRequest {
        name: "skills/sweep".into(),
        etag: rb.etag,
    })
    .await
    .unwrap();
    let e = c
        .get_skill(pb::GetSkillRequest {
            name: "sweep".into(),
            revision: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = c
        .reproduce(reproduce_request("sweep", &sc))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    srv.handle.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_d_skill_trains_and_reproduces() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-3d-0.json");
    let s = trained_skill(&mut c, "sweep-3d", &sc).await;
    assert_eq!(s.model.unwrap().components[0].covariance.len(), 16);
    let r = c
        .reproduce(reproduce_request("sweep-3d", &sc))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.trajectory.len(), sc.steps as usize);
    assert_eq!(r.trajectory[0].position.len(), 3);
}

/// Every bad input is refused with the right code and leaves the store as it was.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_inputs_are_refused_and_change_nothing() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");

    // Before anything is uploaded.
    let empty = create(&mut c, "empty", 2).await;
    let e = train(&mut c, "empty", 3).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    let e = c
        .reproduce(reproduce_request("empty", &sc))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert_eq!(version(&mut c, "empty").await, (1, empty.etag.clone()));

    let s = trained_skill(&mut c, "sk", &sc).await;
    let before = version(&mut c, "sk").await;
    assert_eq!(before.1, s.etag);

    let expect = |r: Result<(), tonic::Status>, code: Code, needle: &str| {
        let e = r.expect_err("must be refused");
        assert_eq!(e.code(), code, "{e:?}");
        assert!(
            e.message().to_lowercase().contains(needle),
            "message {:?} should mention {needle:?}",
            e.message()
        );
    };

    // Create: duplicate, bad id, bad dimension.
    let dup = c
        .create_skill(pb::CreateSkillRequest {
            skill_id: "sk".into(),
            skill: Some(pb::Skill {
                dimension: 2,
                ..Default::default()
            }),
        })
        .await
        .map(|_| ());
    expect(dup, Code::AlreadyExists, "exists");
    for (id, dim, needle) in [
        ("Bad Name", 2, "skill id"),
        ("ok-id", 4, "dimension"),
        ("", 2, "empty"),
    ] {
        let r = c
            .create_skill(pb::CreateSkillRequest {
                skill_id: id.into(),
                skill: Some(pb::Skill {
                    dimension: dim,
                    ..Default::default()
                }),
            })
            .await
            .map(|_| ());
        expect(r, Code::InvalidArgument, needle);
    }
    // Unknown skill.
    let r = c
        .get_skill(pb::GetSkillRequest {
            name: "skills/nope".into(),
            revision: 0,
        })
        .await
        .map(|_| ());
    expect(r, Code::NotFound, "nope");
    let r = c
        .get_skill(pb::GetSkillRequest {
            name: "sk".into(),
            revision: 99,
        })
        .await
        .map(|_| ());
    expect(r, Code::NotFound, "revision 99");
    let r = c
        .get_skill(pb::GetSkillRequest {
            name: "sk@missing".into(),
            revision: 0,
        })
        .await
        .map(|_| ());
    expect(r, Code::NotFound, "alias");

    // Uploads with bad samples: NaN, infinity, time backwards, mixed dimensions, too short.
    let good = sc.demos[0].clone();
    let mut nan = good.clone();
    nan[10][1] = f64::NAN;
    let mut inf = good.clone();
    inf[3][2] = f64::INFINITY;
    let mut back = good.clone();
    back[20][0] = back[19][0] - 0.001;
    let mut mixed = good.clone();
    mixed[5].push(0.1);
    let short = good[..2].to_vec();
    for (demo, needle) in [
        (nan, "nan"),
        (inf, "inf"),
        (back, "strictly increase"),
        (mixed, "2-d"),
        (short, "at least"),
    ] {
        let r = upload(&mut c, "empty", "", &[good.clone(), demo])
            .await
            .map(|_| ());
        expect(r, Code::InvalidArgument, needle);
    }
    // Joint space without a robot binding.
    let joint = pb::UploadDemonstrationsRequest {
        skill: "sk".into(),
        chunk: Some(pb::DemonstrationChunk {
            demonstration_id: "j".into(),
            space: pb::SampleSpace::Joint as i32,
            joint_names: (0..7).map(|i| format!("right_j{i}")).collect(),
            samples: (0..5)
                .map(|i| pb::Sample {
                    t: i as f64,
                    values: vec![0.0; 7],
                })
                .collect(),
        }),
        ..Default::default()
    };
    let r = c
        .upload_demonstrations(futures::stream::iter(vec![joint]))
        .await
        .map(|_| ());
    expect(r, Code::FailedPrecondition, "robot");
    // Stale etag on every kind of write.
    let stale = empty.etag.clone();
    let r = upload(&mut c, "sk", &stale, &sc.demos).await.map(|_| ());
    expect(r, Code::Aborted, "etag");
    let r = c
        .train_skill(pb::TrainSkillRequest {
            name: "sk".into(),
            etag: stale.clone(),
            config: None,
        })
        .await
        .map(|_| ());
    expect(r, Code::Aborted, "etag");
    let r = c
        .delete_skill(pb::DeleteSkillRequest {
            name: "sk".into(),
            etag: stale.clone(),
        })
        .await
        .map(|_| ());
    expect(r, Code::Aborted, "etag");
    let r = c
        .set_skill_alias(pb::SetSkillAliasRequest {
            name: "sk".into(),
            alias: "prod".into(),
            revision: 1,
            etag: stale.clone(),
        })
        .await
        .map(|_| ());
    expect(r, Code::Aborted, "etag");
    let r = c
        .rollback_skill(pb::RollbackSkillRequest {
            name: "sk".into(),
            revision: 1,
            etag: stale,
        })
        .await
        .map(|_| ());
    expect(r, Code::Aborted, "etag");
    // Training: K larger than the data allows, bad options.
    let r = train(&mut c, "sk", 5000).await.map(|_| ());
    expect(r, Code::InvalidArgument, "components");
    let r = train(&mut c, "sk", -1).await.map(|_| ());
    expect(r, Code::InvalidArgument, "fixed_components");

    // Reproduce: steps, obstacle count, malformed obstacles, start of the wrong size.
    let mut rq = reproduce_request("sk", &sc);
    rq.steps = 1;
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "steps",
    );
    rq.steps = 10_001;
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "steps",
    );
    let mut rq = reproduce_request("sk", &sc);
    let disc = |i: usize, r: f64| pb::Obstacle {
        id: format!("o{i}"),
        height: None,
        shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
            center: vec![1.0, 1.0],
            radius: r,
        })),
    };
    rq.obstacles = (0..257).map(|i| disc(i, 0.01)).collect();
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "256",
    );
    rq.obstacles = vec![disc(0, -0.1)];
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "radius",
    );
    rq.obstacles = vec![pb::Obstacle {
        id: "b".into(),
        height: None,
        shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
            center: vec![1.0],
            radius: 0.1,
        })),
    }];
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "center",
    );
    rq.obstacles = vec![pb::Obstacle {
        id: "none".into(),
        height: None,
        shape: None,
    }];
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "shape",
    );
    rq.obstacles = vec![disc(0, 0.01), disc(0, 0.02)];
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "twice",
    );
    let mut rq = reproduce_request("sk", &sc);
    rq.start = vec![0.0, 0.0, 0.0];
    expect(
        c.reproduce(rq.clone()).await.map(|_| ()),
        Code::InvalidArgument,
        "start",
    );
    let mut rq = reproduce_request("sk", &sc);
    rq.tool_radius = Some(f64::NAN);
    expect(
        c.reproduce(rq).await.map(|_| ()),
        Code::InvalidArgument,
        "tool_radius",
    );
    // Bad page tokens.
    let r = c
        .list_skills(pb::ListSkillsRequest {
            page_size: 1,
            page_token: "garbage".into(),
        })
        .await
        .map(|_| ());
    expect(r, Code::InvalidArgument, "page_token");

    assert_eq!(
        version(&mut c, "sk").await,
        before,
        "a refused request changed the skill"
    );
    assert_eq!(version(&mut c, "empty").await, (1, empty.etag));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_uploads_are_resource_exhausted() {
    let limits = lfd_service::Limits {
        max_message_bytes: 64 * 1024,
        max_upload_samples: 1000,
        max_skill_samples: 1500,
        ..Default::default()
    };
    let srv = InProc::with_limits(limits).await;
    let mut c = srv.client().await;
    let s = create(&mut c, "big", 2).await;
    let demo = |n: usize| {
        (0..n)
            .map(|i| vec![i as f64 * 0.01, 0.0, i as f64 * 1e-3])
            .collect::<Vec<_>>()
    };

    // More samples than one upload may carry.
    let e = upload(&mut c, "big", "", &[demo(600), demo(600)])
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("1000"), "{}", e.message());
    // One message over the decoded size limit.
    let msgs = upload_messages("big", "", &[demo(3000)], 3000);
    let e = c
        .upload_demonstrations(futures::stream::iter(msgs))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("max_message_bytes"), "{}", e.message());
    // Per-skill total.
    upload(&mut c, "big", "", &[demo(900)]).await.unwrap();
    let e = upload(&mut c, "big", "", &[demo(800)]).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert!(e.message().contains("1500"), "{}", e.message());
    let (rev, _) = version(&mut c, "big").await;
    assert_eq!(
        rev,
        s.revision + 1,
        "only the accepted upload made a revision"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn list_skills_paginates() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    for i in 0..7 {
        create(&mut c, &format!("s{i}"), 2).await;
    }
    let mut names = vec![];
    let mut token = String::new();
    let mut pages = 0;
    loop {
        let p = c
            .list_skills(pb::ListSkillsRequest {
                page_size: 3,
                page_token: token,
            })
            .await
            .unwrap()
            .into_inner();
        assert!(p.skills.len() <= 3);
        names.extend(p.skills.into_iter().map(|s| s.name));
        pages += 1;
        if p.next_page_token.is_empty() {
            break;
        }
        token = p.next_page_token;
    }
    assert_eq!(pages, 3);
    assert_eq!(
        names,
        (0..7).map(|i| format!("skills/s{i}")).collect::<Vec<_>>()
    );
    let e = c
        .list_skills(pb::ListSkillsRequest {
            page_size: -1,
            page_token: String::new(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
}

/// 16 clients at once: each trains and reproduces its own skill, then all
/// race a conditional write on one skill: exactly one wins, the rest ABORTED.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_concurrent_clients() {
    let srv = InProc::start().await;
    let sc = scenario("sweep-0.json");
    let url = srv.handle.url();
    let mut tasks = vec![];
    for i in 0..16 {
        let url = url.clone();
        let sc = sc.clone();
        tasks.push(tokio::spawn(async move {
            let mut c = connect(&url).await;
            let id = format!("c{i}");
            let s = create(&mut c, &id, 2).await;
            // A quarter of the demonstrations keep the test fast.
            let demos: Vec<_> = sc
                .demos
                .iter()
                .map(|d| d.iter().step_by(4).cloned().collect())
                .collect();
            upload(&mut c, &s.name, &s.etag, &demos).await.unwrap();
            let (_, t) = train(&mut c, &s.name, 3).await.unwrap();
            assert_eq!(t.revision, 3);
            let mut rq = reproduce_request(&s.name, &sc);
            rq.steps = 50;
            let mut last = None;
            for _ in 0..3 {
                let r = c.reproduce(rq.clone()).await.unwrap().into_inner();
                assert_eq!(r.trajectory.len(), 50);
                if let Some(prev) = &last {
                    assert_eq!(prev, &r.trajectory, "reproduce is deterministic");
                }
                last = Some(r.trajectory);
            }
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    // Race: 16 uploads against the same etag.
    let mut c = srv.client().await;
    let (rev, etag) = version(&mut c, "c0").await;
    let mut racers = vec![];
    for i in 0..16 {
        let url = url.clone();
        let etag = etag.clone();
        racers.push(tokio::spawn(async move {
            let mut c = connect(&url).await;
            let demo: Vec<Vec<f64>> = (0..10)
                .map(|k| vec![k as f64 * 0.1, k as f64, i as f64])
                .collect();
            let mut msgs = upload_messages("c0", &etag, &[demo], 100);
            msgs[0].chunk.as_mut().unwrap().demonstration_id = format!("race-{i}");
            c.upload_demonstrations(futures::stream::iter(msgs))
                .await
                .map(|_| ())
        }));
    }
    let mut ok = 0;
    for r in racers {
        match r.await.unwrap() {
            Ok(()) => ok += 1,
            Err(e) => assert_eq!(e.code(), Code::Aborted, "{e:?}"),
        }
    }
    assert_eq!(ok, 1, "exactly one conditional write wins");
    assert_eq!(version(&mut c, "c0").await.0, rev + 1);
    let list = c
        .list_skills(pb::ListSkillsRequest {
            page_size: 100,
            page_token: String::new(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(list.skills.len(), 16);
}

/// A training whose deadline passes is abandoned and stores nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn training_past_its_deadline_stores_nothing() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");
    let s = create(&mut c, "dl", 2).await;
    upload(&mut c, &s.name, &s.etag, &sc.demos).await.unwrap();
    let before = version(&mut c, "dl").await;
    let mut req = tonic::Request::new(pb::TrainSkillRequest {
        name: "dl".into(),
        etag: String::new(),
        config: Some(pb::TrainingConfig {
            components: Some(pb::training_config::Components::Selection(
                pb::ModelSelection {
                    criterion: pb::Criterion::Bic as i32,
                    min_components: 1,
                    max_components: 12,
                },
            )),
            restarts: 8,
            ..Default::default()
        }),
    });
    req.set_timeout(Duration::from_millis(1));
    let r = match c.train_skill(req).await {
        Err(e) => Err(e),
        Ok(s) => {
            let mut s = s.into_inner();
            loop {
                match s.message().await {
                    Ok(Some(_)) => continue,
                    Ok(None) => break Ok(()),
                    Err(e) => break Err(e),
                }
            }
        }
    };
    let e = r.expect_err("a 1 ms deadline cannot be met");
    assert!(
        matches!(e.code(), Code::DeadlineExceeded | Code::Cancelled),
        "{e:?}"
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(version(&mut c, "dl").await, before);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection_are_served() {
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::{
        ServerReflectionRequest, server_reflection_request::MessageRequest,
        server_reflection_response::MessageResponse,
    };
    let srv = InProc::start().await;
    let ch = tonic::transport::Endpoint::from_shared(srv.handle.url())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut h = tonic_health::pb::health_client::HealthClient::new(ch.clone());
    for service in ["", "lfd.v1.SkillService"] {
        let r = h
            .check(tonic_health::pb::HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            r.status,
            tonic_health::pb::health_check_response::ServingStatus::Serving as i32
        );
    }
    let mut refl = ServerReflectionClient::new(ch);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut resp = refl
        .server_reflection_info(futures::stream::iter(vec![req]))
        .await
        .unwrap()
        .into_inner();
    let msg = resp.message().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = msg.message_response else {
        panic!("{msg:?}")
    };
    let names: Vec<_> = list.service.iter().map(|s| s.name.as_str()).collect();
    for want in [
        "lfd.v1.SkillService",
        "grpc.health.v1.Health",
        "grpc.reflection.v1.ServerReflection",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::FileContainingSymbol(
            "lfd.v1.SkillService".into(),
        )),
    };
    let mut resp = refl
        .server_reflection_info(futures::stream::iter(vec![req]))
        .await
        .unwrap()
        .into_inner();
    let msg = resp.message().await.unwrap().unwrap();
    assert!(
        matches!(msg.message_response, Some(MessageResponse::FileDescriptorResponse(f)) if !f.file_descriptor_proto.is_empty())
    );
}

/// The real binary: restart keeps every committed skill; SIGTERM exits 0;
/// the `health` subcommand reflects the state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn binary_restart_persistence_sigterm_and_health_command() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("skills.redb");
    let sc = scenario("sweep-0.json");
    let mut srv = Spawned::start(&store, &[]);
    let health = |addr: String| {
        std::process::Command::new(server_binary())
            .args(["health", "--addr", &addr, "--timeout", "2"])
            .output()
            .unwrap()
    };
    let out = health(srv.addr.to_string());
    assert!(
        out.status.success(),
        "health: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut c = connect(&srv.url()).await;
    let s = trained_skill(&mut c, "keep", &sc).await;
    let r1 = c
        .reproduce(reproduce_request("keep", &sc))
        .await
        .unwrap()
        .into_inner();
    // A training in flight when SIGTERM arrives is finished, not cut off, and
    // its stream ends after the final skill.
    let s2 = create(&mut c, "inflight", 2).await;
    upload(&mut c, &s2.name, &s2.etag, &sc.demos).await.unwrap();
    let req = pb::TrainSkillRequest {
        name: "inflight".into(),
        etag: String::new(),
        config: Some(pb::TrainingConfig {
            components: Some(pb::training_config::Components::Selection(
                pb::ModelSelection {
                    criterion: 0,
                    min_components: 1,
                    max_components: 8,
                },
            )),
            ..Default::default()
        }),
    };
    let mut stream = c.train_skill(req).await.unwrap().into_inner();
    srv.signal("-TERM");
    let finished = tokio::time::timeout(Duration::from_secs(120), async {
        let mut finished = None;
        while let Some(m) = stream
            .message()
            .await
            .expect("in-flight training must finish")
        {
            if let Some(pb::train_skill_response::Event::Skill(s)) = m.event {
                finished = Some(s);
            }
        }
        finished
    })
    .await
    .expect("the training stream must end after SIGTERM");
    assert_eq!(
        finished.expect("final skill").state,
        pb::SkillState::Trained as i32
    );
    drop(stream);
    drop(c);
    assert_eq!(
        srv.signal_and_wait("-TERM"),
        Some(0),
        "SIGTERM must exit 0; logs {:?}",
        srv.logs()
    );
    assert!(
        !health(srv.addr.to_string()).status.success(),
        "health must fail when the server is gone"
    );

    // The restart compacts the store file first; nothing in it changes.
    let srv2 = Spawned::start(&store, &["--compact-store"]);
    assert!(
        srv2.logs()
            .iter()
            .any(|l| l.contains("compacted the store file")),
        "{:?}",
        srv2.logs()
    );
    let mut c = connect(&srv2.url()).await;
    assert_eq!(version(&mut c, "keep").await, (s.revision, s.etag.clone()));
    let r2 = c
        .reproduce(reproduce_request("keep", &sc))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r1.trajectory, r2.trajectory);
}

/// `kill -9` in the middle of an upload stream and of a training loses nothing
/// committed before, and leaves no half-written revision.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_during_upload_and_training_loses_nothing_committed() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("skills.redb");
    let sc = scenario("sweep-0.json");
    let mut srv = Spawned::start(&store, &[]);
    let mut c = connect(&srv.url()).await;
    let done = trained_skill(&mut c, "done", &sc).await;
    let pending = create(&mut c, "pending", 2).await;
    upload(&mut c, "pending", "", &sc.demos[..1]).await.unwrap();
    let pending_v = version(&mut c, "pending").await;

    // An upload stream that never finishes, and a long training.
    let (tx, rx) = tokio::sync::mpsc::channel::<pb::UploadDemonstrationsRequest>(4);
    for m in upload_messages("pending", "", &sc.demos[1..], 50)
        .into_iter()
        .take(3)
    {
        tx.send(m).await.unwrap();
    }
    let mut c2 = connect(&srv.url()).await;
    let up = tokio::spawn(async move {
        c2.upload_demonstrations(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
    });
    let mut c3 = connect(&srv.url()).await;
    let tr = tokio::spawn(async move {
        let req = pb::TrainSkillRequest {
            name: "done".into(),
            etag: String::new(),
            config: Some(pb::TrainingConfig {
                components: Some(pb::training_config::Components::Selection(
                    pb::ModelSelection {
                        criterion: 0,
                        min_components: 1,
                        max_components: 15,
                    },
                )),
                restarts: 20,
                ..Default::default()
            }),
        };
        let mut s = c3.train_skill(req).await?.into_inner();
        while s.message().await?.is_some() {}
        Ok::<_, tonic::Status>(())
    });
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(srv.signal_and_wait("-KILL"), None);
    drop(tx);
    let _ = up.await;
    let _ = tr.await;

    let srv2 = Spawned::start(&store, &[]);
    let mut c = connect(&srv2.url()).await;
    let d = latest(&mut c, "done").await;
    // Either the training finished and committed (one more revision) or nothing changed.
    if d.revision == done.revision {
        assert_eq!(d.etag, done.etag);
        assert_eq!(d.model, done.model);
    } else {
        assert_eq!(d.revision, done.revision + 1);
        assert_eq!(d.state, pb::SkillState::Trained as i32);
    }
    let old = c
        .get_skill(pb::GetSkillRequest {
            name: "done".into(),
            revision: done.revision,
        })
        .await
        .unwrap()
        .into_inner()
        .skill
        .unwrap();
    assert_eq!(old.model, done.model);
    assert_eq!(
        version(&mut c, "pending").await,
        pending_v,
        "the unfinished upload must leave no trace"
    );
    let p = latest(&mut c, "pending").await;
    assert_eq!(p.demonstrations.len(), 1);
    c.reproduce(reproduce_request("done", &sc)).await.unwrap();
    let _ = pending;
}
