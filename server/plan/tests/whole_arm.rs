//! Whole-arm avoidance judged by an independent forward kinematics: the
//! Sawyer's joint origins, axes and collision primitives written out here from
//! the URDF (no URDF parser, no `lfd_kinematics` FK), rpy turned into matrices
//! by hand, distances from parry.
use lfd_kinematics::nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use lfd_kinematics::parry3d_f64::query;
use lfd_kinematics::parry3d_f64::shape::{Ball, Cuboid, Cylinder, Shape as ParryShape};
use lfd_kinematics::sawyer;
use lfd_plan::whole_arm::{ArmMode, ArmPlan, TaskFrame, WholeArm};
use lfd_plan::{Obstacle, Shape, Waypoint};

/// (joint, parent link, child link, xyz, rpy, actuated)
type J = (&'static str, &'static str, [f64; 3], [f64; 3], bool);

/// The chain base → right_hand and the fixed side links, from sawyer.urdf.
const JOINTS: [J; 16] = [
    (
        "base",
        "right_arm_base_link",
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        false,
    ),
    (
        "right_arm_base_link",
        "right_l0",
        [0.0, 0.0, 0.08],
        [0.0, 0.0, 0.0],
        true,
    ),
    (
        "right_l0",
        "right_torso_itb",
        [-0.055, 0.0, 0.22],
        [0.0, -1.57079632679, 0.0],
        false,
    ),
    (
        "right_l0",
        "right_l1",
        [0.081, 0.05, 0.237],
        [-1.57079632679, 1.57079632679, 0.0],
        true,
    ),
    (
        "right_l1",
        "right_l2",
        [0.0, -0.14, 0.1425],
        [1.57079632679, 0.0, 0.0],
        true,
    ),
    (
        "right_l2",
        "right_l3",
        [0.0, -0.042, 0.26],
        [-1.57079632679, 0.0, 0.0],
        true,
    ),
    (
        "right_l3",
        "right_l4",
        [0.0, -0.125, -0.1265],
        [1.57079632679, 0.0, 0.0],
        true,
    ),
    (
        "right_l4",
        "right_arm_itb",
        [-0.055, 0.0, 0.075],
        [0.0, -1.57079632679, 0.0],
        false,
    ),
    (
        "right_l4",
        "right_l5",
        [0.0, 0.031, 0.275],
        [-1.57079632679, 0.0, 0.0],
        true,
    ),
    (
        "right_l5",
        "right_hand_camera",
        [0.039552, -0.033, 0.0695],
        [0.0, 1.57079632679, 0.0],
        false,
    ),
    (
        "right_l5",
        "right_wrist",
        [0.0, 0.0, 0.10541],
        [1.57079632679, 0.0, 0.0],
        false,
    ),
    (
        "right_l5",
        "right_l6",
        [0.0, -0.11, 0.1053],
        [-1.57079632679, -0.17453, 3.1416],
        true,
    ),
    (
        "right_l6",
        "right_hand",
        [0.0, 0.0, 0.0245],
        [0.0, 0.0, 1.570796],
        false,
    ),
    ("right_l1", "right_l1_2", [0.0; 3], [0.0; 3], false),
    ("right_l2", "right_l2_2", [0.0; 3], [0.0; 3], false),
    ("right_l4", "right_l4_2", [0.0; 3], [0.0; 3], false),
];

/// (link, origin xyz, sphere radius or cylinder (radius, length) along z)
enum G {
    Sphere(f64),
    Cylinder(f64, f64),
}
const COLLISIONS: [(&str, [f64; 3], G); 11] = [
    (
        "right_arm_base_link",
        [0.0, 0.0, 0.12],
        G::Cylinder(0.08, 0.24),
    ),
    ("right_l0", [0.08, 0.0, 0.23], G::Sphere(0.07)),
    ("right_l1", [0.0, 0.0, 0.1225], G::Sphere(0.07)),
    ("right_l2", [0.0, 0.0, 0.08], G::Cylinder(0.06, 0.34)),
    ("right_l3", [0.0, -0.01, -0.12], G::Sphere(0.06)),
    ("right_l4", [0.0, 0.0, 0.11], G::Cylinder(0.045, 0.30)),
    ("right_l5", [0.0, 0.0, 0.1], G::Sphere(0.06)),
    ("right_l6", [0.0, 0.015, -0.01], G::Cylinder(0.055, 0.05)),
    ("right_l1_2", [0.0, 0.0, 0.035], G::Cylinder(0.07, 0.14)),
    ("right_l2_2", [0.0, 0.0, 0.26], G::Sphere(0.06)),
    ("right_l4_2", [0.0, 0.01, 0.26], G::Sphere(0.06)),
];

