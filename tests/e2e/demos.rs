//! Demonstration management over real gRPC and through the `lfd` CLI:
//! `ListDemonstrations` (DTW distance to the mean, outlier flags),
//! `DeleteDemonstrations` (a new untrained revision; bad input changes
//! nothing), and training with `exclude_outliers` and `warm_start`.
use std::path::PathBuf;
use std::process::{Command, Output};

use lfd_proto::v1 as pb;
use serde_json::Value;
use tonic::Code;

use crate::common::{self, Client, InProc};

/// The test scenario's three demonstrations plus a copy of the first shifted
/// 5 cm in y (the last one, id `d3`).
fn demos_with_a_shifted_copy() -> Vec<Vec<Vec<f64>>> {
    let mut demos = common::scenario("sweep-0.json").demos;
    let shifted = demos[0]
        .iter()
        .map(|r| vec![r[0], r[1], r[2] + 0.05])
        .collect();
    demos.push(shifted);
    demos
}

async fn list(c: &mut Client, name: &str, revision: u64) -> pb::ListDemonstrationsResponse {
    c.list_demonstrations(pb::ListDemonstrationsRequest {
        name: name.into(),
        revision,
    })
    .await
    .expect("list demonstrations")
    .into_inner()
}

async fn delete(
    c: &mut Client,
    name: &str,
    ids: &[&str],
    etag: &str,
) -> Result<pb::DeleteDemonstrationsResponse, tonic::Status> {
    c.delete_demonstrations(pb::DeleteDemonstrationsRequest {
        name: name.into(),
        ids: ids.iter().map(|s| s.to_string()).collect(),
        etag: etag.into(),
    })
    .await
    .map(|r| r.into_inner())
}

/// Trains with `config`; the final skill.
async fn train(
    c: &mut Client,
    name: &str,
    config: pb::TrainingConfig,
) -> Result<pb::Skill, tonic::Status> {
    let mut stream = c
        .train_skill(pb::TrainSkillRequest {
            name: name.into(),
            etag: String::new(),
            config: Some(config),
        })
        .await?
        .into_inner();
    while let Some(m) = stream.message().await? {
        if let Some(pb::train_skill_response::Event::Skill(s)) = m.event {
            return Ok(s);
        }
    }
    Err(tonic::Status::internal(
        "training stream ended without a skill",
    ))
}

