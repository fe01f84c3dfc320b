//! Exact geometry shared by 2-D and 3-D: obstacles compiled to parry shapes,
//! signed point/segment/ellipse distances and support functions.
//!
//! One source serves both dimensions: the macro `dim_geometry!` is expanded
//! once against `parry2d-f64` and once against `parry3d-f64`. The planner
//! works on [`V3`] vectors; in 2-D the third coordinate is always zero.
//!
//! Signed distances are positive outside, zero on contact and negative
//! (minus the penetration depth) when the shapes overlap.
//!
//! Balls (discs, spheres) and capsules are queried by closed forms: a
//! point's or a segment's distance to the centre or the axis, minus the
//! radius (segment-segment closest points after Ericson, Real-Time
//! Collision Detection, §5.1.9). They are exact to rounding, where GJK on a
//! curved support map stops at its tolerance (measured up to tens of
//! micrometres at centimetre distances, always on the far side, which would
//! overstate a clearance). Boxes and hulls go through parry's GJK/EPA, which
//! terminates exactly on a polytope.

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
                if let Some((c, r)) = self.ball() {
                    let w = p - c;
                    let d = w.norm();
                    return if d > 1e-15 {
                        (d - r, w / d)
                    } else {
                        (-r, V3::x())
                    };
                }
                self.signed_point_parry(p)
            }

            /// [`Compiled::signed_point`] by parry's point projection.
            pub(crate) fn signed_point_parry(&self, p: &V3) -> (f64, V3) {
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
                if let Some((c, r)) = self.ball() {
                    return super::ball_segment(&c, r, a, b);
                }
                if let Local::Capsule(k) = &self.local {
                    let (p, q) = (self.iso * k.segment.a, self.iso * k.segment.b);
                    let (p, q) = (back(&p.coords), back(&q.coords));
                    if let Some(hit) = super::capsule_segment(&p, &q, k.radius, a, b) {
                        return hit;
                    }
                }
                self.signed_segment_gjk(a, b)
            }

            /// [`Compiled::signed_segment`] by GJK/EPA.
            pub(crate) fn signed_segment_gjk(&self, a: &V3, b: &V3) -> (f64, V3) {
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
                if let Some((c, r)) = self.ball() {
                    return c.dot(n) + r * n.norm();
                }
                let ln = self.iso.inverse_transform_vector(&v(n));
                let p = self.support().local_support_point(&ln);
                let w = self.iso * p;
                back(&w.coords).dot(n)
            }

            /// Centre and radius when the obstacle is a ball (disc or
            /// sphere): its queries then have closed forms, which are
            /// exact and several times cheaper than GJK.
            fn ball(&self) -> Option<(V3, f64)> {
                match &self.local {
                    Local::Ball(b) => Some((back(&self.iso.translation.vector), b.radius)),
                    _ => None,
                }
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

/// Signed distance between the segment a-b and the ball (c, r), and the
/// unit normal from the ball towards the segment: the distance from c to
/// the segment's closest point, minus r. A segment through the centre is
/// pushed out perpendicular to itself (its least penetration).
pub(crate) fn ball_segment(c: &V3, r: f64, a: &V3, b: &V3) -> (f64, V3) {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((c - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let w = a + ab * t - c;
    let d = w.norm();
    if d > 1e-15 {
        return (d - r, w / d);
    }
    // any unit vector perpendicular to the segment
    let u = if l2 > 0.0 { ab / l2.sqrt() } else { V3::z() };
    let k = if u.x.abs() < 0.9 { V3::x() } else { V3::y() };
    let p = k - u * u.dot(&k);
    (-r, p / p.norm())
}

/// Closest points of the segments p1-q1 and p2-q2 (C. Ericson, Real-Time
/// Collision Detection, 2005, §5.1.9).
pub(crate) fn closest_segment_points(p1: &V3, q1: &V3, p2: &V3, q2: &V3) -> (V3, V3) {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.norm_squared(), d2.norm_squared(), d2.dot(&r));
    let tiny = 1e-300;
    let (s, t) = if a <= tiny && e <= tiny {
        (0.0, 0.0)
    } else if a <= tiny {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= tiny {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let s = if denom > 0.0 {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t = (b * s + f) / e;
            if t < 0.0 {
                ((-c / a).clamp(0.0, 1.0), 0.0)
            } else if t > 1.0 {
                (((b - c) / a).clamp(0.0, 1.0), 1.0)
            } else {
                (s, t)
            }
        }
    };
    (p1 + d1 * s, p2 + d2 * t)
}

/// Signed distance between the segment a-b and the capsule around p-q of
/// radius `r`, with the unit normal from the capsule towards the segment:
/// the segments' distance minus r. None when the segment crosses the
/// capsule's axis (the penetration depth then needs EPA).
pub(crate) fn capsule_segment(p: &V3, q: &V3, r: f64, a: &V3, b: &V3) -> Option<(f64, V3)> {
    let (on_axis, on_seg) = closest_segment_points(p, q, a, b);
    let w = on_seg - on_axis;
    let d = w.norm();
    (d > 1e-12).then(|| (d - r, w / d))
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
        #![proptest_config(ProptestConfig { cases: 64, rng_seed: proptest::test_runner::RngSeed::Fixed(0xb411), ..ProptestConfig::default() })]
        /// The closed forms for a ball agree with parry (GJK for segments,
        /// point projection for points), in 2-D and 3-D, separated or not.
        #[test]
        fn ball_closed_forms_match_parry(
            c in prop::array::uniform3(-0.05f64..0.05),
            r in 0.001f64..0.03,
            a in prop::array::uniform3(-0.08f64..0.08),
            b in prop::array::uniform3(-0.08f64..0.08),
            three in prop::bool::ANY,
        ) {
            let dim = if three { 3 } else { 2 };
            let k = |p: [f64; 3]| V3::new(p[0], p[1], if three { p[2] } else { 0.0 });
            let (c, a, b) = (k(c), k(a), k(b));
            let o = Obstacle { id: "b".into(), shape: Shape::Sphere { center: c.as_slice()[..dim].to_vec(), radius: r } };
            let (fast, parry_seg, fast_pt, parry_pt) = match Geometry::new(&o, dim).unwrap() {
                Geometry::D2(g) => (g.signed_segment(&a, &b), g.signed_segment_gjk(&a, &b), g.signed_point(&a), g.signed_point_parry(&a)),
                Geometry::D3(g) => (g.signed_segment(&a, &b), g.signed_segment_gjk(&a, &b), g.signed_point(&a), g.signed_point_parry(&a)),
            };
            // EPA (overlap) approximates the ball by a polytope
            // reference: the distance along the segment is convex in its
            // parameter, so a ternary search finds its minimum
            let exact = convex_min(|t| (a + (b - a) * t - c).norm()) - r;
            prop_assert!((fast.0 - exact).abs() < 1e-12, "closed form {} reference {exact}", fast.0);
            // parry agrees in sign convention and normal; GJK on a curved
            // shape stops within its tolerance (tens of micrometres and
            // about a degree seen at centimetre distances), EPA on overlap
            // approximates the ball
            prop_assert!((fast.0 - parry_seg.0).abs() < 1e-4, "closed form {} parry {}", fast.0, parry_seg.0);
            if parry_seg.0 > 1e-6 {
                prop_assert!(fast.1.dot(&parry_seg.1) > 0.99, "normal {:?} vs {:?}", fast.1, parry_seg.1);
                // the closed form's normal points exactly at the closest point
                let q = c + fast.1 * (fast.0 + r);
                prop_assert!(point_segment_distance(&q, &a, &b) < 1e-12);
            }
            prop_assert!((fast_pt.0 - parry_pt.0).abs() < 1e-12);
            prop_assert!((fast_pt.1 - parry_pt.1).norm() < 1e-9);
            let planar = three || fast.1.z == 0.0;
            prop_assert!((fast.1.norm() - 1.0).abs() < 1e-12 && planar);
        }
    }

    /// Minimum of a convex function on [0, 1] by ternary search.
    fn convex_min(f: impl Fn(f64) -> f64) -> f64 {
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..200 {
            let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
            if f(m1) < f(m2) { hi = m2 } else { lo = m1 }
        }
        f(0.5 * (lo + hi))
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, rng_seed: proptest::test_runner::RngSeed::Fixed(0xb411), ..ProptestConfig::default() })]
        /// The closed form for a capsule is the segments' distance minus the
        /// radius (checked against a search along the segment, the distance
        /// to the axis being convex there) and agrees with parry.
        #[test]
        fn capsule_closed_form_matches_a_search_and_parry(
            p in prop::array::uniform3(-0.05f64..0.05),
            q in prop::array::uniform3(-0.05f64..0.05),
            r in 0.001f64..0.02,
            a in prop::array::uniform3(-0.08f64..0.08),
            b in prop::array::uniform3(-0.08f64..0.08),
            three in prop::bool::ANY,
        ) {
            let dim = if three { 3 } else { 2 };
            let k = |v: [f64; 3]| V3::new(v[0], v[1], if three { v[2] } else { 0.0 });
            let (p, q, a, b) = (k(p), k(q), k(a), k(b));
            prop_assume!((p - q).norm() > 1e-4);
            let o = Obstacle { id: "k".into(), shape: Shape::Capsule { a: p.as_slice()[..dim].to_vec(), b: q.as_slice()[..dim].to_vec(), radius: r } };
            let (fast, gjk) = match Geometry::new(&o, dim).unwrap() {
                Geometry::D2(g) => (g.signed_segment(&a, &b), g.signed_segment_gjk(&a, &b)),
                Geometry::D3(g) => (g.signed_segment(&a, &b), g.signed_segment_gjk(&a, &b)),
            };
            let exact = convex_min(|t| point_segment_distance(&(a + (b - a) * t), &p, &q)) - r;
            if exact > -r + 1e-9 {
                prop_assert!((fast.0 - exact).abs() < 1e-11, "closed form {} search {exact}", fast.0);
            }
            if gjk.0 > 1e-6 {
                prop_assert!((fast.0 - gjk.0).abs() < 1e-4, "closed form {} parry {}", fast.0, gjk.0);
                prop_assert!(fast.1.dot(&gjk.1) > 0.99, "normal {:?} vs {:?}", fast.1, gjk.1);
            }
        }
    }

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

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, rng_seed: proptest::test_runner::RngSeed::Fixed(0xb0c5), ..ProptestConfig::default() })]
        /// On a polytope GJK terminates exactly: a rotated box's distance to a
        /// segment matches the exact point-box distance minimised along the
        /// segment (convex there) to rounding. The verification relies on it.
        #[test]
        fn box_segment_distance_is_exact(
            c in prop::array::uniform2(-0.05f64..0.05),
            he in prop::array::uniform2(0.002f64..0.02),
            yaw in -3.1f64..3.1,
            a in prop::array::uniform2(-0.08f64..0.08),
            b in prop::array::uniform2(-0.08f64..0.08),
        ) {
            let (c, a, b) = (V3::new(c[0], c[1], 0.0), V3::new(a[0], a[1], 0.0), V3::new(b[0], b[1], 0.0));
            let o = Obstacle { id: "b".into(), shape: Shape::Box { center: vec![c.x, c.y], half_extents: he.to_vec(), yaw, orientation: None } };
            let (d, _) = Geometry::new(&o, 2).unwrap().signed_segment(&a, &b);
            let (cy, sy) = (yaw.cos(), yaw.sin());
            let point = |p: V3| {
                let w = p - c;
                let (lx, ly) = (cy * w.x + sy * w.y, -sy * w.x + cy * w.y);
                let (dx, dy) = ((lx.abs() - he[0]).max(0.0), (ly.abs() - he[1]).max(0.0));
                (dx * dx + dy * dy).sqrt()
            };
            let exact = convex_min(|t| point(a + (b - a) * t));
            prop_assume!(exact > 1e-6);
            prop_assert!((d - exact).abs() < 1e-12, "GJK {d} exact {exact}");
        }
    }
}
