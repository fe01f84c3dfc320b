//! Bending the task path for the arm: where the null space of the tool task
//! cannot keep a link clear, the tool path itself moves away.
//!
//! The tool pointing down carries the hand and wrist above it, so moving the
//! tool away from an obstacle by Δ moves those links away by about Δ. The
//! obstacle the worst link comes too close to is grown (in the task space of
//! the tool plan) until the tool passes Δ = margin − link clearance (+ a
//! small step) farther from it than before, the reproduction is planned again
//! around the grown obstacle, and the joints are solved along the new path.
//! This repeats for at most [`MAX_BENDS`] rounds, and the bent answer is kept
//! only when its tool path succeeds against the real obstacles. The answer
//! names the link (and obstacle) that forced the bend.

use crate::reproduce::{ReproduceParams, Reproduction, reproduce, verify_path};
use crate::{Obstacle, PlanError, Shape};
use lfd_learn::TrainedModel;

use super::{ArmError, ArmMode, ArmPlan, WholeArm, apply_to_verification};

/// Most re-plans of the task path for the arm.
pub const MAX_BENDS: usize = 5;

/// Least link clearance gained per metre the tool moves, assumed when the
/// last bend gained less (a link far up the arm follows the tool less).
const MIN_SLOPE: f64 = 0.25;

/// Extra distance each bend adds beyond the link's shortfall, metres.
const BEND_STEP: f64 = 0.003;

/// What can stop a whole-arm reproduction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WholeArmError {
    /// The task-space plan (bad parameters or obstacles).
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The arm (unplaceable obstacle, unreachable waypoint).
    #[error(transparent)]
    Arm(#[from] ArmError),
}

/// `shape` grown by `g` metres on every side (a box by its half extents: the
/// grown box holds the rounded one). None for a hull, which is not grown.
fn grown(shape: &Shape, g: f64) -> Option<Shape> {
    Some(match shape {
        Shape::Sphere { center, radius } => Shape::Sphere {
            center: center.clone(),
            radius: radius + g,
        },
        Shape::Box {
            center,
            half_extents,
            yaw,
            orientation,
        } => Shape::Box {
            center: center.clone(),
            half_extents: half_extents.iter().map(|h| h + g).collect(),
            yaw: *yaw,
            orientation: *orientation,
        },
        Shape::Capsule { a, b, radius } => Shape::Capsule {
            a: a.clone(),
            b: b.clone(),
            radius: radius + g,
        },
        Shape::ConvexHull { .. } => return None,
    })
}

/// The tool's clearance to obstacle `id` in `r`'s verification.
fn tool_clearance(r: &Reproduction, id: &str) -> Option<f64> {
    r.verification
        .clearances
        .iter()
        .find(|c| c.obstacle_id == id)
        .map(|c| c.clearance)
}

/// Re-verifies the tool path of `r` (planned around grown obstacles)
/// against the real `obstacles` and the request's goal.
fn verify_against(
    r: &mut Reproduction,
    params: &ReproduceParams,
    model: &TrainedModel,
    obstacles: &[Obstacle],
) -> Result<(), PlanError> {
    let path: Vec<Vec<f64>> = r.trajectory.iter().map(|w| w.position.clone()).collect();
    let reference: Vec<Vec<f64>> = r.reference.iter().map(|w| w.position.clone()).collect();
    let goal = params.goal.clone().unwrap_or_else(|| model.goal.clone());
    let v = verify_path(
        model.dim,
        &path,
        &reference,
        &goal,
        obstacles,
        params.tool_radius,
        params.margin,
    )?;
    let mine = &mut r.verification;
    mine.success = v.success;
    mine.min_clearance = v.min_clearance;
    mine.clearances = v.clearances;
    mine.reason = v.reason;
    Ok(())
}

