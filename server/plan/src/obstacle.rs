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
    /// Checks the shape for dimension `dim`: lengths, finiteness, positive sizes.
    pub fn validate(&self, dim: usize) -> Result<(), PlanError> {
        let _ = dim;
        todo!("issue 3")
    }
}
