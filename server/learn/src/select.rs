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
/// tried, more so the denser the resampling. The count used here is a
/// property of the demonstrations, not of the sampling grid: **thinning at the
/// resolution of the demonstrations' own spread**.
///
/// * The spread is the pooled per-coordinate standard deviation of the
///   demonstrations about their per-phase mean,
///   `sigma = sqrt(sum_{d,j,c} (x_dc(j) - mean_c(j))^2 / (D N dim))`.
/// * Two equal Gaussians of standard deviation `sigma` can be told apart
///   (their mixture is bimodal) only when their centres are more than
///   `2 sigma` apart. So each demonstration is thinned along its own path:
///   a sample is kept when it lies at least `2 sigma` from the last kept one
///   ([`resolvable_samples`]); the kept samples are the demonstration's
///   independent observations of the skill's shape.
/// * `n_eff` is the sum of the kept counts over demonstrations, clamped to
///   `[2, n]`.
///
/// The count tends to `path length / (2 sigma)` per demonstration as the
/// resampling gets denser, so the criteria stop depending on the grid. With
/// a single demonstration (or identical copies, `sigma = 0`) there is no
/// spread: the demonstration counts as `N / tau` samples, `tau` being the
/// integrated autocorrelation time of its first differences
/// ([`integrated_autocorrelation_time`], mean over coordinates, clamped to
/// `[1, N]`).
pub fn effective_sample_size(aligned: &crate::AlignedData) -> f64 {
    let n_per = aligned.points_per_demo;
    let dim = aligned.dim;
    let n_demos = aligned.rows.len() / n_per.max(1);
    let total = aligned.rows.len() as f64;
    if n_demos == 0 || n_per < 4 || dim == 0 {
        return total.max(1.0);
    }
    let demo_rows = |d: usize| &aligned.rows[d * n_per..(d + 1) * n_per];
    let sigma = if n_demos >= 2 {
        let mut ss = 0.0;
        for j in 0..n_per {
            for c in 0..dim {
                let mean =
                    (0..n_demos).map(|e| demo_rows(e)[j][1 + c]).sum::<f64>() / n_demos as f64;
                ss += (0..n_demos)
                    .map(|e| (demo_rows(e)[j][1 + c] - mean).powi(2))
                    .sum::<f64>();
            }
        }
        (ss / (n_demos * n_per * dim) as f64).sqrt()
    } else {
        0.0
    };
    let n_eff = if sigma > 0.0 && sigma.is_finite() {
        (0..n_demos)
            .map(|d| {
                let path: Vec<&[f64]> = demo_rows(d).iter().map(|r| &r[1..]).collect();
                resolvable_samples(&path, 2.0 * sigma) as f64
            })
            .sum::<f64>()
    } else {
        // No spread to resolve against: one demonstration's worth of
        // samples, thinned by the correlation of its increments.
        let rows = demo_rows(0);
        let tau_sum: f64 = (0..dim)
            .map(|c| {
                let diffs: Vec<f64> = (1..n_per)
                    .map(|j| rows[j][1 + c] - rows[j - 1][1 + c])
                    .collect();
                integrated_autocorrelation_time(&diffs)
            })
            .sum();
        let tau = (tau_sum / dim as f64).clamp(1.0, n_per as f64);
        n_per as f64 / tau
    };
    n_eff.clamp(2.0_f64.min(total), total)
}

/// Number of samples kept when `path` is thinned to a minimum spacing of
/// `spacing`: the first sample is kept, then every sample whose Euclidean
/// distance to the last kept one is at least `spacing`. Tends to
/// `1 + length / spacing` for a path sampled densely enough, whatever the
/// sampling rate. Every sample is kept when `spacing` is not positive.
pub fn resolvable_samples(path: &[&[f64]], spacing: f64) -> usize {
    let Some(first) = path.first() else {
        return 0;
    };
    if !(spacing > 0.0) {
        return path.len();
    }
    let s2 = spacing * spacing;
    let mut last = *first;
    let mut kept = 1;
    for p in &path[1..] {
        let d2: f64 = p.iter().zip(last).map(|(a, b)| (a - b) * (a - b)).sum();
        if d2 >= s2 {
            kept += 1;
            last = p;
        }
    }
    kept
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
