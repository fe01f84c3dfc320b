//! The engine's error type. Each variant is one gRPC status code (the mapping
//! is the single exhaustive match behind `From<EngineError> for tonic::Status` in `grpc`); every message says
//! what is wrong and what to change.
use lfd_learn::LearnError;
use lfd_plan::PlanError;
use lfd_store::StoreError;

/// Everything a skill operation can fail with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// The request is malformed (bad name, NaN sample, bad obstacle...): `INVALID_ARGUMENT`.
    #[error("{0}")]
    InvalidArgument(String),
    /// No such skill, revision or alias: `NOT_FOUND`.
    #[error("{0}")]
    NotFound(String),
    /// The skill id is taken: `ALREADY_EXISTS`.
    #[error("{0}")]
    AlreadyExists(String),
    /// The skill is not in a state that allows the operation (untrained,
    /// no demonstrations...): `FAILED_PRECONDITION`.
    #[error("{0}")]
    FailedPrecondition(String),
    /// A stale etag or a concurrent write: `ABORTED` (re-read and retry).
    #[error("{0}")]
    Aborted(String),
    /// A configured limit was exceeded: `RESOURCE_EXHAUSTED`.
    #[error("{0}")]
    ResourceExhausted(String),
    /// The client cancelled or went away: `CANCELLED`.
    #[error("{0}")]
    Cancelled(String),
    /// The request's deadline passed: `DEADLINE_EXCEEDED`.
    #[error("{0}")]
    DeadlineExceeded(String),
    /// The feature is not available in this build: `UNIMPLEMENTED`.
    #[error("{0}")]
    Unimplemented(String),
    /// The store is unreachable right now: `UNAVAILABLE` (retry later).
    #[error("{0}")]
    Unavailable(String),
    /// A bug or corruption: `INTERNAL`.
    #[error("{0}")]
    Internal(String),
}

impl EngineError {
    /// The same error with its message passed through `f`.
    pub fn map_message(self, f: impl FnOnce(String) -> String) -> Self {
        match self {
            Self::InvalidArgument(m) => Self::InvalidArgument(f(m)),
            Self::NotFound(m) => Self::NotFound(f(m)),
            Self::AlreadyExists(m) => Self::AlreadyExists(f(m)),
            Self::FailedPrecondition(m) => Self::FailedPrecondition(f(m)),
            Self::Aborted(m) => Self::Aborted(f(m)),
            Self::ResourceExhausted(m) => Self::ResourceExhausted(f(m)),
            Self::Cancelled(m) => Self::Cancelled(f(m)),
            Self::DeadlineExceeded(m) => Self::DeadlineExceeded(f(m)),
            Self::Unimplemented(m) => Self::Unimplemented(f(m)),
            Self::Unavailable(m) => Self::Unavailable(f(m)),
            Self::Internal(m) => Self::Internal(f(m)),
        }
    }
}

impl From<StoreError> for EngineError {
    fn from(e: StoreError) -> Self {
        let msg = e.to_string();
        match e {
            StoreError::NotFound(_) => Self::NotFound(msg),
            StoreError::AlreadyExists(_) => Self::AlreadyExists(msg),
            // The etag the caller sent is quoted, never echoed whole.
            StoreError::Aborted {
                id,
                expected,
                current,
            } => Self::Aborted(format!(
                "etag mismatch for skill {id}: expected {}, current is {current}; re-read the skill and retry",
                crate::names::quote(&expected)
            )),
            StoreError::Unavailable(_) => Self::Unavailable(msg),
            StoreError::Internal(_) => Self::Internal(msg),
            StoreError::InvalidArgument(_) => Self::InvalidArgument(msg),
        }
    }
}

/// The wire name (`TrainingConfig` field) of a training option that the
/// learn crate names after its own API.
fn training_field(name: &'static str) -> &'static str {
    match name {
        "max_iter" => "max_iterations",
        "reg_covar" => "regularization",
        "window" => "dtw_window",
        other => other,
    }
}

impl From<LearnError> for EngineError {
    fn from(e: LearnError) -> Self {
        let msg = e.to_string();
        match e {
            LearnError::InvalidParameter { name, problem } => Self::InvalidArgument(format!(
                "invalid parameter {}: {problem}",
                training_field(name)
            )),
            LearnError::InvalidSample { .. }
            | LearnError::InvalidDemonstration { .. }
            | LearnError::InvalidDemonstrationSet(_) => Self::InvalidArgument(msg),
            LearnError::Numerical(_) => Self::FailedPrecondition(format!(
                "{msg}; the demonstrations do not support this model: add demonstrations or use fewer components"
            )),
            LearnError::InvalidModel(_) => Self::Internal(msg),
        }
    }
}

impl From<PlanError> for EngineError {
    fn from(e: PlanError) -> Self {
        let msg = e.to_string();
        match e {
            PlanError::InvalidObstacle { .. } | PlanError::InvalidParameter { .. } => {
                Self::InvalidArgument(msg)
            }
            PlanError::NonFinite { .. } => Self::Internal(msg),
        }
    }
}
