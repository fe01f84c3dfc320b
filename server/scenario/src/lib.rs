//! Scenario files for the skill service: the strict format (demonstrations,
//! training choice, start, goal, tool, margin, steps, obstacles), running a
//! scenario in-process, its reproduction-result JSON, and the side-by-side
//! evaluation of the avoidance methods (Ogenyi, Zhou, Ju, Liu, "Adaptive
//! Collision-Free Reaching Skill Learning from Demonstration").
//!
//! Used by the CLI, the Sawyer bridge and the tests, so that every client
//! reads the same files the same way. Pure: no I/O, no async runtime.
#![warn(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod closed_loop;
mod error;
pub mod eval;
mod format;
pub(crate) mod json;
mod motion;
mod obstacles;
mod run;

pub use closed_loop::verify_executed;
pub use error::ScenarioError;
pub use format::{Scenario, TrainSpec};
pub use motion::{Motion, MotionEntry, translated};
pub use obstacles::{parse_obstacles, parse_obstacles_with_heights};
pub use run::{
    NO_OBSTACLE_CLEARANCE, ScenarioOutcome, reproduce_timed, reproduction_json, run_scenario,
};
