//! Skills with a robot binding: joint-space demonstrations mapped to
//! task space by forward kinematics, and the whole-arm clearance check.

use lfd_kinematics::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use lfd_kinematics::parry3d_f64::shape::SharedShape;
use lfd_kinematics::{Chain, IkTarget, OrientationTarget, sawyer};
use lfd_plan::{Obstacle, Shape, Waypoint};
use lfd_store::RobotBinding;

/// Height of the prism a 2-D (table) obstacle is extruded to for the
/// whole-arm check, metres above the table plane.
pub const OBSTACLE_HEIGHT_2D: f64 = 0.3;

/// The chain of a binding: the built-in model (`sawyer`) or the given URDF,
/// from the URDF's root link to `tip_frame` (default `right_hand`).
pub fn chain_for(binding: &RobotBinding) -> Result<Chain, String> {
    let tip = if binding.tip_frame.is_empty() {
        sawyer::TIP_FRAME
    } else {
        binding.tip_frame.as_str()
    };
    let urdf = if !binding.urdf.is_empty() {
        binding.urdf.as_str()
    } else if binding.model.is_empty() || binding.model == "sawyer" {
        sawyer::SAWYER_URDF
    } else {
        return Err(format!(
            "unknown robot model {:?}: the built-in model is \"sawyer\"; or give the URDF text",
            binding.model
        ));
    };
    let model = lfd_kinematics::RobotModel::from_urdf_str(urdf)
        .map_err(|e| format!("robot binding: {e}"))?;
    let root = model
        .links
        .iter()
        .find(|l| l.parent_joint.is_none())
        .map(|l| l.name.clone())
        .ok_or_else(|| "robot binding: the URDF has no root link".to_string())?;
    Chain::new(model, &root, tip).map_err(|e| format!("robot binding: {e}"))
}

fn table_of(binding: &RobotBinding) -> Result<([f64; 3], f64), String> {
    binding.table.ok_or_else(|| {
        "the skill is 2-D but its robot binding has no table frame: set robot.table (origin, yaw) to say where the task plane lies in the base frame".to_string()
    })
}

/// Maps joint-space samples `(t, joint angles in joint_names order)` of
/// demonstration `demo_id` to a `dimension`-D task-space demonstration of the
/// robot bound by `binding`. Columns are matched by name (any order; every
/// chain joint must be present, no unknown names). 3-D skills: the tip
/// (`tip_frame`, default `right_hand`) in the base frame. 2-D skills: the tip
/// in the binding's table frame, z dropped after the transform.
pub fn joint_samples_to_task(
    binding: &RobotBinding,
    dimension: usize,
    demo_id: &str,
    joint_names: &[String],
    samples: &[(f64, Vec<f64>)],
) -> Result<lfd_learn::Demonstration, String> {
    let rows = joint_rows_to_task(binding, dimension, joint_names, samples)?;
    let rows: Vec<Vec<f64>> = rows
        .into_iter()
        .map(|(t, p)| std::iter::once(t).chain(p).collect())
        .collect();
    lfd_learn::Demonstration::from_rows(demo_id, &rows).map_err(|e| e.to_string())
}

/// [`joint_samples_to_task`] without building the demonstration: `(t, position)` rows.
pub fn joint_rows_to_task(
    binding: &RobotBinding,
    dimension: usize,
    joint_names: &[String],
    samples: &[(f64, Vec<f64>)],
) -> Result<Vec<(f64, Vec<f64>)>, String> {
    let chain = chain_for(binding)?;
    let chain_names = chain.joint_names();
    for n in joint_names {
        if !chain_names.contains(n) {
            return Err(format!(
                "joint {n:?} is not a joint of the chain {} -> {} ({chain_names:?})",
                chain.base_name(),
                chain.tip_name()
            ));
        }
    }
    let columns: Vec<usize> = chain_names
        .iter()
        .map(|n| {
            joint_names.iter().position(|x| x == n).ok_or_else(|| {
                format!("joint-space samples lack joint {n:?} (need {chain_names:?}, got {joint_names:?})")
            })
        })
        .collect::<Result<_, _>>()?;
    if dimension != 2 && dimension != 3 {
        return Err(format!("dimension must be 2 or 3, got {dimension}"));
    }
    let table = if dimension == 2 {
        Some(table_of(binding)?)
    } else {
        None
    };
    samples
        .iter()
        .enumerate()
        .map(|(i, (t, v))| {
            if v.len() != joint_names.len() {
                return Err(format!(
                    "sample {i}: {} values for {} joint names",
                    v.len(),
                    joint_names.len()
                ));
            }
            let q: Vec<f64> = columns.iter().map(|&c| v[c]).collect();
            let p = chain
                .fk(&q)
                .map_err(|e| format!("sample {i}: {e}"))?
                .translation
                .vector;
            Ok(match table {
                Some((o, yaw)) => {
                    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw);
                    let local = r * (p - Vector3::from(o));
                    (*t, vec![local.x, local.y])
                }
                None => (*t, vec![p.x, p.y, p.z]),
            })
        })
        .collect()
}

