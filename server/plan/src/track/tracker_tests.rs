//! Closed-loop tests of the tracker: a robot that executes every answer
//! from its splice time on, obstacles that move as scripted.
use super::*;
use crate::Shape;
use lfd_learn::{ComponentChoice, Demonstration, TrainConfig};

fn model() -> Arc<TrainedModel> {
    // three demonstrations of a 0.2 m sweep in 3 s along x, slightly bent
    let demos: Vec<Demonstration> = (0..3)
        .map(|d| {
            let rows: Vec<Vec<f64>> = (0..=300)
                .map(|i| {
                    let s = i as f64 / 300.0;
                    let e = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
                    vec![
                        3.0 * s,
                        0.2 * e,
                        0.01 * (d as f64 - 1.0) * (std::f64::consts::PI * s).sin(),
                    ]
                })
                .collect();
            Demonstration::from_rows(format!("d{d}"), &rows).unwrap()
        })
        .collect();
    let cfg = TrainConfig {
        components: ComponentChoice::Fixed(5),
        ..TrainConfig::default()
    };
    Arc::new(lfd_learn::train(&demos, &cfg, &mut |_| {}).unwrap())
}

fn disc(id: &str, x: f64, y: f64, r: f64) -> Obstacle {
    Obstacle {
        id: id.into(),
        shape: Shape::Sphere {
            center: vec![x, y],
            radius: r,
        },
    }
}

fn setup(obstacles: Vec<Obstacle>) -> TrackSetup {
    TrackSetup {
        params: ReproduceParams {
            obstacles,
            ..ReproduceParams::default()
        },
        velocities: vec![],
        max_speed: Some(0.2),
        max_acceleration: None,
        control_period: None,
        horizon: None,
    }
}

struct Run {
    executed: Vec<(f64, Vec<f64>)>,
    answers: Vec<TrackAnswer>,
    /// (position jump, velocity jump) at every splice
    splices: Vec<(f64, f64)>,
}

fn at(plan: &[Waypoint], t: f64) -> Option<&Waypoint> {
    plan.iter().find(|p| (p.t - t).abs() < 1e-9)
}

/// Runs the loop for at most `max_t`; `scene(t)` gives the obstacles and velocities.
fn run(scene: impl Fn(f64) -> (Vec<Obstacle>, Vec<ObstacleVelocity>), max_t: f64) -> Run {
    let (obs, vel) = scene(0.0);
    let mut s = setup(obs);
    s.velocities = vel;
    let (mut tr, first) = Tracker::start(model(), &s).unwrap();
    let dt = tr.limits().control_period;
    let mut plan = first.trajectory.clone();
    let mut executed = vec![];
    let mut answers = vec![first];
    let mut splices = vec![];
    let mut k = 0usize;
    loop {
        let t = k as f64 * dt;
        let p = at(&plan, t)
            .map(|p| p.position.clone())
            .unwrap_or_else(|| plan.last().unwrap().position.clone());
        executed.push((t, p.clone()));
        let done = answers.last().unwrap().status == TrackStatus::Arrived;
        if done || t >= max_t {
            break;
        }
        let (obstacles, velocities) = scene(t);
        let a = tr
            .update(&SceneUpdate {
                t,
                obstacles,
                velocities,
                position: Some(p),
            })
            .unwrap();
        // continuity against what the robot would have done
        if let (Some(old), Some(old_prev)) = (at(&plan, a.splice_t), at(&plan, a.splice_t - dt)) {
            let new = &a.trajectory[0];
            let jump: f64 = old
                .position
                .iter()
                .zip(&new.position)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            if let Some(new_next) = a.trajectory.get(1) {
                let v_old: Vec<f64> = old
                    .position
                    .iter()
                    .zip(&old_prev.position)
                    .map(|(x, y)| (x - y) / dt)
                    .collect();
                let v_new: Vec<f64> = new_next
                    .position
                    .iter()
                    .zip(&new.position)
                    .map(|(x, y)| (x - y) / dt)
                    .collect();
                let dv = v_old
                    .iter()
                    .zip(&v_new)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt();
                splices.push((jump, dv));
            }
        }
        plan = a.trajectory.clone();
        answers.push(a);
        k += 1;
    }
    Run {
        executed,
        answers,
        splices,
    }
}