const LOWER: [f64; 7] = [
    -3.0503, -3.8095, -3.0426, -3.0439, -2.9761, -2.9761, -4.7124,
];
const UPPER: [f64; 7] = [3.0503, 2.2736, 3.0426, 3.0439, 2.9761, 2.9761, 4.7124];
const VELOCITY: [f64; 7] = [1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545];

fn rot(axis: usize, a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    match axis {
        0 => Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c),
        1 => Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
        _ => Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
    }
}

/// Link poses (rotation, translation) in the base frame for joints `q`.
fn link_poses(q: &[f64]) -> Vec<(&'static str, Matrix3<f64>, Vector3<f64>)> {
    let mut out: Vec<(&str, Matrix3<f64>, Vector3<f64>)> =
        vec![("base", Matrix3::identity(), Vector3::zeros())];
    let mut k = 0;
    for (parent, child, xyz, rpy, actuated) in JOINTS {
        let (_, pr, pt) = *out
            .iter()
            .find(|(n, _, _)| *n == parent)
            .expect("parent first");
        // URDF: R = Rz(yaw) Ry(pitch) Rx(roll); every actuated Sawyer joint turns about its z.
        let mut r = pr * rot(2, rpy[2]) * rot(1, rpy[1]) * rot(0, rpy[0]);
        let t = pt + pr * Vector3::from(xyz);
        if actuated {
            r *= rot(2, q[k]);
            k += 1;
        }
        out.push((child, r, t));
    }
    out
}

fn iso(r: &Matrix3<f64>, t: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(*t),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)),
    )
}

/// Smallest distance of every listed link to a box (pose, cuboid), with the link's name.
fn min_link_distance(q: &[f64], box_pose: &Isometry3<f64>, cuboid: &Cuboid) -> (f64, &'static str) {
    let poses = link_poses(q);
    let mut best = (f64::INFINITY, "");
    for (link, xyz, g) in &COLLISIONS {
        let (_, r, t) = poses.iter().find(|(n, _, _)| n == link).unwrap();
        let c = t + r * Vector3::from(*xyz);
        let d = match g {
            G::Sphere(radius) => query::distance(
                &Isometry3::translation(c.x, c.y, c.z),
                &Ball::new(*radius),
                box_pose,
                cuboid,
            ),
            G::Cylinder(radius, length) => {
                // parry's cylinder runs along y: turn it onto the link's z.
                let m = r * rot(0, std::f64::consts::FRAC_PI_2);
                query::distance(
                    &iso(&m, &c),
                    &Cylinder::new(length / 2.0, *radius),
                    box_pose,
                    cuboid,
                )
            }
        }
        .unwrap();
        let d = if d == 0.0 {
            // Overlapping: the penetration depth, negative.
            let shape: Box<dyn ParryShape> = match g {
                G::Sphere(radius) => Box::new(Ball::new(*radius)),
                G::Cylinder(radius, length) => Box::new(Cylinder::new(length / 2.0, *radius)),
            };
            let pose = match g {
                G::Sphere(_) => Isometry3::translation(c.x, c.y, c.z),
                G::Cylinder(..) => iso(&(r * rot(0, std::f64::consts::FRAC_PI_2)), &c),
            };
            query::contact(&pose, shape.as_ref(), box_pose, cuboid, 0.0)
                .unwrap()
                .map(|c| c.dist)
                .unwrap_or(0.0)
        } else {
            d
        };
        if d < best.0 {
            best = (d, link);
        }
    }
    best
}

fn tool(q: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    let poses = link_poses(q);
    let (_, r, t) = poses.iter().find(|(n, _, _)| *n == "right_hand").unwrap();
    (*t, r.column(2).into_owned())
}