/// Plans a reproduction of `model` for the whole arm: the task-space plan,
/// the joints along it with the null-space avoidance, and, where a link
/// still comes within the margin, up to [`MAX_BENDS`] re-plans of the tool
/// path away from that obstacle. The verification tells the arm's outcome
/// ([`apply_to_verification`]); [`ArmPlan::bent_for_link`] and
/// [`ArmPlan::bent_for_obstacle`] name the link and obstacle that bent the
/// path.
pub fn reproduce_whole_arm(
    model: &TrainedModel,
    params: &ReproduceParams,
    arm: &WholeArm,
    heights: &[Option<f64>],
) -> Result<(Reproduction, ArmPlan), WholeArmError> {
    let plan = |r: &Reproduction| {
        arm.plan(
            &r.trajectory,
            &params.obstacles,
            heights,
            params.margin,
            ArmMode::Avoid,
        )
    };
    let mut r = reproduce(model, params)?;
    let mut p = plan(&r)?;
    let mut bent = params.clone();
    let mut growth = vec![0.0; params.obstacles.len()];
    // (growth, link clearance) of the last bend: how far the link moved per
    // metre of growth, the slope of the next step
    let mut last: Option<(usize, f64, f64)> = None;
    for _ in 0..MAX_BENDS {
        if p.success || p.min_clearance >= params.margin || !r.verification.success {
            break;
        }
        let Some(oi) = params
            .obstacles
            .iter()
            .position(|o| o.id == p.worst_obstacle)
        else {
            break;
        };
        let Some(tool) = tool_clearance(&r, &p.worst_obstacle) else {
            break;
        };
        let shortfall = params.margin - p.min_clearance + BEND_STEP;
        let slope = match last {
            Some((o, g, c)) if o == oi && growth[oi] > g => {
                ((p.min_clearance - c) / (growth[oi] - g)).clamp(MIN_SLOPE, 1.0)
            }
            _ => 1.0,
        };
        last = Some((oi, growth[oi], p.min_clearance));
        // the tool is `tool` from the real obstacle; it must pass about
        // shortfall / slope farther
        growth[oi] = (tool - params.margin + shortfall / slope).max(growth[oi] + BEND_STEP);
        let Some(shape) = grown(&params.obstacles[oi].shape, growth[oi]) else {
            break;
        };
        bent.obstacles[oi].shape = shape;
        let Ok(mut r2) = reproduce(model, &bent) else {
            break;
        };
        verify_against(&mut r2, params, model, &params.obstacles)?;
        if !r2.verification.success {
            break;
        }
        // a bent path the arm cannot follow leaves the answer as it was
        let Ok(mut p2) = plan(&r2) else {
            break;
        };
        if p.bent_for_link.is_empty() {
            p2.bent_for_link = p.worst_link.clone();
            p2.bent_for_obstacle = p.worst_obstacle.clone();
        } else {
            p2.bent_for_link = p.bent_for_link.clone();
            p2.bent_for_obstacle = p.bent_for_obstacle.clone();
        }
        if p2.min_clearance <= p.min_clearance {
            break;
        }
        (r, p) = (r2, p2);
    }
    apply_to_verification(&mut r.verification, &p);
    Ok((r, p))
}

#[cfg(test)]
mod tests {
    use super::grown;
    use crate::Shape;

    #[test]
    fn every_side_grows_and_a_hull_is_left_alone() {
        let g = 0.01;
        let s = grown(
            &Shape::Sphere {
                center: vec![0.0, 0.0],
                radius: 0.02,
            },
            g,
        )
        .unwrap();
        assert_eq!(
            s,
            Shape::Sphere {
                center: vec![0.0, 0.0],
                radius: 0.03
            }
        );
        let b = Shape::Box {
            center: vec![0.1, 0.0],
            half_extents: vec![0.02, 0.05],
            yaw: 0.3,
            orientation: None,
        };
        let Some(Shape::Box {
            half_extents, yaw, ..
        }) = grown(&b, g)
        else {
            panic!("a box stays a box");
        };
        assert_eq!((half_extents, yaw), (vec![0.03, 0.060000000000000005], 0.3));
        let c = Shape::Capsule {
            a: vec![0.0, 0.0],
            b: vec![0.1, 0.0],
            radius: 0.01,
        };
        assert!(matches!(grown(&c, g), Some(Shape::Capsule { radius, .. }) if radius == 0.02));
        let h = Shape::ConvexHull {
            points: vec![vec![0.0, 0.0], vec![0.1, 0.0], vec![0.0, 0.1]],
        };
        assert_eq!(grown(&h, g), None);
    }
}