fn fixed(k: i32) -> pb::TrainingConfig {
    pb::TrainingConfig {
        components: Some(pb::training_config::Components::FixedComponents(k)),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn list_flag_delete_and_retrain_over_grpc() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let s = common::create(&mut c, "demos-grpc", 2).await;
    let name = s.name.clone();
    common::upload(&mut c, &name, &s.etag, &demos_with_a_shifted_copy())
        .await
        .expect("upload");

    // The listing: the shifted copy, and only it, is an outlier.
    let l = list(&mut c, &name, 0).await;
    let (rev, etag) = common::version(&mut c, &name).await;
    assert_eq!((l.revision, l.etag.as_str()), (rev, etag.as_str()));
    assert_eq!(l.name, name);
    assert_eq!(l.outlier_threshold, 3.5);
    let ids: Vec<&str> = l.demonstrations.iter().map(|d| d.id.as_str()).collect();
    assert_eq!(ids, ["d0", "d1", "d2", "d3"]);
    let flagged: Vec<&str> = l
        .demonstrations
        .iter()
        .filter(|d| d.outlier)
        .map(|d| d.id.as_str())
        .collect();
    assert_eq!(flagged, ["d3"], "{l:#?}");
    let off = &l.demonstrations[3];
    assert!(off.outlier_score > 3.5, "{off:?}");
    // A quarter of the 5 cm shift went into the mean (3.75 cm left); DTW
    // slides along the sloped path to come closer still.
    assert!(
        off.dtw_distance > 0.025 && off.dtw_distance < 0.05,
        "{off:?}"
    );
    for d in &l.demonstrations[..3] {
        assert!(
            d.outlier_score < 3.5 && d.dtw_distance < off.dtw_distance / 2.0,
            "{d:?}"
        );
        assert!(
            d.samples > 300 && d.duration_s > 1.0 && d.path_length > 0.05,
            "{d:?}"
        );
    }
    assert!((off.path_length - l.demonstrations[0].path_length).abs() < 1e-9);
    assert_eq!(off.samples, l.demonstrations[0].samples);

    // Train with the outliers left out.
    let trained = train(
        &mut c,
        &name,
        pb::TrainingConfig {
            exclude_outliers: true,
            ..fixed(6)
        },
    )
    .await
    .expect("train excluding outliers");
    let rep = trained.training_report.clone().unwrap();
    assert_eq!(rep.excluded_demonstration_ids, ["d3"]);
    assert_eq!(rep.demonstration_ids, ["d0", "d1", "d2"]);
    assert!(!rep.warm_started);
    assert_eq!(trained.state, pb::SkillState::Trained as i32);
    let trained_rev = trained.revision;

    // Every bad deletion is refused with its code and changes nothing.
    let cases: Vec<(Vec<&str>, &str, Code, &str)> = vec![
        (vec![], "", Code::InvalidArgument, "no demonstration ids"),
        (vec!["d3", "nope"], "", Code::NotFound, "\"nope\""),
        (vec!["d3", "d3"], "", Code::InvalidArgument, "twice"),
        (vec![""], "", Code::InvalidArgument, "empty"),
        (vec!["d3"], "1-stale", Code::Aborted, "etag"),
        (
            vec!["d0", "d1", "d2", "d3"],
            "",
            Code::FailedPrecondition,
            "all 4",
        ),
    ];
    for (ids, etag, code, words) in cases {
        let e = delete(&mut c, &name, &ids, etag).await.unwrap_err();
        assert_eq!(e.code(), code, "{ids:?}: {}", e.message());
        assert!(e.message().contains(words), "{ids:?}: {}", e.message());
        let now = common::latest(&mut c, &name).await;
        assert_eq!(now.revision, trained_rev, "{ids:?} wrote a revision");
        assert_eq!(now.demonstrations.len(), 4);
        assert_eq!(now.state, pb::SkillState::Trained as i32);
    }
    let e = delete(&mut c, "skills/demos-nobody", &["d0"], "")
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{}", e.message());
    let e = delete(&mut c, "skills/Bad Name", &["d0"], "")
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
    let e = c
        .list_demonstrations(pb::ListDemonstrationsRequest {
            name: name.clone(),
            revision: 99,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{}", e.message());

    // Delete the outlier under the current etag: a new revision, untrained.
    let etag = common::latest(&mut c, &name).await.etag;
    let r = delete(&mut c, &name, &["d3"], &etag)
        .await
        .expect("delete d3");
    assert_eq!(r.deleted_ids, ["d3"]);
    let after = r.skill.unwrap();
    assert_eq!(after.revision, trained_rev + 1);
    assert_eq!(after.state, pb::SkillState::Untrained as i32);
    assert!(after.model.is_none() && after.training_report.is_none());
    let ids: Vec<&str> = after.demonstrations.iter().map(|d| d.id.as_str()).collect();
    assert_eq!(ids, ["d0", "d1", "d2"]);
    let e = c
        .reproduce(common::reproduce_request(
            &name,
            &common::scenario("sweep-0.json"),
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{}", e.message());
    assert!(
        list(&mut c, &name, 0)
            .await
            .demonstrations
            .iter()
            .all(|d| !d.outlier)
    );
    // The trained revision still holds it (and its model).
    let old = list(&mut c, &name, trained_rev).await;
    assert_eq!(old.demonstrations.len(), 4);
    assert!(old.demonstrations[3].outlier);

    // Warm start: from the model of the revision trained before the deletion.
    let e = train(
        &mut c,
        &name,
        pb::TrainingConfig {
            warm_start: true,
            ..fixed(6)
        },
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
    let warm = train(
        &mut c,
        &name,
        pb::TrainingConfig {
            warm_start: true,
            ..Default::default()
        },
    )
    .await
    .expect("warm start");
    let rep = warm.training_report.clone().unwrap();
    assert!(rep.warm_started);
    assert_eq!(rep.warm_start_revision, trained_rev);
    assert_eq!(rep.components, 6);
    assert_eq!(rep.scores.len(), 1);
    assert_eq!(rep.demonstration_ids, ["d0", "d1", "d2"]);
    assert!(rep.excluded_demonstration_ids.is_empty());
    assert_eq!(warm.state, pb::SkillState::Trained as i32);
    let sc = common::scenario("sweep-0.json");
    let rr = c
        .reproduce(common::reproduce_request(&name, &sc))
        .await
        .expect("reproduce after warm start")
        .into_inner();
    let v = rr.verification.unwrap();
    assert!(v.success, "{}", v.reason);
    // The warm-started model fits about as well as a cold one.
    let cold = train(&mut c, &name, fixed(6)).await.expect("cold retrain");
    let cold_rep = cold.training_report.unwrap();
    assert!(!cold_rep.warm_started && cold_rep.warm_start_revision == 0);
    assert!(
        rep.mean_log_likelihood
            > cold_rep.mean_log_likelihood - 0.05 * cold_rep.mean_log_likelihood.abs(),
        "warm {} cold {}",
        rep.mean_log_likelihood,
        cold_rep.mean_log_likelihood
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn warm_start_needs_a_model_and_small_sets_have_no_outliers() {
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let s = common::create(&mut c, "demos-small", 2).await;
    let all = demos_with_a_shifted_copy();
    let two = vec![all[0].clone(), all[3].clone()];
    common::upload(&mut c, &s.name, &s.etag, &two)
        .await
        .expect("upload");
    // Two demonstrations 5 cm apart: neither is an outlier.
    let l = list(&mut c, &s.name, 0).await;
    assert_eq!(l.demonstrations.len(), 2);
    assert!(l.demonstrations.iter().all(|d| !d.outlier), "{l:#?}");
    // Each is about half the shift from the mean (less where DTW slides
    // along the sloped path to meet it).
    for d in &l.demonstrations {
        assert!(d.dtw_distance > 0.012 && d.dtw_distance < 0.026, "{l:#?}");
    }
    // Never trained: nothing to warm-start from.
    let e = train(
        &mut c,
        &s.name,
        pb::TrainingConfig {
            warm_start: true,
            ..Default::default()
        },
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{}", e.message());
    assert!(e.message().contains("warm"), "{}", e.message());
    // Excluding outliers with none to exclude trains on everything.
    let t = train(
        &mut c,
        &s.name,
        pb::TrainingConfig {
            exclude_outliers: true,
            ..fixed(3)
        },
    )
    .await
    .expect("train");
    let rep = t.training_report.unwrap();
    assert!(rep.excluded_demonstration_ids.is_empty());
    assert_eq!(rep.demonstration_ids.len(), 2);
    // An empty skill lists nothing.
    let e = common::create(&mut c, "demos-empty", 2).await;
    assert!(list(&mut c, &e.name, 0).await.demonstrations.is_empty());
}

/// The built `lfd` binary next to this test's `deps/` directory.
fn lfd_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let p = exe.parent().unwrap().parent().unwrap().join("lfd");
    assert!(
        p.is_file(),
        "{} not built: run `cargo build --workspace --all-targets` first",
        p.display()
    );
    p
}

fn lfd(server: &str, args: &[&str]) -> Output {
    Command::new(lfd_binary())
        .args(args)
        .args(["--server", server])
        .env_remove("LFD_SERVER")
        .output()
        .expect("lfd runs")
}

fn one_json(o: &Output) -> Value {
    let text = String::from_utf8(o.stdout.clone()).expect("utf-8 stdout");
    let mut it = serde_json::Deserializer::from_str(&text).into_iter::<Value>();
    let v = it.next().expect("one JSON document").expect("valid JSON");
    assert!(it.next().is_none(), "more than one JSON document:\n{text}");
    v
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cli_demo_list_rm_and_train_flags() {
    let srv = InProc::start().await;
    let url = srv.handle.url();
    let dir = tempfile::tempdir().unwrap();
    let mut files = vec![];
    for (i, d) in demos_with_a_shifted_copy().iter().enumerate() {
        let mut text = String::from("t,x,y\n");
        for r in d {
            text.push_str(&format!("{},{},{}\n", r[0], r[1], r[2]));
        }
        let p = dir.path().join(if i == 3 {
            "shifted.csv".to_string()
        } else {
            format!("demo-{i}.csv")
        });
        std::fs::write(&p, text).unwrap();
        files.push(p.display().to_string());
    }
    let run = |args: &[&str]| {
        let url = url.clone();
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        async move {
            tokio::task::spawn_blocking(move || {
                let a: Vec<&str> = args.iter().map(String::as_str).collect();
                lfd(&url, &a)
            })
            .await
            .unwrap()
        }
    };
    let o = run(&["skill", "create", "cli-demos"]).await;
    assert!(o.status.success(), "{}", stderr(&o));
    let mut up = vec!["demo", "upload", "cli-demos"];
    up.extend(files.iter().map(String::as_str));
    let o = run(&up).await;
    assert!(o.status.success(), "{}", stderr(&o));

    // --json: one array, one object per demonstration with the figures.
    let o = run(&["demo", "list", "cli-demos", "--json"]).await;
    assert!(o.status.success(), "{}", stderr(&o));
    let v = one_json(&o);
    let arr = v.as_array().expect("a JSON array");
    assert_eq!(arr.len(), 4);
    for d in arr {
        for k in [
            "id",
            "samples",
            "duration",
            "path_length",
            "dtw_distance",
            "outlier",
            "outlier_score",
        ] {
            assert!(d.get(k).is_some(), "{k} missing: {d}");
        }
    }
    let flagged: Vec<&str> = arr
        .iter()
        .filter(|d| d["outlier"] == true)
        .map(|d| d["id"].as_str().unwrap())
        .collect();
    assert_eq!(flagged, ["shifted"], "{v:#}");
    // The table names the outlier.
    let o = run(&["demo", "list", "cli-demos"]).await;
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    let line = table
        .lines()
        .find(|l| l.starts_with("shifted"))
        .expect("a row for shifted");
    assert!(line.trim_end().ends_with("yes"), "{table}");
    assert!(table.contains("1 outlier(s)"), "{table}");

    // --exclude-outliers: the report names it.
    let o = run(&[
        "train",
        "cli-demos",
        "--components",
        "6",
        "--exclude-outliers",
        "--json",
    ])
    .await;
    assert!(o.status.success(), "{}", stderr(&o));
    let rep = &one_json(&o)["training_report"];
    assert_eq!(
        rep["excluded_demonstration_ids"],
        serde_json::json!(["shifted"]),
        "{rep}"
    );

    // rm: an unknown id fails with the id named, exit 1, nothing on stdout.
    let o = run(&["demo", "rm", "cli-demos", "shifted", "nope"]).await;
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
    assert!(
        stderr(&o).contains("NOT_FOUND") && stderr(&o).contains("nope"),
        "{}",
        stderr(&o)
    );
    let o = run(&["demo", "rm", "cli-demos"]).await;
    assert_eq!(
        o.status.code(),
        Some(1),
        "an rm without ids must be a usage error"
    );
    let o = run(&["demo", "rm", "cli-demos", "shifted", "--json"]).await;
    assert!(o.status.success(), "{}", stderr(&o));
    let v = one_json(&o);
    assert_eq!(v["deleted_ids"], serde_json::json!(["shifted"]));
    assert_eq!(v["skill"]["state"], "untrained", "{v}");
    assert_eq!(v["skill"]["demonstrations"].as_array().unwrap().len(), 3);

    // --warm-start, with and without a conflicting K.
    let o = run(&["train", "cli-demos", "--warm-start", "--components", "4"]).await;
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let o = run(&["train", "cli-demos", "--warm-start", "--json"]).await;
    assert!(o.status.success(), "{}", stderr(&o));
    let v = one_json(&o);
    assert_eq!(v["state"], "trained");
    assert_eq!(v["training_report"]["warm_started"], true, "{v}");
    assert_eq!(v["training_report"]["components"], 6);
    let o = run(&["train", "cli-demos", "--warm-start"]).await;
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("warm-started from the model of revision"));
    // A skill never trained cannot warm-start: exit 1 with the reason.
    let o = run(&["skill", "create", "cli-cold"]).await;
    assert!(o.status.success());
    let o = run(&["demo", "upload", "cli-cold", &files[0]]).await;
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&["train", "cli-cold", "--warm-start"]).await;
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("FAILED_PRECONDITION"), "{}", stderr(&o));
}

/// A disc of 15 mm radius on the table, `height` tall (whole-arm requests).
fn disc(id: &str, height: Option<f64>, center: [f64; 2]) -> pb::Obstacle {
    pb::Obstacle {
        id: id.into(),
        height,
        shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
            center: center.to_vec(),
            radius: 0.015,
        })),
    }
}

/// `Reproduce` of the skill `taught` around one obstacle.
async fn reproduce_taught(
    c: &mut Client,
    obstacle: pb::Obstacle,
    whole_arm: bool,
) -> pb::ReproduceResponse {
    c.reproduce(pb::ReproduceRequest {
        name: "skills/taught".into(),
        obstacles: vec![obstacle],
        whole_arm,
        ..Default::default()
    })
    .await
    .unwrap()
    .into_inner()
}

/// Joint-space demonstrations (`right_j0..6`, as a hand-guided Sawyer records
/// them) through the whole path: upload onto a skill bound to the Sawyer and
/// a table, FK into the table frame, training, and a whole-arm reproduction
/// around a flat obstacle on the path, whose joint trajectory puts the tool,
/// by FK of its joints, on the planned path with the tool pointing down.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn joint_space_demonstrations_train_and_reproduce_with_the_whole_arm() {
    use lfd_kinematics::nalgebra::Vector3;
    use lfd_kinematics::{IkTarget, OrientationTarget, sawyer};
    let srv = InProc::start().await;
    let mut c = srv.client().await;
    let table = [0.65, 0.0, 0.05];
    c.create_skill(pb::CreateSkillRequest {
        skill_id: "taught".into(),
        skill: Some(pb::Skill {
            dimension: 2,
            robot: Some(pb::RobotBinding {
                model: "sawyer".into(),
                urdf: String::new(),
                tip_frame: "right_hand".into(),
                table: Some(pb::TableFrame {
                    origin: table.to_vec(),
                    yaw: 0.0,
                }),
            }),
            ..Default::default()
        }),
    })
    .await
    .unwrap();

    // Three taught sweeps over the table, recorded as joint angles (IK of the
    // tool path, tool down, each sample seeded from the previous one).
    let chain = sawyer::chain("right_hand").unwrap();
    let opts = sawyer::ik_options();
    let mut uploads = vec![];
    let mut task_paths = vec![];
    for k in 0..3 {
        let n = 50;
        let path: Vec<(f64, [f64; 2])> = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                let bump = 0.03 * (std::f64::consts::PI * s).sin() * (1.0 + 0.2 * k as f64);
                (4.0 * s, [-0.12 + 0.24 * s, -0.1 + 0.2 * s + bump])
            })
            .collect();
        let targets: Vec<IkTarget> = path
            .iter()
            .map(|(_, p)| IkTarget {
                position: Vector3::new(table[0] + p[0], table[1] + p[1], table[2]),
                orientation: OrientationTarget::Full(sawyer::tool_down(0.0)),
            })
            .collect();
        let joints = chain.ik_path(&targets, &sawyer::NEUTRAL, &opts).unwrap();
        uploads.push(pb::UploadDemonstrationsRequest {
            skill: "skills/taught".into(),
            chunk: Some(pb::DemonstrationChunk {
                demonstration_id: format!("hand-{k}"),
                space: pb::SampleSpace::Joint as i32,
                joint_names: sawyer::JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
                samples: path
                    .iter()
                    .zip(&joints)
                    .map(|((t, _), q)| pb::Sample {
                        t: *t,
                        values: q.q.clone(),
                    })
                    .collect(),
            }),
            ..Default::default()
        });
        task_paths.push(path);
    }
    let up = c
        .upload_demonstrations(futures::stream::iter(uploads))
        .await
        .unwrap()
        .into_inner();
    let skill = up.skill.unwrap();
    assert_eq!(skill.demonstrations.len(), 3);
    assert!(
        skill
            .demonstrations
            .iter()
            .all(|d| d.space == pb::SampleSpace::Joint as i32 && d.samples == 50)
    );
    // The server's FK put the samples back on the taught path, in the table frame.
    let listed = c
        .list_demonstrations(pb::ListDemonstrationsRequest {
            name: "skills/taught".into(),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(listed.demonstrations.len(), 3);
    for d in &listed.demonstrations {
        assert!(
            (d.duration_s - 4.0).abs() < 1e-9,
            "{}: {} s",
            d.id,
            d.duration_s
        );
    }

    let mut stream = c
        .train_skill(pb::TrainSkillRequest {
            name: "skills/taught".into(),
            config: Some(pb::TrainingConfig {
                components: Some(pb::training_config::Components::FixedComponents(3)),
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    while stream.message().await.unwrap().is_some() {}

    let r = reproduce_taught(&mut c, disc("coaster", Some(0.005), [0.0, 0.02]), true).await;
    let v = r.verification.clone().unwrap();
    assert!(v.success, "{}", v.reason);
    assert!(v.min_clearance >= 0.001 - 1e-9, "{}", v.min_clearance);
    let arm = v.arm_min_clearance.expect("whole-arm clearance");
    assert!(arm >= 0.001 - 1e-9, "{arm} at {}", v.worst_link);
    // The start is the taught one: the mean of the demonstrations' first samples.
    let start = &r.trajectory[0].position;
    assert!(
        (start[0] + 0.12).abs() < 2e-3 && (start[1] + 0.1).abs() < 2e-3,
        "{start:?}"
    );
    let jt = r
        .joint_trajectory
        .clone()
        .expect("joint trajectory of a whole-arm answer");
    assert_eq!(jt.joint_names.len(), 7);
    assert_eq!(jt.points.len(), r.trajectory.len());
    assert!(
        jt.max_tool_tilt <= 1f64.to_radians(),
        "{}",
        jt.max_tool_tilt
    );
    assert!(jt.bent_for_link.is_empty(), "{}", jt.bent_for_link);
    // executed within the default joint limits: never faster than the answer
    let answer_s = r.trajectory.last().unwrap().t;
    assert!(
        jt.executed_duration >= answer_s - 1e-9 && jt.executed_duration.is_finite(),
        "{} s for a {answer_s} s answer",
        jt.executed_duration
    );
    let on_path = |jt: &pb::JointTrajectory, r: &pb::ReproduceResponse| {
        for (p, w) in jt.points.iter().zip(&r.trajectory) {
            let tool = chain.fk(&p.positions).unwrap().translation.vector;
            let d = ((tool.x - table[0] - w.position[0]).powi(2)
                + (tool.y - table[1] - w.position[1]).powi(2)
                + (tool.z - table[2]).powi(2))
            .sqrt();
            assert!(
                d < 2e-3,
                "FK of the joints is {d} m from the waypoint at {} s",
                w.t
            );
        }
    };
    on_path(&jt, &r);

    // A 10 cm cup beside the path: the tool passes it with room to spare,
    // the hand above the tool would not; the answer bends the tool path.
    let beside = [-0.0205, 0.0606];
    let straight = reproduce_taught(&mut c, disc("cup", None, beside), false).await;
    let sv = straight.verification.unwrap();
    assert!(sv.success, "{}", sv.reason);
    let r = reproduce_taught(&mut c, disc("cup", Some(0.1), beside), true).await;
    let v = r.verification.clone().unwrap();
    assert!(v.success, "{}", v.reason);
    let jt = r.joint_trajectory.clone().expect("joint trajectory");
    assert_eq!(jt.bent_for_obstacle, "cup");
    assert!(!jt.bent_for_link.is_empty());
    let arm = v.arm_min_clearance.expect("whole-arm clearance");
    assert!(arm >= 0.001 - 1e-9, "{arm} at {}", v.worst_link);
    let tool_cup = |v: &pb::Verification| {
        v.clearances
            .iter()
            .find(|c| c.obstacle_id == "cup" && c.link.is_empty())
            .map(|c| c.clearance)
            .unwrap()
    };
    assert!(
        tool_cup(&v) > tool_cup(&sv),
        "the tool path did not move away from the cup: {} against {}",
        tool_cup(&v),
        tool_cup(&sv)
    );
    assert!(jt.max_tool_tilt <= 1f64.to_radians());
    on_path(&jt, &r);

    // On the far side of the path the forearm reaches over the cup; whatever
    // the answer, it is not a false claim.
    let r = reproduce_taught(&mut c, disc("cup", Some(0.1), [0.0205, 0.0114]), true).await;
    let v = r.verification.unwrap();
    let arm = v.arm_min_clearance.expect("whole-arm clearance");
    if v.success {
        assert!(arm >= 0.001 - 1e-9, "{arm} at {}", v.worst_link);
    } else {
        assert!(
            v.reason.contains("link") && v.reason.contains("cup"),
            "{}",
            v.reason
        );
    }
}
