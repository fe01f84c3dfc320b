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
    /// Capsule around segment a-b. A zero-length capsule (a = b) is the
    /// sphere of that radius around a.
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

/// Largest accepted coordinate magnitude (centres, capsule ends, hull
/// points), metres: a table-top arm works within a few metres of its base.
pub const MAX_COORDINATE: f64 = 10.0;

/// Largest accepted radius or half extent, metres.
pub const MAX_SIZE: f64 = 10.0;

impl Obstacle {
    /// Checks the shape for dimension `dim`: lengths, finite coordinates
    /// within ±[`MAX_COORDINATE`], sizes in (0, [`MAX_SIZE`]], a
    /// unit-normalisable quaternion, a non-degenerate hull. Errors name the
    /// obstacle id and the field.
    pub fn validate(&self, dim: usize) -> Result<(), PlanError> {
        let err = |field: &str, problem: String| PlanError::InvalidObstacle {
            id: self.id.clone(),
            problem: format!("{field}: {problem}"),
        };
        let finite = |field: &str, v: &[f64]| -> Result<(), PlanError> {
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
        // a coordinate vector: `finite`, and within ±MAX_COORDINATE
        let vec = |field: &str, v: &[f64]| -> Result<(), PlanError> {
            finite(field, v)?;
            if let Some(i) = v.iter().position(|x| x.abs() > MAX_COORDINATE) {
                return Err(err(
                    field,
                    format!(
                        "element {i} is {}, beyond the accepted range ±{MAX_COORDINATE} m",
                        v[i]
                    ),
                ));
            }
            Ok(())
        };
        let positive = |field: &str, r: f64| -> Result<(), PlanError> {
            if !(r.is_finite() && r > 0.0) {
                return Err(err(field, format!("must be a finite number > 0, got {r}")));
            }
            if r > MAX_SIZE {
                return Err(err(
                    field,
                    format!("is {r}, more than the accepted {MAX_SIZE} m"),
                ));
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
                finite("half_extents", half_extents)?;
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
                // Degenerate point sets are refused here, before any hull
                // construction sees them (a hull builder may not cope with them).
                if let Some(problem) = hull_degeneracy(points, dim) {
                    return Err(err("points", problem));
                }
                if crate::geometry::Geometry::new(self, dim).is_none() {
                    return Err(err(
                        "points",
                        "the points are degenerate: the hull has no interior".into(),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Smallest thickness of a convex hull relative to its extent: a hull
/// thinner than this in some direction has no usable interior.
pub const HULL_MIN_RELATIVE_THICKNESS: f64 = 1e-6;

/// Why the points (each of length `dim`, finite) do not span a `dim`-D
/// volume, or None if they do. The test: the farthest point from the first
/// gives a line; the farthest point from that line gives a plane (3-D); every
/// step must reach at least [`HULL_MIN_RELATIVE_THICKNESS`] of the extent.
fn hull_degeneracy(points: &[Vec<f64>], dim: usize) -> Option<String> {
    let p = |i: usize| -> [f64; 3] {
        let v = &points[i];
        [v[0], v[1], if dim == 3 { v[2] } else { 0.0 }]
    };
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let norm = |a: [f64; 3]| dot(a, a).sqrt();
    let o = p(0);
    // farthest point from the first: the extent
    let (i1, extent) = (0..points.len())
        .map(|i| (i, norm(sub(p(i), o))))
        .fold((0, 0.0), |b, c| if c.1 > b.1 { c } else { b });
    let tol = HULL_MIN_RELATIVE_THICKNESS * extent;
    if extent == 0.0 || !extent.is_finite() {
        return Some(
            "the points are degenerate: they all coincide, so the hull has no interior".into(),
        );
    }
    let u = sub(p(i1), o);
    // farthest point from the line o + s u
    let (i2, off_line) = (0..points.len())
        .map(|i| (i, norm(cross(sub(p(i), o), u)) / extent))
        .fold((0, 0.0), |b, c| if c.1 > b.1 { c } else { b });
    if off_line <= tol {
        return Some(format!(
            "the points are degenerate: they are collinear; a convex hull in {dim}-D needs points that span {}",
            if dim == 3 { "a volume" } else { "an area" }
        ));
    }
    if dim == 2 {
        return None;
    }
    let n = cross(u, sub(p(i2), o));
    let nn = norm(n);
    let off_plane = (0..points.len())
        .map(|i| (dot(sub(p(i), o), n) / nn).abs())
        .fold(0.0, f64::max);
    if off_plane <= tol {
        return Some(
            "the points are degenerate: they are coplanar; a convex hull in 3-D needs points that span a volume"
                .into(),
        );
    }
    None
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

    fn hull(points: Vec<Vec<f64>>) -> Obstacle {
        Obstacle {
            id: "h".into(),
            shape: Shape::ConvexHull { points },
        }
    }

    #[test]
    fn degenerate_hulls_are_refused_in_2d_and_3d() {
        let cases: Vec<(usize, Vec<Vec<f64>>, &str)> = vec![
            (2, vec![vec![0.1, 0.1]; 3], "coincide"),
            (2, vec![vec![0.1, 0.1]; 50], "coincide"),
            (
                2,
                vec![
                    vec![0.0, 0.0],
                    vec![0.5, 0.5],
                    vec![1.0, 1.0],
                    vec![0.2, 0.2],
                ],
                "collinear",
            ),
            (3, vec![vec![0.1, 0.2, 0.3]; 4], "coincide"),
            (
                3,
                vec![
                    vec![0.0, 0.0, 0.0],
                    vec![1.0, 1.0, 1.0],
                    vec![0.5, 0.5, 0.5],
                    vec![0.2, 0.2, 0.2],
                ],
                "collinear",
            ),
            (
                3,
                vec![
                    vec![0.0, 0.0, 0.0],
                    vec![1.0, 0.0, 0.0],
                    vec![0.0, 1.0, 0.0],
                    vec![1.0, 1.0, 0.0],
                ],
                "coplanar",
            ),
            // a tilted plane x + y + z = 1
            (
                3,
                vec![
                    vec![1.0, 0.0, 0.0],
                    vec![0.0, 1.0, 0.0],
                    vec![0.0, 0.0, 1.0],
                    vec![0.5, 0.25, 0.25],
                    vec![0.2, 0.3, 0.5],
                ],
                "coplanar",
            ),
        ];
        for (dim, points, word) in cases {
            let e = hull(points.clone()).validate(dim).unwrap_err().to_string();
            assert!(
                e.contains("points") && e.contains(word),
                "{dim}-D {points:?}: {e}"
            );
        }
        let tetra = vec![
            vec![0.0, 0.0, 0.0],
            vec![0.1, 0.0, 0.0],
            vec![0.0, 0.1, 0.0],
            vec![0.0, 0.0, 0.1],
        ];
        assert!(hull(tetra).validate(3).is_ok());
    }

    #[test]
    fn numbers_beyond_physical_sense_are_refused() {
        let sphere = |c: Vec<f64>, r: f64| Obstacle {
            id: "s".into(),
            shape: Shape::Sphere {
                center: c,
                radius: r,
            },
        };
        let e = sphere(vec![0.0, 0.0], 1e308)
            .validate(2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("radius") && e.contains("10 m"), "{e}");
        let e = sphere(vec![0.0, -11.0], 0.1)
            .validate(2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("center") && e.contains("element 1"), "{e}");
        assert!(sphere(vec![10.0, -10.0], 10.0).validate(2).is_ok());
        let b = Obstacle {
            id: "b".into(),
            shape: Shape::Box {
                center: vec![0.0, 0.0, 0.0],
                half_extents: vec![0.1, 20.0, 0.1],
                yaw: 0.0,
                orientation: None,
            },
        };
        assert!(
            b.validate(3)
                .unwrap_err()
                .to_string()
                .contains("half_extents[1]")
        );
        let e = hull(vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1e300]])
            .validate(2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("points[2]"), "{e}");
    }

    #[test]
    fn zero_length_capsule_is_a_sphere() {
        let cap = Obstacle {
            id: "c".into(),
            shape: Shape::Capsule {
                a: vec![0.1, 0.2, 0.3],
                b: vec![0.1, 0.2, 0.3],
                radius: 0.05,
            },
        };
        assert!(cap.validate(3).is_ok());
        let g = crate::geometry::Geometry::new(&cap, 3).unwrap();
        let (d, _) = g.signed_point(&nalgebra::Vector3::new(0.1, 0.2, 0.5));
        assert!((d - 0.15).abs() < 1e-12, "{d}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
        /// Points on a random plane (3-D) or line (2-D), possibly repeated, are
        /// refused without a panic; any point set either validates and compiles
        /// or is refused.
        #[test]
        fn hull_validation_never_panics(
            seed in proptest::collection::vec(-1.0f64..1.0, 24),
            n in 1usize..8,
            dup in 0usize..4,
        ) {
            use proptest::prelude::*;
            // flat sets: combinations of two directions (3-D) or one (2-D)
            let (u, w) = ([seed[0], seed[1], seed[2]], [seed[3], seed[4], seed[5]]);
            let flat3: Vec<Vec<f64>> = (0..n + 3)
                .map(|i| {
                    let (s, t) = (seed[6 + i % 9], seed[15 + (i * 7) % 9]);
                    (0..3).map(|k| 0.1 + s * u[k] + t * w[k]).collect()
                })
                .collect();
            prop_assert!(hull(flat3).validate(3).is_err());
            let flat2: Vec<Vec<f64>> = (0..n + 2)
                .map(|i| (0..2).map(|k| 0.2 + seed[6 + i % 18] * u[k]).collect())
                .collect();
            prop_assert!(hull(flat2).validate(2).is_err());
            for dim in [2usize, 3] {
                let mut pts: Vec<Vec<f64>> = seed.chunks(dim).take(n + dim).map(|c| c.to_vec()).collect();
                for k in 0..dup.min(pts.len()) {
                    let p = pts[k].clone();
                    pts.push(p);
                }
                let o = hull(pts);
                if o.validate(dim).is_ok() {
                    prop_assert!(crate::geometry::Geometry::new(&o, dim).is_some());
                }
            }
        }
    }
}
