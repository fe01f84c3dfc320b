//! Robot kinematics on a URDF. Pure: parses a URDF string, no I/O.
//!
//! * [`RobotModel`] / [`Chain`]: the URDF tree and a base → tip serial chain,
//!   forward kinematics ([`Chain::fk`]) and the geometric Jacobian
//!   ([`Chain::jacobian`]).
//! * [`Chain::ik`] / [`Chain::ik_path`]: weighted, clamping-aware damped least
//!   squares with joint-limit avoidance and a null-space pull to a rest posture.
//! * [`Chain::collision_shapes`]: the links' collision primitives as parry3d shapes.
//! * [`ArmGeometry`] / [`Chain::ik_path_avoiding`]: link-to-obstacle clearances
//!   and IK along a path that pushes the links away from obstacles in the null
//!   space of the tool task.
//! * [`sawyer`]: the built-in Sawyer model.
#![warn(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod avoid;
pub mod collision;
mod error;
pub mod ik;
mod model;
pub mod retime;
pub mod sawyer;

pub use avoid::{ArmGeometry, ArmObstacle, AvoidOptions};
pub use collision::{PlacedShape, distance, signed_distance};
pub use error::KinematicsError;
pub use ik::{IkOptions, IkSolution, IkTarget, OrientationTarget};
pub use model::{Chain, Joint, JointKind, JointLimits, Link, Primitive, RobotModel};
pub use nalgebra;
pub use parry3d_f64;
