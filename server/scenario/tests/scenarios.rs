//! End-to-end checks on a few scenario files copied from the shared examples.
use lfd_plan::Method;
use lfd_scenario::{Scenario, reproduction_json, run_scenario};

fn load(name: &str) -> Scenario {
    let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("test data");
    Scenario::parse(name, &text).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn scenarios_succeed_with_the_margin_kept() {
    for name in ["paper-sweep.json", "s-curve-1.json", "sweep-3d-0.json"] {
        let s = load(name);
        let out = run_scenario(&s, Method::Adaptive).unwrap_or_else(|e| panic!("{e}"));
        let v = &out.reproduction.verification;
        assert!(v.success, "{name}: {:?}", v.reason);
        assert!(v.min_clearance >= s.margin, "{name}: {}", v.min_clearance);
        assert_eq!(out.reproduction.trajectory.len(), s.steps);
        let j = reproduction_json(&out.reproduction, out.train_s, out.reproduce_s);
        assert_eq!(j["verification"]["success"], true);
        assert!(j["verification"]["min_clearance"].is_f64());
        assert_eq!(j["verification"]["reason"], "");
        assert_eq!(j["trajectory"].as_array().unwrap().len(), s.steps);
        assert!(j["timing"]["train_s"].is_f64());
        // no avoidance collides on these scenes, and says why
        let (r, _) = lfd_scenario::reproduce_timed(&out.model, &s, Method::None).unwrap();
        assert!(!r.verification.success && r.verification.reason.is_some());
    }
}

#[test]
fn a_detour_the_long_smoothing_cannot_fit_is_found_shorter() {
    // a far goal past three boxes: at the default smoothing length the
    // answer cuts a box; the ladder's next, shorter length clears them all
    let s = load("regressions/far-goal-boxes.json");
    let model = s.train().unwrap_or_else(|e| panic!("{e}"));
    let p = s.reproduce_params(Method::Adaptive);
    let once = lfd_plan::Tuning {
        smoothing_retries: 0,
        ..lfd_plan::Tuning::default()
    };
    let single = lfd_plan::reproduce_with(&model, &p, &once).unwrap();
    assert!(
        !single.verification.success,
        "the first length fits already"
    );
    let r = lfd_plan::reproduce(&model, &p).unwrap();
    let v = &r.verification;
    assert!(v.success, "{:?}", v.reason);
    assert!(v.min_clearance >= s.margin, "{}", v.min_clearance);
}

#[test]
fn the_eval_table_reports_smoothness_per_method() {
    let t = lfd_scenario::eval::evaluate(&[load("paper-sweep.json")]);
    assert!(t.errors.is_empty(), "{:?}", t.errors);
    let row = |m: Method| t.rows.iter().find(|r| r.method == m).unwrap();
    // plain GMR is the reference itself: no excess, the reference's peaks
    let plain = row(Method::None);
    assert_eq!(plain.turn_excess_deg, 0.0);
    assert!((plain.peak_acceleration_ratio - 1.0).abs() < 1e-12);
    assert!(!plain.reversal);
    let ours = row(Method::Adaptive);
    assert!(ours.success, "{:?}", ours.reason);
    assert!(ours.peak_acceleration > 0.0 && ours.peak_jerk > 0.0);
    assert!(
        ours.peak_acceleration_ratio >= 1.0,
        "{}",
        ours.peak_acceleration_ratio
    );
    assert!(ours.duration_ratio >= 1.0 && ours.duration_ratio < 2.0);
    let s = &t.summaries[0];
    assert_eq!(s.method, Method::Adaptive);
    assert_eq!(s.turn_excess_p95_deg, ours.turn_excess_deg);
    assert_eq!(
        s.peak_acceleration_ratio_median,
        ours.peak_acceleration_ratio
    );
    let md = t.to_markdown();
    assert!(md.contains("turn excess p95 (°)") && md.contains("peak-accel ratio, median"));
}

#[test]
fn malformed_files_are_rejected_naming_file_key_and_problem() {
    let base = r#"{"name": "x", "dimension": 2, "demonstrations": [{"samples": [[0,0,0],[1,1,1],[2,2,2],[3,3,3]]}],
        "train": {"components": 2}, "tool_radius": 0.004, "margin": 0.001, "steps": 50, "obstacles": OBS}"#;
    let cases = [
        (
            r#"[{"id": "o1", "sphere": {"center": [0, 0], "radius": 1}}, {"id": "o2", "box": {"center": [0, 0], "half_extents": [1, 2, 3], "yaw": 0}}]"#,
            "paper-sweep.json: obstacles[1].box.half_extents: expected 2 numbers, got 3",
        ),
        (
            r#"[{"id": "o1", "sphere": {"center": [0, 0], "radius": 1, "colour": 3}}]"#,
            "paper-sweep.json: obstacles[0].sphere.colour: unknown key",
        ),
        (
            r#"[{"id": "o1", "sphere": {"center": [0, 0], "radius": -1}}]"#,
            "obstacles[0].sphere.radius: must be > 0",
        ),
        (
            r#"[{"id": "o1"}]"#,
            "obstacles[0]: expected exactly one shape key",
        ),
        (
            r#"[{"id": "o1", "cone": {}}]"#,
            "obstacles[0].cone: unknown key",
        ),
    ];
    for (obs, want) in cases {
        let e = Scenario::parse("paper-sweep.json", &base.replace("OBS", obs))
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{e}\nwanted: {want}");
    }
    let e = Scenario::parse(
        "a.json",
        r#"{"dimension": 2, "demonstrations": [], "extra": 1}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("a.json: extra: unknown key"), "{e}");
    let e = Scenario::parse("a.json", "{ nope").unwrap_err().to_string();
    assert!(e.starts_with("a.json: (root): not valid JSON"), "{e}");
    let e = Scenario::parse(
        "a.json",
        &base
            .replace("OBS", "[]")
            .replace(r#"{"components": 2}"#, r#"{"criterion": "mdl"}"#),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("train.criterion"), "{e}");
    let e = Scenario::parse(
        "a.json",
        &base.replace("OBS", "[]").replace("[2,2,2]", "[2,2]"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("demonstrations[0].samples[2]: expected 3 numbers"),
        "{e}"
    );
}

#[test]
fn optional_keys_given_as_null_read_as_absent() {
    let text = r#"{"dimension": 2, "demonstrations": [{"id": null, "samples": [[0,0,0],[1,1,1],[2,2,2],[3,3,3]]}],
        "name": null, "train": null, "start": null, "goal": null, "tool_radius": null, "margin": null,
        "steps": null, "confidence": null, "obstacles": null}"#;
    let s = Scenario::parse("nulls.json", text).unwrap();
    let d = lfd_plan::reproduce::ReproduceParams::default();
    assert_eq!(s.name, "nulls");
    assert_eq!(s.start, None);
    assert_eq!(s.goal, None);
    assert_eq!(s.tool_radius, d.tool_radius);
    assert_eq!(s.margin, d.margin);
    assert_eq!(s.steps, d.steps);
    assert!(s.obstacles.is_empty());
    assert_eq!(s.demonstrations[0].0, "demo-0");
    // a required key given as null is still refused, naming its type
    let e = Scenario::parse("nulls.json", r#"{"dimension": 2, "demonstrations": null}"#)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("demonstrations: expected an array, got null"),
        "{e}"
    );
    let e = Scenario::parse(
        "nulls.json",
        r#"{"dimension": 2, "demonstrations": [{"samples": [[0,0,0],[1,1,1],[2,2,2],[3,3,3]]}], "obstacles": [{"id": "o", "sphere": {"center": [0, 0], "radius": null}}]}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("obstacles[0].sphere.radius: expected a number, got null"),
        "{e}"
    );
}

#[test]
fn selection_train_spec_converts() {
    let text = r#"{"dimension": 3, "demonstrations": [{"samples": [[0,0,0,0],[1,1,1,1],[2,2,2,2],[3,3,3,3]]}],
        "train": {"criterion": "aic", "max_components": 4}, "obstacles": [{"id": "b", "box": {"center": [0,0,0], "half_extents": [1,1,1], "orientation": [0,0,0,1]}}]}"#;
    let s = Scenario::parse("s.json", text).unwrap();
    let c = s.train_config();
    assert_eq!(
        c.components,
        lfd_learn::ComponentChoice::Select {
            criterion: lfd_learn::Criterion::Aic,
            min: 1,
            max: 4
        }
    );
    let p = s.reproduce_params(Method::ClassicApf);
    assert_eq!(p.steps, 200);
    assert_eq!(p.obstacles.len(), 1);
    assert_eq!(s.demonstrations().unwrap().len(), 1);
}

#[test]
fn moving_obstacles_parse_strictly() {
    let base = r#"{"dimension": 2, "demonstrations": [{"samples": [[0,0,0],[1,1,1],[2,2,2],[3,3,3]]}],
        "obstacles": [{"id": "o1", "sphere": {"center": [0.5, 0.5], "radius": 0.1}, "motion": MOTION}]}"#;
    let s = Scenario::parse(
        "m.json",
        &base.replace("MOTION", "[[0, 0, 0], [2, 0.2, -0.4]]"),
    )
    .unwrap();
    assert!(s.is_moving());
    assert_eq!(s.motion_end(), 2.0);
    match &s.obstacles_at(1.0)[0].shape {
        lfd_plan::Shape::Sphere { center, .. } => {
            assert!((center[0] - 0.6).abs() < 1e-12 && (center[1] - 0.3).abs() < 1e-12)
        }
        _ => unreachable!(),
    }
    assert_eq!(s.velocities_at(1.0)[0], vec![0.1, -0.2]);
    assert_eq!(s.velocities_at(5.0)[0], vec![0.0, 0.0]);
    let cases = [
        (
            "[]",
            "m.json: obstacles[0].motion: a motion needs at least one entry",
        ),
        (
            "[[0, 1]]",
            "m.json: obstacles[0].motion[0]: expected 3 numbers [t, dx, dy]",
        ),
        (
            "[[0, 1, 2, 3]]",
            "obstacles[0].motion[0]: expected 3 numbers",
        ),
        ("[[-1, 0, 0]]", "obstacles[0].motion[0][0]: t must be ≥ 0"),
        (
            "[[1, 0, 0], [1, 1, 1]]",
            "obstacles[0].motion[1][0]: t must be strictly greater",
        ),
        (
            "[[2, 0, 0], [1, 1, 1]]",
            "obstacles[0].motion[1][0]: t must be strictly greater",
        ),
        (
            "[[0, 0, \"x\"]]",
            "obstacles[0].motion[0]: expected 3 numbers",
        ),
        ("{\"t\": 0}", "obstacles[0].motion: expected an array"),
    ];
    for (m, want) in cases {
        let e = Scenario::parse("m.json", &base.replace("MOTION", m))
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{m}: {e}\nwanted: {want}");
    }
    // an obstacles file (one instant) refuses motions
    let e = lfd_scenario::parse_obstacles(
        "o.json",
        r#"{"obstacles": [{"id": "o1", "sphere": {"center": [0, 0], "radius": 1}, "motion": [[0, 0, 0]]}]}"#,
        2,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("o.json: obstacles[0].motion: moving obstacles belong in a scenario file"),
        "{e}"
    );
    // static scenarios are not moving
    let s = load("paper-sweep.json");
    assert!(!s.is_moving() && s.motion_end() == 0.0);
    assert!(s.demonstrated_peak_speed() > 0.0);
}
