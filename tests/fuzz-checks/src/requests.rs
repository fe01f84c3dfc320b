//! The request path without the transport: protobuf decoding of arbitrary
//! bytes, the protobuf -> domain conversion, and (for Reproduce) the
//! engine's validation and the planner on small skills trained once.
use std::sync::{Arc, OnceLock};

use lfd_proto::v1 as pb;
use lfd_service::engine::{CancelToken, DemoChunk, NewSkill, SampleSpace};
use lfd_service::{Engine, EngineError, Limits, convert};
use prost::Message;

/// Most waypoints the fuzzing engine plans (more is refused as
/// `INVALID_ARGUMENT`), so that one input takes milliseconds.
pub const FUZZ_MAX_STEPS: usize = 200;
/// Most obstacles per request the fuzzing engine accepts.
pub const FUZZ_MAX_OBSTACLES: usize = 16;

/// A refusal is a client error: never `INTERNAL` (nor any other server
/// fault), with a message under 1 KiB.
fn assert_client_error(e: &EngineError) {
    assert!(
        matches!(
            e,
            EngineError::InvalidArgument(_)
                | EngineError::NotFound(_)
                | EngineError::FailedPrecondition(_)
        ),
        "not a client error: {e:?}"
    );
    assert!(
        e.to_string().len() < 1024,
        "message of {} bytes",
        e.to_string().len()
    );
    let status = lfd_service::grpc::status_of(e.clone());
    assert_ne!(status.code(), tonic::Code::Internal, "{status:?}");
}

/// The engine of the `reproduce_request` target: a 2-D skill `flat` and a
/// 3-D skill `solid`, each trained once on four small demonstrations, in a
/// temporary embedded store.
struct Fixture {
    rt: tokio::runtime::Runtime,
    engine: Engine,
    _dir: tempfile::TempDir,
}

/// Four small demonstrations of a `dim`-D sweep (41 samples each, 2 s).
fn demos(dim: usize) -> Vec<DemoChunk> {
    (0..4)
        .map(|d| DemoChunk {
            demonstration_id: format!("d{d}"),
            space: SampleSpace::Task,
            joint_names: vec![],
            samples: (0..=40)
                .map(|i| {
                    let s = i as f64 / 40.0;
                    let w = 0.002 * d as f64;
                    let mut p = vec![0.12 * s + w, 0.1 * s * s - w];
                    if dim == 3 {
                        p.push(0.03 * s + w);
                    }
                    (s * 2.0, p)
                })
                .collect(),
        })
        .collect()
}

/// Creates skill `id` of dimension `dim` in `engine`, uploads four small
/// demonstrations and trains it with K = 3: the skills the request checks
/// run against.
pub async fn train_small_skill(engine: &Engine, id: &str, dim: usize) -> Result<(), EngineError> {
    engine
        .create_skill(NewSkill {
            id: id.into(),
            description: String::new(),
            dimension: dim,
            robot: None,
        })
        .await?;
    let mut up = engine.begin_upload(id, None, false).await?;
    for c in demos(dim) {
        up.push(c)?;
    }
    up.commit().await?;
    let config = lfd_learn::TrainConfig {
        components: lfd_learn::ComponentChoice::Fixed(3),
        ..Default::default()
    };
    engine
        .train_skill(id, None, config, |_| {}, CancelToken::new())
        .await?;
    Ok(())
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap_or_else(|e| panic!("runtime: {e}"));
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("tempdir: {e}"));
        let path = dir.path().join("skills.redb");
        let engine = rt.block_on(async {
            let store = lfd_service::open_store(&path.to_string_lossy())
                .await
                .unwrap_or_else(|e| panic!("store: {e}"));
            let limits = Limits {
                max_steps: FUZZ_MAX_STEPS,
                max_obstacles: FUZZ_MAX_OBSTACLES,
                ..Limits::default()
            };
            let engine = Engine::new(Arc::clone(&store), limits);
            for (id, dim) in [("flat", 2), ("solid", 3)] {
                train_small_skill(&engine, id, dim)
                    .await
                    .unwrap_or_else(|e| panic!("training {id}: {e}"));
            }
            engine
        });
        Fixture {
            rt,
            engine,
            _dir: dir,
        }
    })
}

