//! Exact geometry shared by 2-D and 3-D: obstacles compiled to parry shapes,
//! signed point/segment/ellipse distances and support functions.
//!
//! One source serves both dimensions: the macro `dim_geometry!` is expanded
//! once against `parry2d-f64` and once against `parry3d-f64`. The planner
//! works on [`V3`] vectors; in 2-D the third coordinate is always zero.
//!
//! Signed distances are positive outside, zero on contact and negative
//! (minus the penetration depth) when the shapes overlap.

use crate::ellipse::Ellipse;
use crate::{Obstacle, Shape};
use nalgebra::Vector3;

/// Planner vector: 3 coordinates, z = 0 in 2-D.
pub type V3 = Vector3<f64>;

/// Large finite distance used as "no contact within range".
pub(crate) const FAR: f64 = 1.0e3;

macro_rules! dim_geometry {
    () => {
        use super::{Ellipse, FAR, V3};
        use crate::{Obstacle, Shape};
        use parry::math::{Isometry, Point, Real, Vector};
        use parry::query::PointQuery;
        use parry::query::details::contact_support_map_support_map;
        use parry::shape::{Ball, Capsule, Cuboid, Segment, SupportMap};

        type Mat = nalgebra::SMatrix<f64, D, D>;

        fn v(p: &V3) -> Vector<Real> {
            Vector::from_fn(|i, _| p[i])
        }
        fn pt(p: &V3) -> Point<Real> {
            Point::from(v(p))
        }
        fn back(p: &Vector<Real>) -> V3 {
            V3::from_fn(|i, _| if i < D { p[i] } else { 0.0 })
        }

        /// Local shape of a compiled obstacle.
        #[derive(Debug, Clone)]
        pub(crate) enum Local {
            Ball(Ball),
            Cuboid(Cuboid),
            Capsule(Capsule),
            Hull(Hull),
        }

        /// A compiled obstacle: local shape and pose.
        #[derive(Debug, Clone)]
        pub(crate) struct Compiled {
            pub(crate) iso: Isometry<Real>,
            pub(crate) local: Local,
        }

        /// Ellipse/ellipsoid as a parry support map: the set
        /// {x : xᵀ M⁻¹ x ≤ 1}, M = k² Σ, whose support point in direction d is
        /// M d / sqrt(dᵀ M d).
        pub(crate) struct EllipseSupport {
            m: Mat,
        }

        impl SupportMap for EllipseSupport {
            fn local_support_point(&self, dir: &Vector<Real>) -> Point<Real> {
                let md = self.m * dir;
                let n = dir.dot(&md);
                if n <= 0.0 || !n.is_finite() {
                    return Point::origin();
                }
                Point::from(md / n.sqrt())
            }
        }

        impl Compiled {
            pub(crate) fn new(o: &Obstacle) -> Option<Self> {
                let (iso, local) = match &o.shape {
                    Shape::Sphere { center, radius } => {
                        (translation(center), Local::Ball(Ball::new(*radius)))
                    }
                    Shape::Box {
                        center,
                        half_extents,
                        yaw,
                        orientation,
                    } => (
                        pose(center, *yaw, *orientation),
                        Local::Cuboid(Cuboid::new(Vector::from_fn(|i, _| half_extents[i]))),
                    ),
                    // A zero-length capsule is the sphere around its end.
                    Shape::Capsule { a, b, radius } if a == b => {
                        (translation(a), Local::Ball(Ball::new(*radius)))
                    }
                    Shape::Capsule { a, b, radius } => {
                        let a3 = V3::from_fn(|i, _| if i < D { a[i] } else { 0.0 });
                        let b3 = V3::from_fn(|i, _| if i < D { b[i] } else { 0.0 });
                        (
                            Isometry::identity(),
                            Local::Capsule(Capsule::new(pt(&a3), pt(&b3), *radius)),
                        )
                    }
                    Shape::ConvexHull { points } => {
                        let pts: Vec<Point<Real>> = points
                            .iter()
                            .map(|p| Point::from(Vector::from_fn(|i, _| p[i])))
                            .collect();
                        (Isometry::identity(), Local::Hull(make_hull(&pts)?))
                    }
                };
                Some(Self { iso, local })
            }

            fn support(&self) -> &dyn SupportMap {
                match &self.local {
                    Local::Ball(s) => s,
                    Local::Cuboid(s) => s,
                    Local::Capsule(s) => s,
                    Local::Hull(s) => s,
                }
            }

            fn point_query(&self) -> &dyn PointQuery {
                match &self.local {
                    Local::Ball(s) => s,
                    Local::Cuboid(s) => s,
                    Local::Capsule(s) => s,
                    Local::Hull(s) => s,
                }
            }

            /// Signed distance from `p` to the obstacle surface and the unit
            /// direction in which moving `p` increases it.
            pub(crate) fn signed_point(&self, p: &V3) -> (f64, V3) {
                let lp = self.iso.inverse_transform_point(&pt(p));
                let proj = self.point_query().project_local_point(&lp, false);
                let diff = lp - proj.point;
                let d = diff.norm();
                if d > 1e-15 {
                    let u = back(&(self.iso.rotation * (diff / d)));
                    if proj.is_inside { (-d, -u) } else { (d, u) }
                } else {
                    // on the surface: away from the centre, or +x at the centre
                    let w = p - self.center();
                    let n = w.norm();
                    (0.0, if n > 1e-15 { w / n } else { V3::x() })
                }
            }

            /// Signed distance between the segment a-b and the obstacle, and the
            /// unit normal pointing from the obstacle towards the segment.
            pub(crate) fn signed_segment(&self, a: &V3, b: &V3) -> (f64, V3) {
                let la = self.iso.inverse_transform_point(&pt(a));
                let lb = self.iso.inverse_transform_point(&pt(b));
                let seg = Segment::new(la, lb);
                let id = Isometry::identity();
                match contact_support_map_support_map(&id, self.support(), &seg, FAR) {
                    Some(c) => (c.dist, back(&(self.iso.rotation * c.normal1.into_inner()))),
                    None => (FAR, V3::zeros()),
                }
            }

            /// Signed distance between the ellipse/ellipsoid and the obstacle,
            /// by GJK (EPA when they overlap) on the ellipse's support map.
            pub(crate) fn signed_ellipse_gjk(&self, e: &Ellipse) -> f64 {
                let m = Mat::from_fn(|i, j| e.shape_matrix[(i, j)]);
                let es = EllipseSupport { m };
                let c = Isometry::translation_wrt(&v(&e.center3()));
                let pos12 = self.iso.inverse() * c;
                match contact_support_map_support_map(&pos12, self.support(), &es, FAR) {
                    Some(c) => c.dist,
                    None => FAR,
                }
            }

            /// Signed distance between two obstacles (GJK/EPA).
            pub(crate) fn signed_distance_to(&self, other: &Compiled) -> f64 {
                let pos12 = self.iso.inverse() * other.iso;
                match contact_support_map_support_map(&pos12, self.support(), other.support(), FAR)
                {
                    Some(c) => c.dist,
                    None => FAR,
                }
            }

            /// Support function h(n) = max over the obstacle of x·n (world frame).
            pub(crate) fn support_value(&self, n: &V3) -> f64 {
                let ln = self.iso.inverse_transform_vector(&v(n));
                let p = self.support().local_support_point(&ln);
                let w = self.iso * p;
                back(&w.coords).dot(n)
            }

            /// Radius of a ball around [`Compiled::center`] that contains the obstacle.
            pub(crate) fn bounding_radius(&self) -> f64 {
                match &self.local {
                    Local::Ball(b) => b.radius,
                    Local::Cuboid(c) => c.half_extents.norm(),
                    Local::Capsule(c) => c.half_height() + c.radius,
                    Local::Hull(h) => hull_points(h)
                        .iter()
                        .map(|p| (p.coords - hull_center(h)).norm())
                        .fold(0.0, f64::max),
                }
            }

            /// Centre of the bounding ball.
            pub(crate) fn center(&self) -> V3 {
                match &self.local {
                    Local::Capsule(c) => back(&c.center().coords),
                    Local::Hull(h) => back(&hull_center(h)),
                    _ => back(&self.iso.translation.vector),
                }
            }
        }

        fn hull_center(h: &Hull) -> Vector<Real> {
            let pts = hull_points(h);
            let mut c = Vector::zeros();
            for p in pts {
                c += p.coords;
            }
            c / pts.len().max(1) as f64
        }

        fn translation(center: &[f64]) -> Isometry<Real> {
            Isometry::translation_wrt(&Vector::from_fn(|i, _| center[i]))
        }
    };
}

