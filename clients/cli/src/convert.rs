//! Conversions between the proto messages, the domain types of `lfd-plan`, and
//! the JSON documents the CLI prints (docs/results.md).
//!
//! The "Reproduction result" JSON is built in exactly one place:
//! [`reproduction_json`]; the RPC path first turns the proto response into the
//! domain [`Reproduction`] so both paths share it.
use lfd_plan::{Obstacle, ObstacleClearance, Reproduction, Shape, Verification, Waypoint};
use lfd_proto::v1 as pb;
use serde_json::{Value, json};

/// Domain obstacle → proto obstacle.
pub fn obstacle_to_pb(o: &Obstacle) -> pb::Obstacle {
    use pb::obstacle::Shape as S;
    let shape = match &o.shape {
        Shape::Sphere { center, radius } => S::Sphere(pb::Sphere {
            center: center.clone(),
            radius: *radius,
        }),
        Shape::Box {
            center,
            half_extents,
            yaw,
            orientation,
        } => S::Box(pb::Box {
            center: center.clone(),
            half_extents: half_extents.clone(),
            yaw: *yaw,
            orientation: orientation.map(|q| q.to_vec()).unwrap_or_default(),
        }),
        Shape::Capsule { a, b, radius } => S::Capsule(pb::Capsule {
            a: a.clone(),
            b: b.clone(),
            radius: *radius,
        }),
        Shape::ConvexHull { points } => S::ConvexHull(pb::ConvexHull {
            points: points.iter().flatten().copied().collect(),
        }),
    };
    pb::Obstacle {
        id: o.id.clone(),
        height: None,
        shape: Some(shape),
    }
}

/// Proto waypoints → domain waypoints.
pub fn waypoints(w: &[pb::Waypoint]) -> Vec<Waypoint> {
    w.iter()
        .map(|w| Waypoint {
            t: w.t,
            position: w.position.clone(),
            velocity: w.velocity.clone(),
            acceleration: w.acceleration.clone(),
        })
        .collect()
}

/// Proto Reproduce response → domain reproduction (plus timing `(train_s, reproduce_s)`).
pub fn response_to_domain(r: &pb::ReproduceResponse) -> (Reproduction, (f64, f64)) {
    let verification = verification_to_domain(&r.verification.clone().unwrap_or_default());
    let timing = r
        .timing
        .map(|t| (t.train_s, t.reproduce_s))
        .unwrap_or((0.0, 0.0));
    (
        Reproduction {
            trajectory: waypoints(&r.trajectory),
            reference: waypoints(&r.reference),
            verification,
        },
        timing,
    )
}

/// Proto verification → domain verification (the tool's clearances only;
/// per-link whole-arm entries stay in the proto).
pub fn verification_to_domain(v: &pb::Verification) -> Verification {
    Verification {
        success: v.success,
        min_clearance: v.min_clearance,
        goal_error: v.goal_error,
        max_deviation: v.max_deviation,
        rms_deviation: v.rms_deviation,
        adjusted_components: v.adjusted_components.iter().map(|&i| i as usize).collect(),
        adjusted_means: match v
            .adjusted_means
            .len()
            .checked_div(v.adjusted_components.len())
        {
            Some(d) if d > 0 => v.adjusted_means.chunks(d).map(<[f64]>::to_vec).collect(),
            _ => vec![],
        },
        reason: if v.reason.is_empty() {
            None
        } else {
            Some(v.reason.clone())
        },
        clearances: v
            .clearances
            .iter()
            .filter(|c| c.link.is_empty())
            .map(|c| ObstacleClearance {
                obstacle_id: c.obstacle_id.clone(),
                clearance: c.clearance,
            })
            .collect(),
        max_turn: v.max_turn,
        peak_acceleration: v.peak_acceleration,
        peak_jerk: v.peak_jerk,
        duration_ratio: v.duration_ratio,
    }
}

fn num(x: f64) -> Value {
    serde_json::Number::from_f64(x)
        .map(Value::Number)
        .unwrap_or(Value::Null)
}

