//! Planner errors.
use thiserror::Error;

/// What can be wrong with a reproduction request.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    /// An obstacle is malformed (names the obstacle and the field).
    #[error("obstacle {id}: {problem}")]
    InvalidObstacle {
        /// Obstacle id (or index).
        id: String,
        /// What is wrong.
        problem: String,
    },
    /// A request parameter is out of range.
    #[error("invalid parameter {name}: {problem}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong and what to change.
        problem: String,
    },
    /// The planner produced a non-finite number (a numerical failure, not
    /// an answer): the request is refused rather than answered with it.
    #[error("the planner produced a non-finite {what}; no trajectory is returned for this request")]
    NonFinite {
        /// Which output (e.g. "trajectory position at waypoint 3").
        what: String,
    },
}
