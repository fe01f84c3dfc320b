//! URDF parsing into a kinematic tree and a serial chain; forward kinematics and
//! the geometric Jacobian.

use nalgebra::{Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector3};

use crate::KinematicsError;

/// Kind of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, with limits.
    Revolute,
    /// Rotation about the axis, no position limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
    /// Rigid.
    Fixed,
}

/// Limits of an actuated joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limit (rad or m); `-inf` for continuous joints.
    pub lower: f64,
    /// Upper position limit; `+inf` for continuous joints.
    pub upper: f64,
    /// Velocity limit (rad/s or m/s); `+inf` if the URDF gives none.
    pub velocity: f64,
}

/// A URDF collision primitive (meshes are skipped: this crate needs no files).
#[derive(Debug, Clone, PartialEq)]
pub enum Primitive {
    /// Box with full side lengths.
    Box([f64; 3]),
    /// Cylinder along the local z axis.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Full length.
        length: f64,
    },
    /// Capsule along the local z axis (length between the cap centres).
    Capsule {
        /// Radius.
        radius: f64,
        /// Length of the cylindrical part.
        length: f64,
    },
    /// Sphere.
    Sphere(f64),
}

/// A joint of the tree.
#[derive(Debug, Clone)]
pub struct Joint {
    /// Name.
    pub name: String,
    /// Kind.
    pub kind: JointKind,
    /// Fixed transform parent link → joint frame (URDF `<origin>`).
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint frame.
    pub axis: Vector3<f64>,
    /// Limits (actuated joints).
    pub limits: JointLimits,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
}

impl Joint {
    /// Transform parent link → child link at joint value `q`.
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => self.origin,
            JointKind::Revolute | JointKind::Continuous => {
                let r =
                    UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(self.axis), q);
                self.origin * Isometry3::from_parts(Translation3::identity(), r)
            }
            JointKind::Prismatic => self.origin * Translation3::from(self.axis * q),
        }
    }
}

/// A link of the tree.
#[derive(Debug, Clone)]
pub struct Link {
    /// Name.
    pub name: String,
    /// Index of the joint whose child this link is (None for the root).
    pub parent_joint: Option<usize>,
    /// Collision primitives with their poses in the link frame.
    pub collisions: Vec<(Isometry3<f64>, Primitive)>,
}

/// A robot model: the URDF's kinematic tree.
#[derive(Debug, Clone)]
pub struct RobotModel {
    /// Robot name.
    pub name: String,
    /// Links.
    pub links: Vec<Link>,
    /// Joints.
    pub joints: Vec<Joint>,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    // URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z,
    // i.e. R = Rz(yaw) Ry(pitch) Rx(roll) — nalgebra's `from_euler_angles`.
    let r = UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]);
    Isometry3::from_parts(Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]), r)
}

