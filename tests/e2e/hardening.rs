//! Hostile and careless input over real gRPC: degenerate geometry, numbers
//! beyond physical sense, oversized strings. Every answer is a meaningful
//! status (never a reset stream), messages stay short, and no OK answer
//! carries a non-finite number.
use lfd_proto::v1 as pb;
use tonic::Code;

use crate::common::*;

fn hull(id: &str, points: Vec<f64>) -> pb::Obstacle {
    pb::Obstacle {
        id: id.into(),
        shape: Some(pb::obstacle::Shape::ConvexHull(pb::ConvexHull { points })),
        height: None,
    }
}

fn expect_invalid(r: Result<tonic::Response<pb::ReproduceResponse>, tonic::Status>, needle: &str) {
    let e = r.expect_err("must be refused");
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(
        e.message().contains(needle),
        "message {:?} should mention {needle:?}",
        e.message()
    );
}

/// Coincident, collinear and coplanar hull points are INVALID_ARGUMENT in
/// 2-D and 3-D (coincident 2-D points used to panic inside the hull builder).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn degenerate_hulls_are_invalid_argument() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");
    trained_skill(&mut c, "flat", &sc).await;
    let sc3 = scenario("sweep-3d-0.json");
    trained_skill(&mut c, "solid", &sc3).await;
    let cases: Vec<(&str, Vec<f64>, &str)> = vec![
        ("flat", [0.1, 0.1].repeat(3), "coincide"),
        ("flat", [0.1, 0.1].repeat(50), "coincide"),
        ("flat", vec![0.0, 0.0, 0.1, 0.1, 0.2, 0.2], "collinear"),
        ("solid", [0.1, 0.1, 0.1].repeat(4), "coincide"),
        (
            "solid",
            vec![0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.3, 0.3, 0.3],
            "collinear",
        ),
        (
            "solid",
            vec![0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0, 0.1, 0.1, 0.0],
            "coplanar",
        ),
    ];
    for (skill, points, needle) in cases {
        let sc = if skill == "flat" { &sc } else { &sc3 };
        let mut rq = reproduce_request(skill, sc);
        rq.obstacles = vec![hull("h", points)];
        expect_invalid(c.reproduce(rq).await, needle);
    }
    // The server is still up and answers a good request.
    let r = c.reproduce(reproduce_request("flat", &sc)).await.unwrap();
    assert_eq!(r.into_inner().trajectory.len(), sc.steps as usize);
}

fn all_finite(r: &pb::ReproduceResponse) -> bool {
    r.trajectory.iter().all(|w| {
        w.t.is_finite()
            && w.position.iter().all(|x| x.is_finite())
            && w.velocity.iter().all(|x| x.is_finite())
            && w.acceleration.iter().all(|x| x.is_finite())
    })
}

/// Sizes, coordinates, tool radius and margin beyond physical sense are
/// INVALID_ARGUMENT naming the field (1e308 used to give NaN waypoints in an
/// OK answer); whatever is accepted is answered with finite numbers only.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn numbers_beyond_physical_sense_are_refused() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");
    trained_skill(&mut c, "flat", &sc).await;
    let sc3 = scenario("sweep-3d-0.json");
    trained_skill(&mut c, "solid", &sc3).await;
    let sphere = |center: Vec<f64>, radius: f64| pb::Obstacle {
        id: "s".into(),
        shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere { center, radius })),
        height: None,
    };
    let mut rq = reproduce_request("flat", &sc);
    rq.obstacles = vec![sphere(vec![0.1, 0.1], 1e308)];
    expect_invalid(c.reproduce(rq.clone()).await, "radius");
    rq.obstacles = vec![sphere(vec![1e308, 0.1], 0.01)];
    expect_invalid(c.reproduce(rq.clone()).await, "center");
    let mut rq = reproduce_request("flat", &sc);
    rq.goal = vec![0.0, -1e9];
    expect_invalid(c.reproduce(rq).await, "goal");
    let mut rq = reproduce_request("solid", &sc3);
    rq.tool_radius = Some(1e308);
    expect_invalid(c.reproduce(rq.clone()).await, "tool_radius");
    rq.tool_radius = None;
    rq.margin = Some(1e308);
    expect_invalid(c.reproduce(rq.clone()).await, "margin");
    rq.margin = None;
    rq.confidence = 1e308;
    expect_invalid(c.reproduce(rq).await, "confidence");

    // Values at the edges of the accepted ranges: refused or finite, never NaN.
    for (radius, tool, margin) in [(10.0, 1.0, 1.0), (1e-12, 0.0, 0.0), (5.0, 0.5, 1e-9)] {
        for (skill, s, center) in [
            ("flat", &sc, vec![0.05, 0.05]),
            ("solid", &sc3, vec![0.05, 0.05, 0.05]),
        ] {
            let mut rq = reproduce_request(skill, s);
            rq.obstacles = vec![sphere(center, radius)];
            rq.tool_radius = Some(tool);
            rq.margin = Some(margin);
            match c.reproduce(rq).await {
                Ok(r) => assert!(
                    all_finite(r.get_ref()),
                    "{skill} r={radius}: non-finite answer"
                ),
                Err(e) => assert!(
                    matches!(e.code(), Code::InvalidArgument | Code::FailedPrecondition),
                    "{skill} r={radius}: {e:?}"
                ),
            }
        }
    }
}

