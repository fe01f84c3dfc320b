//! Reproduction and verification.
use crate::{Obstacle, PlanError};
use lfd_learn::TrainedModel;
use serde::{Deserialize, Serialize};

/// Avoidance method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Method {
    /// Component adjustment + modified APF with our default law.
    #[default]
    Adaptive,
    /// The paper's Eq. 27 taken literally.
    PaperEq27,
    /// Classic APF (Khatib) on the tool point.
    ClassicApf,
    /// Plain GMR mean, no avoidance.
    None,
}

/// A reproduction request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReproduceParams {
    /// Start (None = the model's mean start).
    pub start: Option<Vec<f64>>,
    /// Goal (None = the model's mean goal).
    pub goal: Option<Vec<f64>>,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Tool radius, metres.
    pub tool_radius: f64,
    /// Required clearance beyond touching, metres.
    pub margin: f64,
    /// Number of waypoints (start and goal included).
    pub steps: usize,
    /// Method.
    pub method: Method,
    /// Ellipse confidence scale, standard deviations.
    pub confidence: f64,
}

impl Default for ReproduceParams {
    fn default() -> Self {
        Self { start: None, goal: None, obstacles: vec![], tool_radius: 0.004, margin: 0.001, steps: 200, method: Method::Adaptive, confidence: 2.0 }
    }
}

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
    /// Minimum clearance over the swept path (negative = penetration); +inf with no obstacles.
    pub min_clearance: f64,
    /// Distance of the last waypoint from the goal.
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

/// Answer of [`reproduce`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reproduction {
    /// Waypoints, start first, goal last.
    pub trajectory: Vec<Waypoint>,
    /// Unadjusted reference at the same times.
    pub reference: Vec<Waypoint>,
    /// Verification.
    pub verification: Verification,
}

/// Plans a verified reproduction of `model` among `params.obstacles`.
pub fn reproduce(model: &TrainedModel, params: &ReproduceParams) -> Result<Reproduction, PlanError> {
    let _ = (model, params);
    todo!("issue 3")
}