/// An obstacle as a parry shape in the base frame.
fn obstacle_shape(
    o: &Obstacle,
    dimension: usize,
    table: Option<([f64; 3], f64)>,
) -> Result<(Isometry3<f64>, SharedShape), String> {
    let bad = |what: &str| format!("obstacle {}: {what}", o.id);
    if dimension == 3 {
        let p3 = |v: &[f64]| -> Result<Point3<f64>, String> {
            if v.len() == 3 {
                Ok(Point3::new(v[0], v[1], v[2]))
            } else {
                Err(bad("expected 3 coordinates"))
            }
        };
        return Ok(match &o.shape {
            Shape::Sphere { center, radius } => (
                Isometry3::from(p3(center)?.coords),
                SharedShape::ball(*radius),
            ),
            Shape::Box {
                center,
                half_extents,
                orientation,
                ..
            } => {
                let c = p3(center)?;
                let h = p3(half_extents)?;
                let r = match orientation {
                    Some([x, y, z, w]) => UnitQuaternion::from_quaternion(
                        lfd_kinematics::nalgebra::Quaternion::new(*w, *x, *y, *z),
                    ),
                    None => UnitQuaternion::identity(),
                };
                (
                    Isometry3::from_parts(Translation3::from(c.coords), r),
                    SharedShape::cuboid(h.x, h.y, h.z),
                )
            }
            Shape::Capsule { a, b, radius } => (
                Isometry3::identity(),
                SharedShape::capsule(p3(a)?, p3(b)?, *radius),
            ),
            Shape::ConvexHull { points } => {
                let pts: Vec<Point3<f64>> =
                    points.iter().map(|p| p3(p)).collect::<Result<_, _>>()?;
                (
                    Isometry3::identity(),
                    SharedShape::convex_hull(&pts).ok_or_else(|| bad("degenerate convex hull"))?,
                )
            }
        });
    }
    // 2-D: a prism from the table plane up to OBSTACLE_HEIGHT_2D.
    let (origin, tyaw) = table.ok_or_else(|| bad("2-D skill without a table frame"))?;
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tyaw);
    let to_base =
        |x: f64, y: f64, z: f64| Point3::from(Vector3::from(origin) + rot * Vector3::new(x, y, z));
    let p2 = |v: &[f64]| -> Result<(f64, f64), String> {
        if v.len() == 2 {
            Ok((v[0], v[1]))
        } else {
            Err(bad("expected 2 coordinates"))
        }
    };
    let h = OBSTACLE_HEIGHT_2D;
    let prism = |outline: &[(f64, f64)]| -> Result<SharedShape, String> {
        let pts: Vec<Point3<f64>> = outline
            .iter()
            .flat_map(|&(x, y)| [to_base(x, y, 0.0), to_base(x, y, h)])
            .collect();
        SharedShape::convex_hull(&pts).ok_or_else(|| bad("degenerate outline"))
    };
    // Circumscribed 24-gon, so the prism contains the disc.
    let circle = |cx: f64, cy: f64, r: f64| -> Vec<(f64, f64)> {
        let rr = r / (std::f64::consts::PI / 24.0).cos();
        (0..24)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 24.0;
                (cx + rr * a.cos(), cy + rr * a.sin())
            })
            .collect()
    };
    Ok(match &o.shape {
        Shape::Sphere { center, radius } => {
            let (x, y) = p2(center)?;
            let c = to_base(x, y, h / 2.0);
            // parry cylinders run along y: turn onto z.
            let iso = Isometry3::from_parts(
                Translation3::from(c.coords),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
            );
            (iso, SharedShape::cylinder(h / 2.0, *radius))
        }
        Shape::Box {
            center,
            half_extents,
            yaw,
            ..
        } => {
            let (x, y) = p2(center)?;
            let (hx, hy) = p2(half_extents)?;
            let c = to_base(x, y, h / 2.0);
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tyaw + yaw);
            (
                Isometry3::from_parts(Translation3::from(c.coords), r),
                SharedShape::cuboid(hx, hy, h / 2.0),
            )
        }
        Shape::Capsule { a, b, radius } => {
            let (ax, ay) = p2(a)?;
            let (bx, by) = p2(b)?;
            let mut outline = circle(ax, ay, *radius);
            outline.extend(circle(bx, by, *radius));
            (Isometry3::identity(), prism(&outline)?)
        }
        Shape::ConvexHull { points } => {
            let outline: Vec<(f64, f64)> =
                points.iter().map(|p| p2(p)).collect::<Result<_, _>>()?;
            (Isometry3::identity(), prism(&outline)?)
        }
    })
}