struct Scene {
    table: [f64; 3],
    yaw: f64,
    path: Vec<Waypoint>,
    /// Tall box in the table frame: centre, half extents, height.
    bx: ([f64; 2], [f64; 2], f64),
}

impl Scene {
    fn obstacle(&self) -> Obstacle {
        Obstacle {
            id: "tall-box".into(),
            shape: Shape::Box {
                center: self.bx.0.to_vec(),
                half_extents: self.bx.1.to_vec(),
                yaw: 0.0,
                orientation: None,
            },
        }
    }

    /// The box as placed in the base frame, for the independent check.
    fn box_in_base(&self) -> (Isometry3<f64>, Cuboid) {
        let ((cx, cy), (hx, hy), h) = (
            (self.bx.0[0], self.bx.0[1]),
            (self.bx.1[0], self.bx.1[1]),
            self.bx.2,
        );
        let r = rot(2, self.yaw);
        let c = Vector3::from(self.table) + r * Vector3::new(cx, cy, h / 2.0);
        (iso(&r, &c), Cuboid::new(Vector3::new(hx, hy, h / 2.0)))
    }

    fn arm(&self) -> WholeArm {
        WholeArm::new(
            sawyer::chain("right_hand").unwrap(),
            TaskFrame::Table {
                origin: self.table,
                yaw: self.yaw,
            },
            sawyer::NEUTRAL.to_vec(),
        )
        .unwrap()
    }

    fn plan(&self, mode: ArmMode, margin: f64) -> ArmPlan {
        self.arm()
            .plan(
                &self.path,
                &[self.obstacle()],
                &[Some(self.bx.2)],
                margin,
                mode,
            )
            .unwrap()
    }
}

fn line(from: [f64; 2], to: [f64; 2], steps: usize, duration: f64) -> Vec<Waypoint> {
    (0..steps)
        .map(|i| {
            let s = i as f64 / (steps - 1) as f64;
            Waypoint {
                t: s * duration,
                position: vec![
                    from[0] + s * (to[0] - from[0]),
                    from[1] + s * (to[1] - from[1]),
                ],
                ..Waypoint::default()
            }
        })
        .collect()
}

/// The scenes: a tall box 10-20 cm beside a straight sweep, on the side of
/// the elbow.
fn scenes() -> Vec<(&'static str, Scene)> {
    vec![
        (
            "box 15 cm beside a sweep along x",
            Scene {
                table: [0.65, 0.0, 0.05],
                yaw: 0.0,
                path: line([-0.15, 0.0], [0.1, 0.0], 200, 3.0),
                bx: ([-0.02, -0.2], [0.1, 0.05], 0.3),
            },
        ),
        (
            "box 10 cm beside a sweep along y",
            Scene {
                table: [0.65, 0.0, 0.05],
                yaw: 0.0,
                path: line([-0.1, -0.15], [-0.1, 0.15], 200, 3.0),
                bx: ([-0.1, -0.3], [0.1, 0.05], 0.35),
            },
        ),
    ]
}

const MARGIN: f64 = 0.02;

fn check_independently(name: &str, sc: &Scene, p: &ArmPlan, margin: f64) {
    let (pose, cuboid) = sc.box_in_base();
    assert_eq!(p.points.len(), sc.path.len());
    assert_eq!(p.joint_names, sawyer::JOINT_NAMES);
    for (k, (pt, w)) in p.points.iter().zip(&sc.path).enumerate() {
        let q = &pt.positions;
        let (d, link) = min_link_distance(q, &pose, &cuboid);
        assert!(
            d >= margin - 1e-6,
            "{name}: waypoint {k}: link {link} at {:.1} mm",
            d * 1e3
        );
        let (pos, z) = tool(q);
        let target = Vector3::from(sc.table)
            + rot(2, sc.yaw) * Vector3::new(w.position[0], w.position[1], 0.0);
        assert!(
            (pos - target).norm() < 1e-4,
            "{name}: waypoint {k}: tool {:.2} mm off",
            (pos - target).norm() * 1e3
        );
        let tilt = (-z.z).clamp(-1.0, 1.0).acos();
        assert!(
            tilt <= 1f64.to_radians(),
            "{name}: waypoint {k}: tool tilted {:.3} deg",
            tilt.to_degrees()
        );
        for i in 0..7 {
            assert!(
                q[i] >= LOWER[i] && q[i] <= UPPER[i],
                "{name}: waypoint {k}: joint {i} at {}",
                q[i]
            );
        }
        if k > 0 {
            let prev = &p.points[k - 1];
            let dt = pt.t - prev.t;
            for i in 0..7 {
                let v = (q[i] - prev.positions[i]).abs() / dt;
                assert!(
                    v <= VELOCITY[i],
                    "{name}: waypoint {k}: joint {i} at {v:.2} rad/s"
                );
            }
        }
    }
}