fn peaks(x: &[(f64, Vec<f64>)], dt: f64) -> (f64, f64) {
    let d = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
    };
    let v = x
        .windows(2)
        .map(|w| d(&w[1].1, &w[0].1) / dt)
        .fold(0.0, f64::max);
    let a = x
        .windows(3)
        .map(|w| {
            let s: Vec<f64> = (0..w[0].1.len())
                .map(|i| w[2].1[i] - 2.0 * w[1].1[i] + w[0].1[i])
                .collect();
            d(&s, &vec![0.0; s.len()]) / (dt * dt)
        })
        .fold(0.0, f64::max);
    (v, a)
}

fn clearance_to(x: &[(f64, Vec<f64>)], scene: impl Fn(f64) -> Vec<Obstacle>, tool: f64) -> f64 {
    let mut best = f64::INFINITY;
    for (t, p) in x {
        for o in scene(*t) {
            let c = crate::Collider::new(&o, 2).unwrap();
            best = best.min(c.point_distance(p) - tool);
        }
    }
    best
}

#[test]
fn free_scene_reaches_the_goal_within_the_limits() {
    let r = run(|_| (vec![], vec![]), 20.0);
    let last = r.answers.last().unwrap();
    assert_eq!(last.status, TrackStatus::Arrived);
    let (v, a) = peaks(&r.executed, 0.01);
    assert!(v <= 0.2 + 1e-9, "speed {v}");
    assert!(a <= DEFAULT_MAX_ACCELERATION + 1e-9, "acceleration {a}");
    // about the demonstrated duration (3 s)
    let t_end = r.executed.last().unwrap().0;
    assert!((2.5..4.5).contains(&t_end), "{t_end}");
    for (jump, dv) in &r.splices {
        assert_eq!(*jump, 0.0);
        assert!(*dv <= DEFAULT_MAX_ACCELERATION * 0.01 + 1e-12, "{dv}");
    }
}

#[test]
fn waits_for_a_crossing_disc_and_keeps_the_margin() {
    // a 12 mm disc crosses the path at x = 0.1 m downwards at 4 cm/s, on the
    // line at about the time the robot gets there
    let scene = |t: f64| {
        let y = 0.06 - 0.04 * t;
        (
            vec![disc("c", 0.1, y, 0.012)],
            vec![ObstacleVelocity {
                id: "c".into(),
                velocity: vec![0.0, -0.04],
                estimated: false,
            }],
        )
    };
    let r = run(scene, 9.0);
    assert_eq!(r.answers.last().unwrap().status, TrackStatus::Arrived);
    let c = clearance_to(&r.executed, |t| scene(t).0, 0.004);
    assert!(c >= 0.001, "clearance {c}");
    assert!(r.answers.iter().any(|a| a.status != TrackStatus::Following));
    for (jump, dv) in &r.splices {
        assert_eq!(*jump, 0.0);
        assert!(*dv <= DEFAULT_MAX_ACCELERATION * 0.01 + 1e-12, "{dv}");
    }
}

#[test]
fn a_disc_that_parks_on_the_path_is_planned_around() {
    // moves in from the side at 3 cm/s and stops on the path at t = 1 s
    let scene = |t: f64| {
        let y = 0.03 - 0.03 * t.min(1.0);
        (vec![disc("p", 0.12, y, 0.01)], vec![])
    };
    let r = run(scene, 9.0);
    assert_eq!(r.answers.last().unwrap().status, TrackStatus::Arrived);
    assert!(r.answers.iter().any(|a| a.replanned_path));
    let c = clearance_to(&r.executed, |t| scene(t).0, 0.004);
    assert!(c >= 0.001, "clearance {c}");
    for (jump, dv) in &r.splices {
        assert_eq!(*jump, 0.0);
        assert!(*dv <= DEFAULT_MAX_ACCELERATION * 0.01 + 1e-12, "{dv}");
    }
}

#[test]
fn an_obstacle_that_takes_the_goal_ends_in_a_stop_not_a_success() {
    // moves onto the goal (0.2, 0) at 5 cm/s and stays
    let scene = |t: f64| {
        let x = 0.3 - 0.05 * t.min(2.0);
        (vec![disc("g", x, 0.0, 0.02)], vec![])
    };
    let r = run(scene, 9.0);
    let last = r.answers.last().unwrap();
    assert!(
        matches!(last.status, TrackStatus::Waiting | TrackStatus::Stopping),
        "{:?}",
        last.status
    );
    assert!(!last.verification.success);
    let c = clearance_to(&r.executed, |t| scene(t).0, 0.004);
    assert!(c >= 0.0, "collision {c}");
}

