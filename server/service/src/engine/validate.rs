//! Checks of request parameters that run before any work or write.
use lfd_learn::TrainConfig;
use lfd_plan::obstacle::MAX_COORDINATE;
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
            "unknown robot model {}; the built-in model is `sawyer`, or pass URDF text",
            crate::names::quote(&r.model)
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
        if let Some(i) = origin.iter().position(|v| v.abs() > MAX_COORDINATE) {
            return Err(EngineError::InvalidArgument(format!(
                "robot.table.origin: coordinate {i} is {}, beyond the accepted range ±{MAX_COORDINATE} m",
                origin[i]
            )));
        }
    }
    if r.tip_frame.len() > MAX_FRAME_NAME_BYTES {
        return Err(EngineError::InvalidArgument(format!(
            "robot.tip_frame {} is longer than {MAX_FRAME_NAME_BYTES} bytes; name a link of the URDF",
            crate::names::quote(&r.tip_frame)
        )));
    }
    // The binding is used at once: the URDF must parse and the tip frame must
    // be a link reachable from the root (the chain whose joints joint-space
    // demonstrations name).
    crate::robot::chain_for(r).map_err(|e| EngineError::InvalidArgument(e.to_string()))?;
    Ok(())
}

/// Longest accepted robot frame (link) name, bytes.
const MAX_FRAME_NAME_BYTES: usize = 256;

/// Longest page token the stores issue is far below this, bytes.
const MAX_PAGE_TOKEN_BYTES: usize = 256;

/// A page token longer than any the server issues is refused here, quoted
/// (the store's own refusal would echo it whole).
pub(super) fn check_page_token(token: Option<&str>) -> Result<(), EngineError> {
    match token {
        Some(t) if t.len() > MAX_PAGE_TOKEN_BYTES => Err(EngineError::InvalidArgument(format!(
            "page_token {} was not issued by this server; omit it to start from the first page",
            crate::names::quote(t)
        ))),
        _ => Ok(()),
    }
}

/// Checks training options against their ranges and the data: the learn
/// crate's rules ([`TrainConfig::validate_for`]), the one place they live.
pub(super) fn validate_train_config(
    c: &TrainConfig,
    record: &SkillRecord,
) -> Result<(), EngineError> {
    Ok(c.validate_for(record.demonstrations.len())?)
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

/// Checks Reproduce parameters for a `dim`-D skill: this server's limits
/// (`max_steps`, `max_obstacles`), then the planner's rules
/// ([`ReproduceParams::validate`], the one place they live).
pub(super) fn validate_reproduce(
    p: &ReproduceParams,
    dim: usize,
    limits: &Limits,
) -> Result<(), EngineError> {
    if p.steps > limits.max_steps {
        return Err(EngineError::InvalidArgument(format!(
            "invalid parameter steps: this server plans at most {} waypoints (max_steps), got {}",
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
    Ok(p.validate(dim)?)
}
