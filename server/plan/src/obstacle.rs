//! Obstacles in 2-D or 3-D.
use crate::PlanError;
use serde::{Deserialize, Serialize};

/// Shape of an obstacle. Vectors have the scene's dimension D (2 or 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// Disc (2-D) or ball (3-D).
    Sphere {
        /// Centre.
        center: Vec<f64>,
        /// Radius (> 0).
        radius: f64,
    },
    /// Box.
    Box {
        /// Centre.
        center: Vec<f64>,
        /// Half extents (> 0).
        half_extents: Vec<f64>,
        /// 2-D: yaw, radians. Ignored in 3-D.
        yaw: f64,
        /// 3-D: quaternion (x, y, z, w); None = identity. Ignored in 2-D.
        orientation: Option<[f64; 4]>,
    },
    /// Capsule around segment a-b.
    Capsule {
        /// One end.
        a: Vec<f64>,
        /// Other end.
        b: Vec<f64>,
        /// Radius (> 0).
        radius: f64,
    },
    /// Convex hull of points.
    ConvexHull {
        /// Points, each of dimension D.
        points: Vec<Vec<f64>>,
    },
}

/// An obstacle with an id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// Identifier reported in the verification.
    pub id: String,
    /// Shape.
    pub shape: Shape,
}

impl Obstacle {
    /// Checks the shape for dimension `dim`: lengths, finiteness, positive
    /// sizes, a unit-normalisable quaternion, a non-degenerate hull. Errors
    /// name the obstacle id and the field.
    pub fn validate(&self, dim: usize) -> Result<(), PlanError> {
        let err = |field: &str, problem: String| PlanError::InvalidObstacle {
            id: self.id.clone(),
            problem: format!("{field}: {problem}"),
        };
        let vec = |field: &str, v: &[f64]| -> Result<(), PlanError> {
            if v.len() != dim {
                return Err(err(
                    field,
                    format!("expected {dim} numbers, got {}", v.len()),
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(err(field, format!("element {i} is not a finite number")));
            }
            Ok(())
        };
        let positive = |field: &str, r: f64| -> Result<(), PlanError> {
            if !(r.is_finite() && r > 0.0) {
                return Err(err(field, format!("must be a finite number > 0, got {r}")));
            }
            Ok(())
        };
        if dim != 2 && dim != 3 {
            return Err(err("dimension", format!("must be 2 or 3, got {dim}")));
        }
        match &self.shape {
            Shape::Sphere { center, radius } => {
                vec("center", center)?;
                positive("radius", *radius)?;
            }
            Shape::Box {
                center,
                half_extents,
                yaw,
                orientation,
            } => {
                vec("center", center)?;
                vec("half_extents", half_extents)?;
                for (i, h) in half_extents.iter().enumerate() {
                    positive(&format!("half_extents[{i}]"), *h)?;
                }
                if !yaw.is_finite() {
                    return Err(err("yaw", "must be a finite number (radians)".into()));
                }
                if let Some(q) = orientation {
                    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                    if !q.iter().all(|x| x.is_finite()) || n < 1e-9 {
                        return Err(err(
                            "orientation",
                            "expected a non-zero quaternion [x, y, z, w] of finite numbers".into(),
                        ));
                    }
                }
            }
            Shape::Capsule { a, b, radius } => {
                vec("a", a)?;
                vec("b", b)?;
                positive("radius", *radius)?;
            }
            Shape::ConvexHull { points } => {
                if points.len() < dim + 1 {
                    return Err(err(
                        "points",
                        format!(
                            "a convex hull in {dim}-D needs at least {} points, got {}",
                            dim + 1,
                            points.len()
                        ),
                    ));
                }
                for (i, p) in points.iter().enumerate() {
                    vec(&format!("points[{i}]"), p)?;
                }
                if crate::geometry::Geometry::new(self, dim).is_none() {
                    return Err(err("points", "the points are degenerate (collinear or coplanar): the hull has no interior".into()));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_id_and_field() {
        let o = Obstacle {
            id: "o7".into(),
            shape: Shape::Box {
                center: vec![0.0, 0.0],
                half_extents: vec![0.1, 0.1, 0.1],
                yaw: 0.0,
                orientation: None,
            },
        };
        let e = o.validate(2).unwrap_err().to_string();
        assert!(
            e.contains("o7")
                && e.contains("half_extents")
                && e.contains("expected 2 numbers, got 3"),
            "{e}"
        );
        let o = Obstacle {
            id: "c".into(),
            shape: Shape::Sphere {
                center: vec![0.0, 0.0, 0.0],
                radius: -1.0,
            },
        };
        assert!(o.validate(3).unwrap_err().to_string().contains("radius"));
        let o = Obstacle {
            id: "h".into(),
            shape: Shape::ConvexHull {
                points: vec![vec![0.0, 0.0], vec![1.0, 1.0], vec![2.0, 2.0]],
            },
        };
        assert!(
            o.validate(2)
                .unwrap_err()
                .to_string()
                .contains("degenerate")
        );
        let o = Obstacle {
            id: "h".into(),
            shape: Shape::ConvexHull {
                points: vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0]],
            },
        };
        assert!(o.validate(2).is_ok());
    }
}
