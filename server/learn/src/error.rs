//! Errors of the learning core. Each says what is wrong and what to change.
use thiserror::Error;

/// Everything that can go wrong while validating data or training.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LearnError {
    /// A sample of a demonstration is invalid.
    #[error("demonstration {demo} sample {index}: {problem}")]
    InvalidSample {
        /// Index (or id) of the demonstration.
        demo: String,
        /// Index of the sample.
        index: usize,
        /// What is wrong.
        problem: String,
    },
    /// A whole demonstration is invalid (too short, wrong dimension...).
    #[error("demonstration {demo}: {problem}")]
    InvalidDemonstration {
        /// Index (or id) of the demonstration.
        demo: String,
        /// What is wrong.
        problem: String,
    },
    /// The set of demonstrations is unusable (none, too many, mixed dimensions).
    #[error("demonstrations: {0}")]
    InvalidDemonstrationSet(String),
    /// A training or model parameter is out of range.
    #[error("invalid parameter {name}: {problem}")]
    InvalidParameter {
        /// Parameter name, e.g. `components`.
        name: &'static str,
        /// What is wrong and what to change.
        problem: String,
    },
    /// Numerical failure that regularisation could not fix.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A model is inconsistent (dimensions, weights, non-SPD covariance).
    #[error("invalid model: {0}")]
    InvalidModel(String),
}
