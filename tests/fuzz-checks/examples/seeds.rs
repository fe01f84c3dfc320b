//! Writes the protobuf seed inputs of the request targets into
//! `fuzz/corpus/<target>/seed-*.bin`: `cargo run -p lfd-fuzz-checks --example seeds`.
//! The seeds are valid requests on the fuzzing skills (`flat`, 2-D; `solid`,
//! 3-D) with every obstacle shape, so that the fuzzer starts from inputs
//! that reach the planner.
use std::path::Path;

use lfd_proto::v1 as pb;
use pb::obstacle::Shape;
use prost::Message;

fn sphere(id: &str, center: Vec<f64>, radius: f64) -> pb::Obstacle {
    pb::Obstacle {
        id: id.into(),
        shape: Some(Shape::Sphere(pb::Sphere { center, radius })),
        height: None,
    }
}

fn shapes(dim: usize) -> Vec<pb::Obstacle> {
    let p = |x: f64, y: f64, z: f64| {
        if dim == 2 { vec![x, y] } else { vec![x, y, z] }
    };
    let mut hull = vec![p(0.05, 0.05, 0.0), p(0.06, 0.05, 0.0), p(0.05, 0.06, 0.0)];
    if dim == 3 {
        hull.push(p(0.05, 0.05, 0.01));
    }
    vec![
        sphere("s", p(0.07, 0.05, 0.02), 0.008),
        pb::Obstacle {
            id: "b".into(),
            shape: Some(Shape::Box(pb::Box {
                center: p(0.03, 0.01, 0.01),
                half_extents: p(0.005, 0.004, 0.003),
                yaw: if dim == 2 { 0.3 } else { 0.0 },
                orientation: if dim == 3 {
                    vec![0.0, 0.0, 0.38, 0.92]
                } else {
                    vec![]
                },
            })),
            height: None,
        },
        pb::Obstacle {
            id: String::new(),
            shape: Some(Shape::Capsule(pb::Capsule {
                a: p(0.09, 0.07, 0.02),
                b: p(0.1, 0.09, 0.03),
                radius: 0.004,
            })),
            height: None,
        },
        pb::Obstacle {
            id: "h".into(),
            shape: Some(Shape::ConvexHull(pb::ConvexHull {
                points: hull.concat(),
            })),
            height: None,
        },
    ]
}

fn reproduce(
    name: &str,
    dim: usize,
    method: pb::PlanningMethod,
    all: bool,
) -> pb::ReproduceRequest {
    let (start, goal) = if dim == 2 {
        (vec![0.0, 0.0], vec![0.12, 0.1])
    } else {
        (vec![0.0, 0.0, 0.0], vec![0.12, 0.1, 0.03])
    };
    pb::ReproduceRequest {
        name: name.into(),
        revision: 0,
        start: if all { start } else { vec![] },
        goal: if all { goal } else { vec![] },
        obstacles: if all {
            shapes(dim)
        } else {
            vec![sphere("o1", vec![0.06; dim], 0.01)]
        },
        tool_radius: all.then_some(0.004),
        margin: all.then_some(0.001),
        steps: if all { 40 } else { 0 },
        method: method as i32,
        confidence: if all { 2.0 } else { 0.0 },
        whole_arm: false,
    }
}

