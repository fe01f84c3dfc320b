//! The `Track` stream over real gRPC: a closed loop with a disc that crosses
//! the skill's path (the plan changes, every splice is continuous, the
//! executed motion keeps the margin from the disc where it is at each
//! instant), coalescing of a burst of updates, and the errors of a bad
//! stream.
use crate::common::{Client, InProc, Spawned, connect, scenario, trained_skill};
use lfd_proto::v1 as pb;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Code, Streaming};

const DT: f64 = 0.01;
const RADIUS: f64 = 0.008;

/// The disc's centre at time t: it moves up through x = 45 mm at 30 mm/s
/// and reaches the robot's nominal position of t = 2 s at that instant.
fn disc_at(t: f64) -> [f64; 2] {
    [0.045, 0.0045 + 0.03 * t]
}

fn disc(t: f64) -> pb::Obstacle {
    pb::Obstacle {
        id: "hand".into(),
        shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
            center: disc_at(t).to_vec(),
            radius: RADIUS,
        })),
        height: None,
    }
}

fn open(skill: &str) -> pb::TrackRequest {
    pb::TrackRequest {
        request: Some(pb::track_request::Request::Open(pb::TrackOpen {
            name: skill.into(),
            obstacles: vec![disc(0.0)],
            velocities: vec![velocity()],
            tool_radius: Some(0.004),
            margin: Some(0.001),
            max_speed: Some(0.1),
            ..Default::default()
        })),
    }
}

fn velocity() -> pb::ObstacleVelocity {
    pb::ObstacleVelocity {
        obstacle_id: "hand".into(),
        velocity: vec![0.0, 0.03],
        estimated: false,
    }
}

fn update(t: f64, position: Vec<f64>) -> pb::TrackRequest {
    pb::TrackRequest {
        request: Some(pb::track_request::Request::Update(pb::SceneUpdate {
            t,
            obstacles: vec![disc(t)],
            velocities: vec![velocity()],
            position,
        })),
    }
}

async fn stream(
    c: &mut Client,
    first: pb::TrackRequest,
) -> Result<(mpsc::Sender<pb::TrackRequest>, Streaming<pb::TrackResponse>), tonic::Status> {
    let (tx, rx) = mpsc::channel(256);
    tx.send(first).await.unwrap();
    let answers = c.track(ReceiverStream::new(rx)).await?.into_inner();
    Ok((tx, answers))
}

fn at(plan: &[pb::Waypoint], t: f64) -> Option<&pb::Waypoint> {
    plan.iter().find(|w| (w.t - t).abs() < 1e-6)
}

