//! Skills with a robot binding: joint-space demonstrations mapped to
//! task space by forward kinematics, and the binding's whole-arm planner
//! (`lfd_plan::whole_arm`).

use lfd_kinematics::nalgebra::{UnitQuaternion, Vector3};
use lfd_kinematics::{Chain, sawyer};
use lfd_plan::whole_arm::{TaskFrame, WholeArm};
use lfd_store::RobotBinding;

/// What is wrong with a robot binding or with joint-space samples for it.
/// Every message names the binding's field, the joint or the sample.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// `robot.model` names no built-in model and no URDF is given.
    #[error("unknown robot model {0}: the built-in model is \"sawyer\"; or give the URDF text")]
    UnknownModel(String),
    /// The URDF does not parse, or the tip frame is not reachable from its root.
    #[error("robot binding: {0}")]
    Kinematics(#[from] lfd_kinematics::KinematicsError),
    /// The URDF has no link without a parent joint.
    #[error("robot binding: the URDF has no root link")]
    NoRootLink,
    /// A 2-D skill's binding without `robot.table`.
    #[error(
        "the skill is 2-D but its robot binding has no table frame: set robot.table (origin, yaw) to say where the task plane lies in the base frame"
    )]
    NoTableFrame,
    /// A joint name that is not a joint of the chain.
    #[error("joint {name} is not a joint of the chain {base} -> {tip} ({chain:?})")]
    UnknownJoint {
        /// The name, quoted and bounded.
        name: String,
        /// The chain's base link.
        base: String,
        /// The chain's tip link.
        tip: String,
        /// The chain's joints, in order.
        chain: Vec<String>,
    },
    /// A joint of the chain that the samples do not name.
    #[error("joint-space samples lack joint {name:?} (need {chain:?}, got {given} joint names)")]
    MissingJoint {
        /// The joint.
        name: String,
        /// The chain's joints, in order.
        chain: Vec<String>,
        /// How many joint names the samples have.
        given: usize,
    },
    /// A skill dimension other than 2 or 3.
    #[error("dimension must be 2 or 3, got {0}")]
    Dimension(usize),
    /// A sample with a different number of values than joint names.
    #[error("sample {index}: {values} values for {names} joint names")]
    SampleWidth {
        /// Sample index.
        index: usize,
        /// Values in the sample.
        values: usize,
        /// Joint names given.
        names: usize,
    },
    /// Forward kinematics refused a sample (e.g. a non-finite angle).
    #[error("sample {index}: {error}")]
    Sample {
        /// Sample index.
        index: usize,
        /// Why.
        error: lfd_kinematics::KinematicsError,
    },
    /// The mapped samples do not make a demonstration.
    #[error(transparent)]
    Demonstration(#[from] lfd_learn::LearnError),
    /// The whole-arm planner cannot be built for the binding.
    #[error("robot binding: {0}")]
    WholeArm(#[from] lfd_plan::whole_arm::ArmError),
}

/// The chain of a binding: the built-in model (`sawyer`) or the given URDF,
/// from the URDF's root link to `tip_frame` (default `right_hand`).
pub fn chain_for(binding: &RobotBinding) -> Result<Chain, RobotError> {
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
        return Err(RobotError::UnknownModel(crate::names::quote(
            &binding.model,
        )));
    };
    let model = lfd_kinematics::RobotModel::from_urdf_str(urdf)?;
    let root = model
        .links
        .iter()
        .find(|l| l.parent_joint.is_none())
        .map(|l| l.name.clone())
        .ok_or(RobotError::NoRootLink)?;
    Ok(Chain::new(model, &root, tip)?)
}

fn table_of(binding: &RobotBinding) -> Result<([f64; 3], f64), RobotError> {
    binding.table.ok_or(RobotError::NoTableFrame)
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
) -> Result<lfd_learn::Demonstration, RobotError> {
    let rows = joint_rows_to_task(binding, dimension, joint_names, samples)?;
    let rows: Vec<Vec<f64>> = rows
        .into_iter()
        .map(|(t, p)| std::iter::once(t).chain(p).collect())
        .collect();
    Ok(lfd_learn::Demonstration::from_rows(demo_id, &rows)?)
}

