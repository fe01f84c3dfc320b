//! The answer of a reproduction: time-stamped waypoints, the unadjusted
//! reference at the same times, and the planner's verification.

use serde::{Deserialize, Serialize};

/// A time-stamped position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    /// Seconds from the start.
    pub t: f64,
    /// Position.
    pub position: Vec<f64>,
}

/// Clearance to one obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleClearance {
    /// Obstacle id.
    pub obstacle_id: String,
    /// Smallest tool-surface to obstacle-surface distance over the swept path.
    pub clearance: f64,
}

/// The planner's verification of its own answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verification {
    /// Collision-free with margin and at the goal.
    pub success: bool,
    /// Minimum clearance over the swept path (negative = penetration); +inf
    /// with no obstacles (written as 1e9 in JSON by `lfd_scenario::reproduction_json`).
    pub min_clearance: f64,
    /// Distance from the goal at which the method ended before the last
    /// waypoint was pinned to the goal (0 for the adaptive method and plain
    /// GMR, whose paths end at the goal by construction; the APF followers
    /// can stall in a local minimum).
    pub goal_error: f64,
    /// Max deviation from the unadjusted reference.
    pub max_deviation: f64,
    /// RMS deviation from the unadjusted reference.
    pub rms_deviation: f64,
    /// Components moved.
    pub adjusted_components: Vec<usize>,
    /// Why it failed (None on success).
    pub reason: Option<String>,
    /// Per-obstacle clearances.
    pub clearances: Vec<ObstacleClearance>,
}

/// Answer of [`super::reproduce`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reproduction {
    /// Waypoints, start first, goal last.
    pub trajectory: Vec<Waypoint>,
    /// Unadjusted reference at the same times.
    pub reference: Vec<Waypoint>,
    /// Verification.
    pub verification: Verification,
}
