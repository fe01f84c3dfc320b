//! Tracking a skill while the scene moves: re-planning at the control rate,
//! spliced continuously into the motion that is executing.
//!
//! A [`Tracker`] is opened with the skill's request (start, goal, tool,
//! margin, the obstacles at t = 0) and the limits of the robot. Each
//! [`SceneUpdate`] carries the time, the obstacles' current poses (and, if
//! the client knows them, their current velocities) and the robot's
//! position. The answer ([`TrackAnswer`]) is the remaining trajectory from
//! one control period after the update on, every control period, with
//! velocities and accelerations.
//!
//! How an update is answered:
//!
//! 1. **Splice point.** The new plan starts at t_u + dt on the plan that is
//!    executing, at its position, phase and speed: the position jump is
//!    zero and the speed changes by at most a·dt per period.
//! 2. **Prediction.** Each obstacle moves on at its current velocity (sent,
//!    or estimated as the least-squares slope of its distinct poses over the
//!    last 0.1 s) over the horizon; the future part of a scripted motion is
//!    never seen.
//! 3. **Path.** Obstacles that are static (slower than 3 mm/s; one that was
//!    static stays so up to 6 mm/s, so that an obstacle near the threshold
//!    is not detoured and waited for by turns) are avoided
//!    in space with the skill's own adaptive reproduction (Ogenyi, Zhou, Ju,
//!    Liu, "Adaptive Collision-Free Reaching Skill Learning from
//!    Demonstration", sec. 4.3-4.4: only the components they affect move).
//!    The path is recomputed only when a static obstacle appears, leaves or
//!    moves by more than 0.15 mm, and the new path is blended into the one
//!    being followed from the splice phase on with a quintic smoothstep over
//!    a window long enough for the acceleration limit.
//! 4. **Timing.** Moving obstacles are avoided in time: plans at 1, 0.6,
//!    0.3 and 0 times the skill's nominal speed (0: brake and hold) are
//!    checked against the predicted obstacles, swept in space and time over
//!    the horizon, and the fastest that keeps the margin (plus a buffer
//!    that grows with the obstacle's speed) is sent.
//! 5. **Safety.** If none keeps the margin, the answer says so
//!    ([`TrackStatus::Stopping`]) and the plan is the smooth stop.
#![allow(clippy::needless_range_loop)]

mod coalesce;
mod path;
mod scene;
mod timing;
mod tracker;

pub use coalesce::Coalescer;
pub use tracker::Tracker;

use crate::{ObstacleClearance, ReproduceParams, Verification, Waypoint};
use serde::{Deserialize, Serialize};

/// Limits of the motion the tracker plans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Largest tool speed, m/s.
    pub max_speed: f64,
    /// Largest tool acceleration, m/s².
    pub max_acceleration: f64,
    /// Control period: plans are sampled at it and spliced one period after
    /// an update, seconds.
    pub control_period: f64,
    /// How far ahead obstacles are predicted and plans checked, seconds.
    pub horizon: f64,
}

/// Default acceleration limit, m/s².
pub const DEFAULT_MAX_ACCELERATION: f64 = 1.0;
/// Default control period, seconds (100 Hz).
pub const DEFAULT_CONTROL_PERIOD: f64 = 0.01;
/// Default prediction horizon, seconds.
pub const DEFAULT_HORIZON: f64 = 2.0;
/// Without an explicit speed limit: this multiple of the reference's peak
/// speed over 0.2 s chords.
pub const DEFAULT_SPEED_FACTOR: f64 = 1.9;

/// An obstacle's velocity as the client reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleVelocity {
    /// Obstacle id.
    pub id: String,
    /// Linear velocity (the scene's dimension), m/s.
    pub velocity: Vec<f64>,
    /// In answers: estimated from the obstacle's recent poses (the client sent none).
    #[serde(default)]
    pub estimated: bool,
}

/// How a tracker is opened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackSetup {
    /// Start, goal, tool, margin, steps, confidence and the obstacles at t = 0.
    pub params: ReproduceParams,
    /// Velocities of the obstacles at t = 0 (absent: at rest).
    pub velocities: Vec<ObstacleVelocity>,
    /// Speed limit, m/s (None: [`DEFAULT_SPEED_FACTOR`] × the reference's peak).
    pub max_speed: Option<f64>,
    /// Acceleration limit, m/s² (None: [`DEFAULT_MAX_ACCELERATION`]).
    pub max_acceleration: Option<f64>,
    /// Control period, seconds (None: [`DEFAULT_CONTROL_PERIOD`]).
    pub control_period: Option<f64>,
    /// Prediction horizon, seconds (None: [`DEFAULT_HORIZON`]).
    pub horizon: Option<f64>,
}

/// One scene update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneUpdate {
    /// Execution clock, seconds from the start (non-decreasing).
    pub t: f64,
    /// Every obstacle at its current pose (the whole scene: it replaces the previous one).
    pub obstacles: Vec<Obstacle>,
    /// Current velocities of some obstacles (the others are estimated).
    pub velocities: Vec<ObstacleVelocity>,
    /// The robot's measured tool position, if known (monitoring only: plans
    /// continue from what was commanded).
    pub position: Option<Vec<f64>>,
}

use crate::Obstacle;

/// What the robot is asked to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrackStatus {
    /// At the skill's nominal speed.
    Following,
    /// Slower, to let a moving obstacle pass.
    Slowing,
    /// Braking to a hold (or holding) until a moving obstacle has passed.
    Waiting,
    /// No collision-free continuation: a smooth stop.
    Stopping,
    /// At the goal.
    Arrived,
}

/// The answer to an update (or to the opening).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackAnswer {
    /// Time of the first point: the plan replaces the previous one from here.
    pub splice_t: f64,
    /// The remaining trajectory, every control period, in the static
    /// answer's waypoint form: `t` on the execution clock, the velocity by
    /// central and the acceleration by second differences, both always
    /// filled.
    pub trajectory: Vec<Waypoint>,
    /// What the robot is asked to do.
    pub status: TrackStatus,
    /// Multiple of the nominal speed chosen.
    pub rate: f64,
    /// The plan against the obstacles as they are now (not predicted).
    pub verification: Verification,
    /// Smallest clearance against the predicted obstacles within the horizon.
    pub predicted_clearance: f64,
    /// Per obstacle, the same.
    pub predicted_clearances: Vec<ObstacleClearance>,
    /// The velocities the prediction used.
    pub velocities: Vec<ObstacleVelocity>,
    /// Prediction horizon, seconds.
    pub horizon: f64,
    /// Whether the path was recomputed for this update.
    pub replanned_path: bool,
    /// Limits the plan keeps.
    pub limits: Limits,
}
