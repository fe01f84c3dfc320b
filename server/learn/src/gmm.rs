//! Gaussian mixture model (Eq. 1-4) fitted by EM (Eq. 9-13).
use crate::LearnError;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// One Gaussian component: weight pi_m, mean mu_m, covariance Sigma_m (Eq. 1, 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Component {
    /// Mixing weight in (0, 1) (Eq. 2-3).
    pub weight: f64,
    /// Mean.
    pub mean: DVector<f64>,
    /// Covariance, symmetric positive definite.
    pub covariance: DMatrix<f64>,
}

/// A Gaussian mixture model over vectors of a fixed dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gmm {
    components: Vec<Component>,
}

impl Gmm {
    /// Builds a model, checking dimensions, weights (positive, summing to 1
    /// within 1e-9; they are renormalised) and that covariances are SPD.
    pub fn new(components: Vec<Component>) -> Result<Self, LearnError> {
        let _ = components;
        todo!("issue 2")
    }
    /// The components.
    pub fn components(&self) -> &[Component] { &self.components }
    /// Number of components K.
    pub fn n_components(&self) -> usize { self.components.len() }
    /// Dimension of the modelled vectors.
    pub fn dim(&self) -> usize { self.components[0].mean.len() }
    /// Log-density log p(x | theta) (Eq. 1), computed with log-sum-exp.
    pub fn log_pdf(&self, x: &DVector<f64>) -> f64 {
        let _ = x;
        todo!("issue 2")
    }
    /// Responsibilities of each component for `x` (Eq. 9); they sum to 1.
    pub fn responsibilities(&self, x: &DVector<f64>) -> Vec<f64> {
        let _ = x;
        todo!("issue 2")
    }
    /// Returns a copy with component `i`'s mean replaced (used by the planner's
    /// component adjustment; every other component stays bit-identical).
    pub fn with_mean(&self, i: usize, mean: DVector<f64>) -> Self {
        let mut g = self.clone();
        g.components[i].mean = mean;
        g
    }
}

/// Validated EM parameters (builder, in the style of linfa's `GmmParams`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmmParams {
    /// Number of components K.
    pub n_components: usize,
    /// Iteration limit.
    pub max_iter: usize,
    /// Stop when the mean log-likelihood per sample gains less than this.
    pub tolerance: f64,
    /// Ridge added to each covariance diagonal.
    pub reg_covar: f64,
    /// Number of restarts (best log-likelihood kept).
    pub n_init: usize,
    /// Seed of every random choice.
    pub seed: u64,
}

impl GmmParams {
    /// Defaults: 100 iterations, tolerance 1e-3, ridge 1e-6, 1 restart, seed 0.
    pub fn new(n_components: usize) -> Self {
        Self { n_components, max_iter: 100, tolerance: 1e-3, reg_covar: 1e-6, n_init: 1, seed: 0 }
    }
    /// Fits a GMM to `data` (one row per sample) with EM, k-means++ seeded.
    /// `on_iter(iteration, mean_log_likelihood)` is called after every EM step.
    /// Errors say what to change (e.g. "K=12 exceeds the 9 distinct samples; lower K").
    pub fn fit(&self, data: &[Vec<f64>], on_iter: &mut dyn FnMut(usize, f64)) -> Result<(Gmm, FitReport), LearnError> {
        let _ = (data, on_iter);
        todo!("issue 2")
    }
}

/// Outcome of one EM fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Total log-likelihood of the data.
    pub log_likelihood: f64,
    /// Mean log-likelihood per sample.
    pub mean_log_likelihood: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the tolerance was met before `max_iter`.
    pub converged: bool,
    /// Number of samples.
    pub samples: usize,
}
