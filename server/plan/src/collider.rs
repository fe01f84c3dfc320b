//! A compiled obstacle for distance queries from outside the planner: the
//! same exact signed distances (parry, 2-D or 3-D) the verification uses.
use crate::geometry::{Geometry, V3};
use crate::{Obstacle, PlanError};

/// An obstacle compiled once for repeated signed-distance queries.
///
/// Distances are surface distances: positive outside, zero on contact,
/// minus the penetration depth inside.
#[derive(Debug, Clone)]
pub struct Collider {
    geom: Geometry,
}

fn v3(p: &[f64]) -> V3 {
    V3::from_fn(|i, _| p.get(i).copied().unwrap_or(0.0))
}

impl Collider {
    /// Validates `obstacle` for dimension `dim` and compiles it.
    pub fn new(obstacle: &Obstacle, dim: usize) -> Result<Self, PlanError> {
        obstacle.validate(dim)?;
        let geom = Geometry::new(obstacle, dim).ok_or_else(|| PlanError::InvalidObstacle {
            id: obstacle.id.clone(),
            problem: "points: degenerate convex hull".into(),
        })?;
        Ok(Self { geom })
    }

    /// Signed distance from the point `p` to the obstacle's surface.
    pub fn point_distance(&self, p: &[f64]) -> f64 {
        self.geom.signed_point(&v3(p)).0
    }

    /// Signed distance from the segment `a`-`b` to the obstacle's surface
    /// (GJK, EPA when they overlap).
    pub fn segment_distance(&self, a: &[f64], b: &[f64]) -> f64 {
        self.geom.signed_segment(&v3(a), &v3(b)).0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Shape;

    #[test]
    fn disc_distances() {
        let o = Obstacle {
            id: "d".into(),
            shape: Shape::Sphere {
                center: vec![0.0, 0.0],
                radius: 1.0,
            },
        };
        let c = Collider::new(&o, 2).unwrap();
        assert!((c.point_distance(&[3.0, 0.0]) - 2.0).abs() < 1e-12);
        assert!((c.point_distance(&[0.5, 0.0]) + 0.5).abs() < 1e-12);
        let d = c.segment_distance(&[-2.0, 2.0], &[2.0, 2.0]);
        assert!((d - 1.0).abs() < 1e-6, "{d}");
        // through the centre: contact (EPA may report the depth as 0 for a flat segment)
        let d = c.segment_distance(&[-2.0, 0.0], &[2.0, 0.0]);
        assert!(d <= 0.0, "{d}");
        assert!(Collider::new(&o, 3).is_err());
    }
}