/// 2-D geometry (parry2d-f64).
pub(crate) mod d2 {
    use parry2d_f64 as parry;
    pub(crate) const D: usize = 2;
    pub(crate) type Hull = parry::shape::ConvexPolygon;

    trait IsoExt {
        fn translation_wrt(v: &parry::math::Vector<f64>) -> Self;
    }
    impl IsoExt for parry::math::Isometry<f64> {
        fn translation_wrt(v: &parry::math::Vector<f64>) -> Self {
            parry::math::Isometry::translation(v.x, v.y)
        }
    }
    fn pose(center: &[f64], yaw: f64, _q: Option<[f64; 4]>) -> parry::math::Isometry<f64> {
        parry::math::Isometry::new(parry::math::Vector::new(center[0], center[1]), yaw)
    }
    fn make_hull(p: &[parry::math::Point<f64>]) -> Option<Hull> {
        Hull::from_convex_hull(p)
    }
    fn hull_points(h: &Hull) -> &[parry::math::Point<f64>] {
        h.points()
    }
    dim_geometry!();
}

/// 3-D geometry (parry3d-f64).
pub(crate) mod d3 {
    use parry3d_f64 as parry;
    pub(crate) const D: usize = 3;
    pub(crate) type Hull = parry::shape::ConvexPolyhedron;

