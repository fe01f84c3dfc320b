//! Model selection by BIC or AIC over a range of K.
use serde::{Deserialize, Serialize};

/// Information criterion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Criterion {
    /// Bayesian information criterion.
    #[default]
    Bic,
    /// Akaike information criterion.
    Aic,
}

/// Criterion values of one candidate K.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriterionScore {
    /// K.
    pub components: usize,
    /// Log-likelihood of the fit on the training rows.
    pub log_likelihood: f64,
    /// BIC (lower is better).
    pub bic: f64,
    /// AIC (lower is better).
    pub aic: f64,
    /// EM iterations.
    pub iterations: usize,
    /// Whether EM converged.
    pub converged: bool,
}

/// Result of model selection: the whole table and the winner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// One row per candidate K.
    pub table: Vec<CriterionScore>,
    /// Chosen K.
    pub best: usize,
    /// Effective sample size used in the criteria.
    pub effective_samples: f64,
}
