//! Resampling and DTW alignment onto a common phase in [0, 1] (the paper's
//! conclusion: "DTW was used to align the demonstrated trajectories").
use crate::{Demonstration, LearnError};
use serde::{Deserialize, Serialize};

/// Alignment options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlignConfig {
    /// Samples per demonstration after resampling.
    pub resample_points: usize,
    /// Sakoe-Chiba band half-width as a fraction of the length.
    pub window: f64,
}

impl Default for AlignConfig {
    fn default() -> Self { Self { resample_points: 100, window: 0.1 } }
}

/// Demonstrations mapped onto a common phase.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedData {
    /// Rows `[phase, x, y(, z)]`, all demonstrations stacked.
    pub rows: Vec<Vec<f64>>,
    /// Spatial dimension.
    pub dim: usize,
    /// Mean duration of the demonstrations, seconds (phase 1 maps to this time).
    pub duration: f64,
    /// Mean start position.
    pub start: Vec<f64>,
    /// Mean goal position.
    pub goal: Vec<f64>,
}

/// Resamples every demonstration, aligns all to a reference with windowed DTW
/// and maps them onto phase in [0, 1].
pub fn align(demos: &[Demonstration], config: &AlignConfig) -> Result<AlignedData, LearnError> {
    let _ = (demos, config);
    todo!("issue 2")
}
