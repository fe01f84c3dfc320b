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
///   demonstrations about their per-phase mean path `m(j)`,
///   `sigma = sqrt(sum_{d,j,c} (x_dc(j) - m_c(j))^2 / (D N dim))`.
/// * Two equal Gaussians of standard deviation `sigma` can be told apart
///   (their mixture is bimodal) only when their centres are more than
///   `2 sigma` apart. The mean path is therefore thinned to points `2 sigma`
///   apart ([`resolvable_samples`]): `B` resolvable places along the skill.
/// * Each of the `D` demonstrations observes each of them once:
///   `n_eff = D B`, clamped to `[2, n]` (so never more than the rows).
///
/// `B` tends to `1 + path length / (2 sigma)` and stops depending on the
/// resampling density once the grid is finer than `2 sigma`. With a single
/// demonstration (or identical copies, `sigma = 0`) there is no spread: the
/// demonstration counts as `N / tau` samples, `tau` being the integrated
/// autocorrelation time of its first differences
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
    // Per-phase mean path and the pooled per-coordinate spread about it.
    let mean: Vec<Vec<f64>> = (0..n_per)
        .map(|j| {
            (0..dim)
                .map(|c| (0..n_demos).map(|e| demo_rows(e)[j][1 + c]).sum::<f64>() / n_demos as f64)
                .collect()
        })
        .collect();
    let mut ss = 0.0;
    for d in 0..n_demos {
        for (row, m) in demo_rows(d).iter().zip(&mean) {
            ss += (0..dim).map(|c| (row[1 + c] - m[c]).powi(2)).sum::<f64>();
        }
    }
    let sigma = (ss / (n_demos * n_per * dim) as f64).sqrt();
    // Identical copies leave only rounding in `sigma`: treat as no spread.
    let extent = mean
        .iter()
        .flatten()
        .fold(0.0_f64, |acc, v| acc.max(v.abs()));
    let n_eff = if sigma > 1e-12 * (1.0 + extent) && sigma.is_finite() {
        let path: Vec<&[f64]> = mean.iter().map(|r| &r[..]).collect();
        n_demos as f64 * resolvable_samples(&path, 2.0 * sigma)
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

/// Number of samples of `path` (a demonstration sampled evenly in phase)
/// that lie `spacing` apart: `1 + (N - 1) / l*`, where `l*` is the smallest
/// lag, in samples, at which the mean distance between samples `l` apart
/// (`m(l) = mean_j |x(j + l) - x(j)|`) reaches `spacing`, interpolated
/// linearly between integer lags (`m(0) = 0`). The lag is a phase interval,
/// `l* / (N - 1)`, and `m` is an average over all start phases, so the count
/// does not depend on how densely the path is sampled; white noise on the
/// samples biases `m` by the same amount at every density instead of
/// triggering extra samples as a greedy walk would. 1 when the path never
/// moves `spacing` away from itself; `N` when `spacing` is not positive or
/// neighbouring samples are already further apart.
pub fn resolvable_samples(path: &[&[f64]], spacing: f64) -> f64 {
    let n = path.len();
    if n < 2 || spacing.is_nan() || spacing <= 0.0 {
        return n as f64;
    }
    let dist = |a: &[f64], b: &[f64]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
    };
    let mut prev = 0.0;
    for lag in 1..n {
        let m = (0..n - lag)
            .map(|j| dist(path[j + lag], path[j]))
            .sum::<f64>()
            / (n - lag) as f64;
        if m >= spacing {
            let l_star = (lag - 1) as f64 + (spacing - prev) / (m - prev);
            return (1.0 + (n - 1) as f64 / l_star).min(n as f64);
        }
        prev = m;
    }
    1.0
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

    #[test]
    fn resolvable_samples_do_not_depend_on_the_sampling_density() {
        // A unit segment thinned to spacing 0.1: 11 places, at any density.
        for n in [101, 257, 1001, 4000] {
            let pts: Vec<Vec<f64>> = (0..n)
                .map(|i| vec![i as f64 / (n - 1) as f64, 0.0])
                .collect();
            let path: Vec<&[f64]> = pts.iter().map(|p| &p[..]).collect();
            let b = resolvable_samples(&path, 0.1);
            assert!((b - 11.0).abs() < 0.05, "n = {n}: {b}");
            // No spacing: every sample counts.
            assert_eq!(resolvable_samples(&path, 0.0), n as f64);
            // Coarser than the spacing: capped at the samples.
            let coarse: Vec<&[f64]> = path.iter().step_by((n - 1) / 4).copied().collect();
            assert_eq!(resolvable_samples(&coarse, 0.1), coarse.len() as f64);
            // Never moves that far: one place.
            assert_eq!(resolvable_samples(&path, 2.0), 1.0);
        }
    }

    fn aligned(demos: &[Vec<Vec<f64>>]) -> crate::AlignedData {
        let n = demos[0].len();
        crate::AlignedData {
            rows: demos
                .iter()
                .flat_map(|d| {
                    d.iter().enumerate().map(move |(j, p)| {
                        let mut r = vec![j as f64 / (n - 1) as f64];
                        r.extend(p);
                        r
                    })
                })
                .collect(),
            dim: demos[0][0].len(),
            duration: 1.0,
            start: demos[0][0].clone(),
            goal: demos[0][n - 1].clone(),
            points_per_demo: n,
            reference: 0,
            dtw_costs: vec![0.0; demos.len()],
        }
    }

    #[test]
    fn n_eff_counts_places_resolvable_by_the_spread() {
        // Three parallel unit segments, offsets -0.03, 0, +0.03 in y:
        // sigma = sqrt(2 * 0.03^2 / (3 * 2)) = 0.0173, 2 sigma = 0.0346,
        // 1 + 1 / 0.0346 = 29.9 places per demonstration, 89.6 in all,
        // whatever the density (capped by the rows when coarser).
        let make = |n: usize| {
            let demos: Vec<Vec<Vec<f64>>> = [-0.03, 0.0, 0.03]
                .iter()
                .map(|&o| (0..n).map(|i| vec![i as f64 / (n - 1) as f64, o]).collect())
                .collect();
            effective_sample_size(&aligned(&demos))
        };
        let expected = 3.0 * (1.0 + 1.0 / (2.0 * (0.0018f64 / 6.0).sqrt()));
        for n in [100, 400, 1000] {
            assert!((make(n) - expected).abs() < 0.5, "n = {n}: {}", make(n));
        }
        assert_eq!(make(20), 60.0);
        // Identical copies carry one demonstration's information.
        let one: Vec<Vec<f64>> = (0..100)
            .map(|i| vec![(i as f64 / 99.0).sin(), 0.5])
            .collect();
        let single = effective_sample_size(&aligned(std::slice::from_ref(&one)));
        let copies = effective_sample_size(&aligned(&[one.clone(), one.clone(), one]));
        assert_eq!(single, copies);
        assert!((2.0..=100.0).contains(&single));
    }
}
