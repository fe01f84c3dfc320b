//! Collision geometry of the links: the URDF `<collision>` primitives as
//! parry3d shapes, placed for a joint configuration.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::{Chain, KinematicsError, Primitive};

/// One collision primitive of a link, placed in the base frame.
#[derive(Debug, Clone)]
pub struct PlacedShape {
    /// Link the primitive belongs to.
    pub link: String,
    /// Pose of the shape in the base frame (parry conventions: a cylinder's
    /// axis is the shape's local y).
    pub pose: Isometry3<f64>,
    /// The shape.
    pub shape: SharedShape,
}

/// Converts a URDF primitive at `origin` (link frame) into a parry shape and the
/// shape's pose in the link frame. URDF cylinders and capsules run along z,
/// parry's along y, hence the quarter turn about x.
pub fn primitive_shape(origin: &Isometry3<f64>, prim: &Primitive) -> (Isometry3<f64>, SharedShape) {
    let y_to_z = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
    );
    match *prim {
        Primitive::Box(s) => (
            *origin,
            SharedShape::cuboid(s[0] / 2.0, s[1] / 2.0, s[2] / 2.0),
        ),
        Primitive::Sphere(r) => (*origin, SharedShape::ball(r)),
        Primitive::Cylinder { radius, length } => {
            (origin * y_to_z, SharedShape::cylinder(length / 2.0, radius))
        }
        Primitive::Capsule { radius, length } => {
            (*origin, SharedShape::capsule_z(length / 2.0, radius))
        }
    }
}

impl Chain {
    /// Every collision primitive of the links attached to the chain, placed for
    /// joint values `q` (chain order).
    pub fn collision_shapes(&self, q: &[f64]) -> Result<Vec<PlacedShape>, KinematicsError> {
        let poses = self.link_poses(q)?;
        let model = self.model();
        let mut out = Vec::new();
        for (name, pose) in poses {
            let li = model.link_index(name)?;
            for (origin, prim) in &model.links[li].collisions {
                let (local, shape) = primitive_shape(origin, prim);
                out.push(PlacedShape {
                    link: name.to_string(),
                    pose: pose * local,
                    shape,
                });
            }
        }
        Ok(out)
    }
}

/// Surface-to-surface distance between two placed shapes (negative values are
/// not reported by parry: touching or overlapping shapes give 0; see
/// [`signed_distance`]).
pub fn distance(
    a_pose: &Isometry3<f64>,
    a: &SharedShape,
    b_pose: &Isometry3<f64>,
    b: &SharedShape,
) -> Result<f64, KinematicsError> {
    parry3d_f64::query::distance(a_pose, a.as_ref(), b_pose, b.as_ref())
        .map_err(|_| KinematicsError::Collision("distance between these shapes".into()))
}

/// Signed distance: positive = clearance, negative = penetration depth.
pub fn signed_distance(
    a_pose: &Isometry3<f64>,
    a: &SharedShape,
    b_pose: &Isometry3<f64>,
    b: &SharedShape,
) -> Result<f64, KinematicsError> {
    let c = parry3d_f64::query::contact(a_pose, a.as_ref(), b_pose, b.as_ref(), 0.0)
        .map_err(|_| KinematicsError::Collision("contact between these shapes".into()))?;
    match c {
        Some(c) if c.dist <= 0.0 => Ok(c.dist),
        _ => distance(a_pose, a, b_pose, b),
    }
}
