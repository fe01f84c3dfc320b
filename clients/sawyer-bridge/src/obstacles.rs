//! `--obstacles FILE.json`: read strictly by the scenario format's parser
//! (`lfd_scenario`), the same one the CLI uses, and mapped to the proto.
//!
//! The file holds `{"obstacles": [...]}` or the bare array `[...]`.
use anyhow::Context;
use lfd_plan::{Obstacle, Shape};
use lfd_proto::v1 as pb;
use std::path::Path;

/// Loads an obstacles file for a skill of dimension `dim`; errors name the
/// file, the key and the problem. A 2-D obstacle's `height` (whole-arm
/// requests: extruded from the table up to it) travels with it.
pub fn load(path: &Path, dim: usize) -> anyhow::Result<Vec<pb::Obstacle>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let (obstacles, heights) = parse_with_heights(&path.display().to_string(), &text, dim)?;
    Ok(obstacles
        .iter()
        .zip(heights)
        .map(|(o, h)| pb::Obstacle {
            height: h,
            ..to_pb(o)
        })
        .collect())
}

/// Parses an obstacles document (object or bare array) for dimension `dim`.
#[cfg(test)]
fn parse(file: &str, text: &str, dim: usize) -> Result<Vec<Obstacle>, lfd_scenario::ScenarioError> {
    Ok(parse_with_heights(file, text, dim)?.0)
}

/// Parses an obstacles document (object or bare array) for dimension
/// `dim`, with each obstacle's `height` (None when absent).
pub fn parse_with_heights(
    file: &str,
    text: &str,
    dim: usize,
) -> Result<(Vec<Obstacle>, Vec<Option<f64>>), lfd_scenario::ScenarioError> {
    if text.trim_start().starts_with('[') {
        lfd_scenario::parse_obstacles_with_heights(file, &format!("{{\"obstacles\": {text}}}"), dim)
    } else {
        lfd_scenario::parse_obstacles_with_heights(file, text, dim)
    }
}

/// The proto form of an obstacle.
pub fn to_pb(o: &Obstacle) -> pb::Obstacle {
    use pb::obstacle::Shape as S;
    let shape = match &o.shape {
        Shape::Sphere { center, radius } => S::Sphere(pb::Sphere {
            center: center.clone(),
            radius: *radius,
        }),
        Shape::Box {
            center,
            half_extents,
            yaw,
            orientation,
        } => S::Box(pb::Box {
            center: center.clone(),
            half_extents: half_extents.clone(),
            yaw: *yaw,
            orientation: orientation.map(|q| q.to_vec()).unwrap_or_default(),
        }),
        Shape::Capsule { a, b, radius } => S::Capsule(pb::Capsule {
            a: a.clone(),
            b: b.clone(),
            radius: *radius,
        }),
        Shape::ConvexHull { points } => S::ConvexHull(pb::ConvexHull {
            points: points.iter().flatten().copied().collect(),
        }),
    };
    pb::Obstacle {
        id: o.id.clone(),
        height: None,
        shape: Some(shape),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn object_and_bare_array_and_strict_errors() {
        let one = r#"[{"id": "o1", "sphere": {"center": [0.1, 0.2], "radius": 0.03}}]"#;
        let a = parse("o.json", one, 2).unwrap();
        let b = parse("o.json", &format!("{{\"obstacles\": {one}}}"), 2).unwrap();
        assert_eq!(a, b);
        assert_eq!(to_pb(&a[0]).id, "o1");
        let e = parse("o.json", one, 3).unwrap_err().to_string();
        assert!(
            e.contains("o.json: obstacles[0].sphere.center: expected 3 numbers"),
            "{e}"
        );
        let e = parse(
            "o.json",
            r#"[{"sphere": {"center": [0, 0], "radius": 1, "r": 2}}]"#,
            2,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("obstacles[0].sphere.r: unknown key"), "{e}");
        // A height is kept for 2-D obstacles, refused in 3-D.
        let tall = r#"[{"id": "t", "box": {"center": [0, 0], "half_extents": [0.1, 0.1]}, "height": 0.4}]"#;
        assert_eq!(
            parse_with_heights("o.json", tall, 2).unwrap().1,
            vec![Some(0.4)]
        );
        let e = parse(
            "o.json",
            r#"[{"sphere": {"center": [0, 0, 0], "radius": 1}, "height": 0.4}]"#,
            3,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("obstacles[0].height"), "{e}");
    }
}
