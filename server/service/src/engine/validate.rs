//! Checks of request parameters that run before any work or write.
use std::collections::HashSet;

use lfd_learn::{ComponentChoice, TrainConfig};
use lfd_plan::obstacle::MAX_COORDINATE;
use lfd_plan::reproduce::{MAX_CONFIDENCE, MAX_MARGIN, MAX_TOOL_RADIUS};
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
    if let Some(i) = v.iter().position(|x| x.abs() > MAX_COORDINATE) {
        return Err(EngineError::InvalidArgument(format!(
            "{what}: coordinate {i} is {}, beyond the accepted range ±{MAX_COORDINATE} m",
            v[i]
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
    if !(p.tool_radius.is_finite() && (0.0..=MAX_TOOL_RADIUS).contains(&p.tool_radius)) {
        return Err(EngineError::InvalidArgument(format!(
            "tool_radius must be a finite number in [0, {MAX_TOOL_RADIUS}] (metres), got {}",
            p.tool_radius
        )));
    }
    if !(p.margin.is_finite() && (0.0..=MAX_MARGIN).contains(&p.margin)) {
        return Err(EngineError::InvalidArgument(format!(
            "margin must be a finite number in [0, {MAX_MARGIN}] (metres), got {}",
            p.margin
        )));
    }
    if !(p.confidence.is_finite() && p.confidence > 0.0 && p.confidence <= MAX_CONFIDENCE) {
        return Err(EngineError::InvalidArgument(format!(
            "confidence must be a finite number in (0, {MAX_CONFIDENCE}] (standard deviations), got {}",
            p.confidence
        )));
    }
    let mut seen = HashSet::new();
    for o in &p.obstacles {
        if !seen.insert(o.id.as_str()) {
            return Err(EngineError::InvalidArgument(format!(
                "obstacle id {} is used twice; give every obstacle a distinct id",
                crate::names::quote(&o.id)
            )));
        }
        validate_obstacle(o, dim)?;
    }
    Ok(())
}
