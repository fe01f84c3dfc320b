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

impl TrainConfig {
    /// Checks every option without touching data (so a service can reject a
    /// request before streaming progress), with messages that say what to
    /// change. [`train`] calls it first.
    pub fn validate(&self) -> Result<(), LearnError> {
        self.align.validate()?;
        if self.max_iter > MAX_ITERATIONS {
            return Err(LearnError::InvalidParameter {
                name: "max_iter",
                problem: format!(
                    "{} exceeds the limit of {MAX_ITERATIONS}; lower it",
                    self.max_iter
                ),
            });
        }
        if self.restarts > MAX_RESTARTS {
            return Err(LearnError::InvalidParameter {
                name: "restarts",
                problem: format!(
                    "{} exceeds the limit of {MAX_RESTARTS}; lower it",
                    self.restarts
                ),
            });
        }
        let k = match &self.components {
            ComponentChoice::Fixed(k) if *k > MAX_COMPONENTS => {
                return Err(LearnError::InvalidParameter {
                    name: "components",
                    problem: format!("{k} exceeds the limit of {MAX_COMPONENTS}; lower it"),
                });
            }
            ComponentChoice::Fixed(k) => *k,
            ComponentChoice::Select { min, max, .. } => {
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
                *min
            }
        };
        GmmParams {
            n_components: k,
            max_iter: self.max_iter,
            tolerance: self.tolerance,
            reg_covar: self.reg_covar,
            n_init: self.restarts,
            seed: self.seed,
        }
        .validate()
    }

    /// [`TrainConfig::validate`], then the options against the data: a
    /// training on `demonstrations` demonstrations has `demonstrations ×
    /// resample_points` rows, and a mixture cannot have more components than
    /// rows (a fixed K, or the lower end of a range; [`train`] cuts a range's
    /// upper end at the rows).
    pub fn validate_for(&self, demonstrations: usize) -> Result<(), LearnError> {
        self.validate()?;
        let rows = demonstrations * self.align.resample_points;
        let k = match &self.components {
            ComponentChoice::Fixed(k) => *k,
            ComponentChoice::Select { min, .. } => *min,
        };
        if k > rows {
            return Err(LearnError::InvalidParameter {
                name: "components",
                problem: format!(
                    "{k} components need at least {k} rows, but {demonstrations} demonstrations x {} resampled points = {rows}; use fewer components or upload more demonstrations",
                    self.align.resample_points
                ),
            });
        }
        Ok(())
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
    /// Ids of the demonstrations left out of the fit as outliers
    /// ([`crate::consistency`]); empty when none were.
    #[serde(default)]
    pub excluded_demonstration_ids: Vec<String>,
    /// Whether EM continued from an earlier model ([`retrain_from`]) instead
    /// of starting from k-means++.
    #[serde(default)]
    pub warm_started: bool,
    /// The revision whose model a warm start continued from (set by the
    /// service that stores the model; None when not warm-started).
    #[serde(default)]
    pub warm_start_revision: Option<u64>,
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
    config.validate_for(demos.len())?;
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
            // The range was checked by `config.validate()` above.
        } => ((*min..=*max), Some(*criterion)),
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
        // The first K of the range is always fitted (its error returns above).
        #[allow(clippy::expect_used)]
        Some(c) => crate::select::choose(&table, c).expect("at least one candidate"),
        None => *ks.start(),
    };
    // `choose` picks among the table's rows, and a fixed K is the table's only row.
    #[allow(clippy::expect_used)]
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
            excluded_demonstration_ids: vec![],
            warm_started: false,
            warm_start_revision: None,
        },
    })
}

