//! Checks of request parameters that run before any work or write.
use std::collections::HashSet;

use lfd_learn::{ComponentChoice, TrainConfig};
use lfd_plan::{Obstacle, ReproduceParams, Shape};
use lfd_store::{RobotBinding, SkillRecord};

use super::Limits;
use crate::EngineError;

pub(super) fn validate_robot(r: &RobotBinding, dimension: usize) -> Result<(), EngineError> {
    if r.model.is_empty() && r.urdf.is_empty() {
        return Err(EngineError::InvalidArgument(
            "robot binding needs a built-in model name (`sawyer`) or URDF text".into(),
        ));
    }
    if !r.model.is_empty() && r.urdf.is_empty() && r.model != "sawyer" {
        return Err(EngineError::InvalidArgument(format!(
            "unknown robot model {:?}; the built-in model is `sawyer`, or pass URDF text",
            r.model
        )));
    }
    if let Some((origin, yaw)) = &r.table {
        if dimension != 2 {
            return Err(EngineError::InvalidArgument(
                "a table frame only applies to 2-D skills".into(),
            ));
        }
        if !origin.iter().all(|v| v.is_finite()) || !yaw.is_finite() {
            return Err(EngineError::InvalidArgument(
                "table frame origin and yaw must be finite numbers".into(),
            ));
        }
    }
    Ok(())
}

/// Checks training options against their ranges and the data.
pub(super) fn validate_train_config(
    c: &TrainConfig,
    record: &SkillRecord,
) -> Result<(), EngineError> {
    let bad = |m: String| Err(EngineError::InvalidArgument(m));
    let (kmin, kmax) = match &c.components {
        ComponentChoice::Fixed(k) => (*k, *k),
        ComponentChoice::Select { min, max, .. } => (*min, *max),
    };
    if kmin == 0 || kmin > kmax {
        return bad(format!(
            "components: need 1 <= min <= max, got min {kmin}, max {kmax}"
        ));
    }
    if kmax > 100 {
        return bad(format!("components: at most 100, got {kmax}"));
    }
    if c.max_iter == 0 || c.max_iter > 100_000 {
        return bad(format!(
            "max_iterations must be 1..=100000, got {}",
            c.max_iter
        ));
    }
    if !(c.tolerance.is_finite() && c.tolerance > 0.0) {
        return bad(format!(
            "tolerance must be a positive number, got {}",
            c.tolerance
        ));
    }
    if !(c.reg_covar.is_finite() && c.reg_covar > 0.0) {
        return bad(format!(
            "regularization must be a positive number, got {}",
            c.reg_covar
        ));
    }
    if c.restarts == 0 || c.restarts > 100 {
        return bad(format!("restarts must be 1..=100, got {}", c.restarts));
    }
    if c.align.resample_points < 2 || c.align.resample_points > 100_000 {
        return bad(format!(
            "resample_points must be 2..=100000, got {}",
            c.align.resample_points
        ));
    }
    if !(c.align.window.is_finite() && c.align.window > 0.0 && c.align.window <= 1.0) {
        return bad(format!(
            "dtw_window must be in (0, 1], got {}",
            c.align.window
        ));
    }
    let rows = record.demonstrations.len() * c.align.resample_points;
    if kmax > rows {
        return bad(format!(
            "components: {kmax} components need at least {kmax} samples, but the skill has {} demonstrations x {} resampled points = {rows}; use fewer components or upload more demonstrations",
            record.demonstrations.len(),
            c.align.resample_points
        ));
    }
    Ok(())
}

fn check_point(what: &str, v: &[f64], dim: usize) -> Result<(), EngineError> {
    if v.len() != dim {
        return Err(EngineError::InvalidArgument(format!(
            "{what}: has {} numbers, the skill is {dim}-D",
            v.len()
        )));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(EngineError::InvalidArgument(format!(
            "{what}: every number must be finite"
        )));
    }
    Ok(())
}

fn check_size(what: &str, r: f64) -> Result<(), EngineError> {
    if !(r.is_finite() && r > 0.0) {
        return Err(EngineError::InvalidArgument(format!(
            "{what} must be a positive finite number (metres), got {r}"
        )));
    }
    Ok(())
}

/// Obstacle checks live with the obstacle type (`lfd_plan::Obstacle::validate`:
/// lengths, finiteness, positive sizes, non-degenerate hulls); the message names
/// the obstacle and the field.
fn validate_obstacle(o: &Obstacle, dim: usize) -> Result<(), EngineError> {
    o.validate(dim)
        .map_err(|e| EngineError::InvalidArgument(e.to_string()))
}

/// Splits convex hulls given as one flat list of numbers (as they come off
/// the wire) into points of dimension `dim`.
pub fn split_flat_hulls(obstacles: &mut [Obstacle], dim: usize) -> Result<(), EngineError> {
    for o in obstacles {
        if let Shape::ConvexHull { points } = &mut o.shape
            && points.len() == 1
            && points[0].len() != dim
        {
            let flat = std::mem::take(&mut points[0]);
            if flat.len() % dim != 0 {
                return Err(EngineError::InvalidArgument(format!(
                    "obstacle {}: convex_hull.points has {} numbers, not a multiple of the dimension {dim}",
                    o.id,
                    flat.len()
                )));
            }
            *points = flat.chunks(dim).map(|c| c.to_vec()).collect();
        }
    }
    Ok(())
}

/// Checks Reproduce parameters for a `dim`-D skill.
pub(super) fn validate_reproduce(
    p: &ReproduceParams,
    dim: usize,
    limits: &Limits,
) -> Result<(), EngineError> {
    if p.steps < 2 || p.steps > limits.max_steps {
        return Err(EngineError::InvalidArgument(format!(
            "steps must be 2..={}, got {}",
            limits.max_steps, p.steps
        )));
    }
    if p.obstacles.len() > limits.max_obstacles {
        return Err(EngineError::InvalidArgument(format!(
            "at most {} obstacles per request, got {}",
            limits.max_obstacles,
            p.obstacles.len()
        )));
    }
    if let Some(s) = &p.start {
        check_point("start", s, dim)?;
    }
    if let Some(g) = &p.goal {
        check_point("goal", g, dim)?;
    }
    if !(p.tool_radius.is_finite() && p.tool_radius >= 0.0) {
        return Err(EngineError::InvalidArgument(format!(
            "tool_radius must be a finite number >= 0 (metres), got {}",
            p.tool_radius
        )));
    }
    if !(p.margin.is_finite() && p.margin >= 0.0) {
        return Err(EngineError::InvalidArgument(format!(
            "margin must be a finite number >= 0 (metres), got {}",
            p.margin
        )));
    }
    check_size("confidence", p.confidence)?;
    let mut seen = HashSet::new();
    for o in &p.obstacles {
        if !seen.insert(o.id.as_str()) {
            return Err(EngineError::InvalidArgument(format!(
                "obstacle id {:?} is used twice; give every obstacle a distinct id",
                o.id
            )));
        }
        validate_obstacle(o, dim)?;
    }
    Ok(())
}