/// Refused with `code`, a message under 1 KiB that quotes only a prefix of
/// the long input and says how long it was.
fn expect_short<T: std::fmt::Debug>(r: Result<T, tonic::Status>, code: Code, bytes: usize) {
    let e = r.expect_err("must be refused");
    assert_eq!(
        e.code(),
        code,
        "{}",
        &e.message()[..e.message().len().min(200)]
    );
    assert!(
        e.message().len() < 1024,
        "status message of {} bytes",
        e.message().len()
    );
    assert!(
        e.message().contains(&format!("…({bytes} bytes)")),
        "{}",
        e.message()
    );
}

/// A 1 MiB name, etag, alias, page token or obstacle id comes back as a short
/// quoted prefix: status messages stay under 1 KiB (default clients refuse
/// larger trailers and report something else).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn long_input_gives_short_messages() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let mib = "a".repeat(1 << 20);
    let r = c
        .get_skill(pb::GetSkillRequest {
            name: mib.clone(),
            revision: 0,
        })
        .await;
    expect_short(r, Code::InvalidArgument, 1 << 20);
    let r = c
        .create_skill(pb::CreateSkillRequest {
            skill_id: format!("skills/{mib}"),
            skill: Some(pb::Skill {
                dimension: 2,
                ..Default::default()
            }),
        })
        .await;
    expect_short(r, Code::InvalidArgument, (1 << 20) + 7);
    let s = create(&mut c, "short", 2).await;
    let r = c
        .delete_skill(pb::DeleteSkillRequest {
            name: s.name.clone(),
            etag: mib.clone(),
        })
        .await;
    expect_short(r, Code::Aborted, 1 << 20);
    let r = c
        .set_skill_alias(pb::SetSkillAliasRequest {
            name: s.name.clone(),
            alias: mib.clone(),
            revision: 1,
            etag: String::new(),
        })
        .await;
    expect_short(r, Code::InvalidArgument, 1 << 20);
    let r = c
        .get_skill(pb::GetSkillRequest {
            name: format!("short@{mib}"),
            revision: 0,
        })
        .await;
    expect_short(r, Code::InvalidArgument, 1 << 20);
    let r = c
        .list_skills(pb::ListSkillsRequest {
            page_size: 1,
            page_token: mib.clone(),
        })
        .await;
    expect_short(r, Code::InvalidArgument, 1 << 20);
    let r = c
        .list_skill_revisions(pb::ListSkillRevisionsRequest {
            name: s.name.clone(),
            page_size: 1,
            page_token: mib.clone(),
        })
        .await;
    expect_short(r, Code::InvalidArgument, 1 << 20);
    let mut rq = pb::ReproduceRequest {
        name: s.name.clone(),
        ..Default::default()
    };
    rq.obstacles = vec![pb::Obstacle {
        id: mib.clone(),
        shape: None,
        height: None,
    }];
    expect_short(c.reproduce(rq).await, Code::InvalidArgument, 1 << 20);
    // Upload: a later message naming another (long) skill.
    let mut msgs = upload_messages(&s.name, &s.etag, &[vec![vec![0.0, 0.0, 0.0]; 3]], 1);
    msgs[1].skill = mib.clone();
    let r = c.upload_demonstrations(futures::stream::iter(msgs)).await;
    expect_short(r, Code::InvalidArgument, 1 << 20);
}

