//! Demonstrations: validated task-space time series (paper sec. 5.1).
use crate::LearnError;
use serde::{Deserialize, Serialize};

/// Minimum number of samples in one demonstration.
pub const MIN_SAMPLES: usize = 4;
/// Maximum number of demonstrations of one skill.
pub const MAX_DEMONSTRATIONS: usize = 1000;

/// One demonstration: timestamps (seconds from its start, strictly increasing)
/// and task-space positions (2-D or 3-D). Construct with [`Demonstration::new`],
/// which validates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    id: String,
    times: Vec<f64>,
    /// Row-major positions, `times.len() * dim` numbers.
    positions: Vec<f64>,
    dim: usize,
}

impl Demonstration {
    /// Validates and builds a demonstration. Errors name the demonstration id,
    /// the sample index and the problem (non-finite value, time not strictly
    /// increasing, wrong dimension, too few samples).
    pub fn new(id: impl Into<String>, times: Vec<f64>, positions: Vec<Vec<f64>>) -> Result<Self, LearnError> {
        let _ = (id.into(), times, positions);
        todo!("issue 2")
    }
    /// Identifier.
    pub fn id(&self) -> &str { &self.id }
    /// Spatial dimension (2 or 3).
    pub fn dim(&self) -> usize { self.dim }
    /// Number of samples.
    pub fn len(&self) -> usize { self.times.len() }
    /// Whether there are no samples (never true for a validated demonstration).
    pub fn is_empty(&self) -> bool { self.times.is_empty() }
    /// Timestamps.
    pub fn times(&self) -> &[f64] { &self.times }
    /// Position of sample `i`.
    pub fn position(&self, i: usize) -> &[f64] { &self.positions[i * self.dim..(i + 1) * self.dim] }
    /// Duration, seconds (last minus first timestamp).
    pub fn duration(&self) -> f64 { self.times[self.times.len() - 1] - self.times[0] }
}

/// Validates a set of demonstrations: at least one, at most
/// [`MAX_DEMONSTRATIONS`], all of the same dimension.
pub fn validate_set(demos: &[Demonstration]) -> Result<usize, LearnError> {
    let _ = demos;
    todo!("issue 2")
}
