//! Training a skill end to end: validate, align, fit (fixed K or selection).
use crate::{AlignConfig, Criterion, CriterionScore, Demonstration, Gmm, GmmParams, LearnError};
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
            components: ComponentChoice::Select {
                criterion: Criterion::Bic,
                min: 1,
                max: 10,
            },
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
///
/// Pipeline: [`crate::demo::validate_set`], [`crate::align()`] onto phase
/// [0, 1], then EM (Eq. 9-13) over rows `[phase, x, y(, z)]` for a fixed K or
/// for every K of the range, scored by BIC/AIC on the effective sample size
/// ([`crate::select::effective_sample_size`]); the lowest criterion wins. A
/// range whose upper end exceeds the number of distinct rows is cut there.
pub fn train(
    demos: &[Demonstration],
    config: &TrainConfig,
    progress: &mut dyn FnMut(TrainEvent),
) -> Result<TrainedModel, LearnError> {
    let dim = crate::demo::validate_set(demos)?;
    let aligned = crate::align(demos, &config.align)?;
    progress(TrainEvent::Aligned {
        rows: aligned.rows.len(),
    });
    let n_eff = crate::select::effective_sample_size(&aligned);
    let base = GmmParams {
        n_components: 1,
        max_iter: config.max_iter,
        tolerance: config.tolerance,
        reg_covar: config.reg_covar,
        n_init: config.restarts,
        seed: config.seed,
    };
    let (ks, criterion) = match &config.components {
        ComponentChoice::Fixed(k) => ((*k..=*k), None),
        ComponentChoice::Select {
            criterion,
            min,
            max,
        } => {
            if *min == 0 || min > max {
                return Err(LearnError::InvalidParameter {
                    name: "components",
                    problem: format!(
                        "range {min}..={max} is empty or starts at 0; use 1 <= min <= max"
                    ),
                });
            }
            if *max > MAX_COMPONENTS {
                return Err(LearnError::InvalidParameter {
                    name: "max_components",
                    problem: format!("{max} exceeds the limit of {MAX_COMPONENTS}; lower it"),
                });
            }
            ((*min..=*max), Some(*criterion))
        }
    };
    let mut table = Vec::new();
    let mut fits = Vec::new();
    for k in ks.clone() {
        let params = GmmParams {
            n_components: k,
            ..base.clone()
        };
        let mut on_iter = |iteration, mean_log_likelihood| {
            progress(TrainEvent::EmIteration {
                components: k,
                iteration,
                mean_log_likelihood,
            })
        };
        match params.fit(&aligned.rows, &mut on_iter) {
            Ok((gmm, rep)) => {
                let s = crate::select::score(
                    k,
                    dim + 1,
                    rep.log_likelihood,
                    rep.samples,
                    n_eff,
                    rep.iterations,
                    rep.converged,
                );
                progress(TrainEvent::CandidateDone(s.clone()));
                table.push(s);
                fits.push((gmm, rep));
            }
            // K beyond the distinct rows: stop the range there (only when selecting).
            Err(LearnError::InvalidParameter {
                name: "components", ..
            }) if criterion.is_some() && k > *ks.start() => break,
            Err(e) => return Err(e),
        }
    }
    let best_k = match criterion {
        Some(c) => crate::select::choose(&table, c).expect("at least one candidate"),
        None => *ks.start(),
    };
    let idx = table
        .iter()
        .position(|s| s.components == best_k)
        .expect("chosen K is in the table");
    let (gmm, rep) = fits.swap_remove(idx);
    Ok(TrainedModel {
        gmm,
        dim,
        duration: aligned.duration,
        start: aligned.start,
        goal: aligned.goal,
        report: TrainingReport {
            components: best_k,
            criterion,
            table,
            log_likelihood: rep.log_likelihood,
            mean_log_likelihood: rep.mean_log_likelihood,
            iterations: rep.iterations,
            converged: rep.converged,
            seed: config.seed,
            demonstration_ids: demos.iter().map(|d| d.id().to_string()).collect(),
            samples: rep.samples,
            effective_samples: n_eff,
        },
    })
}

/// Largest K accepted in a selection range.
pub const MAX_COMPONENTS: usize = 64;