impl RobotModel {
    /// Parses URDF text (no files are read: meshes are ignored).
    pub fn from_urdf_str(urdf: &str) -> Result<Self, KinematicsError> {
        let robot =
            urdf_rs::read_from_string(urdf).map_err(|e| KinematicsError::Urdf(e.to_string()))?;
        let mut links: Vec<Link> = robot
            .links
            .iter()
            .map(|l| Link {
                name: l.name.clone(),
                parent_joint: None,
                collisions: l
                    .collision
                    .iter()
                    .filter_map(|c| {
                        let prim = match &c.geometry {
                            urdf_rs::Geometry::Box { size } => {
                                Primitive::Box([size[0], size[1], size[2]])
                            }
                            urdf_rs::Geometry::Cylinder { radius, length } => Primitive::Cylinder {
                                radius: *radius,
                                length: *length,
                            },
                            urdf_rs::Geometry::Capsule { radius, length } => Primitive::Capsule {
                                radius: *radius,
                                length: *length,
                            },
                            urdf_rs::Geometry::Sphere { radius } => Primitive::Sphere(*radius),
                            urdf_rs::Geometry::Mesh { .. } => return None,
                        };
                        Some((pose(&c.origin), prim))
                    })
                    .collect(),
            })
            .collect();
        let index = |name: &str, links: &[Link]| -> Result<usize, KinematicsError> {
            links
                .iter()
                .position(|l| l.name == name)
                .ok_or_else(|| KinematicsError::UnknownLink {
                    link: name.to_string(),
                    available: links
                        .iter()
                        .map(|l| l.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                })
        };
        let mut joints = Vec::with_capacity(robot.joints.len());
        for (ji, j) in robot.joints.iter().enumerate() {
            let parent = index(&j.parent.link, &links)?;
            let child = index(&j.child.link, &links)?;
            if links[child].parent_joint.is_some() {
                return Err(KinematicsError::NotATree(format!(
                    "link {:?} has two parent joints",
                    j.child.link
                )));
            }
            links[child].parent_joint = Some(ji);
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    // Kept as fixed in the tree; rejected if it lies on a chain.
                    let _ = other;
                    JointKind::Fixed
                }
            };
            let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
            let axis = if axis.norm() > 0.0 {
                axis.normalize()
            } else {
                Vector3::x()
            };
            let (lower, upper) = match kind {
                JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
                _ => (j.limit.lower, j.limit.upper),
            };
            let velocity = if j.limit.velocity > 0.0 {
                j.limit.velocity
            } else {
                f64::INFINITY
            };
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                origin: pose(&j.origin),
                axis,
                limits: JointLimits {
                    lower,
                    upper,
                    velocity,
                },
                parent,
                child,
            });
            // Remember unsupported kinds by name for chain construction.
            if matches!(
                j.joint_type,
                urdf_rs::JointType::Floating
                    | urdf_rs::JointType::Planar
                    | urdf_rs::JointType::Spherical
            ) {
                #[allow(clippy::expect_used)] // the joint was pushed just above
                let last = joints.last_mut().expect("just pushed");
                last.name = format!("{}\u{0}{:?}", j.name, j.joint_type);
            }
        }
        // Cycle check: walking up from every link must reach a root.
        for start in 0..links.len() {
            let mut cur = start;
            let mut steps = 0;
            while let Some(j) = links[cur].parent_joint {
                cur = joints[j].parent;
                steps += 1;
                if steps > links.len() {
                    return Err(KinematicsError::NotATree(format!(
                        "cycle through link {:?}",
                        links[start].name
                    )));
                }
            }
        }
        Ok(Self {
            name: robot.name,
            links,
            joints,
        })
    }

    /// Index of a link by name.
    pub fn link_index(&self, name: &str) -> Result<usize, KinematicsError> {
        self.links
            .iter()
            .position(|l| l.name == name)
            .ok_or_else(|| KinematicsError::UnknownLink {
                link: name.to_string(),
                available: self
                    .links
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

/// A serial chain from a base link to a tip link, with the links hanging off it
/// (fixed children such as `right_l1_2`) for collision geometry.
#[derive(Debug, Clone)]
pub struct Chain {
    model: RobotModel,
    base: usize,
    pub(crate) tip: usize,
    /// Joint indices from base to tip (fixed ones included).
    pub(crate) path: Vec<usize>,
    /// Indices into `path` of the actuated joints.
    pub(crate) actuated: Vec<usize>,
    /// For each link below the base whose pose depends only on chain joints:
    /// (link index, index into `path` after which its chain ancestor is placed
    /// (None = the base itself), fixed transform from that ancestor).
    pub(crate) attached: Vec<(usize, Option<usize>, Isometry3<f64>)>,
}

impl Chain {
    /// The chain of `model` from `base` to `tip`.
    pub fn new(model: RobotModel, base: &str, tip: &str) -> Result<Self, KinematicsError> {
        let b = model.link_index(base)?;
        let t = model.link_index(tip)?;
        let mut path = Vec::new();
        let mut cur = t;
        while cur != b {
            let Some(j) = model.links[cur].parent_joint else {
                return Err(KinematicsError::NotAChain {
                    base: base.into(),
                    tip: tip.into(),
                });
            };
            path.push(j);
            cur = model.joints[j].parent;
        }
        path.reverse();
        for &j in &path {
            if let Some((name, kind)) = model.joints[j].name.split_once('\u{0}') {
                return Err(KinematicsError::UnsupportedJoint {
                    joint: name.into(),
                    kind: kind.to_lowercase(),
                });
            }
        }
        let actuated: Vec<usize> = (0..path.len())
            .filter(|&i| model.joints[path[i]].kind != JointKind::Fixed)
            .collect();
        // Link of each chain position: base = None, after path[i] = Some(i).
        let chain_link_pos = |link: usize| -> Option<Option<usize>> {
            if link == b {
                return Some(None);
            }
            path.iter()
                .position(|&j| model.joints[j].child == link)
                .map(Some)
        };
        let mut attached = Vec::new();
        for li in 0..model.links.len() {
            // Walk up through fixed joints until a chain link is reached.
            let mut cur = li;
            let mut acc = Isometry3::identity();
            let found = loop {
                if let Some(pos) = chain_link_pos(cur) {
                    break Some(pos);
                }
                match model.links[cur].parent_joint {
                    Some(j) if model.joints[j].kind == JointKind::Fixed => {
                        acc = model.joints[j].origin * acc;
                        cur = model.joints[j].parent;
                    }
                    _ => break None,
                }
            };
            if let Some(pos) = found {
                attached.push((li, pos, acc));
            }
        }
        Ok(Self {
            model,
            base: b,
            tip: t,
            path,
            actuated,
            attached,
        })
    }

    /// Parses `urdf` and builds the chain `base` → `tip`.
    pub fn from_urdf_str(urdf: &str, base: &str, tip: &str) -> Result<Self, KinematicsError> {
        Self::new(RobotModel::from_urdf_str(urdf)?, base, tip)
    }

    /// The underlying model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Base link name.
    pub fn base_name(&self) -> &str {
        &self.model.links[self.base].name
    }

    /// Tip link name.
    pub fn tip_name(&self) -> &str {
        &self.model.links[self.tip].name
    }

    /// Number of actuated joints (degrees of freedom).
    pub fn dof(&self) -> usize {
        self.actuated.len()
    }

    /// Names of the actuated joints, base to tip.
    pub fn joint_names(&self) -> Vec<String> {
        self.actuated
            .iter()
            .map(|&i| self.model.joints[self.path[i]].name.clone())
            .collect()
    }

    /// Limits of the actuated joints, base to tip.
    pub fn limits(&self) -> Vec<JointLimits> {
        self.actuated
            .iter()
            .map(|&i| self.model.joints[self.path[i]].limits)
            .collect()
    }

    pub(crate) fn check(&self, q: &[f64]) -> Result<(), KinematicsError> {
        if q.len() != self.dof() {
            return Err(KinematicsError::WrongLength {
                expected: self.dof(),
                got: q.len(),
            });
        }
        if q.iter().any(|v| !v.is_finite()) {
            return Err(KinematicsError::NonFinite("joint value"));
        }
        Ok(())
    }

    /// Poses (in the base frame) of the frames after each joint of the path.
    pub(crate) fn path_frames(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut out = Vec::with_capacity(self.path.len());
        let mut cur = Isometry3::identity();
        let mut k = 0;
        for (i, &j) in self.path.iter().enumerate() {
            let joint = &self.model.joints[j];
            let v = if k < self.actuated.len() && self.actuated[k] == i {
                k += 1;
                q[k - 1]
            } else {
                0.0
            };
            cur *= joint.transform(v);
            out.push(cur);
        }
        out
    }

    /// Forward kinematics: pose of the tip in the base frame.
    pub fn fk(&self, q: &[f64]) -> Result<Isometry3<f64>, KinematicsError> {
        self.check(q)?;
        Ok(self
            .path_frames(q)
            .last()
            .copied()
            .unwrap_or_else(Isometry3::identity))
    }

    /// Poses of every link attached to the chain (chain links and their fixed
    /// children), in the base frame, as (link name, pose).
    pub fn link_poses(&self, q: &[f64]) -> Result<Vec<(&str, Isometry3<f64>)>, KinematicsError> {
        self.check(q)?;
        let frames = self.path_frames(q);
        Ok(self
            .attached
            .iter()
            .map(|(li, pos, acc)| {
                let anchor = pos.map(|p| frames[p]).unwrap_or_else(Isometry3::identity);
                (self.model.links[*li].name.as_str(), anchor * acc)
            })
            .collect())
    }

    /// Tip pose and the geometric Jacobian (rows: linear velocity of the tip
    /// origin, then angular velocity, both in the base frame), `6 × dof`.
    pub fn jacobian(&self, q: &[f64]) -> Result<(Isometry3<f64>, Matrix6xX<f64>), KinematicsError> {
        self.check(q)?;
        let frames = self.path_frames(q);
        Ok(self.jacobian_from_frames(&frames))
    }

    /// [`Chain::jacobian`] from the frames of [`Chain::path_frames`].
    pub(crate) fn jacobian_from_frames(
        &self,
        frames: &[Isometry3<f64>],
    ) -> (Isometry3<f64>, Matrix6xX<f64>) {
        let tip = frames.last().copied().unwrap_or_else(Isometry3::identity);
        let p_tip = tip.translation.vector;
        let mut jac = Matrix6xX::zeros(self.dof());
        for (c, &i) in self.actuated.iter().enumerate() {
            let joint = &self.model.joints[self.path[i]];
            // The joint axis is fixed in the joint frame, which equals the child
            // frame rotated about that same axis: frames[i] works.
            let f = frames[i];
            let z = f.rotation * joint.axis;
            match joint.kind {
                JointKind::Prismatic => {
                    jac.fixed_view_mut::<3, 1>(0, c).copy_from(&z);
                }
                _ => {
                    let p = f.translation.vector;
                    jac.fixed_view_mut::<3, 1>(0, c)
                        .copy_from(&z.cross(&(p_tip - p)));
                    jac.fixed_view_mut::<3, 1>(3, c).copy_from(&z);
                }
            }
        }
        (tip, jac)
    }
}