/// Whether every time, position, velocity and acceleration of `w` is finite.
pub fn finite(w: &[lfd_plan::Waypoint]) -> bool {
    w.iter().all(|p| {
        p.t.is_finite()
            && p.position.iter().all(|x| x.is_finite())
            && p.velocity.iter().all(|x| x.is_finite())
            && p.acceleration.iter().all(|x| x.is_finite())
    })
}

/// Target `reproduce_request`: the bytes as a `ReproduceRequest`; one that
/// decodes goes through [`convert::reproduce_from_pb`] and the engine's
/// reproduce on the skills `flat` (2-D) and `solid` (3-D). It is refused
/// with a client error or answered with a finite trajectory and reference
/// (and a response that encodes).
pub fn reproduce_request(data: &[u8]) {
    let _ = reproduce_checked(data);
}

/// [`reproduce_request`], saying what happened: None when the bytes are
/// not a `ReproduceRequest`, Some(true) when it was answered, Some(false)
/// when it was refused.
pub fn reproduce_checked(data: &[u8]) -> Option<bool> {
    let req = pb::ReproduceRequest::decode(data).ok()?;
    let f = fixture();
    let out = convert::reproduce_from_pb(req).and_then(|r| f.rt.block_on(f.engine.reproduce(r)));
    match out {
        Ok(o) => {
            assert!(
                finite(&o.reproduction.trajectory),
                "non-finite trajectory in an answer"
            );
            assert!(
                finite(&o.reproduction.reference),
                "non-finite reference in an answer"
            );
            let _ = convert::reproduction_to_pb(o).encode_to_vec();
            Some(true)
        }
        Err(e) => {
            if std::env::var_os("FUZZ_DEBUG").is_some() {
                eprintln!("refused: {e}");
            }
            assert_client_error(&e);
            Some(false)
        }
    }
}

/// Target `track_messages`: the bytes as a stream of length-delimited
/// `TrackRequest`s; the first converts as the opening
/// ([`convert::track_open_from_pb`]), the others as scene updates
/// ([`convert::track_update_from_pb`]). Each is converted or refused with a
/// client error.
pub fn track_messages(mut data: &[u8]) {
    let mut n = 0usize;
    while !data.is_empty() && n < 64 {
        let Ok(m) = pb::TrackRequest::decode_length_delimited(&mut data) else {
            return;
        };
        let out = if n == 0 {
            match m.request {
                Some(pb::track_request::Request::Open(o)) => {
                    convert::track_open_from_pb(o).map(|_| ())
                }
                _ => return,
            }
        } else {
            convert::track_update_from_pb(n, m).map(|_| ())
        };
        if let Err(e) = out {
            assert_client_error(&e);
        }
        n += 1;
    }
}

/// Target `skill_messages`: the first byte picks a message type, the rest
/// is decoded as it: `CreateSkillRequest` ([`convert::new_skill_from_pb`]),
/// `UploadDemonstrationsRequest` ([`convert::chunk_from_pb`]),
/// `TrainSkillRequest` ([`convert::train_config_from_pb`],
/// [`convert::train_options_from_pb`]) or `Obstacle`
/// ([`convert::obstacle_from_pb`]). Each is converted or refused with a
/// client error.
pub fn skill_messages(data: &[u8]) {
    let Some((&kind, body)) = data.split_first() else {
        return;
    };
    let out = match kind % 4 {
        0 => match pb::CreateSkillRequest::decode(body) {
            Ok(m) => convert::new_skill_from_pb(m).map(|_| ()),
            Err(_) => return,
        },
        1 => match pb::UploadDemonstrationsRequest::decode(body) {
            Ok(m) => match m.chunk {
                Some(c) => convert::chunk_from_pb(c).map(|_| ()),
                None => Ok(()),
            },
            Err(_) => return,
        },
        2 => match pb::TrainSkillRequest::decode(body) {
            Ok(m) => convert::train_options_from_pb(m.config.as_ref())
                .and_then(|_| convert::train_config_from_pb(m.config))
                .map(|_| ()),
            Err(_) => return,
        },
        _ => match pb::Obstacle::decode(body) {
            Ok(m) => convert::obstacle_from_pb(0, m).map(|_| ()),
            Err(_) => return,
        },
    };
    if let Err(e) = out {
        assert_client_error(&e);
    }
}