/// Incremental training (beyond the paper, cf. its refs. 19 and 20): when
/// demonstrations are added to a trained skill, re-align the whole set and
/// warm-start EM from `previous.gmm` ([`GmmParams::fit_from`]) with the same K,
/// instead of re-running k-means and the K selection from scratch. Usually
/// converges in a few iterations. `config.components` is ignored (K is kept);
/// the report's table holds the one refined fit, `criterion` is carried over.
pub fn retrain_from(
    previous: &TrainedModel,
    demos: &[Demonstration],
    config: &TrainConfig,
    progress: &mut dyn FnMut(TrainEvent),
) -> Result<TrainedModel, LearnError> {
    let dim = crate::demo::validate_set(demos)?;
    if dim != previous.dim {
        return Err(LearnError::InvalidDemonstrationSet(format!(
            "the skill is {}-D but the demonstrations are {dim}-D",
            previous.dim
        )));
    }
    let aligned = crate::align(demos, &config.align)?;
    progress(TrainEvent::Aligned {
        rows: aligned.rows.len(),
    });
    let n_eff = crate::select::effective_sample_size(&aligned);
    let k = previous.gmm.n_components();
    let params = GmmParams {
        n_components: k,
        max_iter: config.max_iter,
        tolerance: config.tolerance,
        reg_covar: config.reg_covar,
        n_init: 1,
        seed: config.seed,
    };
    let mut on_iter = |iteration, mean_log_likelihood| {
        progress(TrainEvent::EmIteration {
            components: k,
            iteration,
            mean_log_likelihood,
        })
    };
    let (gmm, rep) = params.fit_from(&previous.gmm, &aligned.rows, &mut on_iter)?;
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
    Ok(TrainedModel {
        gmm,
        dim,
        duration: aligned.duration,
        start: aligned.start,
        goal: aligned.goal,
        report: TrainingReport {
            components: k,
            criterion: previous.report.criterion,
            table: vec![s],
            log_likelihood: rep.log_likelihood,
            mean_log_likelihood: rep.mean_log_likelihood,
            iterations: rep.iterations,
            converged: rep.converged,
            seed: config.seed,
            demonstration_ids: demos.iter().map(|d| d.id().to_string()).collect(),
            samples: rep.samples,
            effective_samples: n_eff,
            excluded_demonstration_ids: vec![],
            warm_started: true,
            warm_start_revision: None,
        },
    })
}

/// Largest K accepted, fixed or as the upper end of a selection range.
pub const MAX_COMPONENTS: usize = 64;

/// Largest EM iteration limit accepted.
pub const MAX_ITERATIONS: usize = 100_000;

/// Largest number of EM restarts accepted.
pub const MAX_RESTARTS: usize = 100;

#[cfg(test)]
mod tests {
    use super::*;

    fn demos() -> Vec<Demonstration> {
        (0..3)
            .map(|d| {
                let n = 80 + 10 * d;
                let times: Vec<f64> = (0..n).map(|i| 0.02 * i as f64).collect();
                let pos = (0..n)
                    .map(|i| {
                        let s = i as f64 / (n - 1) as f64;
                        vec![
                            0.12 * s + 0.002 * (d as f64 - 1.0) * (3.0 * s).sin(),
                            0.1 * s * s + 0.03 * (std::f64::consts::PI * s).sin(),
                        ]
                    })
                    .collect();
                Demonstration::new(format!("d{d}"), times, pos).unwrap()
            })
            .collect()
    }

