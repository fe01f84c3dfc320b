//! The built-in Rethink Robotics Sawyer model (Apache-2.0, see `data/NOTICE`).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::{Chain, IkOptions, KinematicsError};

/// The Sawyer arm URDF, base → right_hand, mesh-free (sawyer_description 5.3.0).
pub const SAWYER_URDF: &str = include_str!("../data/sawyer.urdf");

/// Base link of the Sawyer model.
pub const BASE_FRAME: &str = "base";

/// Default tool frame.
pub const TIP_FRAME: &str = "right_hand";

/// The seven arm joints, base to tip.
pub const JOINT_NAMES: [&str; 7] = [
    "right_j0", "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6",
];

/// Neutral pose (intera named_poses.yaml), also the IK rest posture.
pub const NEUTRAL: [f64; 7] = [0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161];

/// The Sawyer chain base → `tip` from the built-in URDF.
pub fn chain(tip: &str) -> Result<Chain, KinematicsError> {
    Chain::from_urdf_str(SAWYER_URDF, BASE_FRAME, tip)
}

/// IK options with the neutral pose as the null-space rest posture.
pub fn ik_options() -> IkOptions {
    IkOptions {
        rest: Some(NEUTRAL.to_vec()),
        ..IkOptions::default()
    }
}

/// Orientation of `right_hand` with the tool pointing straight down (tool z =
/// base −z) and its x axis along `yaw` (yaw 0: tool x = base +y, as at the
/// neutral pose).
pub fn tool_down(yaw: f64) -> UnitQuaternion<f64> {
    let x = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let z = Vector3::new(0.0, 0.0, -1.0);
    let y = z.cross(&x);
    let m = Matrix3::from_columns(&[x, y, z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}
