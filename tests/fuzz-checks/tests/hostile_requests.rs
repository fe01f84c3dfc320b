//! Fuzz-style test of the request path without the transport (bounded: a
//! couple of hundred generated requests on small trained skills, a few
//! seconds): protobuf Reproduce requests with hostile numbers (NaN, ±Inf,
//! ±1e308, subnormals, values at and just past the accepted ranges), wrong
//! vector lengths, degenerate hulls and odd enum values go through the
//! protobuf→domain conversion, the validation and the planner. Each is
//! either refused with a client error or answered with finite numbers only;
//! never a panic, never INTERNAL. Unlike the `reproduce_request` fuzz target
//! (same skills, same checks), it runs under the default limits and its
//! requests name only skills that exist, so NOT_FOUND counts as a failure.
use std::sync::Arc;

use lfd_fuzz_checks::{finite, train_small_skill};
use lfd_proto::v1 as pb;
use lfd_service::{Engine, EngineError, Limits, convert};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e308),
        Just(-1e308),
        Just(0.0),
        Just(-0.0),
        Just(5e-324),
        Just(10.0),
        Just(10.000001),
        Just(1.0),
        Just(1.000001),
        -0.2f64..0.2,
        -0.2f64..0.2,
        0.0f64..0.05,
        0.0f64..0.05,
    ]
}

fn numbers(max: usize) -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec(number(), 0..=max)
}

fn obstacle() -> impl Strategy<Value = pb::Obstacle> {
    use pb::obstacle::Shape;
    let shape = prop_oneof![
        (numbers(4), number())
            .prop_map(|(center, radius)| Some(Shape::Sphere(pb::Sphere { center, radius }))),
        (numbers(4), numbers(4), number(), numbers(5)).prop_map(
            |(center, half_extents, yaw, orientation)| {
                Some(Shape::Box(pb::Box {
                    center,
                    half_extents,
                    yaw,
                    orientation,
                }))
            }
        ),
        (numbers(4), numbers(4), number())
            .prop_map(|(a, b, radius)| Some(Shape::Capsule(pb::Capsule { a, b, radius }))),
        numbers(16).prop_map(|points| Some(Shape::ConvexHull(pb::ConvexHull { points }))),
        // degenerate hulls: copies of one point, points on a line
        (number(), number(), 3usize..8).prop_map(|(x, y, n)| {
            Some(Shape::ConvexHull(pb::ConvexHull {
                points: [x, y].repeat(n),
            }))
        }),
        (number(), 3usize..6).prop_map(|(x, n)| {
            Some(Shape::ConvexHull(pb::ConvexHull {
                points: (0..n)
                    .flat_map(|i| [x * i as f64, 0.0, 0.01 * i as f64])
                    .collect(),
            }))
        }),
        Just(None),
    ];
    (prop_oneof![Just(String::new()), "[a-z]{1,4}"], shape).prop_map(|(id, shape)| pb::Obstacle {
        id,
        shape,
        height: None,
    })
}

fn request() -> impl Strategy<Value = pb::ReproduceRequest> {
    (
        prop_oneof![Just("flat"), Just("solid")],
        numbers(4),
        numbers(4),
        proptest::collection::vec(obstacle(), 0..4),
        (
            proptest::option::of(number()),
            proptest::option::of(number()),
            number(),
        ),
        prop_oneof![1 => Just(-1), 1 => Just(1), 1 => Just(10_001), 12 => 2i32..30],
        prop_oneof![1 => Just(-1), 1 => Just(5), 12 => 0i32..5],
    )
        .prop_map(
            |(name, start, goal, obstacles, (tool_radius, margin, confidence), steps, method)| {
                pb::ReproduceRequest {
                    name: name.into(),
                    revision: 0,
                    start,
                    goal,
                    obstacles,
                    tool_radius,
                    margin,
                    steps,
                    method,
                    confidence,
                    whole_arm: false,
                }
            },
        )
}

#[test]
fn hostile_reproduce_requests_are_refused_or_finite() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("skills.redb");
    let engine = rt.block_on(async {
        let store = lfd_service::open_store(path.to_str().expect("utf-8 path"))
            .await
            .expect("store");
        let engine = Engine::new(Arc::clone(&store), Limits::default());
        for (id, dim) in [("flat", 2), ("solid", 3)] {
            train_small_skill(&engine, id, dim)
                .await
                .unwrap_or_else(|e| panic!("training {id}: {e}"));
        }
        engine
    });
    let mut runner = TestRunner::new(Config {
        cases: 1000,
        failure_persistence: None,
        ..Config::default()
    });
    let (answered, refused) = (std::cell::Cell::new(0usize), std::cell::Cell::new(0usize));
    runner
        .run(&request(), |req| {
            let out =
                convert::reproduce_from_pb(req).and_then(|r| rt.block_on(engine.reproduce(r)));
            match out {
                Ok(o) => {
                    answered.set(answered.get() + 1);
                    prop_assert!(
                        finite(&o.reproduction.trajectory),
                        "non-finite trajectory in an answer"
                    );
                    prop_assert!(
                        finite(&o.reproduction.reference),
                        "non-finite reference in an answer"
                    );
                }
                Err(e) => {
                    refused.set(refused.get() + 1);
                    if std::env::var_os("HOSTILE_DEBUG").is_some() {
                        eprintln!("refused: {e}");
                    }
                    prop_assert!(
                        matches!(
                            e,
                            EngineError::InvalidArgument(_) | EngineError::FailedPrecondition(_)
                        ),
                        "{e:?}"
                    );
                    prop_assert!(e.to_string().len() < 1024);
                }
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    // both outcomes are exercised
    assert!(
        answered.get() > 0 && refused.get() > 0,
        "answered {}, refused {}",
        answered.get(),
        refused.get()
    );
}