    #[test]
    fn train_fixed_k_and_serde_round_trip() {
        let mut events = 0;
        let m = train(
            &demos(),
            &TrainConfig {
                components: ComponentChoice::Fixed(4),
                ..TrainConfig::default()
            },
            &mut |_| events += 1,
        )
        .unwrap();
        assert!(events > 2);
        assert_eq!(m.report.components, 4);
        assert_eq!(m.report.criterion, None);
        assert_eq!(m.report.table.len(), 1);
        assert_eq!(m.report.demonstration_ids, vec!["d0", "d1", "d2"]);
        let s = serde_json::to_string(&m).unwrap();
        let back: TrainedModel = serde_json::from_str(&s).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn train_selects_and_reports_the_table() {
        let cfg = TrainConfig {
            components: ComponentChoice::Select {
                criterion: Criterion::Aic,
                min: 1,
                max: 5,
            },
            ..TrainConfig::default()
        };
        let m = train(&demos(), &cfg, &mut |_| {}).unwrap();
        assert_eq!(m.report.table.len(), 5);
        assert_eq!(
            Some(m.report.components),
            crate::select::choose(&m.report.table, Criterion::Aic)
        );
        assert_eq!(m.gmm.n_components(), m.report.components);
        // Deterministic.
        assert_eq!(train(&demos(), &cfg, &mut |_| {}).unwrap(), m);
    }

    #[test]
    fn retrain_warm_starts_from_the_previous_model() {
        let all = demos();
        let cfg = TrainConfig {
            components: ComponentChoice::Fixed(4),
            ..TrainConfig::default()
        };
        let first = train(&all[..2], &cfg, &mut |_| {}).unwrap();
        let warm = retrain_from(&first, &all, &cfg, &mut |_| {}).unwrap();
        let cold = train(&all, &cfg, &mut |_| {}).unwrap();
        assert_eq!(warm.gmm.n_components(), 4);
        assert_eq!(warm.report.demonstration_ids.len(), 3);
        assert!(warm.report.warm_started && !cold.report.warm_started);
        // As good a fit (mean log-likelihood within 1 %), no more iterations.
        assert!(
            warm.report.mean_log_likelihood
                > cold.report.mean_log_likelihood - 0.01 * cold.report.mean_log_likelihood.abs()
        );
        assert!(warm.report.iterations <= cold.report.iterations.max(3));
    }

    #[test]
    fn a_single_demonstration_trains() {
        let one = &demos()[..1];
        let cfg = TrainConfig {
            components: ComponentChoice::Select {
                criterion: Criterion::Bic,
                min: 1,
                max: 6,
            },
            ..TrainConfig::default()
        };
        let m = train(one, &cfg, &mut |_| {}).unwrap();
        assert!(m.report.effective_samples >= 2.0 && m.report.effective_samples <= 100.0);
        assert_eq!(m.report.samples, 100);
        let c = m.gmm.regress_phase(&[0.0, 1.0]);
        assert!((c[1].mean[0] - 0.12).abs() < 0.01, "{}", c[1].mean);
    }

    #[test]
    fn bad_parameters_say_what_to_change() {
        let e = train(
            &demos(),
            &TrainConfig {
                components: ComponentChoice::Fixed(301),
                ..TrainConfig::default()
            },
            &mut |_| {},
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid parameter components: 301 exceeds the limit of 64; lower it"
        );
        let few_rows = TrainConfig {
            components: ComponentChoice::Fixed(40),
            align: AlignConfig {
                resample_points: 10,
                ..AlignConfig::default()
            },
            ..TrainConfig::default()
        };
        let e = train(&demos(), &few_rows, &mut |_| {}).unwrap_err();
        assert!(
            e.to_string()
                .contains("40 components need at least 40 rows, but 3 demonstrations x 10 resampled points = 30"),
            "{e}"
        );
        let e = train(
            &demos(),
            &TrainConfig {
                tolerance: f64::NAN,
                ..TrainConfig::default()
            },
            &mut |_| {},
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                LearnError::InvalidParameter {
                    name: "tolerance",
                    ..
                }
            ),
            "{e}"
        );
        let e = train(
            &demos(),
            &TrainConfig {
                restarts: 0,
                ..TrainConfig::default()
            },
            &mut |_| {},
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                LearnError::InvalidParameter {
                    name: "restarts",
                    ..
                }
            ),
            "{e}"
        );
        assert!(train(&[], &TrainConfig::default(), &mut |_| {}).is_err());
        assert!(TrainConfig::default().validate().is_ok());
        assert!(
            TrainConfig {
                components: ComponentChoice::Fixed(0),
                ..TrainConfig::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn bad_ranges_are_rejected() {
        for (min, max) in [(0, 3), (4, 2), (1, 1000)] {
            let cfg = TrainConfig {
                components: ComponentChoice::Select {
                    criterion: Criterion::Bic,
                    min,
                    max,
                },
                ..TrainConfig::default()
            };
            assert!(train(&demos(), &cfg, &mut |_| {}).is_err());
        }
    }
}
