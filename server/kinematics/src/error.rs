//! Errors of the kinematics crate.

/// What can go wrong building a chain or solving for it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The URDF text did not parse.
    #[error("URDF does not parse: {0}")]
    Urdf(String),
    /// A named link is not in the model.
    #[error("link {link:?} is not in the URDF (links: {available})")]
    UnknownLink {
        /// The link asked for.
        link: String,
        /// Comma-separated list of the model's links.
        available: String,
    },
    /// The tip is not below the base in the kinematic tree.
    #[error(
        "link {tip:?} is not a descendant of {base:?}; choose a tip frame on the arm below the base"
    )]
    NotAChain {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },
    /// The model is not a tree (a link with two parents, or a cycle).
    #[error("URDF is not a tree: {0}")]
    NotATree(String),
    /// A joint type we cannot handle on the chain.
    #[error(
        "joint {joint:?} of type {kind} on the chain is not supported (revolute, continuous, prismatic, fixed are)"
    )]
    UnsupportedJoint {
        /// Joint name.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// Wrong number of joint values.
    #[error("expected {expected} joint values, got {got}")]
    WrongLength {
        /// Actuated joints of the chain.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// Joint names do not match the chain.
    #[error("joint names {given:?} do not match the chain's joints {expected:?}")]
    JointNames {
        /// Chain joints, in order.
        expected: Vec<String>,
        /// Names given.
        given: Vec<String>,
    },
    /// A non-finite value.
    #[error("non-finite {0}")]
    NonFinite(&'static str),
    /// IK did not converge.
    #[error(
        "IK did not converge for waypoint {waypoint} (target [{:.4}, {:.4}, {:.4}]): position error {position_error:.2e} m, orientation error {orientation_error:.2e} rad after {iterations} iterations; the pose is probably out of reach or outside the joint limits",
        target[0], target[1], target[2]
    )]
    IkFailed {
        /// Index of the waypoint (0 for a single solve).
        waypoint: usize,
        /// Target position.
        target: [f64; 3],
        /// Remaining position error, metres.
        position_error: f64,
        /// Remaining orientation error, radians.
        orientation_error: f64,
        /// Iterations spent.
        iterations: usize,
    },
    /// A collision query is not supported for this pair of shapes.
    #[error("collision query unsupported: {0}")]
    Collision(String),
}