#[test]
fn the_default_solution_hits_the_box_and_the_avoiding_one_keeps_the_margin() {
    for (name, sc) in scenes() {
        // The tool path itself is clear of the box.
        let plain = sc.plan(ArmMode::Plain, MARGIN);
        let (pose, cuboid) = sc.box_in_base();
        let worst = plain
            .points
            .iter()
            .map(|p| min_link_distance(&p.positions, &pose, &cuboid))
            .fold((f64::INFINITY, ""), |a, b| if b.0 < a.0 { b } else { a });
        assert!(
            worst.0 < 0.0,
            "{name}: the default IK should hit the box, closest {worst:?}"
        );
        assert!(
            !plain.success && plain.reason.as_deref().unwrap().contains("tall-box"),
            "{:?}",
            plain.reason
        );
        let avoid = sc.plan(ArmMode::Avoid, MARGIN);
        assert!(avoid.success, "{name}: {:?}", avoid.reason);
        check_independently(name, &sc, &avoid, MARGIN);
    }
}

/// Planning is a pure function of its inputs: the same 200-waypoint request
/// planned again gives the same answer, bit for bit (no state kept between
/// calls, no unseeded choice). The time is printed, not asserted; the
/// release figure is in the README (`cargo bench -p lfd-kinematics`).
#[test]
fn two_hundred_waypoints_plan_the_same_every_time() {
    let (_, sc) = scenes().remove(0);
    let arm = sc.arm();
    let obstacle = sc.obstacle();
    let plan = || {
        arm.plan(
            &sc.path,
            std::slice::from_ref(&obstacle),
            &[Some(sc.bx.2)],
            MARGIN,
            ArmMode::Avoid,
        )
        .unwrap()
    };
    let first = plan();
    assert!(first.success, "{:?}", first.reason);
    assert_eq!(first.points.len(), sc.path.len());
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let again = plan();
        best = best.min(t.elapsed().as_secs_f64());
        assert_eq!(again, first);
    }
    eprintln!("whole-arm plan of 200 waypoints: {:.1} ms", best * 1e3);
}

#[test]
fn point_of_the_independent_fk_matches_the_reference_vector() {
    // sawyer_fk_check.json, neutral pose.
    let (p, _) = tool(&sawyer::NEUTRAL);
    assert!(
        (p - Vector3::new(0.449597778, 0.160300000, 0.215754054)).norm() < 1e-6,
        "{p}"
    );
    let _ = Point3::<f64>::origin();
}

/// A skill taught as three sweeps along x on the table, 3 s each.
fn sweep_skill() -> lfd_learn::TrainedModel {
    let demos: Vec<lfd_learn::Demonstration> = (0..3)
        .map(|d| {
            let rows: Vec<Vec<f64>> = (0..150)
                .map(|k| {
                    let s = k as f64 / 149.0;
                    let wiggle = 1e-3 * (d as f64 - 1.0) * (std::f64::consts::PI * s).sin();
                    vec![3.0 * s, -0.15 + 0.25 * s, wiggle]
                })
                .collect();
            lfd_learn::Demonstration::from_rows(format!("d{d}"), &rows).unwrap()
        })
        .collect();
    let config = lfd_learn::TrainConfig {
        components: lfd_learn::ComponentChoice::Fixed(4),
        ..lfd_learn::TrainConfig::default()
    };
    lfd_learn::train(&demos, &config, &mut |_| {}).unwrap()
}

