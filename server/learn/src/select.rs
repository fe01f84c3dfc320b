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

/// One row of the criterion table (Schwarz 1978; Akaike 1974), scored on the
/// effective sample size (see [`effective_sample_size`]):
///
/// ```text
/// LL_eff = LL * n_eff / n
/// BIC    = -2 LL_eff + p ln(n_eff)
/// AIC    = -2 LL_eff + 2 p
/// p      = (K - 1) + K d + K d (d + 1) / 2     (full covariances)
/// ```
///
/// With `n_eff = n` these are the textbook criteria.
pub fn score(
    components: usize,
    dim: usize,
    log_likelihood: f64,
    samples: usize,
    effective_samples: f64,
    iterations: usize,
    converged: bool,
) -> CriterionScore {
    let p = crate::gmm::n_parameters(components, dim) as f64;
    let ll_eff = log_likelihood * effective_samples / samples as f64;
    CriterionScore {
        components,
        log_likelihood,
        bic: -2.0 * ll_eff + p * effective_samples.ln(),
        aic: -2.0 * ll_eff + 2.0 * p,
        iterations,
        converged,
    }
}

impl CriterionScore {
    /// The value of `criterion` for this row.
    pub fn value(&self, criterion: Criterion) -> f64 {
        match criterion {
            Criterion::Bic => self.bic,
            Criterion::Aic => self.aic,
        }
    }
}

/// The K with the lowest criterion value (the smaller K on exact ties).
/// `None` for an empty table.
pub fn choose(table: &[CriterionScore], criterion: Criterion) -> Option<usize> {
    table
        .iter()
        .min_by(|a, b| {
            a.value(criterion)
                .total_cmp(&b.value(criterion))
                .then(a.components.cmp(&b.components))
        })
        .map(|s| s.components)
}

/// Effective number of independent samples in aligned demonstrations.
///
/// Densely resampled trajectories are strongly autocorrelated: neighbouring
/// rows carry almost the same information, so the textbook BIC (which assumes
/// independent samples) keeps rewarding extra components up to the largest K
/// tried. The remedy used here is temporal thinning through the integrated
/// autocorrelation time: for each demonstration, the residual series is its
/// deviation from the across-demonstration mean at the same phase (with a
/// single demonstration: its first differences); per coordinate, the
/// integrated autocorrelation time `tau = 1 + 2 sum_l rho(l)` is estimated
/// with Geyer's initial monotone sequence
/// ([`integrated_autocorrelation_time`]); the demonstration contributes `N / tau` independent samples
/// (tau taken as the mean over coordinates, clamped to `[1, N]`). The total is
/// clamped to `[2, n]`.
pub fn effective_sample_size(aligned: &crate::AlignedData) -> f64 {
    let n_per = aligned.points_per_demo;
    let dim = aligned.dim;
    let n_demos = aligned.rows.len() / n_per.max(1);
    let total = aligned.rows.len() as f64;
    if n_demos == 0 || n_per < 4 {
        return total.max(1.0);
    }
    let demo_rows = |d: usize| &aligned.rows[d * n_per..(d + 1) * n_per];
    let mut n_eff = 0.0;
    for d in 0..n_demos {
        let mut tau_sum = 0.0;
        for c in 0..dim {
            let series: Vec<f64> = if n_demos >= 2 {
                (0..n_per)
                    .map(|j| {
                        let mean = (0..n_demos).map(|e| demo_rows(e)[j][1 + c]).sum::<f64>()
                            / n_demos as f64;
                        demo_rows(d)[j][1 + c] - mean
                    })
                    .collect()
            } else {
                (1..n_per)
                    .map(|j| demo_rows(d)[j][1 + c] - demo_rows(d)[j - 1][1 + c])
                    .collect()
            };
            tau_sum += integrated_autocorrelation_time(&series);
        }
        let tau = (tau_sum / dim as f64).clamp(1.0, n_per as f64);
        n_eff += n_per as f64 / tau;
    }
    n_eff.clamp(2.0_f64.min(total), total)
}

/// Integrated autocorrelation time `tau = 1 + 2 sum_{l>=1} rho(l)` by Geyer's
/// initial monotone sequence estimator: the sums of adjacent pairs
/// `G_m = rho(2m) + rho(2m+1)` (with `rho(0) = 1`) are accumulated while
/// positive and forced non-increasing, so `tau = 2 sum_m G_m - 1`. Robust to
/// the short-lag alternation that DTW step patterns leave in the residuals.
/// 1 for a constant or too short series.
pub fn integrated_autocorrelation_time(x: &[f64]) -> f64 {
    let n = x.len();
    if n < 4 {
        return 1.0;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
    if var <= 0.0 || !var.is_finite() {
        return 1.0;
    }
    let rho = |lag: usize| {
        (0..n - lag)
            .map(|i| (x[i] - mean) * (x[i + lag] - mean))
            .sum::<f64>()
            / n as f64
            / var
    };
    let mut sum = 0.0;
    let mut prev = f64::INFINITY;
    let mut m = 0;
    while 2 * m + 1 < n {
        let g = (if m == 0 { 1.0 } else { rho(2 * m) }) + rho(2 * m + 1);
        if g <= 0.0 {
            break;
        }
        let g = g.min(prev);
        sum += g;
        prev = g;
        m += 1;
    }
    (2.0 * sum - 1.0).max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textbook_criteria_when_n_eff_is_n() {
        // K=2, d=2: p = 1 + 4 + 6 = 11.
        let s = score(2, 2, -100.0, 50, 50.0, 7, true);
        assert!((s.bic - (200.0 + 11.0 * 50f64.ln())).abs() < 1e-12);
        assert!((s.aic - (200.0 + 22.0)).abs() < 1e-12);
        // Thinned: LL scaled by n_eff / n.
        let t = score(2, 2, -100.0, 50, 10.0, 7, true);
        assert!((t.bic - (40.0 + 11.0 * 10f64.ln())).abs() < 1e-12);
    }

    #[test]
    fn choose_lowest_then_smallest_k() {
        let row = |k, bic, aic| CriterionScore {
            components: k,
            log_likelihood: 0.0,
            bic,
            aic,
            iterations: 1,
            converged: true,
        };
        let t = vec![row(1, 5.0, 1.0), row(2, 3.0, 2.0), row(3, 3.0, 0.5)];
        assert_eq!(choose(&t, Criterion::Bic), Some(2));
        assert_eq!(choose(&t, Criterion::Aic), Some(3));
        assert_eq!(choose(&[], Criterion::Bic), None);
    }

    #[test]
    fn autocorrelation_time() {
        // Alternating series: rho(1) < 0, tau = 1.
        let alt: Vec<f64> = (0..100)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert_eq!(integrated_autocorrelation_time(&alt), 1.0);
        assert_eq!(integrated_autocorrelation_time(&[1.0; 10]), 1.0);
        // A smooth series is strongly correlated.
        let smooth: Vec<f64> = (0..200).map(|i| (i as f64 / 30.0).sin()).collect();
        assert!(integrated_autocorrelation_time(&smooth) > 10.0);
    }
}