/// [`joint_samples_to_task`] without building the demonstration: `(t, position)` rows.
pub fn joint_rows_to_task(
    binding: &RobotBinding,
    dimension: usize,
    joint_names: &[String],
    samples: &[(f64, Vec<f64>)],
) -> Result<Vec<(f64, Vec<f64>)>, RobotError> {
    let chain = chain_for(binding)?;
    let chain_names = chain.joint_names();
    for n in joint_names {
        if !chain_names.contains(n) {
            return Err(RobotError::UnknownJoint {
                name: crate::names::quote(n),
                base: chain.base_name().to_string(),
                tip: chain.tip_name().to_string(),
                chain: chain_names.clone(),
            });
        }
    }
    let columns: Vec<usize> = chain_names
        .iter()
        .map(|n| {
            joint_names
                .iter()
                .position(|x| x == n)
                .ok_or_else(|| RobotError::MissingJoint {
                    name: n.to_string(),
                    chain: chain_names.clone(),
                    given: joint_names.len(),
                })
        })
        .collect::<Result<_, _>>()?;
    if dimension != 2 && dimension != 3 {
        return Err(RobotError::Dimension(dimension));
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
                return Err(RobotError::SampleWidth {
                    index: i,
                    values: v.len(),
                    names: joint_names.len(),
                });
            }
            let q: Vec<f64> = columns.iter().map(|&c| v[c]).collect();
            let p = chain
                .fk(&q)
                .map_err(|error| RobotError::Sample { index: i, error })?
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

/// The whole-arm planner of a binding for a `dimension`-D skill: the chain,
/// its collision geometry and the task frame (2-D skills need the binding's
/// table frame). Built once per cached model.
pub fn whole_arm_for(binding: &RobotBinding, dimension: usize) -> Result<WholeArm, RobotError> {
    let chain = chain_for(binding)?;
    let frame = if dimension == 2 {
        let (origin, yaw) = table_of(binding)?;
        TaskFrame::Table { origin, yaw }
    } else {
        TaskFrame::Base
    };
    let rest: Vec<f64> = if chain.dof() == 7 {
        sawyer::NEUTRAL.to_vec()
    } else {
        vec![0.0; chain.dof()]
    };
    Ok(WholeArm::new(chain, frame, rest)?)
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
        let e = joint_rows_to_task(&b, 3, &n, &[(0.0, vec![0.0; 7])]).unwrap_err();
        assert!(
            matches!(&e, RobotError::UnknownJoint { name, .. } if name.contains("elbow")),
            "{e:?}"
        );
        assert!(e.to_string().contains("elbow"), "{e}");
        let e = joint_rows_to_task(&b, 3, &names()[..6], &[(0.0, vec![0.0; 6])]).unwrap_err();
        assert!(
            matches!(&e, RobotError::MissingJoint { name, given: 6, .. } if name == "right_j6"),
            "{e:?}"
        );
        let e = joint_rows_to_task(&b, 2, &names(), &[(0.0, vec![0.0; 7])]).unwrap_err();
        assert_eq!(e, RobotError::NoTableFrame);
        assert!(e.to_string().contains("robot.table"), "{e}");
        let e = joint_rows_to_task(&b, 3, &names(), &[(0.0, vec![0.0; 6])]).unwrap_err();
        assert_eq!(
            e,
            RobotError::SampleWidth {
                index: 0,
                values: 6,
                names: 7
            }
        );
        assert_eq!(
            joint_rows_to_task(&b, 4, &names(), &[(0.0, vec![0.0; 7])]).unwrap_err(),
            RobotError::Dimension(4)
        );
        let mut bad_tip = binding(None);
        bad_tip.tip_frame = "gripper".into();
        let e = joint_rows_to_task(&bad_tip, 3, &names(), &[(0.0, vec![0.0; 7])]).unwrap_err();
        assert!(matches!(e, RobotError::Kinematics(_)), "{e:?}");
        assert!(e.to_string().contains("gripper"), "{e}");
        let mut unknown = binding(None);
        unknown.model = "ur5".into();
        let e = chain_for(&unknown).unwrap_err();
        assert!(
            matches!(&e, RobotError::UnknownModel(m) if m.contains("ur5")),
            "{e:?}"
        );
    }

    #[test]
    fn whole_arm_plan_names_the_closest_link() {
        use lfd_plan::whole_arm::ArmMode;
        use lfd_plan::{Obstacle, Shape, Waypoint};
        let arm = whole_arm_for(&binding(Some(([0.6, 0.0, 0.0], 0.0))), 2).unwrap();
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
        let p = arm
            .plan(
                &traj,
                std::slice::from_ref(&far),
                &[],
                0.001,
                ArmMode::Plain,
            )
            .unwrap();
        assert!(p.success && p.min_clearance > 0.3, "{p:?}");
        assert_eq!(p.points.len(), 20);
        // A disc right beside the path: the wrist hits it though a 4 mm tool would not.
        let near = Obstacle {
            id: "near".into(),
            shape: Shape::Sphere {
                center: vec![0.03, 0.0],
                radius: 0.02,
            },
        };
        let p = arm
            .plan(&traj, &[far, near], &[], 0.001, ArmMode::Plain)
            .unwrap();
        assert!(!p.success && p.min_clearance < 0.0, "{p:?}");
        assert!(p.worst_link.starts_with("right_"), "{}", p.worst_link);
        assert_eq!(p.worst_obstacle, "near");
        let reason = p.reason.unwrap();
        assert!(
            reason.contains(&p.worst_link) && reason.contains("near"),
            "{reason}"
        );
        // A 2-D skill needs the binding's table frame.
        assert_eq!(
            whole_arm_for(&binding(None), 2).unwrap_err(),
            RobotError::NoTableFrame
        );
    }
}