#[test]
fn a_cup_the_hand_would_hit_bends_the_tool_path() {
    use lfd_plan::ReproduceParams;
    use lfd_plan::whole_arm::reproduce_whole_arm;
    let model = sweep_skill();
    // A cup 10 cm tall whose side is 11 mm from the tool's edge: the tool
    // path needs no avoidance, the hand above the tool passes through it.
    let sc = Scene {
        table: [0.65, 0.0, 0.05],
        yaw: 0.0,
        path: vec![],
        bx: ([-0.02, 0.03], [0.015, 0.015], 0.1),
    };
    let params = ReproduceParams {
        obstacles: vec![sc.obstacle()],
        tool_radius: 0.004,
        margin: 0.005,
        steps: 200,
        ..ReproduceParams::default()
    };
    let arm = sc.arm();
    let heights = [Some(sc.bx.2)];
    let straight = lfd_plan::reproduce(&model, &params).unwrap();
    assert!(
        straight.verification.success,
        "{:?}",
        straight.verification.reason
    );
    let unbent = arm
        .plan(
            &straight.trajectory,
            &params.obstacles,
            &heights,
            params.margin,
            ArmMode::Avoid,
        )
        .unwrap();
    assert!(
        !unbent.success && unbent.min_clearance < 0.0,
        "the null space alone should not keep the hand clear: {:?}",
        unbent.reason
    );
    let t0 = std::time::Instant::now();
    let (r, p) = reproduce_whole_arm(&model, &params, &arm, &heights).unwrap();
    let took = t0.elapsed().as_secs_f64();
    assert!(r.verification.success, "{:?}", r.verification.reason);
    assert!(p.success, "{:?}", p.reason);
    assert_eq!(p.bent_for_obstacle, "tall-box");
    assert_eq!(p.bent_for_link, unbent.worst_link);
    // the tool path still keeps the margin from the real cup, and it moved
    let c = r
        .verification
        .clearances
        .iter()
        .find(|c| c.obstacle_id == "tall-box")
        .unwrap();
    assert!(c.clearance >= params.margin, "{}", c.clearance);
    assert!(r.verification.min_clearance >= params.margin);
    eprintln!(
        "unbent: {} at {:.1} mm from {}; bent for {}: tool {:.1} mm from the cup (was {:.1}), closest link {} at {:.1} mm, RMS deviation {:.1} mm, largest turn {:.1} deg, duration {:.2}x, joint speed {:.2} of the limit; {:.1} ms",
        unbent.worst_link,
        unbent.min_clearance * 1e3,
        unbent.worst_obstacle,
        p.bent_for_link,
        c.clearance * 1e3,
        straight.verification.clearances[0].clearance * 1e3,
        p.worst_link,
        p.min_clearance * 1e3,
        r.verification.rms_deviation * 1e3,
        r.verification.max_turn.to_degrees(),
        r.verification.duration_ratio,
        p.max_velocity_ratio,
        took * 1e3
    );
    let sc = Scene {
        path: r.trajectory.clone(),
        ..sc
    };
    check_independently("cup beside the sweep", &sc, &p, params.margin);
}

#[test]
fn the_executed_duration_keeps_a_slow_pace_and_stretches_a_fast_one() {
    let (_, mut sc) = scenes().remove(0);
    // 25 cm in 3 s, starting and ending at full speed: within the default
    // limits the robot keeps the skill's time stamps but for the
    // rest-to-rest ends
    let slow = sc.plan(ArmMode::Plain, MARGIN);
    let t_slow = slow.points.last().unwrap().t;
    assert!(
        slow.executed_duration >= t_slow - 1e-9 && slow.executed_duration < 1.6 * t_slow,
        "{} s for a {t_slow} s skill",
        slow.executed_duration
    );
    // avoiding the box moves the elbow through its null space: never faster
    // than the skill either
    let avoid = sc.plan(ArmMode::Avoid, MARGIN);
    assert!(avoid.executed_duration >= t_slow - 1e-9);
    // the same path in 0.2 s asks for more than the joints may do: the
    // execution is slower than the skill, never faster
    sc.path = line([-0.15, 0.0], [0.1, 0.0], 200, 0.2);
    let fast = sc.plan(ArmMode::Plain, MARGIN);
    assert!(fast.max_velocity_ratio > 1.0, "{}", fast.max_velocity_ratio);
    assert!(
        fast.executed_duration > 2.0 * 0.2,
        "{} s for a 0.2 s skill",
        fast.executed_duration
    );
}