fn write(dir: &Path, target: &str, name: &str, bytes: &[u8]) {
    let d = dir.join(target);
    std::fs::create_dir_all(&d).expect("corpus directory");
    std::fs::write(d.join(format!("seed-{name}.bin")), bytes).expect("seed file");
}

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus");
    use pb::PlanningMethod as M;
    for (i, (name, dim, method, all)) in [
        ("flat", 2, M::Adaptive, true),
        ("skills/flat", 2, M::PaperEq27, false),
        ("flat", 2, M::ClassicApf, true),
        ("solid", 3, M::Adaptive, true),
        ("skills/solid", 3, M::None, false),
        ("solid", 3, M::Unspecified, true),
    ]
    .into_iter()
    .enumerate()
    {
        let r = reproduce(name, dim, method, all);
        write(
            &dir,
            "reproduce_request",
            &format!("reproduce-{i}"),
            &r.encode_to_vec(),
        );
    }
    // Whole-arm with heights: refused (the fuzzing skills have no robot).
    let mut r = reproduce("flat", 2, M::Adaptive, true);
    r.whole_arm = true;
    r.obstacles[0].height = Some(0.2);
    write(&dir, "reproduce_request", "whole-arm", &r.encode_to_vec());

    // Track streams: an opening, then scene updates (length-delimited).
    for (i, dim) in [2usize, 3].into_iter().enumerate() {
        let r = reproduce(
            if dim == 2 { "flat" } else { "solid" },
            dim,
            M::Adaptive,
            true,
        );
        let open = pb::TrackOpen {
            name: r.name,
            revision: 0,
            start: r.start,
            goal: r.goal,
            obstacles: r.obstacles,
            velocities: vec![pb::ObstacleVelocity {
                obstacle_id: "s".into(),
                velocity: vec![0.01; dim],
                estimated: false,
            }],
            tool_radius: r.tool_radius,
            margin: r.margin,
            steps: 40,
            confidence: 2.0,
            max_speed: Some(0.2),
            max_acceleration: Some(1.0),
            control_period: Some(0.01),
            horizon: Some(1.0),
        };
        let mut stream = pb::TrackRequest {
            request: Some(pb::track_request::Request::Open(open)),
        }
        .encode_length_delimited_to_vec();
        for k in 1..=3 {
            let update = pb::SceneUpdate {
                t: 0.1 * k as f64,
                obstacles: vec![sphere("s", vec![0.07 + 0.001 * k as f64; dim], 0.008)],
                velocities: vec![pb::ObstacleVelocity {
                    obstacle_id: "s".into(),
                    velocity: vec![0.01; dim],
                    estimated: true,
                }],
                position: vec![0.01 * k as f64; dim],
            };
            stream.extend(
                pb::TrackRequest {
                    request: Some(pb::track_request::Request::Update(update)),
                }
                .encode_length_delimited_to_vec(),
            );
        }
        write(&dir, "track_messages", &format!("track-{i}"), &stream);
    }

    // Skill messages: a tag byte, then the message.
    let tagged = |tag: u8, m: Vec<u8>| [vec![tag], m].concat();
    let create = pb::CreateSkillRequest {
        skill_id: "reach".into(),
        skill: Some(pb::Skill {
            dimension: 2,
            description: "a reach".into(),
            ..Default::default()
        }),
    };
    write(
        &dir,
        "skill_messages",
        "create",
        &tagged(0, create.encode_to_vec()),
    );
    let upload = pb::UploadDemonstrationsRequest {
        skill: "skills/reach".into(),
        etag: String::new(),
        replace: true,
        chunk: Some(pb::DemonstrationChunk {
            demonstration_id: "d0".into(),
            space: pb::SampleSpace::Task as i32,
            joint_names: vec![],
            samples: (0..5)
                .map(|i| pb::Sample {
                    t: 0.1 * i as f64,
                    values: vec![0.01 * i as f64, 0.02 * i as f64],
                })
                .collect(),
        }),
    };
    write(
        &dir,
        "skill_messages",
        "upload",
        &tagged(1, upload.encode_to_vec()),
    );
    let joint = pb::UploadDemonstrationsRequest {
        chunk: Some(pb::DemonstrationChunk {
            demonstration_id: "j0".into(),
            space: pb::SampleSpace::Joint as i32,
            joint_names: (0..7).map(|i| format!("right_j{i}")).collect(),
            samples: vec![pb::Sample {
                t: 0.0,
                values: vec![0.0; 7],
            }],
        }),
        ..Default::default()
    };
    write(
        &dir,
        "skill_messages",
        "upload-joint",
        &tagged(1, joint.encode_to_vec()),
    );
    for (i, components) in [
        Some(pb::training_config::Components::FixedComponents(3)),
        Some(pb::training_config::Components::Selection(
            pb::ModelSelection {
                criterion: pb::Criterion::Aic as i32,
                min_components: 2,
                max_components: 5,
            },
        )),
    ]
    .into_iter()
    .enumerate()
    {
        let train = pb::TrainSkillRequest {
            name: "skills/reach".into(),
            etag: String::new(),
            config: Some(pb::TrainingConfig {
                components,
                seed: 7,
                max_iterations: 50,
                tolerance: Some(1e-4),
                regularization: Some(1e-6),
                restarts: 2,
                resample_points: 100,
                dtw_window: 0.1,
                exclude_outliers: i == 1,
                warm_start: false,
            }),
        };
        write(
            &dir,
            "skill_messages",
            &format!("train-{i}"),
            &tagged(2, train.encode_to_vec()),
        );
    }
    for (i, o) in shapes(3).into_iter().enumerate() {
        write(
            &dir,
            "skill_messages",
            &format!("obstacle-{i}"),
            &tagged(3, o.encode_to_vec()),
        );
    }
}