/// Whole-arm verification (beyond the paper): solves IK along `trajectory`
/// (tool pointing down, seeded waypoint to waypoint from the neutral pose) and
/// measures every link's collision primitive against every obstacle. Returns
/// the smallest signed distance (negative = penetration; +inf without
/// obstacles) and the link that came closest. 2-D obstacles are prisms from
/// the table plane up to [`OBSTACLE_HEIGHT_2D`].
pub fn whole_arm_check(
    binding: &RobotBinding,
    dimension: usize,
    trajectory: &[Waypoint],
    obstacles: &[Obstacle],
) -> Result<(f64, String), String> {
    let chain = chain_for(binding)?;
    let table = if dimension == 2 {
        Some(table_of(binding)?)
    } else {
        None
    };
    let coords = |w: &Waypoint, d: usize| -> Result<(), String> {
        if w.position.len() == d {
            Ok(())
        } else {
            Err(format!(
                "waypoint at t={} has {} coordinates, the skill is {d}-D",
                w.t,
                w.position.len()
            ))
        }
    };
    let (yaw, targets): (f64, Vec<Vector3<f64>>) = match table {
        Some((o, yaw)) => {
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            let pts = trajectory
                .iter()
                .map(|w| {
                    coords(w, 2)?;
                    Ok(Vector3::from(o) + r * Vector3::new(w.position[0], w.position[1], 0.0))
                })
                .collect::<Result<_, String>>()?;
            (yaw, pts)
        }
        None => (
            0.0,
            trajectory
                .iter()
                .map(|w| {
                    coords(w, 3)?;
                    Ok(Vector3::new(w.position[0], w.position[1], w.position[2]))
                })
                .collect::<Result<_, String>>()?,
        ),
    };
    if obstacles.is_empty() || targets.is_empty() {
        return Ok((f64::INFINITY, String::new()));
    }
    let shapes: Vec<(Isometry3<f64>, SharedShape)> = obstacles
        .iter()
        .map(|o| obstacle_shape(o, dimension, table))
        .collect::<Result<_, _>>()?;
    let orientation = OrientationTarget::Full(sawyer::tool_down(yaw));
    let ik_targets: Vec<IkTarget> = targets
        .iter()
        .map(|p| IkTarget {
            position: *p,
            orientation,
        })
        .collect();
    let seed: Vec<f64> = if chain.dof() == 7 {
        sawyer::NEUTRAL.to_vec()
    } else {
        vec![0.0; chain.dof()]
    };
    let opts = lfd_kinematics::IkOptions {
        rest: Some(seed.clone()),
        ..Default::default()
    };
    let sols = chain
        .ik_path(&ik_targets, &seed, &opts)
        .map_err(|e| format!("whole-arm check: {e}"))?;
    let mut best = (f64::INFINITY, String::new());
    for s in &sols {
        for link in chain.collision_shapes(&s.q).map_err(|e| e.to_string())? {
            for (pose, shape) in &shapes {
                let d = lfd_kinematics::signed_distance(&link.pose, &link.shape, pose, shape)
                    .map_err(|e| e.to_string())?;
                if d < best.0 {
                    best = (d, link.link.clone());
                }
            }
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn binding(table: Option<([f64; 3], f64)>) -> RobotBinding {
        RobotBinding {
            model: "sawyer".into(),
            urdf: String::new(),
            tip_frame: String::new(),
            table,
        }
    }

    fn names() -> Vec<String> {
        sawyer::JOINT_NAMES.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn joint_samples_map_through_fk_matched_by_name() {
        let q = sawyer::NEUTRAL.to_vec();
        let b = binding(None);
        let a = joint_rows_to_task(&b, 3, &names(), &[(0.0, q.clone())]).unwrap();
        // sawyer_fk_check.json, neutral case.
        assert!((a[0].1[0] - 0.449597778).abs() < 1e-6 && (a[0].1[2] - 0.215754054).abs() < 1e-6);
        // Columns in another order give the same answer.
        let mut rn = names();
        rn.reverse();
        let mut rq = q.clone();
        rq.reverse();
        assert_eq!(a, joint_rows_to_task(&b, 3, &rn, &[(0.0, rq)]).unwrap());
        // 2-D: into the table frame (rotated a quarter turn).
        let t = binding(Some(([0.449597778, 0.0, 0.0], std::f64::consts::FRAC_PI_2)));
        let p = joint_rows_to_task(&t, 2, &names(), &[(0.0, q.clone())]).unwrap();
        assert!(
            (p[0].1[0] - 0.1603).abs() < 1e-6 && p[0].1[1].abs() < 1e-6,
            "{p:?}"
        );
        let samples: Vec<(f64, Vec<f64>)> = (0..5).map(|i| (i as f64 * 0.1, q.clone())).collect();
        let d = joint_samples_to_task(&t, 2, "d0", &names(), &samples).unwrap();
        assert_eq!(d.len(), 5);
    }

    #[test]
    fn bad_joint_inputs_are_named() {
        let b = binding(None);
        let mut n = names();
        n[3] = "elbow".into();
        assert!(
            joint_rows_to_task(&b, 3, &n, &[(0.0, vec![0.0; 7])])
                .unwrap_err()
                .contains("elbow")
        );
        assert!(
            joint_rows_to_task(&b, 3, &names()[..6], &[(0.0, vec![0.0; 6])])
                .unwrap_err()
                .contains("right_j6")
        );
        assert!(
            joint_rows_to_task(&b, 2, &names(), &[(0.0, vec![0.0; 7])])
                .unwrap_err()
                .contains("table")
        );
        let mut bad_tip = binding(None);
        bad_tip.tip_frame = "gripper".into();
        assert!(
            joint_rows_to_task(&bad_tip, 3, &names(), &[(0.0, vec![0.0; 7])])
                .unwrap_err()
                .contains("gripper")
        );
    }

    #[test]
    fn whole_arm_check_finds_the_closest_link() {
        let b = binding(Some(([0.6, 0.0, 0.0], 0.0)));
        let traj: Vec<Waypoint> = (0..20)
            .map(|i| Waypoint {
                t: i as f64 * 0.1,
                position: vec![0.0, -0.1 + 0.01 * i as f64],
                ..Waypoint::default()
            })
            .collect();
        let far = Obstacle {
            id: "far".into(),
            shape: Shape::Sphere {
                center: vec![0.0, 1.0],
                radius: 0.05,
            },
        };
        let (d, link) = whole_arm_check(&b, 2, &traj, std::slice::from_ref(&far)).unwrap();
        assert!(d > 0.3 && !link.is_empty(), "{d} {link}");
        // A disc right beside the path: the hand (3.5 cm radius) hits it though a 4 mm tool would not.
        let near = Obstacle {
            id: "near".into(),
            shape: Shape::Sphere {
                center: vec![0.03, 0.0],
                radius: 0.02,
            },
        };
        let (d, link) = whole_arm_check(&b, 2, &traj, &[far, near]).unwrap();
        assert!(d < 0.0, "{d} {link}");
        assert!(link.starts_with("right_"), "{link}");
        let (d, _) = whole_arm_check(&b, 2, &traj, &[]).unwrap();
        assert!(d.is_infinite());
    }
}