/// CreateSkill checks the robot binding at once: a URDF that does not parse
/// and a tip frame that is not a link are INVALID_ARGUMENT, nothing is created.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_robot_bindings_are_refused_at_create() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let table = Some(pb::TableFrame {
        origin: vec![0.6, 0.0, -0.1],
        yaw: 0.0,
    });
    let cases = [
        ("urdf", "<robot name=\"x\"><link name=", "", "robot binding"),
        ("tip", "", "no_such_link", "no_such_link"),
        ("longtip", "", &"l".repeat(10_000)[..], "tip_frame"),
    ];
    for (id, urdf, tip, needle) in cases {
        let r = c
            .create_skill(pb::CreateSkillRequest {
                skill_id: id.into(),
                skill: Some(pb::Skill {
                    dimension: 2,
                    robot: Some(pb::RobotBinding {
                        model: if urdf.is_empty() {
                            "sawyer".into()
                        } else {
                            String::new()
                        },
                        urdf: urdf.into(),
                        tip_frame: tip.into(),
                        table: table.clone(),
                    }),
                    ..Default::default()
                }),
            })
            .await;
        let e = r.expect_err("must be refused");
        assert_eq!(e.code(), Code::InvalidArgument, "{id}: {e:?}");
        assert!(e.message().contains(needle), "{id}: {}", e.message());
        assert!(
            e.message().len() < 1024,
            "{id}: {} bytes",
            e.message().len()
        );
        let g = c
            .get_skill(pb::GetSkillRequest {
                name: id.into(),
                revision: 0,
            })
            .await
            .unwrap_err();
        assert_eq!(g.code(), Code::NotFound, "{id} was created");
    }
    // The built-in model with its default tip frame is accepted.
    c.create_skill(pb::CreateSkillRequest {
        skill_id: "arm".into(),
        skill: Some(pb::Skill {
            dimension: 2,
            robot: Some(pb::RobotBinding {
                model: "sawyer".into(),
                urdf: String::new(),
                tip_frame: String::new(),
                table,
            }),
            ..Default::default()
        }),
    })
    .await
    .expect("sawyer binding accepted");
}

/// One rule-book: a bad planning parameter gets the same INVALID_ARGUMENT
/// message from Reproduce and from the opening of a Track stream (both go
/// through the planner's own checks), and a bad sample the same message in
/// an upload whichever other samples it comes with.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_mistake_gets_the_same_message_on_every_rpc() {
    use tokio_stream::wrappers::ReceiverStream;
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");
    let skill = trained_skill(&mut c, "rules", &sc).await;
    let sphere = |id: &str, radius: f64| pb::Obstacle {
        id: id.into(),
        shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
            center: vec![0.05, 0.05],
            radius,
        })),
        height: None,
    };
    type Mistake = (&'static str, fn(&mut pb::ReproduceRequest));
    let mistakes: [Mistake; 6] = [
        ("margin", |r| r.margin = Some(-1.0)),
        ("tool_radius", |r| r.tool_radius = Some(2.0)),
        ("steps", |r| r.steps = 1),
        ("confidence", |r| r.confidence = 11.0),
        ("goal", |r| r.goal = vec![0.1]),
        ("obstacles", |r| {
            let o = pb::Obstacle {
                id: "twice".into(),
                ..r.obstacles[0].clone()
            };
            r.obstacles = vec![o.clone(), o];
        }),
    ];
    for (field, spoil) in mistakes {
        let mut rq = reproduce_request(&skill.name, &sc);
        rq.obstacles = vec![sphere("o", 0.01)];
        spoil(&mut rq);
        let by_reproduce = c.reproduce(rq.clone()).await.unwrap_err();
        let open = pb::TrackOpen {
            name: rq.name.clone(),
            start: rq.start.clone(),
            goal: rq.goal.clone(),
            obstacles: rq.obstacles.clone(),
            tool_radius: rq.tool_radius,
            margin: rq.margin,
            steps: rq.steps,
            confidence: rq.confidence,
            ..Default::default()
        };
        let (tx, rx) = tokio::sync::mpsc::channel(1);
        tx.send(pb::TrackRequest {
            request: Some(pb::track_request::Request::Open(open)),
        })
        .await
        .unwrap();
        let by_track = c.track(ReceiverStream::new(rx)).await.unwrap_err();
        assert_eq!(by_reproduce.code(), Code::InvalidArgument, "{field}");
        assert_eq!(by_track.code(), Code::InvalidArgument, "{field}");
        assert_eq!(
            by_reproduce.message(),
            by_track.message(),
            "{field}: Reproduce and Track disagree"
        );
        assert!(by_reproduce.message().contains(field), "{by_reproduce:?}");
    }

    // A non-finite sample: the same message alone or among good samples.
    let good: Vec<pb::Sample> = (0..10)
        .map(|i| pb::Sample {
            t: i as f64 * 0.1,
            values: vec![0.01 * i as f64, 0.0],
        })
        .collect();
    let mut bad = good.clone();
    bad[4].values[1] = f64::NAN;
    let mut messages = vec![];
    for extra in [0, 3] {
        let mut demos = vec![("bad", bad.clone())];
        for k in 0..extra {
            demos.push((["g0", "g1", "g2"][k], good.clone()));
        }
        let reqs: Vec<pb::UploadDemonstrationsRequest> = demos
            .into_iter()
            .map(|(id, samples)| pb::UploadDemonstrationsRequest {
                skill: skill.name.clone(),
                chunk: Some(pb::DemonstrationChunk {
                    demonstration_id: id.into(),
                    samples,
                    ..Default::default()
                }),
                ..Default::default()
            })
            .collect();
        let e = c
            .upload_demonstrations(tokio_stream::iter(reqs))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument);
        messages.push(e.message().to_string());
    }
    assert_eq!(messages[0], messages[1]);
    assert!(messages[0].contains("sample 4"), "{}", messages[0]);
}