/// The reproduction result document (docs/results.md). Built in one place,
/// `lfd_scenario::reproduction_json`, for every path of the CLI.
pub fn reproduction_json(r: &Reproduction, train_s: f64, reproduce_s: f64) -> Value {
    lfd_scenario::reproduction_json(r, train_s, reproduce_s)
}

/// Adds the whole-arm part of a response (when present) to a reproduction
/// result document: `joint_trajectory` (`joint_names`, `points` with `t`,
/// `positions`, `velocities`; `max_tool_tilt`; `executed_duration_s` and
/// `executed_over_demonstrated`), one more entry per link and
/// obstacle in `verification.clearances` (with `link`), and
/// `verification.arm_min_clearance`, `worst_link`, `worst_obstacle`.
pub fn add_whole_arm_json(doc: &mut Value, r: &pb::ReproduceResponse) {
    let Some(jt) = &r.joint_trajectory else {
        return;
    };
    let v = r.verification.clone().unwrap_or_default();
    let clear = |x: f64| {
        num(if x.is_finite() {
            x
        } else {
            lfd_scenario::NO_OBSTACLE_CLEARANCE
        })
    };
    if let Some(list) = doc["verification"]["clearances"].as_array_mut() {
        for c in v.clearances.iter().filter(|c| !c.link.is_empty()) {
            list.push(json!({"obstacle_id": c.obstacle_id, "link": c.link, "clearance": clear(c.clearance)}));
        }
    }
    doc["verification"]["arm_min_clearance"] = clear(v.arm_min_clearance.unwrap_or(f64::INFINITY));
    doc["verification"]["worst_link"] = json!(v.worst_link);
    doc["verification"]["worst_obstacle"] = json!(v.worst_obstacle);
    doc["joint_trajectory"] = json!({
        "joint_names": jt.joint_names,
        "points": jt.points.iter().map(|p| json!({
            "t": p.t, "positions": p.positions, "velocities": p.velocities,
        })).collect::<Vec<_>>(),
        "max_tool_tilt": num(jt.max_tool_tilt),
        "bent_for_link": jt.bent_for_link,
        "bent_for_obstacle": jt.bent_for_obstacle,
        "executed_duration_s": num(jt.executed_duration),
    });
    let demonstrated = r.reference.last().map(|w| w.t).unwrap_or(0.0);
    if demonstrated > 0.0 && jt.executed_duration > 0.0 {
        doc["joint_trajectory"]["executed_over_demonstrated"] =
            num(jt.executed_duration / demonstrated);
    }
}

fn state_name(s: i32) -> &'static str {
    match pb::SkillState::try_from(s).unwrap_or(pb::SkillState::Unspecified) {
        pb::SkillState::Unspecified => "unspecified",
        pb::SkillState::Empty => "empty",
        pb::SkillState::Untrained => "untrained",
        pb::SkillState::Trained => "trained",
    }
}

/// Name of a criterion enum value.
pub fn criterion_name(c: i32) -> Option<&'static str> {
    match pb::Criterion::try_from(c).unwrap_or(pb::Criterion::Unspecified) {
        pb::Criterion::Unspecified => None,
        pb::Criterion::Bic => Some("bic"),
        pb::Criterion::Aic => Some("aic"),
    }
}

fn ts(t: &Option<prost_types::Timestamp>) -> Value {
    match t {
        Some(t) => json!(t.seconds as f64 + t.nanos as f64 * 1e-9),
        None => Value::Null,
    }
}