    trait IsoExt {
        fn translation_wrt(v: &parry::math::Vector<f64>) -> Self;
    }
    impl IsoExt for parry::math::Isometry<f64> {
        fn translation_wrt(v: &parry::math::Vector<f64>) -> Self {
            parry::math::Isometry::translation(v.x, v.y, v.z)
        }
    }
    fn pose(center: &[f64], _yaw: f64, q: Option<[f64; 4]>) -> parry::math::Isometry<f64> {
        let t = parry::math::Vector::new(center[0], center[1], center[2]);
        let rot = match q {
            Some([x, y, z, w]) => {
                nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
            }
            None => nalgebra::UnitQuaternion::identity(),
        };
        parry::math::Isometry::from_parts(nalgebra::Translation3::from(t), rot)
    }
    fn make_hull(p: &[parry::math::Point<f64>]) -> Option<Hull> {
        Hull::from_convex_hull(p)
    }
    fn hull_points(h: &Hull) -> &[parry::math::Point<f64>] {
        h.points()
    }
    dim_geometry!();
}

/// A compiled obstacle of either dimension.
#[derive(Debug, Clone)]
pub(crate) enum Geometry {
    D2(d2::Compiled),
    D3(d3::Compiled),
}

impl Geometry {
    /// Compiles a validated obstacle for dimension `dim` (None if the hull is degenerate).
    pub(crate) fn new(o: &Obstacle, dim: usize) -> Option<Self> {
        if dim == 2 {
            d2::Compiled::new(o).map(Geometry::D2)
        } else {
            d3::Compiled::new(o).map(Geometry::D3)
        }
    }

    /// Signed distance from a point to the surface, and the outward direction.
    pub(crate) fn signed_point(&self, p: &V3) -> (f64, V3) {
        match self {
            Geometry::D2(g) => g.signed_point(p),
            Geometry::D3(g) => g.signed_point(p),
        }
    }

    /// Signed distance from a segment to the surface, and the normal from the obstacle to the segment.
    pub(crate) fn signed_segment(&self, a: &V3, b: &V3) -> (f64, V3) {
        match self {
            Geometry::D2(g) => g.signed_segment(a, b),
            Geometry::D3(g) => g.signed_segment(a, b),
        }
    }

    /// Signed distance between two obstacles of the same dimension.
    pub(crate) fn signed_distance_to(&self, other: &Geometry) -> f64 {
        match (self, other) {
            (Geometry::D2(a), Geometry::D2(b)) => a.signed_distance_to(b),
            (Geometry::D3(a), Geometry::D3(b)) => a.signed_distance_to(b),
            _ => FAR,
        }
    }

    /// Support function value h(n) = max x·n over the obstacle.
    pub(crate) fn support_value(&self, n: &V3) -> f64 {
        match self {
            Geometry::D2(g) => g.support_value(n),
            Geometry::D3(g) => g.support_value(n),
        }
    }

    /// Bounding ball (centre, radius).
    pub(crate) fn bounding_ball(&self) -> (V3, f64) {
        match self {
            Geometry::D2(g) => (g.center(), g.bounding_radius()),
            Geometry::D3(g) => (g.center(), g.bounding_radius()),
        }
    }

    /// Signed distance between an ellipse/ellipsoid and the obstacle:
    /// Eberly's exact point distance for spheres, GJK/EPA otherwise.
    pub(crate) fn signed_ellipse(&self, o: &Obstacle, e: &Ellipse) -> f64 {
        if let Shape::Sphere { center, radius } = &o.shape {
            return e.signed_distance_to_point(center) - radius;
        }
        match self {
            Geometry::D2(g) => g.signed_ellipse_gjk(e),
            Geometry::D3(g) => g.signed_ellipse_gjk(e),
        }
    }
}

/// Distance from point `p` to segment a-b.
pub(crate) fn point_segment_distance(p: &V3, a: &V3, b: &V3) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// Ellipse-to-obstacle distance by GJK on the ellipse's support map
        /// agrees with Eberly's exact point distance (a capsule of zero length is a disc).
        #[test]
        fn gjk_ellipse_distance_matches_eberly(cx in -0.03f64..0.03, cy in -0.03f64..0.03, r in 0.001f64..0.01, phi in -3.2f64..3.2, a in 0.002f64..0.02, ratio in 0.05f64..1.0) {
            let (c, s) = (phi.cos(), phi.sin());
            let b = a * ratio;
            let rm = nalgebra::Matrix2::new(c, -s, s, c);
            let sig = rm * nalgebra::Matrix2::new(a * a / 4.0, 0.0, 0.0, b * b / 4.0) * rm.transpose();
            let e = Ellipse::from_covariance(&[0.0, 0.0], &DMatrix::from_row_slice(2, 2, sig.as_slice()), 2.0);
            let exact = e.signed_distance_to_point(&[cx, cy]) - r;
            prop_assume!(exact > 1e-5); // EPA on overlap is approximate; compare separated pairs
            let o = Obstacle { id: "c".into(), shape: Shape::Capsule { a: vec![cx, cy], b: vec![cx, cy], radius: r } };
            let g = Geometry::new(&o, 2).unwrap();
            let gjk = g.signed_ellipse(&o, &e);
            prop_assert!((gjk - exact).abs() < 1e-7 + 1e-4 * exact, "gjk {gjk} eberly {exact}");
        }
    }
}
