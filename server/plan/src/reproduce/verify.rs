//! Verification of any path: the tool swept along every segment, its exact
//! signed surface-to-surface clearance to every obstacle, start and goal
//! inside grown obstacles, the goal error and the deviation from the
//! reference (a path farther from the reference than the reference's own
//! extent is not a reproduction of the skill, however clear it is).

use super::answer::{ObstacleClearance, Verification};
use super::request::Tuning;
use super::scene::{Ctx, compile, v3};
use crate::geometry::V3;
use crate::{Obstacle, PlanError};

/// Verifies any path (positions of dimension `dim`) against obstacles: the
/// same check [`super::reproduce`] applies to its own answers. `goal` is the goal
/// the path must end at; `reference` (same length) gives the deviations.
pub fn verify_path(
    dim: usize,
    path: &[Vec<f64>],
    reference: &[Vec<f64>],
    goal: &[f64],
    obstacles: &[Obstacle],
    tool_radius: f64,
    margin: f64,
) -> Result<Verification, PlanError> {
    if path.is_empty() || path.len() != reference.len() {
        return Err(PlanError::InvalidParameter {
            name: "path",
            problem: "path and reference must be non-empty and of equal length".into(),
        });
    }
    for o in obstacles {
        o.validate(dim)?;
    }
    let scene = compile(obstacles, dim)?;
    let tuning = Tuning::default();
    let ctx = Ctx {
        scene,
        r: tool_radius,
        margin,
        tuning: &tuning,
        dim,
    };
    let p: Vec<V3> = path.iter().map(|q| v3(q)).collect();
    let r: Vec<V3> = reference.iter().map(|q| v3(q)).collect();
    Ok(verify(&ctx, &p, &r, &p[0].clone(), &v3(goal), 0.0, vec![]))
}