fn sub(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

fn norm(a: &[f64]) -> f64 {
    a.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Distance from the origin to the segment a-b.
fn origin_to_segment(a: &[f64], b: &[f64]) -> f64 {
    let ab = sub(b, a);
    let l2: f64 = ab.iter().map(|x| x * x).sum();
    let u = if l2 > 0.0 {
        (-a.iter().zip(&ab).map(|(x, y)| x * y).sum::<f64>() / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    norm(&[a[0] + u * ab[0], a[1] + u * ab[1]])
}

#[tokio::test]
async fn track_a_crossing_disc_over_grpc() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");
    let skill = trained_skill(&mut c, "track-e2e", &sc).await;

    let (tx, mut answers) = stream(&mut c, open(&skill.name)).await.expect("open");
    let first = answers.message().await.unwrap().expect("first answer");
    assert_eq!(first.sequence, 0);
    assert_eq!(first.splice_t, 0.0);
    assert!(first.trajectory.len() > 100, "{}", first.trajectory.len());
    let limits = first.limits.clone().expect("limits");
    assert_eq!((limits.control_period, limits.max_speed), (DT, 0.1));
    let w0 = &first.trajectory[0];
    assert_eq!(w0.velocity.len(), 2);
    assert_eq!(w0.acceleration.len(), 2);

    let first_plan = first.trajectory.clone();
    let mut plan = first.trajectory;
    let mut executed: Vec<(f64, Vec<f64>)> = vec![(0.0, plan[0].position.clone())];
    let mut slowed = 0;
    let mut arrived = false;
    let mut k = 0u64;
    while k < 2000 {
        k += 1;
        let t = k as f64 * DT;
        let p = at(&plan, t)
            .map(|w| w.position.clone())
            .unwrap_or_else(|| plan.last().unwrap().position.clone());
        executed.push((t, p.clone()));
        tx.send(update(t, p)).await.unwrap();
        let a = answers
            .message()
            .await
            .unwrap()
            .expect("an answer per update");
        assert_eq!(a.sequence, k);
        assert_eq!(a.update_t, t);
        assert!(
            (a.splice_t - (t + DT)).abs() < 1e-9,
            "{} at {t}",
            a.splice_t
        );
        assert!(a.latency_s > 0.0 && a.latency_s < 1.0, "{}", a.latency_s);
        assert!(
            !a.stopped,
            "no safe continuation at t = {t}: {:?}",
            a.verification
        );
        // continuity at the splice: no jump in position, the velocity
        // changes by at most the acceleration limit over one period
        if let (Some(old), Some(prev)) = (at(&plan, a.splice_t), at(&plan, a.splice_t - DT)) {
            let new = &a.trajectory[0];
            assert!(
                norm(&sub(&old.position, &new.position)) < 1e-12,
                "jump at {t}"
            );
            if let Some(next) = a.trajectory.get(1) {
                let v_old = norm(&sub(&old.position, &prev.position)) / DT;
                let v_new = norm(&sub(&next.position, &new.position)) / DT;
                assert!(
                    (v_new - v_old).abs() <= limits.max_acceleration * DT + 1e-9,
                    "velocity jump {} at {t}",
                    v_new - v_old
                );
            }
        }
        if a.rate < 1.0 {
            slowed += 1;
        }
        plan = a.trajectory;
        if a.status == pb::TrackStatus::Arrived as i32 {
            arrived = true;
            break;
        }
    }
    drop(tx);
    assert!(
        answers.message().await.unwrap().is_none(),
        "the stream ends after the client's side"
    );
    assert!(arrived, "not at the goal after {k} updates");
    // the disc made the plan change: slower than nominal for a while, and
    // the arrival is not when the plan at t = 0 said (the disc moves on, so
    // the detour planned at t = 0 can shrink as well as grow)
    assert!(slowed > 0);
    let planned_end = first_plan.last().unwrap().t;
    let executed_end = executed.last().unwrap().0;
    assert!(
        (executed_end - planned_end).abs() > 0.05,
        "executed until {executed_end} s, the plan at t = 0 ended at {planned_end} s ({slowed} slowed answers)"
    );
    // the executed motion kept the margin from the disc where it was,
    // swept between ticks (both move linearly between them)
    let mut min_clearance = f64::INFINITY;
    for w in executed.windows(2) {
        let a = sub(&w[0].1, &disc_at(w[0].0));
        let b = sub(&w[1].1, &disc_at(w[1].0));
        min_clearance = min_clearance.min(origin_to_segment(&a, &b) - RADIUS - 0.004);
    }
    assert!(min_clearance >= 0.001 - 1e-9, "clearance {min_clearance}");
    // and the skill's plan without the disc would not have
    let mut free = open(&skill.name);
    if let Some(pb::track_request::Request::Open(o)) = &mut free.request {
        o.obstacles.clear();
        o.velocities.clear();
    }
    let (free_tx, mut free_answers) = stream(&mut c, free).await.expect("open without the disc");
    let free_plan = free_answers
        .message()
        .await
        .unwrap()
        .expect("first answer without the disc")
        .trajectory;
    drop(free_tx);
    let mut nominal = f64::INFINITY;
    for w in &free_plan {
        nominal = nominal.min(norm(&sub(&w.position, &disc_at(w.t))) - RADIUS - 0.004);
    }
    assert!(
        nominal < 0.001,
        "the scene does not test anything: {nominal}"
    );
}

#[tokio::test]
async fn track_coalesces_a_burst_and_refuses_bad_streams() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let sc = scenario("sweep-0.json");
    let skill = trained_skill(&mut c, "track-e2e-burst", &sc).await;

    // a burst of 200 updates sent without reading: answers to fewer, the
    // last one answered, and every update either answered or superseded
    let (tx, mut answers) = stream(&mut c, open(&skill.name)).await.expect("open");
    let start = answers.message().await.unwrap().unwrap().trajectory[0]
        .position
        .clone();
    let n = 200u64;
    for k in 1..=n {
        tx.send(update(k as f64 * 1e-4, start.clone()))
            .await
            .unwrap();
    }
    drop(tx);
    let mut seen = vec![];
    let mut superseded = 0u64;
    while let Some(a) = answers.message().await.unwrap() {
        superseded += u64::from(a.superseded);
        seen.push(a.sequence);
    }
    assert_eq!(seen.last(), Some(&n), "the latest update is answered");
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    assert_eq!(seen.len() as u64 + superseded, n, "{seen:?}");

    // an update as the first message
    let e = stream(&mut c, update(0.01, start.clone()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("first message"), "{}", e.message());
    // an unknown skill
    let e = stream(&mut c, open("skills/nope")).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    // a start of the wrong dimension
    let mut bad = open(&skill.name);
    if let Some(pb::track_request::Request::Open(o)) = &mut bad.request {
        o.start = vec![0.0, 0.0, 0.0];
    }
    let e = stream(&mut c, bad).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("start"), "{}", e.message());
    // time going backwards ends the stream with INVALID_ARGUMENT
    let (tx, mut answers) = stream(&mut c, open(&skill.name)).await.unwrap();
    answers.message().await.unwrap().unwrap();
    tx.send(update(0.5, start.clone())).await.unwrap();
    assert_eq!(answers.message().await.unwrap().unwrap().sequence, 1);
    tx.send(update(0.2, start.clone())).await.unwrap();
    let e = answers.message().await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("non-decreasing"), "{}", e.message());
}

/// `--max-track-streams 1`: a second stream is refused with
/// RESOURCE_EXHAUSTED while the first is open, and accepted once it ended.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn open_track_streams_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let srv = Spawned::start(
        &dir.path().join("skills.redb"),
        &["--max-track-streams", "1"],
    );
    let mut c = connect(&srv.url()).await;
    let sc = scenario("sweep-0.json");
    let skill = trained_skill(&mut c, "track-e2e-bound", &sc).await;

    let (tx, mut answers) = stream(&mut c, open(&skill.name)).await.expect("open");
    answers.message().await.unwrap().expect("first answer");
    let e = stream(&mut c, open(&skill.name)).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("Track streams are open"),
        "{}",
        e.message()
    );

    drop(tx);
    while answers.message().await.unwrap().is_some() {}
    let (_tx, mut answers) = stream(&mut c, open(&skill.name))
        .await
        .expect("a stream after the first ended");
    answers.message().await.unwrap().expect("first answer");
}
