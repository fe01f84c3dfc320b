//! Obstacle lists in the scenario format: `sphere`, `box`, `capsule` and
//! `convex_hull`, each with an optional `id`, in 2-D an optional `height`
//! (for whole-arm requests) and, in scenario files, an optional `motion`.
use crate::ScenarioError;
use crate::json::{P, kind};
use crate::motion::{Motion, parse_motion};
use lfd_plan::{Obstacle, Shape};
use serde_json::Value;

/// Parses an obstacles document `{"obstacles": [...]}` (the CLI's
/// `--obstacles FILE.json`) strictly, for a skill of dimension `dim`.
/// Heights (2-D only) are checked and dropped; see [`parse_obstacles_with_heights`].
pub fn parse_obstacles(
    file_name: &str,
    text: &str,
    dim: usize,
) -> Result<Vec<Obstacle>, ScenarioError> {
    Ok(parse_obstacles_with_heights(file_name, text, dim)?.0)
}

/// [`parse_obstacles`] with each obstacle's `height` (2-D obstacles only:
/// the shape extruded from the table plane up to `height` metres for
/// whole-arm requests; None when absent), parallel to the obstacles.
pub fn parse_obstacles_with_heights(
    file_name: &str,
    text: &str,
    dim: usize,
) -> Result<(Vec<Obstacle>, Vec<Option<f64>>), ScenarioError> {
    let p = P { file: file_name };
    let root: Value =
        serde_json::from_str(text).map_err(|e| p.err("", format!("not valid JSON: {e}")))?;
    let m = p.obj("", &root, &["obstacles"], &["obstacles"])?;
    Ok(
        parse_obstacles_value(&p, "obstacles", &m["obstacles"], dim, false)?
            .into_iter()
            .map(|(o, _, h)| (o, h))
            .unzip(),
    )
}

/// Whether a motion is allowed: in scenario files, not in obstacles files
/// (a reproduction plans for one instant).
pub(crate) type AllowMotion = bool;

pub(crate) fn parse_obstacles_value(
    p: &P,
    key: &str,
    v: &Value,
    dim: usize,
    allow_motion: AllowMotion,
) -> Result<Vec<(Obstacle, Option<Motion>, Option<f64>)>, ScenarioError> {
    let arr = p.arr(key, v)?;
    let mut out = Vec::with_capacity(arr.len());
    let mut ids = std::collections::HashSet::new();
    for (i, o) in arr.iter().enumerate() {
        let ok = format!("{key}[{i}]");
        let om = p.obj(
            &ok,
            o,
            &[
                "id",
                "sphere",
                "box",
                "capsule",
                "convex_hull",
                "motion",
                "height",
            ],
            &[],
        )?;
        let height = match om.get("height") {
            Some(_) if dim != 2 => {
                return Err(p.err(
                    &format!("{ok}.height"),
                    "height belongs to obstacles of 2-D (table) scenes; 3-D obstacles are given as 3-D shapes",
                ));
            }
            Some(hv) => {
                let h = p.positive(&format!("{ok}.height"), hv)?;
                if h > lfd_plan::whole_arm::MAX_HEIGHT {
                    return Err(p.err(
                        &format!("{ok}.height"),
                        format!(
                            "must be at most {} metres, got {h}",
                            lfd_plan::whole_arm::MAX_HEIGHT
                        ),
                    ));
                }
                Some(h)
            }
            None => None,
        };
        let motion = match om.get("motion") {
            Some(_) if !allow_motion => {
                return Err(p.err(
                    &format!("{ok}.motion"),
                    "moving obstacles belong in a scenario file (lfd scenario run); a reproduction plans for one instant",
                ));
            }
            Some(mv) => Some(parse_motion(p, &format!("{ok}.motion"), mv, dim)?),
            None => None,
        };
        let id = match om.get("id") {
            Some(Value::String(s)) => s.clone(),
            Some(v) => {
                return Err(p.err(
                    &format!("{ok}.id"),
                    format!("expected a string, got {}", kind(v)),
                ));
            }
            None => format!("obstacle-{i}"),
        };
        if !ids.insert(id.clone()) {
            return Err(p.err(&format!("{ok}.id"), format!("duplicate obstacle id {id:?}")));
        }
        let kinds: Vec<&String> = om
            .keys()
            .filter(|k| !matches!(k.as_str(), "id" | "motion" | "height"))
            .collect();
        if kinds.len() != 1 {
            return Err(p.err(
                &ok,
                format!(
                    "expected exactly one shape key (sphere, box, capsule or convex_hull), got {}",
                    kinds.len()
                ),
            ));
        }
        let k = kinds[0].as_str();
        let sk = format!("{ok}.{k}");
        let sv = &om[k];
        let shape = match k {
            "sphere" => {
                let s = p.obj(&sk, sv, &["center", "radius"], &["center", "radius"])?;
                Shape::Sphere {
                    center: p.vec(&format!("{sk}.center"), &s["center"], dim)?,
                    radius: p.positive(&format!("{sk}.radius"), &s["radius"])?,
                }
            }
            "box" => {
                let allowed: &[&str] = if dim == 2 {
                    &["center", "half_extents", "yaw"]
                } else {
                    &["center", "half_extents", "orientation"]
                };
                let s = p.obj(&sk, sv, allowed, &["center", "half_extents"])?;
                let he = p.vec(&format!("{sk}.half_extents"), &s["half_extents"], dim)?;
                for (j, h) in he.iter().enumerate() {
                    if *h <= 0.0 {
                        return Err(p.err(
                            &format!("{sk}.half_extents[{j}]"),
                            format!("must be > 0, got {h}"),
                        ));
                    }
                }
                let yaw = s
                    .get("yaw")
                    .map(|v| p.num(&format!("{sk}.yaw"), v))
                    .transpose()?
                    .unwrap_or(0.0);
                let orientation = match s.get("orientation") {
                    Some(v) => {
                        let q = p.vec(&format!("{sk}.orientation"), v, 4)?;
                        if q.iter().map(|x| x * x).sum::<f64>() < 1e-18 {
                            return Err(p.err(
                                &format!("{sk}.orientation"),
                                "the quaternion [x, y, z, w] must not be zero",
                            ));
                        }
                        Some([q[0], q[1], q[2], q[3]])
                    }
                    None => None,
                };
                Shape::Box {
                    center: p.vec(&format!("{sk}.center"), &s["center"], dim)?,
                    half_extents: he,
                    yaw,
                    orientation,
                }
            }
            "capsule" => {
                let s = p.obj(&sk, sv, &["a", "b", "radius"], &["a", "b", "radius"])?;
                Shape::Capsule {
                    a: p.vec(&format!("{sk}.a"), &s["a"], dim)?,
                    b: p.vec(&format!("{sk}.b"), &s["b"], dim)?,
                    radius: p.positive(&format!("{sk}.radius"), &s["radius"])?,
                }
            }
            _ => {
                let s = p.obj(&sk, sv, &["points"], &["points"])?;
                let pts = p.arr(&format!("{sk}.points"), &s["points"])?;
                let points = pts
                    .iter()
                    .enumerate()
                    .map(|(j, q)| p.vec(&format!("{sk}.points[{j}]"), q, dim))
                    .collect::<Result<Vec<_>, _>>()?;
                Shape::ConvexHull { points }
            }
        };
        let obstacle = Obstacle { id, shape };
        obstacle
            .validate(dim)
            .map_err(|e| p.err(&sk, e.to_string()))?;
        out.push((obstacle, motion, height));
    }
    Ok(out)
}