/// Training report → JSON.
pub fn report_json(r: &pb::TrainingReport) -> Value {
    json!({
        "components": r.components,
        "criterion": criterion_name(r.criterion),
        "scores": r.scores.iter().map(|s| json!({
            "components": s.components, "log_likelihood": num(s.log_likelihood),
            "bic": num(s.bic), "aic": num(s.aic), "iterations": s.iterations, "converged": s.converged,
        })).collect::<Vec<_>>(),
        "log_likelihood": num(r.log_likelihood),
        "mean_log_likelihood": num(r.mean_log_likelihood),
        "iterations": r.iterations,
        "converged": r.converged,
        "seed": r.seed,
        "demonstration_ids": r.demonstration_ids,
        "samples": r.samples,
        "effective_samples": num(r.effective_samples),
        "train_seconds": num(r.train_seconds),
        "excluded_demonstration_ids": r.excluded_demonstration_ids,
        "warm_started": r.warm_started,
        "warm_start_revision": (r.warm_start_revision > 0).then_some(r.warm_start_revision),
    })
}

/// A demonstration listing → a JSON array, one object per demonstration:
/// id, samples, duration (s), path_length (m), dtw_distance (m, to the
/// time-aligned mean), outlier, outlier_score, space.
pub fn demonstrations_json(r: &pb::ListDemonstrationsResponse) -> Value {
    Value::Array(
        r.demonstrations
            .iter()
            .map(|d| {
                json!({
                    "id": d.id,
                    "samples": d.samples,
                    "duration": num(d.duration_s),
                    "path_length": num(d.path_length),
                    "dtw_distance": num(d.dtw_distance),
                    "outlier": d.outlier,
                    "outlier_score": num(d.outlier_score),
                    "space": if d.space == pb::SampleSpace::Joint as i32 { "joint" } else { "task" },
                })
            })
            .collect(),
    )
}

/// A demonstration listing as a table (lengths in millimetres).
pub fn demonstrations_table(r: &pb::ListDemonstrationsResponse) -> String {
    let mut s = format!(
        "{:<24} {:>8} {:>10} {:>12} {:>13} {:>7} {:>8}\n",
        "ID", "SAMPLES", "DURATION", "PATH", "DTW TO MEAN", "SCORE", "OUTLIER"
    );
    for d in &r.demonstrations {
        s.push_str(&format!(
            "{:<24} {:>8} {:>8.3} s {:>9.1} mm {:>10.2} mm {:>7.2} {:>8}\n",
            d.id,
            d.samples,
            d.duration_s,
            d.path_length * 1e3,
            d.dtw_distance * 1e3,
            d.outlier_score,
            if d.outlier { "yes" } else { "no" },
        ));
    }
    s
}

/// Skill → JSON (all fields of the proto message, snake_case).
pub fn skill_json(s: &pb::Skill) -> Value {
    let model = s.model.as_ref().map(|m| {
        json!({
            "dimension": m.dimension,
            "duration": num(m.duration),
            "start": m.start, "goal": m.goal,
            "components": m.components.iter().map(|c| json!({
                "weight": num(c.weight), "mean": c.mean, "covariance": c.covariance,
            })).collect::<Vec<_>>(),
        })
    });
    json!({
        "name": s.name,
        "description": s.description,
        "dimension": s.dimension,
        "revision": s.revision,
        "etag": s.etag,
        "create_time": ts(&s.create_time),
        "update_time": ts(&s.update_time),
        "state": state_name(s.state),
        "demonstrations": s.demonstrations.iter().map(|d| json!({
            "id": d.id, "samples": d.samples, "duration": num(d.duration),
            "space": if d.space == pb::SampleSpace::Joint as i32 { "joint" } else { "task" },
        })).collect::<Vec<_>>(),
        "model": model,
        "training_report": s.training_report.as_ref().map(report_json),
        "robot": s.robot.as_ref().map(|r| json!({"model": r.model, "tip_frame": r.tip_frame, "table": r.table.as_ref().map(|t| json!({"origin": t.origin, "yaw": t.yaw}))})),
        "aliases": s.aliases,
    })
}

/// `skills/{id}` from a bare id (or a full name, returned unchanged).
pub fn resource_name(name: &str) -> String {
    if name.starts_with("skills/") {
        name.to_string()
    } else {
        format!("skills/{name}")
    }
}

/// Short id from `skills/{id}`.
pub fn short_name(name: &str) -> &str {
    name.strip_prefix("skills/").unwrap_or(name)
}