#[test]
fn bad_updates_are_rejected_by_name() {
    let (mut tr, _) = Tracker::start(model(), &setup(vec![])).unwrap();
    let u = |t: f64| SceneUpdate {
        t,
        obstacles: vec![],
        velocities: vec![],
        position: None,
    };
    tr.update(&u(0.5)).unwrap();
    let e = tr.update(&u(0.2)).unwrap_err().to_string();
    assert!(e.contains("non-decreasing"), "{e}");
    let mut bad = u(0.6);
    bad.velocities.push(ObstacleVelocity {
        id: "x".into(),
        velocity: vec![0.0, 0.0],
        estimated: false,
    });
    let e = tr.update(&bad).unwrap_err().to_string();
    assert!(e.contains("no obstacle with id"), "{e}");
    let mut bad = u(0.6);
    bad.obstacles = vec![disc("a", 0.0, 0.0, 0.1), disc("a", 1.0, 0.0, 0.1)];
    assert!(
        tr.update(&bad)
            .unwrap_err()
            .to_string()
            .contains("duplicate")
    );
    let mut s = setup(vec![]);
    s.max_acceleration = Some(-1.0);
    assert!(
        Tracker::start(model(), &s)
            .unwrap_err()
            .to_string()
            .contains("max_acceleration")
    );
}

#[test]
fn a_slow_drift_near_the_static_speed_gets_one_steady_plan() {
    // a disc on the path drifts across it at 4 mm/s, between the static and
    // the moving speed, its pose seen at 50 Hz (every other update repeats
    // it) and no velocity sent: the estimate must not flip it between a
    // detour (static) and a wait (moving) from one update to the next
    let v = 0.5 * (super::scene::STATIC_SPEED + super::scene::MOVING_SPEED);
    let scene = move |t: f64| {
        let seen = (t / 0.02 + 1e-9).floor() * 0.02;
        (vec![disc("d", 0.1, -v * seen, 0.01)], vec![])
    };
    let r = run(scene, 12.0);
    assert_eq!(r.answers.last().unwrap().status, TrackStatus::Arrived);
    let c = clearance_to(&r.executed, |t| scene(t).0, 0.004);
    assert!(c >= 0.001, "clearance {c}");
    // a flipping class shows as slowing, stopping and following in turn
    let changes = r
        .answers
        .windows(2)
        .filter(|w| w[0].status != w[1].status)
        .count();
    assert!(changes <= 3, "{changes} changes of status");
    assert!(r.answers.iter().all(|a| a.status != TrackStatus::Stopping));
    assert!(r.answers.iter().any(|a| a.replanned_path));
    for (jump, dv) in &r.splices {
        assert_eq!(*jump, 0.0);
        assert!(*dv <= DEFAULT_MAX_ACCELERATION * 0.01 + 1e-12, "{dv}");
    }
}

#[test]
fn a_rejected_update_leaves_no_pose_behind() {
    let (mut tr, _) = Tracker::start(model(), &setup(vec![])).unwrap();
    let u = |t: f64, x: f64| SceneUpdate {
        t,
        obstacles: vec![disc("d", x, 0.05, 0.01)],
        velocities: vec![],
        position: None,
    };
    tr.update(&u(0.0, 0.1)).unwrap();
    // beyond the accepted coordinates: rejected by name
    let e = tr.update(&u(0.02, 50.0)).unwrap_err().to_string();
    assert!(e.contains("beyond the accepted range"), "{e}");
    // the disc has not moved: its estimate must not see the rejected pose
    let a = tr.update(&u(0.03, 0.1)).unwrap();
    let v = &a.velocities[0].velocity;
    assert!(v.iter().all(|x| x.abs() < 1e-12), "{v:?}");
    // nor a valid obstacle's pose beside the bad one in a rejected update
    let mut bad = u(0.05, 0.15);
    bad.obstacles.push(disc("e", 50.0, 0.0, 0.01));
    assert!(tr.update(&bad).is_err());
    let a = tr.update(&u(0.06, 0.1)).unwrap();
    let v = &a.velocities[0].velocity;
    assert!(v.iter().all(|x| x.abs() < 1e-12), "{v:?}");
}
