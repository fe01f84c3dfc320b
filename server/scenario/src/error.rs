//! Errors of the scenario format and of running a scenario.
use lfd_learn::LearnError;
use lfd_plan::PlanError;
use thiserror::Error;

/// A malformed scenario, or a pipeline failure while running one.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ScenarioError {
    /// The file is not valid JSON or does not follow the format.
    #[error("{file}: {key}: {problem}")]
    Invalid {
        /// File name as given.
        file: String,
        /// Key path, e.g. `obstacles[1].box.half_extents` (`(root)` for the document).
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// Training failed.
    #[error("{file}: training failed: {source}")]
    Train {
        /// File name.
        file: String,
        /// Learning error.
        source: LearnError,
    },
    /// Planning rejected the request.
    #[error("{file}: reproduction failed: {source}")]
    Plan {
        /// File name.
        file: String,
        /// Planner error.
        source: PlanError,
    },
}