/// Diagonal of the axis-aligned bounding box of `path`.
pub(crate) fn extent(path: &[V3]) -> f64 {
    let mut lo = V3::repeat(f64::INFINITY);
    let mut hi = V3::repeat(f64::NEG_INFINITY);
    for p in path {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if path.is_empty() {
        0.0
    } else {
        (hi - lo).norm()
    }
}

/// Verifies a path: swept clearance per obstacle, goal error, deviation from
/// the reference (point by point at the same times, at most the reference's
/// own extent), success and reason.
pub(crate) fn verify(
    ctx: &Ctx,
    traj: &[V3],
    reference: &[V3],
    start: &V3,
    goal: &V3,
    goal_error: f64,
    adjusted: Vec<usize>,
) -> Verification {
    let n = traj.len();
    let mut clearances = Vec::with_capacity(ctx.scene.len());
    let mut min_clearance = f64::INFINITY;
    let mut reasons: Vec<String> = vec![];
    let mut worst_segment = vec![0usize; ctx.scene.len()];
    for (oi, o) in ctx.scene.iter().enumerate() {
        // exact signed swept clearance, segments visited by increasing lower bound
        let mut lb: Vec<(f64, usize)> = (0..n.saturating_sub(1))
            .map(|j| (o.segment_lower_bound(&traj[j], &traj[j + 1]), j))
            .collect();
        if n == 1 {
            lb.push((o.point_lower_bound(&traj[0]), 0));
        }
        lb.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = f64::INFINITY;
        for (l, j) in lb {
            if l - ctx.r >= best {
                break;
            }
            let b = if n == 1 { traj[0] } else { traj[j + 1] };
            let (d, _) = o.geom.signed_segment(&traj[j], &b);
            if d - ctx.r < best {
                best = d - ctx.r;
                worst_segment[oi] = j;
            }
        }
        min_clearance = min_clearance.min(best);
        clearances.push(ObstacleClearance {
            obstacle_id: o.obstacle.id.clone(),
            clearance: best,
        });
    }
    let slack = 1e-9;
    for (oi, o) in ctx.scene.iter().enumerate() {
        if let Some(cg) = ctx.inside_grown(o, goal) {
            reasons.push(format!(
                "goal is inside obstacle {} grown by tool radius + margin (clearance {:.6} m < margin {:.6} m): move the goal or the obstacle",
                o.obstacle.id, cg, ctx.margin
            ));
        }
        if let Some(cs) = ctx.inside_grown(o, start) {
            reasons.push(format!("start is inside obstacle {} grown by tool radius + margin (clearance {:.6} m < margin {:.6} m)", o.obstacle.id, cs, ctx.margin));
        }
        let c = clearances[oi].clearance;
        if c < ctx.margin - slack {
            let what = if c < 0.0 {
                "collision with"
            } else {
                "margin not kept to"
            };
            reasons.push(format!(
                "{what} obstacle {}: swept clearance {:.6} m < margin {:.6} m on segment {}",
                o.obstacle.id, c, ctx.margin, worst_segment[oi]
            ));
        }
    }
    let end_error = (traj[n - 1] - goal).norm();
    let goal_error = goal_error.max(end_error);
    if goal_error > ctx.tuning.goal_tolerance || end_error > 1e-12 {
        reasons.push(format!("goal not reached: the path ended {goal_error:.6} m from the goal (local minimum of the potential field)"));
    }
    let mut max_dev: f64 = 0.0;
    let mut sum2 = 0.0;
    for (a, b) in traj.iter().zip(reference) {
        let d = (a - b).norm();
        max_dev = max_dev.max(d);
        sum2 += d * d;
    }
    // a detour larger than the skill itself is not a reproduction of it
    let extent = extent(reference);
    if max_dev > extent {
        reasons.push(format!(
            "the path strays {max_dev:.6} m from the reference, more than the skill's own extent ({extent:.6} m, the diagonal of the reference's bounding box): the obstacles leave no reproduction of the skill"
        ));
    }
    let success = reasons.is_empty() && traj.iter().all(|p| p.iter().all(|v| v.is_finite()));
    if !success && reasons.is_empty() {
        reasons.push("path has non-finite coordinates".into());
    }
    Verification {
        success,
        min_clearance,
        goal_error,
        max_deviation: max_dev,
        rms_deviation: (sum2 / n as f64).sqrt(),
        adjusted_components: adjusted,
        adjusted_means: vec![],
        reason: if success {
            None
        } else {
            Some(reasons.join("; "))
        },
        clearances,
        max_turn: super::smoothness::max_turn(traj, super::smoothness::TURN_CHORD),
        peak_acceleration: 0.0,
        peak_jerk: 0.0,
        duration_ratio: 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Shape;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// An independent check (dense samples of every segment, analytic
        /// distance to discs and capsules) never sees a violation the
        /// verification called a success.
        #[test]
        fn verification_never_passes_a_penetrating_path(
            pts in prop::collection::vec((-0.05f64..0.05, -0.05f64..0.05), 2..12),
            obs in prop::collection::vec((-0.04f64..0.04, -0.04f64..0.04, 0.001f64..0.02, 0.0f64..0.03, -3.2f64..3.2, prop::bool::ANY), 1..4),
        ) {
            let path: Vec<Vec<f64>> = pts.iter().map(|&(x, y)| vec![x, y]).collect();
            let obstacles: Vec<Obstacle> = obs.iter().enumerate().map(|(i, &(x, y, r, l, a, cap))| {
                let shape = if cap {
                    Shape::Capsule { a: vec![x, y], b: vec![x + l * a.cos(), y + l * a.sin()], radius: r }
                } else {
                    Shape::Sphere { center: vec![x, y], radius: r }
                };
                Obstacle { id: format!("o{i}"), shape }
            }).collect();
            let (tool, margin) = (0.004, 0.001);
            let v = verify_path(2, &path, &path, path.last().unwrap(), &obstacles, tool, margin).unwrap();
            // independent brute force
            let seg_d = |p: [f64; 2], a: [f64; 2], b: [f64; 2]| {
                let ab = [b[0] - a[0], b[1] - a[1]];
                let l2 = ab[0] * ab[0] + ab[1] * ab[1];
                let t = if l2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
                ((a[0] + t * ab[0] - p[0]).powi(2) + (a[1] + t * ab[1] - p[1]).powi(2)).sqrt()
            };
            let mut brute = f64::INFINITY;
            for w in path.windows(2) {
                for s in 0..=200 {
                    let t = s as f64 / 200.0;
                    let p = [w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])];
                    for o in &obstacles {
                        let d = match &o.shape {
                            Shape::Sphere { center, radius } => ((p[0] - center[0]).powi(2) + (p[1] - center[1]).powi(2)).sqrt() - radius,
                            Shape::Capsule { a, b, radius } => seg_d(p, [a[0], a[1]], [b[0], b[1]]) - radius,
                            _ => unreachable!(),
                        };
                        brute = brute.min(d - tool);
                    }
                }
            }
            // exact swept clearance is never above the sampled one
            prop_assert!(v.min_clearance <= brute + 1e-9, "verify {} > brute {}", v.min_clearance, brute);
            if brute < margin - 1e-9 {
                prop_assert!(!v.success);
                prop_assert!(v.reason.is_some());
            }
            if v.success {
                prop_assert!(brute >= margin - 1e-9);
            }
        }
    }
}
