//! The answer of a reproduction: time-stamped waypoints, the unadjusted
//! reference at the same times, and the planner's verification.

use serde::{Deserialize, Serialize};

/// A time-stamped position, with the velocity and acceleration a robot
/// should have there (empty when not computed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Waypoint {
    /// Seconds from the start.
    pub t: f64,
    /// Position.
    pub position: Vec<f64>,
    /// Velocity, m/s (same dimension as `position`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub velocity: Vec<f64>,
    /// Acceleration, m/s² (same dimension as `position`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub acceleration: Vec<f64>,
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
    /// Spatial mean of each moved component after the adjustment
    /// (μ_i + Δμ_i, sec. 4.3), in the order of `adjusted_components`.
    #[serde(default)]
    pub adjusted_means: Vec<Vec<f64>>,
    /// Why it failed (None on success).
    pub reason: Option<String>,
    /// Per-obstacle clearances.
    pub clearances: Vec<ObstacleClearance>,
    /// Largest turn between consecutive 0.5 mm chords of the path, radians.
    #[serde(default)]
    pub max_turn: f64,
    /// Largest acceleration at the waypoints' own time stamps (second
    /// divided differences), m/s².
    #[serde(default)]
    pub peak_acceleration: f64,
    /// Largest jerk at the waypoints' own time stamps (third divided differences), m/s³.
    #[serde(default)]
    pub peak_jerk: f64,
    /// Duration of the answer over the demonstrated duration (1 = the
    /// demonstrated timing; above 1 where a detour is longer).
    #[serde(default)]
    pub duration_ratio: f64,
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
