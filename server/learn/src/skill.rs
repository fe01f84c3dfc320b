//! Training a skill end to end: validate, align, fit (fixed K or selection).
use crate::{AlignConfig, Criterion, CriterionScore, Demonstration, Gmm, LearnError};
use serde::{Deserialize, Serialize};

/// How K is chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ComponentChoice {
    /// Fixed K.
    Fixed(usize),
    /// Choose by a criterion over `min..=max`.
    Select {
        /// Criterion.
        criterion: Criterion,
        /// Smallest K.
        min: usize,
        /// Largest K.
        max: usize,
    },
}

/// Training options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// How K is chosen.
    pub components: ComponentChoice,
    /// Alignment options.
    pub align: AlignConfig,
    /// EM iteration limit.
    pub max_iter: usize,
    /// EM tolerance on the mean log-likelihood gain.
    pub tolerance: f64,
    /// Covariance ridge.
    pub reg_covar: f64,
    /// EM restarts.
    pub restarts: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            components: ComponentChoice::Select { criterion: Criterion::Bic, min: 1, max: 10 },
            align: AlignConfig::default(),
            max_iter: 100,
            tolerance: 1e-3,
            reg_covar: 1e-6,
            restarts: 1,
            seed: 0,
        }
    }
}

/// Progress events of [`train`].
#[derive(Debug, Clone, PartialEq)]
pub enum TrainEvent {
    /// Alignment finished.
    Aligned {
        /// Rows produced.
        rows: usize,
    },
    /// One EM iteration for candidate K.
    EmIteration {
        /// K.
        components: usize,
        /// Iteration number (1-based).
        iteration: usize,
        /// Mean log-likelihood per sample.
        mean_log_likelihood: f64,
    },
    /// A candidate K is done.
    CandidateDone(CriterionScore),
}

/// Training report stored with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingReport {
    /// Chosen K.
    pub components: usize,
    /// Criterion used (None when K was fixed).
    pub criterion: Option<Criterion>,
    /// Whole criterion table.
    pub table: Vec<CriterionScore>,
    /// Log-likelihood of the chosen model.
    pub log_likelihood: f64,
    /// Mean log-likelihood per sample.
    pub mean_log_likelihood: f64,
    /// EM iterations of the chosen fit.
    pub iterations: usize,
    /// Whether EM converged.
    pub converged: bool,
    /// Seed.
    pub seed: u64,
    /// Ids of the demonstrations used.
    pub demonstration_ids: Vec<String>,
    /// Rows EM saw.
    pub samples: usize,
    /// Effective sample size used by the criteria.
    pub effective_samples: f64,
}

/// A trained skill model: a GMM over (phase, position) plus what is needed to
/// reproduce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainedModel {
    /// GMM over `[phase, x, y(, z)]`.
    pub gmm: Gmm,
    /// Spatial dimension.
    pub dim: usize,
    /// Mean demonstration duration, seconds.
    pub duration: f64,
    /// Mean start.
    pub start: Vec<f64>,
    /// Mean goal.
    pub goal: Vec<f64>,
    /// Report.
    pub report: TrainingReport,
}

/// Validates, aligns and fits. Deterministic for a given config.
pub fn train(demos: &[Demonstration], config: &TrainConfig, progress: &mut dyn FnMut(TrainEvent)) -> Result<TrainedModel, LearnError> {
    let _ = (demos, config, progress);
    todo!("issue 2")
}
