//! Gaussian mixture regression (Eq. 5-7).
use crate::Gmm;
use nalgebra::{DMatrix, DVector};

/// Conditional distribution of the output dimensions given the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Conditional {
    /// Conditional mean (Eq. 6 blended by the responsibilities of the input).
    pub mean: DVector<f64>,
    /// Conditional covariance (Eq. 7 plus the spread of the component means).
    pub covariance: DMatrix<f64>,
}

impl Gmm {
    /// GMR: the conditional mean and covariance of dimensions `outputs` given
    /// dimensions `inputs` at each row of `queries` (`queries[j].len() == inputs.len()`).
    pub fn conditional(&self, inputs: &[usize], outputs: &[usize], queries: &[Vec<f64>]) -> Vec<Conditional> {
        let _ = (inputs, outputs, queries);
        todo!("issue 2")
    }
    /// Shorthand for the skill layout: output = dims 1.., input = dim 0 (phase).
    pub fn regress_phase(&self, phases: &[f64]) -> Vec<Conditional> {
        let outputs: Vec<usize> = (1..self.dim()).collect();
        let q: Vec<Vec<f64>> = phases.iter().map(|&p| vec![p]).collect();
        self.conditional(&[0], &outputs, &q)
    }
}
