//! Collision-free reproduction of a learned skill (paper sections 3 and 4):
//! covariance ellipses (Eq. 22-23), exact obstacle-to-ellipse distances
//! (replacing the sampled Eq. 24-26), component adjustment (sec. 4.3), the
//! classic and modified artificial potential fields (Eq. 14-21, 27-28), and a
//! verification of every answer.
//!
//! [`whole_arm`] plans the joints of a robot arm along the answer, keeping
//! every link clear of the obstacles.
//!
//! 2-D and 3-D share one source. Pure: no I/O, no async runtime.
#![warn(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod collider;
pub mod ellipse;
pub mod error;
pub(crate) mod geometry;
pub mod obstacle;
pub mod reproduce;
pub mod track;
pub mod whole_arm;

pub use collider::Collider;
pub use error::PlanError;
pub use obstacle::{Obstacle, Shape};
pub use reproduce::{
    Method, ObstacleClearance, ReproduceParams, Reproduction, Smoothness, Tuning, Verification,
    Waypoint, adjusted_gmm, path_smoothness, reproduce, reproduce_with, verify_path,
};
